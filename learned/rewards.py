"""Reward terms of the paper (plus one documented extra), each a small pure function.

Every function takes batched arrays (leading dimension N environments) and
returns an (N,) array of the *unweighted* term. ``REWARD_WEIGHTS`` holds the
paper's weights; as in Isaac Lab (the public port), the weighted sum is
multiplied by the policy period dt (0.02 s), which keeps the paper's ratios.
"""

from __future__ import annotations

import numpy as np


def foot_tracking(err_m: np.ndarray, sigma_m: float = 0.8) -> np.ndarray:
    """Paper's task kernel exp(-||r_f - r_f*|| / sigma); err_m (N,) m."""
    return np.exp(-np.asarray(err_m) / sigma_m)


def foot_tracking_sharp(err_m: np.ndarray, sigma_m: float = 0.15) -> np.ndarray:
    """Extra precision kernel exp(-(e / sigma)^2) (not in the paper; see learned/README.md)."""
    return np.exp(-np.square(np.asarray(err_m) / sigma_m))


def joint_vel_sq(joint_vel_rad_s: np.ndarray) -> np.ndarray:
    """||qd||^2, (N, n_joints) rad/s -> (N,)."""
    return np.sum(np.square(joint_vel_rad_s), axis=1)


def joint_acc_sq(joint_vel_rad_s: np.ndarray, prev_joint_vel_rad_s: np.ndarray, dt_s: float) -> np.ndarray:
    """||(qd - qd_prev) / dt||^2 over one policy period."""
    return np.sum(np.square((joint_vel_rad_s - prev_joint_vel_rad_s) / dt_s), axis=1)


def torque_sq(joint_torque_nm: np.ndarray) -> np.ndarray:
    """||tau||^2, (N, n_joints) Nm -> (N,)."""
    return np.sum(np.square(joint_torque_nm), axis=1)


def action_rate_sq(action: np.ndarray, prev_action: np.ndarray) -> np.ndarray:
    """||a_t - a_{t-1}||^2."""
    return np.sum(np.square(action - prev_action), axis=1)


def collisions(n_collisions: np.ndarray) -> np.ndarray:
    """Number of thigh/shank (and swing foot) links touching the ground, (N,)."""
    return np.asarray(n_collisions, float)


def base_approach(
    base_vel_xy_world: np.ndarray, base_to_target_xy_m: np.ndarray, radius_m: float = 1.0, v_ref_m_s: float = 0.5
) -> np.ndarray:
    """Base speed toward a target out of reach, clip(v . u / v_ref, -1, 1); 1 once within ``radius_m``.

    Not in the paper (a far-range lever, off unless its weight is set): a dense reward for
    walking toward a target the foot cannot reach from where the base stands (horizontal base-to-target
    distance > ``radius_m``). Inside the radius it is constant at its maximum, so it never pays to stay
    outside. 1.0 m: the benchmark's close-range targets lie within it of the stance base (no reason to walk
    for them). (N, 2) m/s and m, world frame -> (N,).
    """
    d = np.linalg.norm(base_to_target_xy_m, axis=1)
    u = base_to_target_xy_m / np.maximum(d, 1e-9)[:, None]
    v = np.sum(base_vel_xy_world * u, axis=1)
    return np.where(d > radius_m, np.clip(v / v_ref_m_s, -1.0, 1.0), 1.0)


# The RF hip's horizontal reach disc: every close-range target (x 0.35-0.80, y -0.52 to -0.02 m in the
# stance control frame) lies within 0.65 m of the ANYmal C RF_HAA origin (0.30, -0.10), plus the stance's shift.
HIP_APPROACH_RADIUS_M = 0.7


def hip_approach(
    hip_vel_xy_world: np.ndarray, hip_to_target_xy_m: np.ndarray, approach_speed_m_s: float = 0.5
) -> np.ndarray:
    """``base_approach`` measured at the swing leg's hip (its HAA origin) with a 0.7 m radius.

    Not in the paper (a lever added after training segment 3): the base-centred term is saturated for
    targets within 1.0 m of the base centre, which includes cross-body targets 0.6-1.2 m to the left of
    the robot that the right front foot cannot reach (the segment-3 policy missed them by 0.4-1.0 m without
    stepping). At the hip, turning toward a target pays as well as walking (the hip velocity includes
    the yaw rate times the hip's lever arm). (N, 2) m/s and m, world frame -> (N,). ``approach_speed_m_s``: the hip
    speed that earns the full term (segment 5 halves it: at 0.5 m/s a pure turn needs ~1.6 rad/s, since the
    hip sits ~0.32 m from the base centre).
    """
    return base_approach(
        hip_vel_xy_world, hip_to_target_xy_m, radius_m=HIP_APPROACH_RADIUS_M, v_ref_m_s=approach_speed_m_s
    )


def target_heading(
    base_heading_xy_world: np.ndarray, base_to_target_xy_m: np.ndarray, hip_to_target_xy_m: np.ndarray
) -> np.ndarray:
    """cos of the angle between the base's heading and the direction from the base to a target out of the
    hip's reach (``hip_approach``'s 0.7 m disc); 1 within it.

    Not in the paper (segment 5b's lever): segment 5's far-range falls were left targets approached by
    stepping sideways, heading kept (|yaw| < 15 deg), until the robot rolled over its missing right front
    leg; this term pays turning toward the target and walking forward instead. Inside the disc it is at
    its maximum, so it never pays to stay out of reach, and close-range tracking is unchanged.
    ``base_heading_xy_world``: the base x axis's horizontal components; (N, 2) world frame -> (N,).
    """
    h = base_heading_xy_world / np.maximum(np.linalg.norm(base_heading_xy_world, axis=1), 1e-9)[:, None]
    u = base_to_target_xy_m / np.maximum(np.linalg.norm(base_to_target_xy_m, axis=1), 1e-9)[:, None]
    far = np.linalg.norm(hip_to_target_xy_m, axis=1) > HIP_APPROACH_RADIUS_M
    return np.where(far, np.sum(h * u, axis=1), 1.0)


def lateral_speed_sq(base_vel_y_base_m_s: np.ndarray, hip_to_target_xy_m: np.ndarray) -> np.ndarray:
    """Squared sideways base speed (base frame y, m/s) while the target is out of the hip's reach
    (``hip_approach``'s 0.7 m disc); 0 within it. A penalty: its weight is negative.

    Not in the paper (segment 6's lever): segment 5's and 5b's far-range falls were left targets approached
    by side-stepping on three legs with the heading kept, until the robot rolled over its missing right
    front leg, and the heading term (weight 3, then 10) did not change that gait. This term prices the
    side-step itself, so turning toward the target and walking forward is the cheaper way there. Zero
    within the disc, so close-range tracking (where the base shifts sideways to reach) pays nothing.
    (N,) m/s and (N, 2) m -> (N,) m^2/s^2.
    """
    far = np.linalg.norm(hip_to_target_xy_m, axis=1) > HIP_APPROACH_RADIUS_M
    return np.where(far, np.square(base_vel_y_base_m_s), 0.0)


def termination(terminated: np.ndarray) -> np.ndarray:
    """1 where the episode ended by a base collision or tilt (not a time-out)."""
    return np.asarray(terminated, float)


REWARD_WEIGHTS: dict[str, float] = {
    "foot_tracking": 15.0,
    "foot_tracking_sharp": 10.0,
    "joint_vel": -5e-2,
    "joint_acc": -5e-6,
    "torque": -2e-5,
    "action_rate": -1e-2,
    "collisions": -2.0,
    "termination": -80.0,
}


def reward_terms(
    err_m: np.ndarray,
    joint_vel_rad_s: np.ndarray,
    prev_joint_vel_rad_s: np.ndarray,
    joint_torque_nm: np.ndarray,
    action: np.ndarray,
    prev_action: np.ndarray,
    n_collisions: np.ndarray,
    terminated: np.ndarray,
    dt_s: float,
    base_vel_xy_world: np.ndarray | None = None,
    base_to_target_xy_m: np.ndarray | None = None,
    hip_vel_xy_world: np.ndarray | None = None,
    hip_to_target_xy_m: np.ndarray | None = None,
    approach_speed_m_s: float = 0.5,
    base_heading_xy_world: np.ndarray | None = None,
    base_vel_y_base_m_s: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """All unweighted terms by name, each (N,); ``base_approach`` (``hip_approach``) only when the base's
    (hip's) velocity and its vector to the target are given, ``target_heading`` when the base heading and both
    vectors to the target are, ``lateral_speed`` when the base's sideways speed and the hip's vector to the target
    are; ``approach_speed_m_s``: the approach terms' v_ref."""
    extra = {}
    if base_vel_xy_world is not None and base_to_target_xy_m is not None:
        extra["base_approach"] = base_approach(base_vel_xy_world, base_to_target_xy_m, v_ref_m_s=approach_speed_m_s)
    if hip_vel_xy_world is not None and hip_to_target_xy_m is not None:
        extra["hip_approach"] = hip_approach(hip_vel_xy_world, hip_to_target_xy_m, approach_speed_m_s)
    if base_heading_xy_world is not None and base_to_target_xy_m is not None and hip_to_target_xy_m is not None:
        extra["target_heading"] = target_heading(base_heading_xy_world, base_to_target_xy_m, hip_to_target_xy_m)
    if base_vel_y_base_m_s is not None and hip_to_target_xy_m is not None:
        extra["lateral_speed"] = lateral_speed_sq(base_vel_y_base_m_s, hip_to_target_xy_m)
    return extra | {
        "foot_tracking": foot_tracking(err_m),
        "foot_tracking_sharp": foot_tracking_sharp(err_m),
        "joint_vel": joint_vel_sq(joint_vel_rad_s),
        "joint_acc": joint_acc_sq(joint_vel_rad_s, prev_joint_vel_rad_s, dt_s),
        "torque": torque_sq(joint_torque_nm),
        "action_rate": action_rate_sq(action, prev_action),
        "collisions": collisions(n_collisions),
        "termination": termination(terminated),
    }


def total_reward(terms: dict[str, np.ndarray], weights: dict[str, float], dt_s: float) -> np.ndarray:
    """(N,) sum_k w_k * term_k * dt."""
    out: np.ndarray | None = None
    for name, w in weights.items():
        v = w * dt_s * terms[name]
        out = v if out is None else out + v
    if out is None:
        raise ValueError("total_reward: no reward terms")
    return out
