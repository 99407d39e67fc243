"""Task-scene objects in the MuJoCo world: MjSpec builders and the per-step object logic.

A ``SceneConfig`` is one episode's concrete scene: its kind, the pose of its object (world frame,
already randomised) and its parameters. ``add_scene_objects`` adds the bodies, joints and springs to
the world ``MjSpec``; ``SceneRuntime`` is the simulator-side hook called after every physics step:
it releases the door latch when the handle passes its angle, drops the backpack over the box, and
keeps the peak robot-object contact force. It never knows the controller.

Object frame: origin at the object's reference point on the ground, x pointing away from the robot
(into the wall or door, the direction of a push), z up; ``yaw_rad`` turns it about the world z axis.
Reference points: ``button_press`` the button centre on the wall face (at ground height),
``door_push`` and ``door_walk_through`` the hinge axis on the door's robot-side face, ``box_push`` the box centre,
``backpack_transport`` the container's centre, ``fridge_pull`` the hinge axis on the door's front face
(the door extends to -y and opens towards the robot).

Collision bits: the robot has contype 2 / conaffinity 1, the ground 1 / 2 (``robot_model``). Scene
objects use contype 1 / conaffinity 1|2|4, so they touch the robot, the ground and each other. The
carried backpack uses 4 / 4 (it touches only the container) until it is released, then 4 / 5: the
ground too, never the robot (it starts inside the shank it hung on).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

# The scene definitions (kinds, parameters, SceneConfig) live in scene_config.py (no MuJoCo); importable here too.
from pedibench.sim.scene_config import DOOR_KINDS, SCENE_KINDS, SCENE_PARAMS, SceneConfig, unit_scale

__all__ = [
    "DOOR_KINDS",
    "SCENE_KINDS",
    "SCENE_PARAMS",
    "SceneConfig",
    "SceneRuntime",
    "add_scene_objects",
    "unit_scale",
]

SCENE_PREFIX = "scene_"
BAG_CLEARANCE_M = 0.03  # the carried backpack's bottom above the foot frame (along the shank), x length_scale
OBJ_CONTYPE, OBJ_CONAFFINITY = 1, 7
CARRIED_CONTYPE, CARRIED_CONAFFINITY = 4, 4
RELEASED_CONTYPE, RELEASED_CONAFFINITY = 4, 5


def _geom(body, name: str, size, pos, rgba, **kw):
    return body.add_geom(
        name=SCENE_PREFIX + name,
        type=kw.pop("type", mujoco.mjtGeom.mjGEOM_BOX),
        size=list(size),
        pos=list(pos),
        rgba=list(rgba),
        contype=kw.pop("contype", OBJ_CONTYPE),
        conaffinity=kw.pop("conaffinity", OBJ_CONAFFINITY),
        **kw,
    )


def _inertial(body, mass_kg: float, half, com=(0.0, 0.0, 0.0)) -> None:
    """Explicit mass and box inertia (the robot's spec does not infer inertia from geoms)."""
    x, y, z = (2 * h for h in half)
    body.mass, body.ipos, body.explicitinertial = mass_kg, list(com), True
    body.inertia = [mass_kg / 12 * (y * y + z * z), mass_kg / 12 * (x * x + z * z), mass_kg / 12 * (x * x + y * y)]


def _joint(body, name: str, kind, axis, rng=None, stiffness=0.0, springref=0.0, damping=0.0):
    j = body.add_joint(name=SCENE_PREFIX + name, type=kind, axis=list(axis))
    # MuJoCo 4: stiffness and damping are polynomial coefficients (linear first)
    j.stiffness, j.springref, j.damping = [stiffness, 0.0, 0.0], springref, [damping, 0.0, 0.0]
    if rng is not None:
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.range = list(rng)
    return j


def add_scene_objects(spec: mujoco.MjSpec, scene: SceneConfig, swing_foot_site: str) -> None:
    """Add ``scene``'s bodies to the world ``spec`` (after the robot, so its qpos stays first)."""
    pos = [scene.x_m, scene.y_m, 0.0]
    root = spec.worldbody.add_body(name=SCENE_PREFIX + "root", pos=pos, quat=scene.quat_wxyz())
    build = {
        "button_press": _button,
        "door_push": _door,
        "door_walk_through": _door_in_wall,
        "box_push": _box,
        "backpack_transport": _backpack,
        "fridge_pull": _fridge,
    }
    build[scene.kind](spec, root, scene, swing_foot_site)


def _v(L: float, *xs: float) -> tuple[float, ...]:
    """Lengths (ANYmal C's) scaled by ``L``."""
    return tuple(x * L for x in xs)


def _button(spec, root, sc: SceneConfig, _site) -> None:
    L, M = sc.length_scale, sc.mass_scale
    h = sc.p("height_m")
    # The wall: 0.1 m thick behind x = 0, 1.2 m wide, from the ground to 0.3 m above the button (x L).
    top = h + 0.3 * L
    _geom(root, "wall", (0.05 * L, 0.6 * L, top / 2), (0.05 * L, 0, top / 2), (0.8, 0.8, 0.75, 1))
    b = root.add_body(name=SCENE_PREFIX + "button", pos=[0, 0, h])
    # Pressing moves it along +x (into the wall); the spring returns it to 0 (damping 2 N s/m x M / L).
    stroke = (0.0, sc.p("travel_m"))
    _joint(b, "button", mujoco.mjtJoint.mjJNT_SLIDE, (1, 0, 0), stroke, sc.p("stiffness_n_m"), 0, 2.0 * M / L)
    _inertial(b, 0.02 * M, _v(L, 0.01, 0.015, 0.025), _v(L, -0.01, 0, 0))
    # 0.03 m wide (y) x 0.05 m tall (z), standing 0.02 m out of the wall face (x L).
    _geom(b, "button", _v(L, 0.01, 0.015, 0.025), _v(L, -0.01, 0, 0), (0.9, 0.1, 0.1, 1))
    # It slides into the wall: the pair never collides (a static parent is not filtered by MuJoCo).
    spec.add_exclude(bodyname1=root.name, bodyname2=b.name)


def _door(spec, root, sc: SceneConfig, _site) -> None:
    L, M = sc.length_scale, sc.mass_scale
    w, hh, t = sc.p("width_m"), sc.p("handle_height_m"), 0.04 * L
    # Hinge axis at the origin, door along +y; +angle opens it away from the robot (about -z).
    d = root.add_body(name=SCENE_PREFIX + "door", pos=[0, 0, 0])
    _joint(
        d,
        "door",
        mujoco.mjtJoint.mjJNT_HINGE,
        (0, 0, -1),
        (0.0, math.radians(100)),
        sc.p("hinge_stiffness_nm_rad"),
        0.0,
        sc.p("hinge_damping_nms_rad"),
    )
    _geom(d, "door", (t / 2, w / 2, 0.5 * L), (t / 2, w / 2, 0.53 * L), (0.6, 0.45, 0.3, 1))
    _inertial(d, 8.0 * M, (t / 2, w / 2, 0.5 * L), (t / 2, w / 2, 0.53 * L))
    # Lever handle: pivot 0.37 m from the hinge, 0.04 m in front of the door, lever 0.15 m towards the hinge
    # (x L); +angle turns its end down. A preloaded spring holds it up against its stop at 0.
    r_pivot = sc.p("push_radius_m") + 0.12 * L
    hd = d.add_body(name=SCENE_PREFIX + "handle", pos=[-0.04 * L, r_pivot, hh])
    k_handle, c_handle = sc.p("handle_stiffness_nm_rad"), 0.02 * M * L
    _joint(hd, "handle", mujoco.mjtJoint.mjJNT_HINGE, (1, 0, 0), (0.0, 0.6), k_handle, -0.3, c_handle)
    _geom(hd, "handle", _v(L, 0.015, 0.075, 0.012), _v(L, 0, -0.075, 0), (0.75, 0.75, 0.8, 1))
    _geom(hd, "handle_neck", _v(L, 0.01, 0.01, 0.01), _v(L, 0.025, 0, 0), (0.75, 0.75, 0.8, 1))
    _inertial(hd, 0.1 * M, _v(L, 0.015, 0.075, 0.012), _v(L, 0, -0.075, 0))


def _door_in_wall(spec, root, sc: SceneConfig, site) -> None:
    """``_door`` in a wall: ``wall_m`` of wall on either side of the doorway, in the door's closed plane."""
    _door(spec, root, sc, site)
    L = sc.length_scale
    w, t, h, wall = sc.p("width_m"), 0.04 * L, 1.1 * L, sc.p("wall_m")
    gap = 0.05 * L  # the door's hinge-side edge swings into -y as it opens: the wall leaves it room
    col = (0.8, 0.8, 0.75, 1)
    _geom(root, "wall_hinge_side", (t / 2, wall / 2, h / 2), (t / 2, -gap - wall / 2, h / 2), col)
    _geom(root, "wall_latch_side", (t / 2, wall / 2, h / 2), (t / 2, w + 0.005 * L + wall / 2, h / 2), col)
    # the door leaf turns in the wall's plane: the static walls and the door never collide
    spec.add_exclude(bodyname1=root.name, bodyname2=SCENE_PREFIX + "door")


def _fridge(spec, root, sc: SceneConfig, _site) -> None:
    L, M = sc.length_scale, sc.mass_scale
    w, t, h = sc.p("width_m"), sc.p("thickness_m"), 1.0 * L
    col = (0.92, 0.92, 0.95, 1)
    # The cabinet behind the door (static), 5 mm behind it (x L).
    _geom(root, "fridge_cabinet", (0.3 * L, w / 2, h / 2), (t + 0.005 * L + 0.3 * L, -w / 2, h / 2), col)
    d = root.add_body(name=SCENE_PREFIX + "fridge_door", pos=[0, 0, 0])
    k = sc.p("hinge_stiffness_nm_rad")
    # +angle (about -z) swings the free edge towards the robot; springref < 0 preloads it shut (the seal)
    _joint(
        d,
        "fridge_door",
        mujoco.mjtJoint.mjJNT_HINGE,
        (0, 0, -1),
        (0.0, math.radians(100)),
        k,
        -sc.p("seal_torque_nm") / k,
        sc.p("hinge_damping_nms_rad"),
    )
    _geom(d, "fridge_door", (t / 2, w / 2, h / 2 - 0.02 * L), (t / 2, -w / 2, h / 2 + 0.02 * L), col)
    spec.geom(SCENE_PREFIX + "fridge_door").friction = [sc.p("friction"), 0.005, 0.0001]
    spec.geom(SCENE_PREFIX + "fridge_door").priority = 2
    _inertial(d, 6.0 * M, (t / 2, w / 2, h / 2 - 0.02 * L), (t / 2, -w / 2, h / 2 + 0.02 * L))
    spec.add_exclude(bodyname1=root.name, bodyname2=d.name)


def _box(spec, root, sc: SceneConfig, _site) -> None:
    s, h = sc.p("side_m"), sc.p("height_m")
    # A free body must hang from the world body: posed in the world frame.
    b = spec.worldbody.add_body(name=SCENE_PREFIX + "box", pos=[sc.x_m, sc.y_m, h / 2], quat=sc.quat_wxyz())
    b.add_freejoint(name=SCENE_PREFIX + "box")
    mu = sc.p("friction")
    # priority 2: this friction is the box-ground (and box-foot) friction, not the ground's.
    _geom(b, "box", (s / 2, s / 2, h / 2), (0, 0, 0), (0.75, 0.55, 0.3, 1))
    _inertial(b, sc.p("mass_kg"), (s / 2, s / 2, h / 2))
    spec.geom(SCENE_PREFIX + "box").friction = [mu, 0.005, 0.0001]
    spec.geom(SCENE_PREFIX + "box").priority = 2


def _backpack(spec, root, sc: SceneConfig, site: str) -> None:
    L = sc.length_scale
    inner, h, wall = sc.p("box_inner_m"), sc.p("box_height_m"), 0.02 * L
    col = (0.45, 0.35, 0.25, 1)
    half = inner / 2 + wall / 2
    _geom(root, "container_floor", (half + wall / 2, half + wall / 2, 0.01 * L), (0, 0, 0.01 * L), col)
    for i, (x, y, sx, sy) in enumerate(
        [(half, 0, wall / 2, half + wall / 2), (-half, 0, wall / 2, half + wall / 2)]
        + [(0, half, half + wall / 2, wall / 2), (0, -half, half + wall / 2, wall / 2)]
    ):
        _geom(root, f"container_wall{i}", (sx, sy, h / 2), (x, y, h / 2), col)
    # The backpack: a free body welded to the swing foot until it is released over the container.
    foot = spec.site(site)
    foot_body = foot.parent
    s = sc.p("backpack_side_m")
    bp = spec.worldbody.add_body(name=SCENE_PREFIX + "backpack", pos=[0, 0, 0.5 * L])
    bp.add_freejoint(name=SCENE_PREFIX + "backpack")
    _geom(
        bp,
        "backpack",
        (s / 2, s / 2, s / 2),
        (0, 0, 0),
        (0.2, 0.3, 0.7, 1),
        contype=CARRIED_CONTYPE,
        conaffinity=CARRIED_CONAFFINITY,
    )
    _inertial(bp, sc.p("mass_kg"), (s / 2, s / 2, s / 2))
    # It hangs on the lower shank: its bottom BAG_CLEARANCE_M (x L) above the foot frame.
    eq = spec.add_equality(name=SCENE_PREFIX + "carry", type=mujoco.mjtEq.mjEQ_WELD)
    eq.name1, eq.name2 = foot_body.name, SCENE_PREFIX + "backpack"
    eq.objtype = mujoco.mjtObj.mjOBJ_BODY
    rel = np.asarray(foot.pos, float) + np.array([0.0, 0.0, BAG_CLEARANCE_M * L + s / 2])
    # weld data: anchor (3), relpose pos (3), relpose quat (4), torquescale: body2 pose in body1's frame
    eq.data = [0, 0, 0, *rel.tolist(), 1, 0, 0, 0, 1] + [0.0] * (len(eq.data) - 11)
    eq.solref = [0.005, 1.0]  # stiff: the bag does not sag on its weld


class SceneRuntime:
    """Per-episode object logic run after every physics step, and the object read-outs."""

    def __init__(self, model: mujoco.MjModel, scene: SceneConfig, robot_geoms: np.ndarray, swing_site: int):
        self.scene, self.model = scene, model
        self.kind = scene.kind
        self.swing_site = swing_site
        obj = np.zeros(model.ngeom, bool)
        for g in range(model.ngeom):
            if (model.geom(g).name or "").startswith(SCENE_PREFIX):
                obj[g] = True
        self._obj = obj.tolist()
        self._robot = np.asarray(robot_geoms, bool).tolist()
        self._force6 = np.zeros(6)
        names = ("button", "door", "handle", "box", "backpack", "fridge_door")
        j = {n: model.joint(SCENE_PREFIX + n) for n in names if _has(model, n)}
        self.qadr = {n: int(v.qposadr[0]) for n, v in j.items()}
        self.jid = {n: int(v.id) for n, v in j.items()}
        if self.kind in DOOR_KINDS:
            self.door_range = model.jnt_range[self.jid["door"]].copy()
            self.latch_rad = math.radians(scene.p("latch_deg"))
        if self.kind == "backpack_transport":
            self.eq = model.equality(SCENE_PREFIX + "carry").id
            self.bp_geom = model.geom(SCENE_PREFIX + "backpack").id
        self.reset(None)

    def reset(self, data: mujoco.MjData | None) -> None:
        self.peak_force_n = 0.0
        self.window_force_n = 0.0
        self.latched = self.kind in DOOR_KINDS
        self.released = False
        if self.kind in DOOR_KINDS:
            self.model.jnt_range[self.jid["door"]] = (0.0, 0.005)  # latched: the bolt lets it move 0.3 deg
        if self.kind == "backpack_transport":
            self._set_bag_collisions(CARRIED_CONTYPE, CARRIED_CONAFFINITY)
            if data is not None:
                data.eq_active[self.eq] = 1
                _place_backpack(self.model, data, self.qadr["backpack"], self.eq)

    # ---------------------------------------------------------------- stepping
    def after_step(self, data: mujoco.MjData) -> None:
        f = self.contact_force_n(data)
        if f > self.window_force_n:
            self.window_force_n = f
            self.peak_force_n = max(self.peak_force_n, f)
        if self.latched and data.qpos[self.qadr["handle"]] >= self.latch_rad:
            self.latched = False  # the bolt is out: the door swings on its spring-damper hinge
            self.model.jnt_range[self.jid["door"]] = self.door_range
        if self.kind == "backpack_transport" and not self.released and self._over_container(data):
            self.released = True
            data.eq_active[self.eq] = 0
            self._set_bag_collisions(RELEASED_CONTYPE, RELEASED_CONAFFINITY)

    def _set_bag_collisions(self, contype: int, conaffinity: int) -> None:
        """The bag's collision bits; MuJoCo's broad phase filters on the body's aggregate bits, so set both."""
        m, g = self.model, self.bp_geom
        m.geom_contype[g], m.geom_conaffinity[g] = contype, conaffinity
        b = m.geom_bodyid[g]
        m.body_contype[b], m.body_conaffinity[b] = contype, conaffinity

    def _over_container(self, data) -> bool:
        """The carried bag is over the opening (its centre far enough in for it to fit) and above the rim."""
        sc = self.scene
        bag = data.xpos[self.model.geom_bodyid[self.bp_geom]]
        local = sc.rotation().T @ (bag - np.array([sc.x_m, sc.y_m, 0.0]))
        half = sc.p("backpack_side_m") / 2
        margin = sc.p("box_inner_m") / 2 - half
        return abs(local[0]) < margin and abs(local[1]) < margin and local[2] - half > sc.p("box_height_m")

    def contact_force_n(self, data: mujoco.MjData) -> float:
        """Sum of the contact force magnitudes (N) between robot geoms and scene objects, now."""
        obj, rob = self._obj, self._robot
        total = 0.0
        for i, (a, b) in enumerate(data.contact.geom[: data.ncon].tolist()):
            if (obj[a] and rob[b]) or (obj[b] and rob[a]):
                mujoco.mj_contactForce(self.model, data, i, self._force6)
                total += float(np.linalg.norm(self._force6[:3]))
        return total

    # ---------------------------------------------------------------- read-out
    def read(self, data: mujoco.MjData) -> dict[str, float]:
        """The object's state now, plus ``force_n``: the peak contact force since the last read."""
        out = {"force_n": self.window_force_n}
        self.window_force_n = 0.0
        q = data.qpos
        if self.kind == "button_press":
            out["travel_m"] = float(q[self.qadr["button"]])
        elif self.kind in DOOR_KINDS:
            out["handle_rad"] = float(q[self.qadr["handle"]])
            out["door_rad"] = float(q[self.qadr["door"]])
            out["latched"] = float(self.latched)
            if self.kind == "door_walk_through":  # where the robot's base is (its free joint comes first)
                out["base_x_m"], out["base_y_m"] = float(q[0]), float(q[1])
        elif self.kind == "fridge_pull":
            out["door_rad"] = float(q[self.qadr["fridge_door"]])
        elif self.kind == "box_push":
            a = self.qadr["box"]
            out["box_x_m"], out["box_y_m"] = float(q[a]), float(q[a + 1])
        else:
            a = self.qadr["backpack"]
            out["bag_x_m"], out["bag_y_m"], out["bag_z_m"] = (float(v) for v in q[a : a + 3])
            out["released"] = float(self.released)
        return out


def _has(model, name: str) -> bool:
    try:
        model.joint(SCENE_PREFIX + name)
        return True
    except KeyError:
        return False


def _place_backpack(model, data, qadr: int, eq: int) -> None:
    """Put the welded backpack where the weld wants it (at the foot), so the episode starts at rest."""
    mujoco.mj_kinematics(model, data)
    b1 = model.eq_obj1id[eq]
    rel = model.eq_data[eq, 3:6]
    R = data.xmat[b1].reshape(3, 3)
    data.qpos[qadr : qadr + 3] = data.xpos[b1] + R @ rel
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, data.xmat[b1])
    data.qpos[qadr + 3 : qadr + 7] = q
