"""``mpc_wbc``'s benchmark for ``pedibench bench``: MPC solve times, step time and realtime factors, four and
three legs, over walking episodes that the harness's ``BenchRig`` runs (this package needs no simulator)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from pedibench.baselines.mpc_wbc_config import DEFAULT_THREE_LEG_GAIT

from pedibench.core.errors import PedibenchError
from pedibench.robots.model import RobotModel
from pedibench.robots.spec import DEFAULT_ROBOT

Factory = Callable[[RobotModel, str | None], Any]  # (robot, "field=value,..." or None) -> an mpc_wbc controller


def walk_bench(make: Factory, quick: bool = True, robot: str = DEFAULT_ROBOT, rig=None) -> dict[str, float]:
    """MPC build+solve time, controller step time and realtime factor over one walking episode (ms, x), of
    the controller ``make(model, arg)`` builds (``mpc_wbc.make_mpc_wbc``).

    ``robot``: a robot name (``pedibench bench --robot``); the far step-response target is scaled by
    its ``length_scale``. ``rig``: the harness's ``BenchRig`` (``pedibench bench`` passes it), which runs
    the episode, so that this package needs no simulator.
    """
    from pedibench.robots.model import load_robot

    if rig is None:
        raise PedibenchError("mpc_wbc bench: needs the harness's BenchRig (run it through `pedibench bench`)")
    model = load_robot(robot)
    ctrl = make(model, None)
    duration = 4.0 if quick else 10.0
    L = model.spec.length_scale
    far = (1.6 * L, -0.4 * L, -0.1 * L)
    rec, wall = rig.timed_episode(ctrl, duration, far)
    ms = 1e3 * np.asarray(ctrl.mpc_solve_times_s[1:] or [np.nan])
    # on three legs: the same far target with the three-legged schedule from the standing start (wbc_qp
    # lifts RF, then the walk: from about 1.7 s on ANYmal C), physics included
    tripod = make(model, f"gait={DEFAULT_THREE_LEG_GAIT}")
    rec3, wall3 = rig.timed_episode(tripod, duration + 1.0, far)
    return {
        "mpc_wbc_mpc_solve_ms_median": float(np.median(ms)),
        "mpc_wbc_mpc_solve_ms_p99": float(np.percentile(ms, 99)),
        "mpc_wbc_step_ms_median": float(np.median(rec.compute_s) * 1e3),
        "mpc_wbc_realtime_factor": float(rec.t_s[-1] / wall),
        "mpc_wbc_tripod_realtime_factor": float(rec3.t_s[-1] / wall3),
        "mpc_wbc_tripod_walk_share": float(tripod.time_in_three_leg_modes_s / rec3.t_s[-1]),
    }
