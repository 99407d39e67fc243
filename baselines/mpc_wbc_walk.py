"""Where ``mpc_wbc`` walks to and how fast: the base goal pose from which ``wbc_qp`` reaches the target, and
the velocity and yaw-rate command toward it.

The goal puts the target in front of RF's hip at a comfortable reach (``reach_point``; heading = bearing to
the target); the command is proportional in position and heading, a trapezoid in speed (cruise, then brake
to the goal), velocity and acceleration limited, slowed on rough ground (the spread of the heights where the
feet last stood, blind). The final approach turns on the spot and steps only forward or back, so that no
heading error becomes a placement error.
"""

from __future__ import annotations

import math

import numpy as np
from pedibench.baselines.mpc_wbc_config import THREE_LEG_MODES, MpcWbcConfig

from pedibench.core.frames import yaw_rotation
from pedibench.core.state import RobotState


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _yaw(state: RobotState) -> float:
    R = state.rotation_base_to_world
    return float(math.atan2(R[1, 0], R[0, 0]))


class WalkCommand:
    """The goal pose of a walk (``goal_xy`` m, ``goal_yaw`` rad, world) and the command toward it
    (``v_cmd`` (2,) m/s world, ``yaw_rate_cmd`` rad/s), for one episode.

    ``hip_offset``: (3,) m, RF's hip (HFE) from the base, base frame (level); ``reach_shift_xy``: (2,) m, the
    base motion of ``wbc_qp``'s CoM shift, heading frame.
    """

    def __init__(self, cfg: MpcWbcConfig, hip_offset: np.ndarray, reach_shift_xy: np.ndarray, state: RobotState):
        self.cfg, self.hip_offset, self.reach_shift_xy = cfg, hip_offset, reach_shift_xy
        self.goal_xy = state.base_pos_world[:2].copy()
        self.goal_yaw = _yaw(state)
        self.v_cmd = np.zeros(2)  # world frame
        self.final_approach = False
        self.goal_local = (0.0, 0.0)
        self.yaw_rate_cmd = 0.0

    def halt(self) -> None:
        """Zero command at once (stepping in place)."""
        self.v_cmd = np.zeros(2)
        self.yaw_rate_cmd = 0.0

    def reach_point(
        self, base_xy: np.ndarray, yaw: float, target_z: float, base_z: float, radius_m: float | None = None
    ) -> np.ndarray:
        """(2,) where, for a base at ``base_xy``/``yaw``, a target at height ``target_z`` is best reached
        (``radius_m``: the comfortable reach radius, default ``reach_radius_m``)."""
        cfg = self.cfg
        radius = cfg.reach_radius_m if radius_m is None else radius_m
        dz = target_z - (base_z + self.hip_offset[2])
        fwd = math.sqrt(max(radius**2 - dz * dz, 0.0))
        fwd = min(max(fwd, cfg.reach_fwd_min_m), cfg.reach_fwd_max_m)
        side = -1.0 if self.hip_offset[1] < 0 else 1.0
        local = self.hip_offset[:2] + np.array([fwd, side * cfg.reach_out_m])
        return base_xy + yaw_rotation(yaw)[:2, :2] @ local

    def plan(self, state: RobotState, target_world: np.ndarray, three_legs: bool = False) -> None:
        """Pick the base goal pose for ``target_world``.

        The goal heading is the bearing from the base to the goal itself, so the robot walks
        straight ahead to it;
        the goal puts the target at the reach point after ``wbc_qp``'s CoM shift (``three_legs``:
        the base walks already shifted, the target at the reach point of the base itself).
        """
        cfg = self.cfg
        base_xy = state.base_pos_world[:2]
        tz, bz = float(target_world[2]), float(state.base_pos_world[2])
        yaw = _yaw(state)
        d = target_world[:2] - base_xy
        if np.linalg.norm(d) > cfg.heading_dist_m:
            yaw = math.atan2(d[1], d[0])
        # the target's offset from the base goal in the heading frame: the reach point, then wbc_qp's shift
        local = self.reach_point(np.zeros(2), 0.0, tz, bz, cfg.reach_radius3_m if three_legs else None)
        if not three_legs:
            local = local + self.reach_shift_xy
        goal = base_xy
        d_r = float(np.linalg.norm(d))
        if three_legs and d_r > max(abs(float(local[1])), cfg.heading_dist_m):
            # the walk starts just beyond the reach: the goal lies near the base, so its bearing is no
            # heading; face the target instead, with it at the reach point's lateral offset
            yaw = math.atan2(d[1], d[0]) - math.asin(float(local[1]) / d_r)
        for _ in range(0 if three_legs else 4):  # fixed point: heading toward the goal that this heading gives
            goal = target_world[:2] - yaw_rotation(yaw)[:2, :2] @ local
            step = goal - base_xy
            if np.linalg.norm(step) < cfg.heading_dist_m:
                break
            yaw = math.atan2(step[1], step[0])
        goal = target_world[:2] - yaw_rotation(yaw)[:2, :2] @ local
        self.goal_xy, self.goal_yaw = goal, yaw
        self.goal_local = (float(local[0]), float(local[1]))
        self.final_approach = False

    def update(
        self,
        state: RobotState,
        dt: float,
        mode: str,
        planned_target: np.ndarray | None,
        target_vel: np.ndarray,
        stance_ground_z: np.ndarray,
    ) -> tuple[float, float]:
        """Velocity/yaw-rate command toward the goal (acceleration limited); returns (distance, yaw error).

        ``mode``: the planner's (walk3 adds the target's velocity ``target_vel``, the modes on three legs
        have their own speed limit); ``planned_target``: the target the goal was planned for (world);
        ``stance_ground_z``: the heights where the legs walked on last stood (their spread slows the walk).
        """
        cfg = self.cfg
        yaw = _yaw(state)
        e = self.goal_xy - state.base_pos_world[:2]
        dist = float(np.linalg.norm(e))
        self.final_approach |= dist <= cfg.heading_dist_m
        Rh = yaw_rotation(yaw)[:2, :2]
        if self.final_approach and planned_target is not None:
            # Final approach without sideways steps (no heading error becomes a placement error): turn on the spot
            # so the target lies at the reach point's lateral offset, and step only forward or back.
            d = planned_target[:2] - state.base_pos_world[:2]
            r = float(np.linalg.norm(d))
            x_des, y_des = self.goal_local
            if r > abs(y_des) + 1e-3:
                aim = math.atan2(d[1], d[0]) - math.asin(y_des / r)
                e_fwd = math.sqrt(r * r - y_des * y_des) - x_des
            else:  # the target is (nearly) under the base: back straight off
                aim, e_fwd = yaw, -x_des
            e_yaw = e_final = _wrap(aim - yaw)
            dist = abs(e_fwd)
            e_h = np.array([e_fwd, 0.0])
        else:
            # heading control: face the goal while far from it
            yaw_goal = math.atan2(e[1], e[0])
            if abs(_wrap(yaw_goal - yaw)) > 0.5 * math.pi:
                yaw_goal = self.goal_yaw  # a goal behind: back up rather than turn around
            e_yaw = _wrap(yaw_goal - yaw)
            e_final = _wrap(self.goal_yaw - yaw)
            e_h = Rh.T @ e
        # trapezoid: cruise, then brake at dec_m_s2 so the robot arrives without overshoot
        speed = min(cfg.pos_gain_1_s * dist, math.sqrt(2.0 * cfg.dec_m_s2 * max(dist - 0.5 * cfg.goal_tol_m, 0.0)))
        v_h = e_h * (speed / dist) if dist > 1e-9 else np.zeros(2)
        if mode == "walk3":  # the goal moves with a moving target
            v_h = v_h + Rh.T @ target_vel[:2]
        # blind roughness estimate: the spread of the heights where the feet last stood; rough
        # ground halves the forward speed limit at most
        v_top = cfg.v3_max_m_s if mode in THREE_LEG_MODES else cfg.v_max_m_s
        spread = float(np.ptp(stance_ground_z))
        slow = min(max((spread - cfg.rough_spread_m) / cfg.rough_spread_m, 0.0), 1.0)
        v_fwd = v_top * (1.0 - (1.0 - cfg.rough_speed_factor) * slow)
        v_h[0] = np.clip(v_h[0], -cfg.v_lat_max_m_s, v_fwd)
        v_h[1] = np.clip(v_h[1], -cfg.v_lat_max_m_s, cfg.v_lat_max_m_s)
        if abs(e_yaw) > 0.6:  # turn first, mostly on the spot
            v_h *= 0.3
        v_des = Rh @ v_h
        dv = v_des - self.v_cmd
        n = np.linalg.norm(dv)
        if n > cfg.acc_max_m_s2 * dt:
            dv *= cfg.acc_max_m_s2 * dt / n
        self.v_cmd = self.v_cmd + dv
        w_des = float(np.clip(cfg.yaw_gain_1_s * e_yaw, -cfg.yaw_rate_max_rad_s, cfg.yaw_rate_max_rad_s))
        self.yaw_rate_cmd += float(np.clip(w_des - self.yaw_rate_cmd, -2.0 * dt, 2.0 * dt))
        return dist, e_final

    def brake(self, dt: float) -> None:
        """Ramp the command down to rest at ``acc_max_m_s2`` (and the yaw rate at 2 rad/s^2)."""
        a = self.cfg.acc_max_m_s2 * dt
        n = float(np.linalg.norm(self.v_cmd))
        self.v_cmd = self.v_cmd * (max(0.0, n - a) / n) if n > 0 else self.v_cmd
        self.yaw_rate_cmd -= float(np.clip(self.yaw_rate_cmd, -2.0 * dt, 2.0 * dt))
