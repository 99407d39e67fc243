"""``pedibench bench``'s fixed-base IK figures (entry point ``pedibench.bench: fixed_base_ik``)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from pedibench.core.errors import PedibenchError
from pedibench.core.state import RobotState
from pedibench.robots.model import load_robot
from pedibench.robots.spec import DEFAULT_ROBOT

from .fixed_base_ik import FixedBaseIKController, close_range_box_control


def bench(quick: bool = True, robot: str = DEFAULT_ROBOT) -> dict[str, float]:
    """Time the IK on random close-range targets.

    Returns (microseconds):
    - ``fixed_base_ik_solve_us_median`` / ``_p99``: one warm-started ``solve`` per call with a
      *new* random target every call (the worst case for a control step; unreachable targets
      also pay the multi-start, which sets the p99);
    - ``fixed_base_ik_compute_us_median``: a full ``compute`` call with a held target
      (the usual case in an episode: target constant, IK already converged).
    """
    model = load_robot(robot)
    ctrl = FixedBaseIKController(model)
    rng = np.random.default_rng(0)
    lo, hi = close_range_box_control(robot)
    n = 2000 if quick else 20000
    targets = [tuple(ctrl.target_in_stance_base(t)) for t in rng.uniform(lo, hi, (n, 3))]
    times = np.empty(n)
    for i, tgt in enumerate(targets):
        t0 = time.perf_counter()
        ctrl.solve(tgt)
        times[i] = time.perf_counter() - t0
    times_us = times * 1e6
    state = RobotState(
        time_s=0.0,
        base_pos_world=np.array([0.0, 0.0, model.nominal_base_height_m]),
        base_quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
        base_linvel_world=np.zeros(3),
        base_angvel_base=np.zeros(3),
        joint_pos_rad=model.nominal_joint_pos_rad.copy(),
        joint_vel_rad_s=np.zeros(model.spec.n_joints),
        joint_torque_nm=np.zeros(model.spec.n_joints),
        foot_pos_world=model.foot_positions(model.nominal_pin_q()),
        foot_contact=np.ones(model.spec.n_legs, dtype=bool),
    )
    held = (lo + hi) / 2  # the box centre (ANYmal C: 0.6, -0.25, -0.25 m)
    ctrl.reset(model, dataclasses.replace(state, time_s=0.0))
    for k in range(200):  # land, shift onto three legs, converge and let the rate limiter arrive
        state = dataclasses.replace(state, time_s=0.02 * k)
        ctrl.compute(state, held)
    if (ctrl.compute(state, held).info or {}).get("in_transition", True):
        raise PedibenchError("fixed_base_ik bench: still in the stance transition after 4 s")
    m = 500 if quick else 5000
    ctimes = np.empty(m)
    for i in range(m):
        t0 = time.perf_counter()
        ctrl.compute(state, held)
        ctimes[i] = time.perf_counter() - t0
    return {
        "fixed_base_ik_solve_us_median": float(np.median(times_us)),
        "fixed_base_ik_solve_us_p99": float(np.percentile(times_us, 99)),
        "fixed_base_ik_compute_us_median": float(np.median(ctimes) * 1e6),
    }
