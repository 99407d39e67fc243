"""The training model: the core's world model at the env's dt and terrain, plus the contact and frame
sensors the env reads (``mujoco.rollout`` returns states and sensor data only)."""

from __future__ import annotations

import mujoco
import numpy as np

from pedibench.core.errors import PedibenchError
from pedibench.robots.model import RobotModel
from pedibench.sim.world import WorldConfig, build_world_spec

from .env_config import EnvConfig


def swing_body_name(robot: RobotModel) -> str:
    """The MuJoCo body that carries the swing foot: the one its knee joint moves."""
    return robot.body_of_joint(robot.spec.knee_joint(robot.spec.swing_leg))


def _add_training_sensors(spec: mujoco.MjSpec, robot: RobotModel) -> dict[str, list[str]]:
    """Contact sensors (count of ground contacts) and the swing shank CoM frame sensor; returns groups.

    Every name comes from the robot spec: bodies by joint role (``RobotModel.body_of_joint``),
    geoms by the body they belong to, told apart from the foot geoms on the same body by
    ``foot_geom_keyword``.
    """
    S, O = mujoco.mjtSensor, mujoco.mjtObj
    groups: dict[str, list[str]] = {"base": [], "collision": []}

    def contact(name: str, objtype, objname: str) -> str:
        spec.add_sensor(
            name=name,
            type=S.mjSENS_CONTACT,
            objtype=objtype,
            objname=objname,
            reftype=O.mjOBJ_GEOM,
            refname="ground",
            intprm=[1, 0, 1],  # data: "found" (number of matching contacts)
        )
        return name

    rs = robot.spec
    groups["base"] += [contact(f"c_{link}", O.mjOBJ_BODY, link) for link in rs.base_collision_links]

    def knee_body_geoms(leg: str, feet: bool) -> list[str]:
        """Geoms of the body the knee moves: the foot geoms (``feet``) or the rest (the shank)."""
        geoms = spec.body(robot.body_of_joint(rs.knee_joint(leg))).geoms
        return [g.name for g in geoms if (rs.foot_geom_keyword in g.name) == feet]

    swing = rs.swing_leg
    for leg in rs.legs:
        # One collision per link (hip+thigh, shank), as the paper counts thigh/shank collisions.
        thigh = [
            contact(f"c_{leg}_hip", O.mjOBJ_BODY, robot.body_of_joint(rs.hip_abduction_joint(leg))),
            contact(f"c_{leg}_thigh", O.mjOBJ_BODY, robot.body_of_joint(rs.hip_flexion_joint(leg))),
        ]
        shank = [contact(f"c_{leg}_shank{k}", O.mjOBJ_GEOM, g) for k, g in enumerate(knee_body_geoms(leg, feet=False))]
        groups[f"{leg}_thigh"] = thigh
        groups[f"{leg}_shank"] = shank
        groups["collision"] += [f"{leg}_thigh", f"{leg}_shank"]
    # The swing foot touching the ground counts as a collision too (as in the port).
    foot = [contact(f"c_{swing}_foot{k}", O.mjOBJ_GEOM, g) for k, g in enumerate(knee_body_geoms(swing, feet=True))]
    groups[f"{swing}_foot"] = foot
    groups["collision"].append(f"{swing}_foot")
    spec.add_sensor(name="swing_body_com", type=S.mjSENS_FRAMEPOS, objtype=O.mjOBJ_BODY, objname=swing_body_name(robot))
    return groups


def build_training_model(robot: RobotModel, cfg: EnvConfig) -> tuple[mujoco.MjModel, dict[str, list[str]]]:
    """The core world model at the env's dt and terrain, with the training sensors."""
    spec = build_world_spec(
        robot, WorldConfig(robot=robot.spec.name, physics_dt_s=cfg.physics_dt_s, terrain=cfg.terrain)
    )
    groups = _add_training_sensors(spec, robot)
    # Training-only solver settings (measured 2.3x faster than the core's elliptic cones with
    # impratio 10 and 100 iterations); evaluation runs in the unchanged core world.
    spec.option.cone = mujoco.mjtCone(cfg.cone)
    spec.option.impratio = cfg.impratio
    spec.option.iterations = cfg.solver_iterations
    spec.option.ls_iterations = cfg.solver_iterations
    spec.option.noslip_iterations = cfg.noslip_iterations
    return spec.compile(), groups


def swing_hip_offset_base(m: mujoco.MjModel, robot: RobotModel) -> np.ndarray:
    """Origin of the swing leg's hip-abduction body in the base frame (m): fixed, as that body hangs
    from the floating base (checked)."""
    hip = m.body(robot.body_of_joint(robot.spec.hip_abduction_joint(robot.spec.swing_leg)))
    if m.body_jntnum[hip.parentid] != 1 or m.jnt_type[m.body_jntadr[hip.parentid]] != mujoco.mjtJoint.mjJNT_FREE:
        raise PedibenchError(f"swing hip body {hip.name!r} does not hang from the floating base")
    return np.array(m.body_pos[hip.id], float)


def copy_model(m: mujoco.MjModel) -> mujoco.MjModel:
    import copy

    return copy.copy(m)
