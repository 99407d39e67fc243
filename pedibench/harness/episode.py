"""One episode: robot + scenario + target schedule + controller + duration -> record.

The runner is the only place that knows both the simulator and the
controller; it converts the target into the controller's declared frame and
records what the metrics need at the controller rate (or 50 Hz for
controllers that run at every physics step).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pedibench.control.protocol import Controller
from pedibench.core.blas import one_blas_thread
from pedibench.core.errors import check_target
from pedibench.core.frames import ControlFrame, Frame, express
from pedibench.core.state import RobotState
from pedibench.fidelity.plant import make_plant
from pedibench.fidelity.profile import IDEAL, Profile
from pedibench.harness import loco_metrics, metrics
from pedibench.harness.divergence import Divergence, DivergenceDetector
from pedibench.harness.target_path import TargetPath
from pedibench.sim.world import ForceDisturbance, Simulator, TwistPushes, WorldConfig, steps_per_period

RECORD_DT_S = 0.02
TRACE_DT_S = 0.1  # base path sampling of the stored per-episode trace (episode_trace)


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that defines an episode except the controller.

    ``targets``: piecewise-constant schedule of (start time s, (3,) m) in
    ``target_frame`` ("control" or "world"); empty = hold the swing foot where it starts.
    ``path``: a moving target (``pedibench.harness.target_path``) in ``target_frame``; when set, the target
    at every controller call is the path's point at that time, and ``targets`` is not used.
    """

    world: WorldConfig = field(default_factory=WorldConfig)
    duration_s: float = 5.0
    targets: tuple[tuple[float, tuple[float, float, float]], ...] = ()
    target_frame: str = "control"
    disturbances: tuple[ForceDisturbance | TwistPushes, ...] = ()
    seed: int = 0
    settle_s: float = 1.0  # contact, slip and displacement metrics start here
    final_window_s: float = 0.2
    profile: Profile = IDEAL  # what the controller sees and drives (fidelity.profile); metrics use ground truth
    path: TargetPath | None = None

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
    # Under a non-ideal profile: the controller's view at the record samples, (K, 3) m world frame.
    estimated_base_pos_world: np.ndarray | None = None
    estimated_swing_foot_world: np.ndarray | None = None
    # The control frame locked at the start (targets are given in it) and the swing leg's index, for traces.
    control: ControlFrame | None = None
    swing_index: int | None = None
    # (n, 2) [time s, value]: the controller's friction estimate (``info["friction_mu"]``) where it changed
    friction_mu: np.ndarray | None = None
    moving_target: bool = False  # the target followed a path (EpisodeSpec.path): the trace keeps it
    # Set when the episode ended because the simulation or the controller diverged (harness.divergence):
    # the record up to then is not data, the row says so (status "diverged").
    divergence: Divergence | None = None

    @property
    def error_m(self) -> np.ndarray:
        return metrics.tracking_error(self.swing_foot_world, self.target_world)


def run_episode(
    sim: Simulator,
    controller: Controller,
    spec: EpisodeSpec,
    on_control: Callable[[RobotState, np.ndarray], None] | None = None,
) -> EpisodeRecord:
    """Run ``controller`` in ``sim`` (already built for ``spec.world`` and its disturbances).

    ``on_control(state, target_world)``, if given, is called before every controller call and once
    with the final state (``target_world`` (3,) m); ``sim.data`` then holds that instant. It must
    not change the simulation (videos use it to render what is being measured).

    The episode runs on one BLAS thread (``pedibench.core.blas``): its record does not depend on the
    environment's thread count.
    """
    with one_blas_thread():
        return _run_episode(sim, controller, spec, on_control)


def _run_episode(
    sim: Simulator,
    controller: Controller,
    spec: EpisodeSpec,
    on_control: Callable[[RobotState, np.ndarray], None] | None,
) -> EpisodeRecord:
    robot = sim.robot
    swing = robot.spec.swing_index
    state = sim.reset(seed=spec.seed)
    plant = make_plant(sim, spec.profile, spec.seed)  # None under the ideal profile: the controller sees `state`
    seen = state if plant is None else plant.reset(state)
    controller.reset(robot, seen)
    control = ControlFrame.lock(state)
    frame = Frame.parse(spec.target_frame)
    schedule = [
        (t, control.to_world(np.asarray(p, float)) if frame is Frame.CONTROL else np.asarray(p, float))
        for t, p in sorted(spec.targets, key=lambda x: x[0])
    ] or [(0.0, state.foot_pos_world[swing].copy())]
    moving = _path_in_world(spec.path, control if frame is Frame.CONTROL else None)

    dt = sim.cfg.physics_dt_s
    n_ctrl = steps_per_period(dt, controller.control_dt_s) if controller.control_dt_s else 1
    n_rec = max(1, steps_per_period(dt, RECORD_DT_S) // n_ctrl) if n_ctrl < steps_per_period(dt, RECORD_DT_S) else 1
    n_calls = int(round(spec.duration_s / (n_ctrl * dt)))
    ctrl_frame = controller.target_frame

    rec = _Samples(-(-n_calls // n_rec) + 1, len(robot.spec.legs), swing, plant is not None)  # ceil(calls/n_rec) + 1
    compute_s = np.empty(n_calls)
    info_counts: dict[str, int] = {}
    friction: list[tuple[float, float]] = []
    fallen, fall_time = False, None
    detector = DivergenceDetector(sim.data, state, robot.spec.length_scale)
    diverged: Divergence | None = None
    n_joints = len(robot.joint_names)
    i_sched = 0
    target_world = schedule[0][1]
    expressed_from: np.ndarray | None = None  # the world target last expressed in the control frame, and the result
    expressed = target_world
    perf = time.perf_counter
    for call in range(n_calls):
        state = sim.state()
        diverged = detector.check_state(state)
        if diverged is not None:
            break
        while i_sched + 1 < len(schedule) and state.time_s + 1e-9 >= schedule[i_sched + 1][0]:
            i_sched += 1
            target_world = schedule[i_sched][1]
        if moving is not None:
            target_world = moving(state.time_s)
        if on_control is not None:
            on_control(state, target_world)
        seen = state if plant is None else plant.observe(state)
        if plant is not None:
            diverged = detector.check_state(state, seen)
            if diverged is not None:
                break
        if call % n_rec == 0:
            rec.add(state, target_world, seen)
            if sim.fallen():
                fallen, fall_time = True, state.time_s
                break
        if ctrl_frame is Frame.CONTROL:  # the control frame is fixed: a held target is expressed once
            if target_world is not expressed_from:
                expressed_from, expressed = target_world, express(target_world, ctrl_frame, seen, control)
            target = expressed.copy()
        else:
            target = express(target_world, ctrl_frame, seen, control)
        t0 = perf()
        cmd = controller.compute(seen, target)
        compute_s[call] = perf() - t0
        diverged = detector.check_command(cmd, n_joints, state.time_s)
        if diverged is not None:
            call += 1  # this call's compute time is recorded
            break
        if cmd.info:
            for key, value in cmd.info.items():
                if value is True:
                    info_counts[key] = info_counts.get(key, 0) + 1
            mu = cmd.info.get("friction_mu")  # a controller's friction estimate: kept where it changes
            if mu is not None and (not friction or friction[-1][1] != mu):
                friction.append((state.time_s, float(mu)))
        if plant is None:
            sim.apply(cmd)
            sim.step(n_ctrl)
        else:
            plant.apply(cmd)
            plant.step(n_ctrl)
        diverged = detector.check_sim(state.time_s)
        if diverged is not None:
            call += 1
            break
    else:
        call = n_calls
    if not fallen and diverged is None:  # one last sample at the end time
        state = sim.state()
        if moving is not None:
            target_world = moving(state.time_s)
        if on_control is not None:
            on_control(state, target_world)
        rec.add(state, target_world, state if plant is None else plant.observe(state))
        if sim.fallen():
            fallen, fall_time = True, state.time_s
        diverged = detector.check_state(state)
    s = slice(0, rec.k)
    return EpisodeRecord(
        rec.t[s],
        rec.swing_foot(s),
        rec.target[s],
        rec.base[s],
        rec.feet[s],
        rec.contact[s],
        compute_s[: max(call, 0)],
        fallen,
        fall_time,
        info_counts,
        call,
        rec.est_base[s] if rec.est_base is not None else None,
        rec.est_foot[s] if rec.est_foot is not None else None,
        control=control,
        swing_index=swing,
        friction_mu=np.array(friction).reshape(-1, 2) if friction else None,
        divergence=diverged,
        moving_target=spec.path is not None,
    )


def _path_in_world(path: TargetPath | None, control: ControlFrame | None) -> Callable[[float], np.ndarray] | None:
    """time s -> the path's point (3,) m in the world; ``control``: the frame the path is given in (None: world)."""
    if path is None:
        return None
    R = np.eye(3) if control is None else control.rotation_control_to_world
    origin = np.zeros(3) if control is None else control.origin_world

    def at(t_s: float) -> np.ndarray:
        return origin + R @ path.target_at(t_s)

    return at


class _Samples:
    """Preallocated record buffers, filled one sample at a time."""

    def __init__(self, n: int, n_legs: int, swing: int, estimated: bool = False):
        self.est_base = np.empty((n, 3)) if estimated else None
        self.est_foot = np.empty((n, 3)) if estimated else None
        self.t = np.empty(n)
        self.target = np.empty((n, 3))
        self.base = np.empty((n, 3))
        self.feet = np.empty((n, n_legs, 3))
        self.contact = np.empty((n, n_legs), dtype=bool)
        self.swing, self.k = swing, 0

    def add(self, state, target_world: np.ndarray, seen=None) -> None:
        k = self.k
        if self.est_base is not None and self.est_foot is not None and seen is not None:
            self.est_base[k] = seen.base_pos_world
            self.est_foot[k] = seen.foot_pos_world[self.swing]
        self.t[k] = state.time_s
        self.target[k] = target_world
        self.base[k] = state.base_pos_world
        self.feet[k] = state.foot_pos_world
        self.contact[k] = state.foot_contact
        self.k = k + 1

    def swing_foot(self, s: slice) -> np.ndarray:
        """(k, 3) the swing foot's samples: its column of ``feet``, as a contiguous array."""
        return np.ascontiguousarray(self.feet[s, self.swing])


def contact_edges(foot_contact: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per leg, the sample indices of touchdowns (contact rising edges) and of lift-offs (falling edges).

    ``foot_contact`` (K, n_legs) bool at the record samples. A foot already in contact at the first sample
    has no touchdown there: it stood on that spot from the start.
    """
    c = np.asarray(foot_contact, bool)
    down = [np.flatnonzero(c[1:, leg] & ~c[:-1, leg]) + 1 for leg in range(c.shape[1])]
    up = [np.flatnonzero(~c[1:, leg] & c[:-1, leg]) + 1 for leg in range(c.shape[1])]
    return down, up


def footholds(foot_contact: np.ndarray, feet_xy: np.ndarray) -> list[np.ndarray]:
    """Per leg, (k, 2) m: the foot's xy at each touchdown (``feet_xy`` (K, n_legs, >= 2), any frame)."""
    down, _ = contact_edges(foot_contact)
    return [np.asarray(feet_xy)[d, leg, :2] for leg, d in enumerate(down)]


def episode_trace(record: EpisodeRecord, dt_s: float = TRACE_DT_S, with_target: bool = True) -> dict:
    """Compact trace of where the robot went, for the path and foothold figures (a row's ``trace``).

    In the control frame (origin: the base at the start, x: its heading, z up), where the targets are:
    ``t_s`` (n,) and ``base_xy_m`` (n, 2) every ``dt_s`` plus the last sample; per leg (robot leg order),
    ``touchdown`` [[t s, x m, y m], ...] at each contact rising edge and ``liftoff_t_s`` at each falling
    edge; ``feet_xy_start_m`` (n_legs, 2), the first sample's feet; ``swing_leg``, the pedipulating leg's
    index. Positions to 1 mm; the record samples every 20 ms, so edges are timed to 20 ms. A moving target's
    path, ``target_m`` (n, 3), unless ``with_target`` is false (a row that stores it in its series).
    """
    t = record.t_s
    if not len(t):
        return {"frame": "control", "t_s": [], "base_xy_m": [], "touchdown": [], "liftoff_t_s": []}
    control = record.control
    if control is None:  # a record made without a frame: the world axes, from the start
        R, origin = np.eye(3), record.base_pos_world[0]
    else:
        R, origin = control.rotation_control_to_world, control.origin_world
    base = (record.base_pos_world - origin) @ R  # row-wise R.T @ (p - origin)
    feet = (record.feet_world - origin) @ R
    step = max(1, int(round(dt_s / max(float(np.diff(t).mean()), 1e-9)))) if len(t) > 1 else 1
    idx = np.unique(np.r_[np.arange(0, len(t), step), len(t) - 1])
    down, up = contact_edges(record.foot_contact)
    out = {
        "frame": "control",
        "t_s": np.round(t[idx], 2).tolist(),
        "base_xy_m": np.round(base[idx, :2], 3).tolist(),
        "touchdown": [np.round(np.c_[t[d], feet[d, leg, :2]], 3).tolist() for leg, d in enumerate(down)],
        "liftoff_t_s": [np.round(t[u], 2).tolist() for u in up],
        "feet_xy_start_m": np.round(feet[0, :, :2], 3).tolist(),
        "swing_leg": record.swing_index,
    }
    if record.moving_target and with_target:  # the moving target's path over time, (n, 3) m in the control frame
        out["target_m"] = np.round((record.target_world[idx] - origin) @ R, 3).tolist()
    return out


def episode_metrics(record: EpisodeRecord, spec: EpisodeSpec, stance: tuple[int, ...]) -> dict:
    """The per-episode row of numbers every experiment stores."""
    t = record.t_s
    err = record.error_m
    kept, lost_leg, lost_t = metrics.stance_contact(record.foot_contact, t, stance, spec.settle_s)
    comp = record.compute_s
    row = {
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
    if record.friction_mu is not None:
        row.update(metrics.friction_estimate(record.friction_mu))
    if record.estimated_base_pos_world is not None and len(t):
        # What the controller believed against the truth: the estimator's share of the error.
        base_diff = record.estimated_base_pos_world - record.base_pos_world
        base_err = np.linalg.norm(base_diff, axis=1)
        foot_err = np.linalg.norm(record.estimated_swing_foot_world - record.swing_foot_world, axis=1)
        row["estimator_base_error_max_m"] = float(base_err.max())
        # the height alone: what a walking controller's base-height task and footholds see
        row["estimator_height_error_max_m"] = float(np.abs(base_diff[:, 2]).max())
        row["estimator_base_error_final_m"] = metrics.final_error(base_err, t, spec.final_window_s)
        row["estimator_foot_error_final_m"] = metrics.final_error(foot_err, t, spec.final_window_s)
    if spec.path is not None and record.swing_index is not None and len(t):
        # following a moving target (harness.loco_metrics, docs/metrics.md): from settle to the last motion's end
        row.update(
            loco_metrics.episode_loco_metrics(
                t,
                record.swing_foot_world,
                record.target_world,
                record.foot_contact[:, record.swing_index],
                episode_trace(record),
                spec.settle_s,
                spec.path.motion_end_s,
            )
        )
    return row
