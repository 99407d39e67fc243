"""The simulated world: MuJoCo ground, friction, payload, disturbances, read-outs.

The simulator never knows which controller drives it. It takes a
``JointCommand`` and advances a whole number of physics steps; the joint PD
runs inside ``mj_step`` (see ``RobotModel._add_actuators``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from pedibench.core.errors import PedibenchError, TimingError
from pedibench.core.state import JointCommand, RobotState
from pedibench.robots.model import GROUND_CONAFFINITY, GROUND_CONTYPE, RobotModel, load_robot
from pedibench.robots.spec import DEFAULT_ROBOT
from pedibench.sim.scene_objects import SCENE_PREFIX, SceneConfig, SceneRuntime, add_scene_objects

SCENE_GEOM = 20  # geom category of task-scene objects (Simulator.contacts ignores them)


def steps_per_period(physics_dt_s: float, period_s: float) -> int:
    """Number of physics steps in one period; raises ``TimingError`` if not whole."""
    if physics_dt_s <= 0 or period_s <= 0:
        raise TimingError(physics_dt_s, period_s)
    ratio = period_s / physics_dt_s
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-6 * max(1.0, ratio):
        raise TimingError(physics_dt_s, period_s)
    return n


@dataclass(frozen=True)
class TerrainConfig:
    """Flat plane, or the paper's rough height field (uniform heights on a grid)."""

    kind: str = "flat"  # "flat" | "rough"
    amplitude_m: float = 0.08
    grid_m: float = 0.2
    size_m: float = 8.0  # side of the square patch centred on the origin
    seed: int = 0

    def __post_init__(self):
        if self.kind not in ("flat", "rough"):
            raise PedibenchError(f"terrain kind {self.kind!r}; valid: flat, rough")


def scaled_terrain(kind: str, seed: int, length_scale: float) -> TerrainConfig:
    """The paper's terrain (``TerrainConfig`` defaults) scaled as a whole to a robot ``length_scale`` times
    ANYmal C's size: heights, grid and patch, so the same random field (exactly the paper's at 1.0)."""
    L = length_scale
    d = TerrainConfig
    return TerrainConfig(kind=kind, seed=seed, amplitude_m=d.amplitude_m * L, grid_m=d.grid_m * L, size_m=d.size_m * L)


@dataclass(frozen=True)
class WorldConfig:
    robot: str = DEFAULT_ROBOT
    physics_dt_s: float = 0.0025  # 400 Hz PD, as in the paper
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    friction: float = 1.0  # ground sliding friction coefficient
    payload_kg: float = 0.0  # point mass rigidly attached at the swing foot
    scene: SceneConfig | None = None  # task-scene objects (pedibench.sim.scene_objects), posed for this episode


@dataclass(frozen=True)
class ForceDisturbance:
    """An external force on the base (``link="base"``) or at a foot (``link=leg``).

    ``force_n`` (3,) is in the world frame, applied at the base origin or the
    foot point from ``start_s`` for ``duration_s`` with a time ``profile``:
    ``constant``, ``ramp`` (linear from 0) or ``half_sine``.
    """

    link: str
    force_n: tuple[float, float, float]
    start_s: float = 0.0
    duration_s: float = math.inf
    profile: str = "constant"

    def __post_init__(self):
        if self.profile not in ("constant", "ramp", "half_sine"):
            raise PedibenchError(f"force profile {self.profile!r}; valid: constant, ramp, half_sine")

    def scale(self, t_s: float) -> float:
        tau = t_s - self.start_s
        if tau < 0 or tau > self.duration_s:
            return 0.0
        if self.profile == "constant":
            return 1.0
        if self.profile == "ramp":
            return min(1.0, tau / self.duration_s) if math.isfinite(self.duration_s) else 1.0
        return math.sin(math.pi * tau / self.duration_s)


@dataclass(frozen=True)
class TwistPushes:
    """The paper's pushes: every ``interval_s`` the base twist is set to a random
    vector, each component uniform in ±``max_lin_m_s`` / ±``max_ang_rad_s`` (world)."""

    interval_s: float = 3.0
    max_lin_m_s: float = 0.6
    max_ang_rad_s: float = 0.6
    seed: int = 0


class Simulator:
    """One MuJoCo world with one robot in it."""

    def __init__(self, cfg: WorldConfig, disturbances: tuple = ()):
        self.cfg = cfg
        self.robot: RobotModel = load_robot(cfg.robot)
        self.model = build_world_model(self.robot, cfg)
        self.data = mujoco.MjData(self.model)
        self.disturbances = tuple(disturbances)
        self._index()
        self._cache_views()
        # Task-scene object logic (latch, release, contact force), run after every physics step.
        self.scene: SceneRuntime | None = None
        if cfg.scene is not None:
            swing_site = int(self.foot_sites[self.robot.spec.swing_index])
            robot_geoms = (self.geom_category >= 0) & (self.geom_category < SCENE_GEOM)
            self.scene = SceneRuntime(self.model, cfg.scene, robot_geoms, swing_site)
        self._pd_on: bool | None = True  # None: mixed per joint (apply_drive)
        self._built_joint_props: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # set_joint_properties
        self._next_push_s = math.inf
        self._push_rng = np.random.default_rng(0)
        self.reset()

    # ------------------------------------------------------------------ set-up
    def _index(self) -> None:
        m, spec = self.model, self.robot.spec
        jn = self.robot.joint_names
        if [m.joint(i + 1).name for i in range(len(jn))] != list(jn) or list(m.jnt_dofadr[1 : 1 + len(jn)]) != list(
            range(6, 6 + len(jn))
        ):
            raise PedibenchError("MuJoCo joint order does not match the robot spec")
        self.base_body = m.body("base").id
        self.foot_sites = np.array([m.site(f).id for f in spec.foot_frames])
        self.foot_bodies = self.model.site_bodyid[self.foot_sites]
        self.pd_ids = np.array([m.actuator(f"pd_{n}").id for n in jn])
        self.ff_ids = np.array([m.actuator(f"ff_{n}").id for n in jn])
        self.kp = m.actuator_gainprm[self.pd_ids, 0].copy()
        self.kd = -m.actuator_biasprm[self.pd_ids, 2].copy()
        self.joint_dof = np.array([m.joint(n).dofadr[0] for n in jn])
        self.nq_robot, self.nv_robot = spec.nq, spec.nv  # scene objects' coordinates follow the robot's
        # geom category: -1 not robot, 0..n_legs-1 foot sphere of that leg, 10 base, 11 other leg link,
        # 20 scene object
        # (a foot touching a scene object is not a foot contact)
        cat = np.full(m.ngeom, -1)
        foot_geom_names = {}
        for i, _fg in enumerate(self.robot.foot_geoms):
            for gi in range(m.ngeom):
                if m.geom_bodyid[gi] == self.foot_bodies[i] and m.geom_type[gi] == mujoco.mjtGeom.mjGEOM_SPHERE:
                    foot_geom_names[gi] = i
        scene_geoms = {gi for gi in range(m.ngeom) if (m.geom(gi).name or "").startswith(SCENE_PREFIX)}
        for gi in range(m.ngeom):
            b = m.geom_bodyid[gi]
            if gi in scene_geoms:
                cat[gi] = SCENE_GEOM
                continue
            if b == 0:
                continue
            if gi in foot_geom_names:
                cat[gi] = foot_geom_names[gi]
            elif b == self.base_body:
                cat[gi] = 10
            else:
                cat[gi] = 11
        self.geom_category = cat
        self._geom_category_list = cat.tolist()
        self._contacts_time = -1.0
        self._contacts: tuple[np.ndarray, bool, int] = (np.zeros(len(self.foot_sites), dtype=bool), False, 0)

    def _cache_views(self) -> None:
        """Views into ``self.data``'s buffers, made once: each attribute read of an ``MjData`` field builds a
        new NumPy wrapper, which costs as much as the copy itself at 400 Hz. MjData never reallocates them."""
        d = self.data
        self._qpos, self._qvel, self._ctrl = d.qpos, d.qvel, d.ctrl
        self._joint_torque = d.qfrc_actuator[6 : self.nv_robot]  # joint dofs follow the 6 free-joint dofs
        self._base_xmat = d.xmat[self.base_body].reshape(3, 3)
        self._site_xpos = d.site_xpos
        self._foot_index = as_slice(self.foot_sites)
        self._pd_index, self._ff_index = as_slice(self.pd_ids), as_slice(self.ff_ids)
        self._n_act = len(self.pd_ids)

    # ------------------------------------------------------------------ joint properties (fidelity's hook)
    def set_joint_properties(self, damping_nm_s_per_rad, friction_nm) -> None:
        """Write the robot joints' damping (N m s/rad) and dry friction (N m), scalars or (n_joints,);
        the first call keeps the as-built values (and actuator-force ranges) for ``restore_joint_properties``."""
        m, dofs = self.model, self.joint_dof
        if self._built_joint_props is None:
            jnt = m.dof_jntid[dofs]
            self._built_joint_props = (
                m.dof_damping[dofs].copy(),
                m.dof_frictionloss[dofs].copy(),
                m.jnt_actfrcrange[jnt].copy(),
            )
        m.dof_damping[dofs] = damping_nm_s_per_rad
        m.dof_frictionloss[dofs] = friction_nm

    def restore_joint_properties(self) -> None:
        """Put back the as-built joint damping, friction and actuator-force ranges; a no-op when
        ``set_joint_properties`` was never called (or already restored)."""
        saved = self._built_joint_props
        if saved is None:
            return
        m, dofs = self.model, self.joint_dof
        m.dof_damping[dofs], m.dof_frictionloss[dofs], m.jnt_actfrcrange[m.dof_jntid[dofs]] = saved
        self._built_joint_props = None

    def reset(self, joint_pos_rad: np.ndarray | None = None, seed: int = 0) -> RobotState:
        """Nominal stance at the origin, standing on the ground (terrain-aware)."""
        d, r = self.data, self.robot
        mujoco.mj_resetData(self.model, d)
        self._contacts_time = -1.0
        q = r.nominal_joint_pos_rad if joint_pos_rad is None else np.asarray(joint_pos_rad, float)
        d.qpos[7 : self.nq_robot] = q
        d.qpos[3:7] = (1, 0, 0, 0)
        feet_xy = r.foot_positions(r.pin_q([0, 0, 0], [1, 0, 0, 0], q))[:, :2]
        mujoco.mj_kinematics(self.model, d)  # places the ground geom for the ray casts
        ground = max(self.ground_height(x, y, r.spec.foot_probe_radius_m) for x, y in feet_xy)
        d.qpos[:3] = (0.0, 0.0, r.standing_base_height(q) + ground + 0.002)
        d.ctrl[self.pd_ids] = q
        d.ctrl[self.ff_ids] = 0.0
        self._set_pd(True)
        self._push_rng = np.random.default_rng(seed)
        pushes = [x for x in self.disturbances if isinstance(x, TwistPushes)]
        self._next_push_s = pushes[0].interval_s if pushes else math.inf
        if self.scene is not None:
            self.scene.reset(d)
        mujoco.mj_forward(self.model, d)
        return self.state()

    def ground_height(self, x: float, y: float, radius_m: float = 0.0) -> float:
        """Highest ground (m) within ``radius_m`` of a world point (x, y), as MuJoCo collides with it."""
        if self.cfg.terrain.kind == "flat":
            return 0.0
        return ground_height_near(self.model, self.data, self.model.geom("ground").id, x, y, radius_m)

    # ---------------------------------------------------------------- stepping
    def _set_pd(self, on: bool) -> None:
        if on == self._pd_on:
            return
        m = self.model
        m.actuator_gainprm[self.pd_ids, 0] = self.kp if on else 0.0
        m.actuator_biasprm[self.pd_ids, 1] = -self.kp if on else 0.0
        m.actuator_biasprm[self.pd_ids, 2] = -self.kd if on else 0.0
        self._pd_on = on

    def apply_drive(self, pd_on: np.ndarray, pd_target_rad: np.ndarray, torque_nm: np.ndarray) -> None:
        """Actuation hook (``pedibench.fidelity.actuation``): per joint, the PD actuator on (towards
        ``pd_target_rad``) or off, plus ``torque_nm`` through the torque actuator, until the next call."""
        m, d = self.model, self.data
        on = np.asarray(pd_on, float)
        m.actuator_gainprm[self.pd_ids, 0] = self.kp * on
        m.actuator_biasprm[self.pd_ids, 1] = -self.kp * on
        m.actuator_biasprm[self.pd_ids, 2] = -self.kd * on
        self._pd_on = None  # mixed: the next apply() rewrites every gain
        d.ctrl[self.pd_ids] = pd_target_rad
        d.ctrl[self.ff_ids] = torque_nm

    def apply(self, cmd: JointCommand) -> None:
        """Hold ``cmd`` until the next call."""
        ctrl = self._ctrl
        ff = np.zeros(self._n_act) if cmd.torque_ff_nm is None else np.asarray(cmd.torque_ff_nm, float)
        if cmd.joint_pos_target_rad is None:
            self._set_pd(False)
        else:
            self._set_pd(True)
            ctrl[self._pd_index] = cmd.joint_pos_target_rad
            if cmd.joint_vel_target_rad_s is not None:
                ff = ff + self.kd * np.asarray(cmd.joint_vel_target_rad_s, float)
        ctrl[self._ff_index] = ff

    def step(self, n_steps: int = 1) -> None:
        """Advance ``n_steps`` physics steps; disturbances update once per call."""
        if self.disturbances:
            self._apply_disturbances(self.data.time)
        if self.scene is None:
            mujoco.mj_step(self.model, self.data, nstep=n_steps)
            return
        for _ in range(n_steps):
            mujoco.mj_step(self.model, self.data)
            self.scene.after_step(self.data)

    def _apply_disturbances(self, t: float) -> None:
        d = self.data
        if not self.disturbances:
            return
        d.xfrc_applied[:] = 0.0
        for dist in self.disturbances:
            if isinstance(dist, ForceDisturbance):
                s = dist.scale(t)
                if s == 0.0:
                    continue
                f = s * np.asarray(dist.force_n, float)
                if dist.link == "base":
                    body, point = self.base_body, d.xpos[self.base_body]
                else:
                    leg = self.robot.spec.legs.index(dist.link)
                    body, point = self.foot_bodies[leg], d.site_xpos[self.foot_sites[leg]]
                # xfrc_applied acts at the body CoM: add the moment of the offset.
                d.xfrc_applied[body, :3] += f
                d.xfrc_applied[body, 3:] += np.cross(point - d.xipos[body], f)
            elif isinstance(dist, TwistPushes) and t + 1e-9 >= self._next_push_s:
                rng = self._push_rng
                d.qvel[:3] = rng.uniform(-dist.max_lin_m_s, dist.max_lin_m_s, 3)
                R = d.xmat[self.base_body].reshape(3, 3)  # free-joint angular velocity is in the base frame
                d.qvel[3:6] = R.T @ rng.uniform(-dist.max_ang_rad_s, dist.max_ang_rad_s, 3)
                self._next_push_s += dist.interval_s

    # ---------------------------------------------------------------- read-out
    def state(self) -> RobotState:
        d = self.data
        # mj_step leaves xmat/site_xpos at the pre-step pose but qpos/qvel at the post-step one; re-run
        # the kinematics (~2 us) so that every field describes one instant. Contacts stay those of the
        # last step's collision pass.
        mujoco.mj_kinematics(self.model, d)
        # One copy per MuJoCo buffer; the state's fields are views into these copies.
        qpos, qvel = self._qpos.copy(), self._qvel.copy()
        nq, nv = self.nq_robot, self.nv_robot
        return RobotState(
            float(d.time),  # time_s
            qpos[:3],  # base_pos_world
            qpos[3:7],  # base_quat_wxyz
            qvel[:3],  # base_linvel_world
            qvel[3:6],  # base_angvel_base
            qpos[7:nq],  # joint_pos_rad
            qvel[6:nv],  # joint_vel_rad_s
            self._joint_torque.copy(),  # joint_torque_nm
            self._site_xpos[self._foot_index].copy(),  # foot_pos_world (a slice is a view: copy it)
            self.contacts()[0].copy(),  # foot_contact
            self._base_xmat.copy(),  # base_rotation
        )

    def contacts(self) -> tuple[np.ndarray, bool, int]:
        """(foot_contact (n_legs,) bool, base touches ground, number of leg-link ground contacts)."""
        d = self.data
        if self._contacts_time == d.time:
            return self._contacts
        feet = np.zeros(len(self.foot_sites), dtype=bool)
        base_hit, n_leg = False, 0
        cat = self._geom_category_list
        # Plain Python over a handful of contacts beats numpy's per-call overhead here.
        for a, b in d.contact.geom[: d.ncon].tolist():
            c = max(cat[a], cat[b])
            if 0 <= c < 10:
                feet[c] = True
            elif c == 10:
                base_hit = True
            elif c == 11:
                n_leg += 1
        self._contacts_time = d.time
        self._contacts = (feet, base_hit, n_leg)
        return self._contacts

    def fallen(self) -> bool:
        """Base touches the ground, or the base is tilted more than 60 degrees."""
        _, base_hit, _ = self.contacts()
        zz = self._base_xmat[2, 2]  # world z of the base z axis
        return base_hit or zz < 0.5


def as_slice(ids: np.ndarray) -> slice | np.ndarray:
    """``ids`` as a slice when they are consecutive (indexing with it is a view, and cheaper), else ``ids``."""
    ids = np.asarray(ids)
    if ids.size and np.array_equal(ids, np.arange(ids[0], ids[0] + ids.size)):
        return slice(int(ids[0]), int(ids[0]) + ids.size)
    return ids


_PROBE_DIRECTIONS = np.vstack(
    [[0.0, 0.0]] + [r * np.array([np.cos(a), np.sin(a)]) for r in (0.5, 1.0) for a in np.arange(8) * np.pi / 4]
)


def ground_height_near(
    model: mujoco.MjModel, data: mujoco.MjData, ground_geom: int, x: float, y: float, radius_m: float
) -> float:
    """Highest height-field point (m) found by vertical rays at (x, y) and on two rings of ``radius_m``.

    Ray casts hit MuJoCo's triangulated height field itself; interpolating the grid instead is off by
    up to ~5 cm on the paper's terrain, enough to spawn stance feet 2.5 cm deep. ``data`` must hold
    the ground geom's pose (any ``mj_kinematics``: the geom is static).
    """
    hf = int(model.geom_dataid[ground_geom])
    top = float(data.geom_xpos[ground_geom, 2] + model.hfield_size[hf, 2] + 1.0)
    down = np.array([0.0, 0.0, -1.0])
    best = -math.inf
    for dx, dy in _PROBE_DIRECTIONS * radius_m:
        dist = mujoco.mj_rayHfield(model, data, ground_geom, np.array([x + dx, y + dy, top]), down)
        if dist >= 0:
            best = max(best, top - dist)
    if best == -math.inf:
        half = model.hfield_size[hf, :2].tolist()
        raise PedibenchError(
            f"no ground under ({x:.3f}, {y:.3f}) m: the height field spans +-{half} m around "
            f"{data.geom_xpos[ground_geom, :2].tolist()} (or its pose was never computed: run mj_kinematics)"
        )
    return best


# -------------------------------------------------------------------- building
_TERRAIN_CACHE: dict[TerrainConfig, np.ndarray] = {}


def terrain_heights(t: TerrainConfig) -> np.ndarray:
    """(n, n) heights (m) on the grid, rows along y; seeded, uniform in ±amplitude."""
    if t not in _TERRAIN_CACHE:
        n = int(round(t.size_m / t.grid_m)) + 1
        rng = np.random.default_rng(t.seed)
        _TERRAIN_CACHE[t] = rng.uniform(-t.amplitude_m, t.amplitude_m, (n, n))
    return _TERRAIN_CACHE[t]


def build_world_spec(robot: RobotModel, cfg: WorldConfig) -> mujoco.MjSpec:
    spec = robot.mjspec()
    spec.option.timestep = cfg.physics_dt_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST  # stiff PD damping, implicitly
    # Elliptic cones, impratio 10 and 3 no-slip iterations remove the soft-contact creep that
    # otherwise lets a standing robot's feet slide ~9 cm in 9 s on the rough terrain.
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.option.noslip_iterations = 3
    spec.worldbody.add_light(pos=[0, 0, 4], dir=[0, 0, -1])
    # priority 1: the ground's friction wins over the robot's (MuJoCo otherwise takes the max).
    common = dict(
        contype=GROUND_CONTYPE,
        conaffinity=GROUND_CONAFFINITY,
        friction=[cfg.friction, 0.005, 0.0001],
        priority=1,
        rgba=[0.35, 0.45, 0.4, 1],
    )
    t = cfg.terrain
    if t.kind == "flat":
        spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], **common)
    else:
        h = terrain_heights(t)
        n = h.shape[0]
        # MuJoCo rescales height-field data to [0, 1]; hand it exactly that, so heights match h.
        lo, hi = float(h.min()), float(h.max())
        hi = max(hi, lo + 1e-6)  # a zero-amplitude field would divide by zero
        spec.add_hfield(
            name="terrain",
            size=[t.size_m / 2, t.size_m / 2, hi - lo, 0.1],
            nrow=n,
            ncol=n,
            userdata=((h - lo) / (hi - lo)).ravel().tolist(),
        )
        spec.worldbody.add_geom(
            name="ground", type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="terrain", pos=[0, 0, lo], **common
        )
    if cfg.payload_kg > 0:
        site = spec.site(robot.spec.swing_foot_frame)
        body = site.parent.add_body(name="payload", pos=site.pos)
        body.mass = cfg.payload_kg
        body.ipos = [0, 0, 0]
        body.inertia = [1e-5, 1e-5, 1e-5]
        body.explicitinertial = True
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[0.03 * robot.spec.length_scale, 0, 0],  # visual only
            contype=0,
            conaffinity=0,
            rgba=[0.2, 0.2, 0.9, 1],
        )
    if cfg.scene is not None:
        add_scene_objects(spec, cfg.scene, robot.spec.swing_foot_frame)
    return spec


def build_world_model(robot: RobotModel, cfg: WorldConfig) -> mujoco.MjModel:
    return build_world_spec(robot, cfg).compile()
