"""``pedibench bench``: speed figures measured side by side in one run.

Core figures: the raw MuJoCo step rate of the world model, the harness's
physics-step rate while it runs the ``stand`` controller, and their ratio.
Controller packages add their own figures through the ``pedibench.bench``
entry-point group (``f(quick: bool) -> dict[str, float]``); one that also takes ``robot`` (a robot
name) is measured on ``--robot``, one that does not is listed as skipped for robots other than the default.
One that takes ``rig`` gets a ``BenchRig``: the harness's simulation lent to a controller package, so
that the package times its controller in closed loop without importing the simulator or the harness.
"""

from __future__ import annotations

import importlib.metadata
import inspect
import time
from pathlib import Path

import mujoco
import numpy as np

from pedibench.control.protocol import Controller, make_controller
from pedibench.core.state import RobotState
from pedibench.harness.episode import EpisodeRecord, EpisodeSpec, run_episode
from pedibench.harness.experiment import load_experiment
from pedibench.robots.model import load_robot
from pedibench.robots.spec import DEFAULT_ROBOT, get_robot_spec
from pedibench.sim.world import Simulator, WorldConfig


class BenchRig:
    """What ``pedibench bench`` lends a controller package's ``bench(quick, robot, rig)``: fresh worlds of
    ``robot``, a controller driven in closed loop, a timed episode and the benchmark's target boxes."""

    def __init__(self, robot: str = DEFAULT_ROBOT):
        self.robot = robot

    def physics_step_states(
        self, controller: Controller, target_control: np.ndarray, n_steps: int
    ) -> tuple[RobotState, list[RobotState]]:
        """Reset a fresh world, ``controller.reset`` on its first state, then call ``controller`` at every
        physics step for ``n_steps`` steps; returns the first state and the states it was called with."""
        sim = Simulator(WorldConfig(robot=self.robot))
        s0 = sim.reset()
        controller.reset(sim.robot, s0)
        states = []
        for _ in range(n_steps):
            s = sim.state()
            states.append(s)
            sim.apply(controller.compute(s, target_control))
            sim.step(1)
        return s0, states

    def timed_episode(
        self, controller: Controller, duration_s: float, target_control: tuple[float, float, float]
    ) -> tuple[EpisodeRecord, float]:
        """One episode of ``duration_s`` on flat ground with one control-frame target from t = 0 (the
        harness's ``run_episode``) and its wall time in s."""
        world = WorldConfig(robot=self.robot)
        sim = Simulator(world)
        x, y, z = (float(v) for v in target_control)
        spec = EpisodeSpec(world=world, duration_s=duration_s, targets=((0.0, (x, y, z)),))
        t0 = time.perf_counter()
        rec = run_episode(sim, controller, spec)
        return rec, time.perf_counter() - t0

    def target_box_control(self, experiment: str) -> tuple[np.ndarray, np.ndarray]:
        """An experiment's target box (lower (3,), upper (3,)) m in the control frame, scaled to the robot."""
        t = load_experiment(experiment, robot=self.robot).targets
        return np.array(t.low), np.array(t.high)


def core_bench(quick: bool = True, robot: str = DEFAULT_ROBOT) -> dict[str, float]:
    reps = 3 if quick else 7
    sim_s = 5.0 if quick else 20.0
    cfg = WorldConfig(robot=robot)
    sim = Simulator(cfg)
    n_steps = int(round(sim_s / cfg.physics_dt_s))
    raw, harness = [], []
    ctrl = make_controller("stand", sim.robot)
    spec = EpisodeSpec(world=cfg, duration_s=sim_s)
    for _ in range(reps):  # interleaved, so both see the same machine load
        sim.reset()
        sim.apply(ctrl.compute(sim.state(), np.zeros(3)))
        t0 = time.perf_counter()
        mujoco.mj_step(sim.model, sim.data, nstep=n_steps)
        raw.append(n_steps / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        run_episode(sim, ctrl, spec)
        harness.append(n_steps / (time.perf_counter() - t0))
    r, h = float(np.median(raw)), float(np.median(harness))
    return {"mj_step_per_s_raw": r, "harness_steps_per_s_stand": h, "harness_overhead_ratio": r / h}


# The controllers whose per-call time (the whole ``compute``, as the harness times it) has a goal, with the
# control-frame target of their timed episode: a close-range reach for wbc_qp, a far target that makes
# mpc_wbc walk, stop and reach.
CALL_TARGETS = {"wbc_qp": (0.6, -0.25, -0.25), "mpc_wbc": (1.6, -0.4, -0.1)}


def call_bench(quick: bool = True, robot: str = DEFAULT_ROBOT, duration_s: float | None = None) -> dict[str, float]:
    """Median and p99 of the controller call (ms, ``compute`` as ``run_episode`` times it) of the default
    ``wbc_qp`` and ``mpc_wbc`` over one episode each (``duration_s``: 4 s, or 10 s with ``--full``), at 400 Hz."""
    rig = BenchRig(robot)
    L = get_robot_spec(robot).length_scale
    duration_s = duration_s or (4.0 if quick else 10.0)
    out: dict[str, float] = {}
    for name, target in CALL_TARGETS.items():
        ctrl = make_controller(name, load_robot(robot))
        rec, _ = rig.timed_episode(ctrl, duration_s, tuple(L * np.asarray(target)))
        ms = 1e3 * rec.compute_s[1:]  # the first call builds what the controller caches
        out[f"{name}_call_ms_median"] = float(np.median(ms))
        out[f"{name}_call_ms_p99"] = float(np.percentile(ms, 99))
    return out


def timing_figures(path: str | Path) -> dict[str, float | str]:
    """The wall time of a ``reproduce --timing`` run (its ``timing.json``): ``reproduce_quick_wall_s`` or
    ``reproduce_full_wall_s``, and where it came from. Raises ``PedibenchError`` for a missing or bad file."""
    from pedibench.core.errors import PedibenchError, read_json

    p = Path(path)
    if not p.is_file():
        raise PedibenchError(f"--timing-file {p}: no such file (write one with `pedibench reproduce --timing`)")
    d = read_json(p)
    if not isinstance(d, dict) or "total_wall_s" not in d or d.get("quick") is None:
        raise PedibenchError(f"--timing-file {p}: not a timing.json of `pedibench reproduce --timing`")
    mode = "quick" if d["quick"] else "full"
    return {f"reproduce_{mode}_wall_s": float(d["total_wall_s"]), f"reproduce_{mode}_from": str(p)}


def run_bench(
    quick: bool = True, only: list[str] | None = None, robot: str | None = None, timing_files: list | None = None
) -> dict[str, float | str]:
    """Every group's figures; ``timing_files``: ``reproduce --timing`` outputs whose wall times are listed too
    (read before anything is measured, so a bad path fails at once)."""
    robot = robot or DEFAULT_ROBOT
    get_robot_spec(robot)  # an unknown name is a one-line error, before anything is measured
    figures: dict[str, float | str] = {} if robot == DEFAULT_ROBOT else {"robot": robot}
    for path in timing_files or ():
        figures.update(timing_figures(path))
    if not only or "core" in only:
        figures.update(core_bench(quick, robot))
    if not only or "calls" in only:
        try:
            figures.update(call_bench(quick, robot))
        except Exception as exc:  # noqa: BLE001 - e.g. a robot a controller cannot be built for
            figures["calls_error"] = f"{type(exc).__name__}: {exc}"
    for ep in importlib.metadata.entry_points(group="pedibench.bench"):
        if only and ep.name not in only:
            continue
        try:
            fn = ep.load()
            params = inspect.signature(fn).parameters
            extra = {"rig": BenchRig(robot)} if "rig" in params else {}
            if robot == DEFAULT_ROBOT:
                figures.update(fn(quick, **extra))
            elif "robot" in params:
                figures.update(fn(quick, robot=robot, **extra))
            else:
                figures[f"{ep.name}_skipped"] = f"measures {DEFAULT_ROBOT} only (no robot argument)"
        except Exception as exc:  # noqa: BLE001 - a missing extra must not hide the other figures
            figures[f"{ep.name}_error"] = f"{type(exc).__name__}: {exc}"
    return figures


# Each goal: (direction, value). Per call and per solve: the default controllers on ANYmal C, this machine.
GOALS = {
    "harness_overhead_ratio": ("<=", 1.1),  # mj_step stays the floor
    "fixed_base_ik_solve_us_median": ("<=", 50.0),
    "wbc_qp_solve_ms_median": ("<=", 0.15),  # QP build + solve, fastest solver
    "wbc_qp_call_ms_median": ("<=", 0.2),  # the whole call, default solver (stretch 0.1)
    "mpc_wbc_call_ms_median": ("<=", 0.3),  # the 400 Hz call, walking and reaching
    "mpc_wbc_mpc_solve_ms_median": ("<=", 0.3),  # convex MPC build + solve
    "train_env_vs_raw_ratio": (">=", 0.6),
    "sweep_scaling_efficiency_2_workers": (">=", 0.95),
    "sweep_scaling_efficiency_2_workers_cpu": (">=", 0.95),
    "mpc_wbc_realtime_factor": (">=", 1.0),  # fast enough to run on a robot
    "mpc_wbc_tripod_realtime_factor": (">=", 1.0),  # the same, walking on three legs
    "video_wall_per_sim_s": ("<=", 3.0),
    "reproduce_quick_wall_s": ("<=", 180.0),  # from a timing.json (--timing-file)
    "reproduce_full_wall_s": ("<=", 1800.0),
}


def format_table(figures: dict) -> str:
    """One line per figure: its value, and where it has a goal the goal, value / goal and whether it is met."""
    lines = [f"{'figure':44s} {'value':>14s}   {'goal':10s} {'ratio':>7s}"]
    for k in sorted(figures):
        v = figures[k]
        goal = GOALS.get(k)
        g = ""
        if goal and isinstance(v, float):
            ok = v <= goal[1] if goal[0] == "<=" else v >= goal[1]
            g = f"{goal[0] + ' ' + format(goal[1], 'g'):10s} {v / goal[1]:7.2f}  {'met' if ok else 'NOT met'}"
        val = f"{v:14.4g}" if isinstance(v, float) else f"{str(v)[:60]}"
        lines.append(f"{k:44s} {val}   {g}")
    return "\n".join(lines)
