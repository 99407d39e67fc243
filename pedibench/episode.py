"""One episode: robot + scenario + target schedule + controller + duration -> record.

The runner is the only place that knows both the simulator and the
controller; it converts the target into the controller's declared frame and
records what the metrics need at the controller rate (or 50 Hz for
controllers that run at every physics step).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pedibench import metrics
from pedibench.controller import Controller
from pedibench.errors import check_target
from pedibench.frames import ControlFrame, Frame, express
from pedibench.world import ForceDisturbance, Simulator, TwistPushes, WorldConfig, steps_per_period

RECORD_DT_S = 0.02


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that defines an episode except the controller.

    ``targets``: piecewise-constant schedule of (start time s, (3,) m) in
    ``target_frame`` ("control" or "world"); empty = hold the swing foot where it starts.
    """

    world: WorldConfig = field(default_factory=WorldConfig)
    duration_s: float = 5.0
    targets: tuple[tuple[float, tuple[float, float, float]], ...] = ()
    target_frame: str = "control"
    disturbances: tuple[ForceDisturbance | TwistPushes, ...] = ()
    seed: int = 0
    settle_s: float = 1.0  # contact, slip and displacement metrics start here
    final_window_s: float = 0.2

    def __post_init__(self):
        frame = Frame.parse(self.target_frame)
        if frame is Frame.BASE:
            raise ValueError("episode targets are given in the control or world frame")
        for t_s, target in self.targets:
            check_target(target)
            if not np.isfinite(t_s):
                raise ValueError(f"target time {t_s} is not finite")


@dataclass
class EpisodeRecord:
    t_s: np.ndarray  # (K,)
    swing_foot_world: np.ndarray  # (K, 3)
    target_world: np.ndarray  # (K, 3)
    base_pos_world: np.ndarray  # (K, 3)
    feet_world: np.ndarray  # (K, n_legs, 3)
    foot_contact: np.ndarray  # (K, n_legs) bool
    compute_s: np.ndarray  # (M,) seconds per controller call
    fallen: bool
    fall_time_s: float | None
    info_counts: dict[str, int]
    n_calls: int

    @property
    def error_m(self) -> np.ndarray:
        return metrics.tracking_error(self.swing_foot_world, self.target_world)


def run_episode(sim: Simulator, controller: Controller, spec: EpisodeSpec) -> EpisodeRecord:
    """Run ``controller`` in ``sim`` (already built for ``spec.world`` and its disturbances)."""
    robot = sim.robot
    swing = robot.spec.swing_index
    state = sim.reset(seed=spec.seed)
    controller.reset(robot, state)
    control = ControlFrame.lock(state)
    frame = Frame.parse(spec.target_frame)
    schedule = [
        (t, control.to_world(np.asarray(p, float)) if frame is Frame.CONTROL else np.asarray(p, float))
        for t, p in sorted(spec.targets, key=lambda x: x[0])
    ] or [(0.0, state.foot_pos_world[swing].copy())]

    dt = sim.cfg.physics_dt_s
    n_ctrl = steps_per_period(dt, controller.control_dt_s) if controller.control_dt_s else 1
    n_rec = max(1, steps_per_period(dt, RECORD_DT_S) // n_ctrl) if n_ctrl < steps_per_period(dt, RECORD_DT_S) else 1
    n_calls = int(round(spec.duration_s / (n_ctrl * dt)))
    ctrl_frame = controller.target_frame

    K = n_calls // n_rec + 1
    t_rec = np.empty(K)
    foot_rec = np.empty((K, 3))
    tgt_rec = np.empty((K, 3))
    base_rec = np.empty((K, 3))
    feet_rec = np.empty((K, len(robot.spec.legs), 3))
    contact_rec = np.empty((K, len(robot.spec.legs)), dtype=bool)
    compute_s = np.empty(n_calls)
    info_counts: dict[str, int] = {}
    fallen, fall_time = False, None
    k_rec = 0
    i_sched = 0
    target_world = schedule[0][1]
    perf = time.perf_counter
    for call in range(n_calls):
        state = sim.state()
        while i_sched + 1 < len(schedule) and state.time_s + 1e-9 >= schedule[i_sched + 1][0]:
            i_sched += 1
            target_world = schedule[i_sched][1]
        if call % n_rec == 0:
            t_rec[k_rec] = state.time_s
            foot_rec[k_rec] = state.foot_pos_world[swing]
            tgt_rec[k_rec] = target_world
            base_rec[k_rec] = state.base_pos_world
            feet_rec[k_rec] = state.foot_pos_world
            contact_rec[k_rec] = state.foot_contact
            k_rec += 1
            if sim.fallen():
                fallen, fall_time = True, state.time_s
                break
        target = express(target_world, ctrl_frame, state, control)
        t0 = perf()
        cmd = controller.compute(state, target)
        compute_s[call] = perf() - t0
        if cmd.info:
            for key, value in cmd.info.items():
                if value is True:
                    info_counts[key] = info_counts.get(key, 0) + 1
        sim.apply(cmd)
        sim.step(n_ctrl)
    else:
        call = n_calls
    if not fallen:  # one last sample at the end time
        state = sim.state()
        t_rec[k_rec] = state.time_s
        foot_rec[k_rec] = state.foot_pos_world[swing]
        tgt_rec[k_rec] = target_world
        base_rec[k_rec] = state.base_pos_world
        feet_rec[k_rec] = state.foot_pos_world
        contact_rec[k_rec] = state.foot_contact
        k_rec += 1
        if sim.fallen():
            fallen, fall_time = True, state.time_s
    s = slice(0, k_rec)
    return EpisodeRecord(
        t_rec[s],
        foot_rec[s],
        tgt_rec[s],
        base_rec[s],
        feet_rec[s],
        contact_rec[s],
        compute_s[: max(call, 0)],
        fallen,
        fall_time,
        info_counts,
        call,
    )


def episode_metrics(record: EpisodeRecord, spec: EpisodeSpec, stance: tuple[int, ...]) -> dict:
    """The per-episode row of numbers every experiment stores."""
    t = record.t_s
    err = record.error_m
    kept, lost_leg, lost_t = metrics.stance_contact(record.foot_contact, t, stance, spec.settle_s)
    comp = record.compute_s
    return {
        "final_error_m": metrics.final_error(err, t, spec.final_window_s),
        "fallen": bool(record.fallen),
        "fall_time_s": record.fall_time_s,
        "stance_kept": bool(kept),
        "stance_lost_leg": lost_leg,
        "stance_lost_time_s": lost_t,
        "base_displacement_m": metrics.horizontal_displacement(record.base_pos_world, t, spec.settle_s),
        "base_height_change_m": metrics.height_change(record.base_pos_world, t, spec.settle_s),
        "stance_foot_slip_m": metrics.stance_foot_slip(
            record.feet_world, record.foot_contact, t, stance, spec.settle_s
        ),
        "compute_us_median": float(np.median(comp) * 1e6) if len(comp) else float("nan"),
        "compute_us_p99": float(np.percentile(comp, 99) * 1e6) if len(comp) else float("nan"),
        "n_calls": int(record.n_calls),
        "info_counts": dict(record.info_counts),
        "duration_s": float(t[-1]) if len(t) else 0.0,
    }
