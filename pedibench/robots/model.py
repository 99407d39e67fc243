"""One URDF, two models: Pinocchio for the controllers, MuJoCo for the simulator.

The MuJoCo model is generated from the *Pinocchio* model rather than from the
URDF a second time, so both share joint placements, merged link inertias and
collision primitives exactly. Known traps of the raw URDF import are avoided
by construction:

- MuJoCo would infer ~29 kg of base inertia from collision geoms; we write
  Pinocchio's merged inertias explicitly (``inertiafromgeom`` off).
- The .dae visual meshes are skipped; collision geometry doubles as visuals.
- Collision primitives become MuJoCo primitives; collision meshes (Go2 ships convex STLs) become
  MuJoCo mesh geoms, which MuJoCo collides as their convex hulls: exact for convex files.
- Every foot is a sphere: the URDF's own (ANYmal C), or, where the spec gives
  ``foot_sphere_radius_m``, a sphere at the foot frame that replaces the foot's mesh in both models
  (contact classification, spawn height and the stance logic all reason about a foot sphere).
- Foot sites sit exactly at the URDF foot frames, not at sphere centres.
- MuJoCo joints are created leg by leg in the spec's order, so MuJoCo
  ``qpos[7:]`` *is* pedibench joint order; Pinocchio's order is mapped by name.
"""

from __future__ import annotations

import functools
import site
import sys
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from pedibench.core.errors import PedibenchError
from pedibench.robots.spec import RobotSpec, get_robot_spec

# MuJoCo collision bits: robot geoms touch the ground, never each other.
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
GROUND_CONTYPE, GROUND_CONAFFINITY = 1, 2


def example_robot_data_dir() -> Path:
    """Folder ``.../share/example-robot-data/robots`` of the installed wheel."""
    candidates = [*site.getsitepackages(), site.getusersitepackages(), *sys.path]
    for base in candidates:
        p = Path(base) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if p.is_dir():
            return p
    raise PedibenchError("example-robot-data is not installed (pip install example-robot-data)")


def _quat_wxyz(rotation: np.ndarray) -> np.ndarray:
    q = pin.Quaternion(rotation)  # x, y, z, w storage
    return np.array([q.w, q.x, q.y, q.z])


@dataclass(frozen=True)
class FootGeom:
    parent_joint: int
    center_in_joint: np.ndarray  # (3,) m
    radius_m: float


class RobotModel:
    """Pinocchio model, MuJoCo robot spec and the name maps between them.

    State vectors in pedibench: base position (3, world), base quaternion
    (4, w x y z, base-to-world), joint vectors (n_joints,) in ``spec.joint_names`` order.
    """

    def __init__(self, spec: RobotSpec):
        self.spec = spec
        robots = example_robot_data_dir()
        self.package_root = robots.parent.parent  # resolves package://example-robot-data/...
        self.urdf_path = robots / spec.erd_dir / spec.urdf
        self.srdf_path = robots / spec.erd_dir / spec.srdf if spec.srdf else None
        self.pin_model = pin.buildModelFromUrdf(str(self.urdf_path), pin.JointModelFreeFlyer())
        self.pin_collision = pin.buildGeomFromUrdf(
            self.pin_model, str(self.urdf_path), pin.GeometryType.COLLISION, package_dirs=[str(self.package_root)]
        )
        m = self.pin_model
        self.joint_names = spec.joint_names
        self.n_joints = len(self.joint_names)
        missing = [n for n in self.joint_names if not m.existJointName(n)]
        if missing:
            raise PedibenchError(f"robot {spec.name}: joints {missing} not in {self.urdf_path}")
        jids = [m.getJointId(n) for n in self.joint_names]
        self.pin_joint_ids = np.array(jids)
        self.pin_q_index = np.array([m.joints[j].idx_q for j in jids])  # spec joint i -> pin q index
        self.pin_v_index = np.array([m.joints[j].idx_v for j in jids])
        self.foot_frame_ids = [int(m.getFrameId(f)) for f in spec.foot_frames]
        self.total_mass_kg = float(sum(m.inertias[j].mass for j in range(1, m.njoints)))
        self.effort_limit_nm = m.effortLimit[self.pin_v_index].copy()
        self.velocity_limit_rad_s = m.velocityLimit[self.pin_v_index].copy()
        self.joint_lower_rad = m.lowerPositionLimit[self.pin_q_index].copy()
        self.joint_upper_rad = m.upperPositionLimit[self.pin_q_index].copy()
        self.nominal_joint_pos_rad = self._nominal_joint_pos()
        self.foot_geoms = self._foot_geoms()
        self.nominal_base_height_m = self.standing_base_height(self.nominal_joint_pos_rad)

    # ----------------------------------------------------------------- pinocchio
    def pin_q(self, base_pos_world, base_quat_wxyz, joint_pos) -> np.ndarray:
        """Pinocchio configuration (nq,) from a pedibench state (quaternion x y z w inside)."""
        q = np.zeros(self.pin_model.nq)
        q[:3] = base_pos_world
        w, x, y, z = np.asarray(base_quat_wxyz, float).tolist()  # floats: unpacking an array makes 4 NumPy scalars
        q[3:7] = (x, y, z, w)
        q[self.pin_q_index] = joint_pos
        return q

    def pin_v(self, base_linvel_base, base_angvel_base, joint_vel) -> np.ndarray:
        """Pinocchio velocity (nv,): free-flyer twist in the *base* frame, then joints."""
        v = np.zeros(self.pin_model.nv)
        v[:3] = base_linvel_base
        v[3:6] = base_angvel_base
        v[self.pin_v_index] = joint_vel
        return v

    def joints_from_pin_q(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q)[self.pin_q_index]

    def joints_from_pin_v(self, v: np.ndarray) -> np.ndarray:
        return np.asarray(v)[self.pin_v_index]

    def nominal_pin_q(self) -> np.ndarray:
        return self.pin_q([0.0, 0.0, self.nominal_base_height_m], [1, 0, 0, 0], self.nominal_joint_pos_rad)

    def foot_positions(self, q: np.ndarray, data: pin.Data | None = None) -> np.ndarray:
        """(n_legs, 3) m, world frame, foot frames in spec leg order."""
        data = data or self.pin_model.createData()
        pin.framesForwardKinematics(self.pin_model, data, q)
        return np.array([data.oMf[f].translation for f in self.foot_frame_ids])

    def _nominal_joint_pos(self) -> np.ndarray:
        spec = self.spec
        if spec.srdf_pose is not None:
            if self.srdf_path is None:
                raise PedibenchError(f"robot {spec.name}: srdf_pose set but no srdf")
            pin.loadReferenceConfigurations(self.pin_model, str(self.srdf_path), False)
            q = self.pin_model.referenceConfigurations[spec.srdf_pose]
            return self.joints_from_pin_q(q).copy()
        table = dict(spec.nominal_joint_pos_rad)
        return np.array([table[n] for n in self.joint_names])

    def _foot_geoms(self) -> list[FootGeom]:
        """The lowest sphere of each foot's parent body, the ground contact (or the spec's foot sphere)."""
        out = []
        for fid in self.foot_frame_ids:
            frame = self.pin_model.frames[fid]
            if self.spec.foot_sphere_radius_m is not None:  # replaces the URDF foot collision (a mesh)
                centre = frame.placement.translation.copy()  # foot frame in its parent joint's frame
                out.append(FootGeom(int(frame.parentJoint), centre, float(self.spec.foot_sphere_radius_m)))
                continue
            best = None
            for go in self.pin_collision.geometryObjects:
                g = go.geometry
                if go.parentJoint != frame.parentJoint or type(g).__name__ != "Sphere":
                    continue
                if best is None or go.placement.translation[2] < best.center_in_joint[2]:
                    best = FootGeom(go.parentJoint, go.placement.translation.copy(), float(g.radius))
            if best is None:
                raise PedibenchError(f"robot {self.spec.name}: no sphere collision at {frame.name}")
            out.append(best)
        return out

    def standing_base_height(self, joint_pos: np.ndarray) -> float:
        """Base height at which the lowest foot sphere just touches z = 0."""
        q = self.pin_q([0, 0, 0], [1, 0, 0, 0], joint_pos)
        data = self.pin_model.createData()
        pin.forwardKinematics(self.pin_model, data, q)
        lows = [(data.oMi[g.parent_joint].act(g.center_in_joint))[2] - g.radius_m for g in self.foot_geoms]
        return float(-min(lows))

    # -------------------------------------------------------------------- mujoco
    def mjspec(self) -> mujoco.MjSpec:
        """A fresh MuJoCo spec of the robot alone (no ground, no options)."""
        spec = mujoco.MjSpec()
        spec.modelname = self.spec.name
        spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
        spec.compiler.autolimits = True
        spec.compiler.degree = False  # URDF limits are radians
        m = self.pin_model
        data = m.createData()
        pin.forwardKinematics(m, data, pin.neutral(m))
        children: dict[int, list[int]] = {j: [] for j in range(m.njoints)}
        for j in range(1, m.njoints):
            children[m.parents[j]].append(j)
        order = {n: i for i, n in enumerate(self.joint_names)}

        def subtree_key(j: int) -> int:
            keys = [order.get(m.names[j], 10**6)] + [subtree_key(c) for c in children[j]]
            return min(keys)

        geoms_by_joint: dict[int, list] = {}
        for go in self.pin_collision.geometryObjects:
            geoms_by_joint.setdefault(go.parentJoint, []).append(go)
        replaced_feet = set(self.foot_frame_ids) if self.spec.foot_sphere_radius_m is not None else set()
        frames_by_joint: dict[int, list[int]] = {}
        for fid in self.foot_frame_ids:
            frames_by_joint.setdefault(m.frames[fid].parentJoint, []).append(int(fid))

        def add(parent_body, j: int) -> None:
            placement = m.jointPlacements[j]
            body = parent_body.add_body(
                name=self._mj_body_name(j), pos=placement.translation, quat=_quat_wxyz(placement.rotation)
            )
            inertia = m.inertias[j]
            body.mass = inertia.mass
            body.ipos = inertia.lever
            I = inertia.inertia  # noqa: E741 - about the CoM, joint-frame axes
            body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
            body.explicitinertial = True
            if m.joints[j].shortname() == "JointModelFreeFlyer":
                body.add_freejoint(name="root")
                body.add_site(name="imu", pos=[0, 0, 0])
            else:
                axis = data.joints[j].S[3:6].copy()  # angular part of the motion subspace
                name = m.names[j]
                qi = m.joints[j].idx_q
                body.add_joint(
                    name=name,
                    type=mujoco.mjtJoint.mjJNT_HINGE,
                    axis=axis,
                    range=[m.lowerPositionLimit[qi], m.upperPositionLimit[qi]],
                    limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                    actfrclimited=mujoco.mjtLimited.mjLIMITED_TRUE,
                    actfrcrange=[-m.effortLimit[m.joints[j].idx_v], m.effortLimit[m.joints[j].idx_v]],
                )
            for go in geoms_by_joint.get(j, []):
                if int(go.parentFrame) in replaced_feet:  # the foot mesh: its sphere instead
                    self._add_foot_sphere(
                        body, go.name, self.foot_geoms[self.foot_frame_ids.index(int(go.parentFrame))]
                    )
                else:
                    self._add_geom(spec, body, go)
            for fid in frames_by_joint.get(j, []):
                body.add_site(name=m.frames[fid].name, pos=m.frames[fid].placement.translation, size=[0.01, 0, 0])
            for c in sorted(children[j], key=subtree_key):
                add(body, c)

        add(spec.worldbody, 1)
        self._add_actuators(spec)
        self._add_sensors(spec)
        return spec

    def _mj_body_name(self, j: int) -> str:
        name = self.pin_model.names[j]
        return "base" if name == "root_joint" else self.body_of_joint(name)

    @staticmethod
    def body_of_joint(joint_name: str) -> str:
        """MuJoCo body moved by ``joint_name``: pedibench names each body after its parent joint
        (for ANYmal C this equals the URDF link name, e.g. LF_KFE -> LF_KFE_link)."""
        return f"{joint_name}_link"

    def _geom_rgba(self, geom_name: str) -> list[float]:
        return [0.8, 0.3, 0.1, 1] if self.spec.foot_geom_keyword in geom_name else [0.55, 0.55, 0.6, 1]

    def _add_foot_sphere(self, body, name: str, foot: FootGeom) -> None:
        body.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[foot.radius_m, 0.0, 0.0],
            pos=foot.center_in_joint,
            contype=ROBOT_CONTYPE,
            conaffinity=ROBOT_CONAFFINITY,
            rgba=self._geom_rgba(name),
        )

    def _add_geom(self, spec: mujoco.MjSpec, body, go) -> None:
        g = go.geometry
        kind = type(g).__name__
        extra: dict = {}
        if kind == "Box":
            gtype, size = mujoco.mjtGeom.mjGEOM_BOX, np.asarray(g.halfSide)
        elif kind == "Cylinder":
            gtype, size = mujoco.mjtGeom.mjGEOM_CYLINDER, np.array([g.radius, g.halfLength, 0.0])
        elif kind == "Capsule":
            gtype, size = mujoco.mjtGeom.mjGEOM_CAPSULE, np.array([g.radius, g.halfLength, 0.0])
        elif kind == "Sphere":
            gtype, size = mujoco.mjtGeom.mjGEOM_SPHERE, np.array([g.radius, 0.0, 0.0])
        elif go.meshPath and Path(go.meshPath).suffix.lower() in (".stl", ".obj"):
            # A collision mesh: MuJoCo collides its convex hull (Go2's *_convex.stl are convex already).
            mesh = f"mesh_{Path(go.meshPath).stem}"
            if spec.mesh(mesh) is None:
                spec.add_mesh(name=mesh, file=str(go.meshPath), scale=np.asarray(go.meshScale, float))
            gtype, size, extra = mujoco.mjtGeom.mjGEOM_MESH, np.zeros(3), {"meshname": mesh}
        else:  # other shapes (e.g. .dae meshes) are visual detail for this purpose
            return
        body.add_geom(
            name=go.name,
            type=gtype,
            size=size,
            pos=go.placement.translation,
            quat=_quat_wxyz(go.placement.rotation),
            contype=ROBOT_CONTYPE,
            conaffinity=ROBOT_CONAFFINITY,
            rgba=self._geom_rgba(go.name),
            **extra,
        )

    def _add_actuators(self, spec: mujoco.MjSpec) -> None:
        """Per joint: a PD actuator (ctrl = position target) and a motor (ctrl = torque).

        Running the PD inside ``mj_step`` keeps the 400 Hz loop out of Python.
        Joint ``actfrcrange`` clips their *sum* to the effort limit.
        """
        kp, kd = self.spec.kp_nm_per_rad, self.spec.kd_nm_s_per_rad
        for name in self.joint_names:
            a = spec.add_actuator(name=f"pd_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
            a.gainprm[0] = kp
            a.biasprm[:3] = [0.0, -kp, -kd]
        for name in self.joint_names:
            spec.add_actuator(name=f"ff_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)

    def _add_sensors(self, spec: mujoco.MjSpec) -> None:
        """Sensors for batched read-out (``mujoco.rollout`` returns only sensordata)."""
        S, O = mujoco.mjtSensor, mujoco.mjtObj  # noqa: E741
        spec.add_sensor(name="base_pos", type=S.mjSENS_FRAMEPOS, objtype=O.mjOBJ_SITE, objname="imu")
        spec.add_sensor(name="base_quat", type=S.mjSENS_FRAMEQUAT, objtype=O.mjOBJ_SITE, objname="imu")
        spec.add_sensor(name="base_linvel_base", type=S.mjSENS_VELOCIMETER, objtype=O.mjOBJ_SITE, objname="imu")
        spec.add_sensor(name="base_angvel_base", type=S.mjSENS_GYRO, objtype=O.mjOBJ_SITE, objname="imu")
        for name in self.joint_names:
            spec.add_sensor(name=f"q_{name}", type=S.mjSENS_JOINTPOS, objtype=O.mjOBJ_JOINT, objname=name)
        for name in self.joint_names:
            spec.add_sensor(name=f"qd_{name}", type=S.mjSENS_JOINTVEL, objtype=O.mjOBJ_JOINT, objname=name)
        for name in self.joint_names:
            spec.add_sensor(name=f"tau_{name}", type=S.mjSENS_JOINTACTFRC, objtype=O.mjOBJ_JOINT, objname=name)
        for f in self.spec.foot_frames:
            spec.add_sensor(name=f"pos_{f}", type=S.mjSENS_FRAMEPOS, objtype=O.mjOBJ_SITE, objname=f)


@functools.cache
def load_robot(name: str) -> RobotModel:
    """The (cached) robot model for a registered robot name."""
    return RobotModel(get_robot_spec(name))
