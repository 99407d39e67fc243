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

import mujoco
import numpy as np

from pedibench.control.protocol import Controller, make_controller
from pedibench.core.state import RobotState
from pedibench.harness.episode import EpisodeRecord, EpisodeSpec, run_episode
from pedibench.harness.experiment import load_experiment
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
        spec = EpisodeSpec(world=world, duration_s=duration_s, targets=((0.0, tuple(target_control)),))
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


def run_bench(quick: bool = True, only: list[str] | None = None, robot: str | None = None) -> dict[str, float | str]:
    robot = robot or DEFAULT_ROBOT
    get_robot_spec(robot)  # an unknown name is a one-line error, before anything is measured
    figures: dict[str, float | str] = {} if robot == DEFAULT_ROBOT else {"robot": robot}
    if not only or "core" in only:
        figures.update(core_bench(quick, robot))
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


GOALS = {
    "harness_overhead_ratio": ("<=", 1.25),
    "fixed_base_ik_solve_us_median": ("<=", 50.0),
    "wbc_qp_solve_ms_median": ("<=", 0.15),  # issue 16: QP build + solve, fastest solver, ANYmal C
    "train_env_vs_raw_ratio": (">=", 0.6),
    "sweep_scaling_efficiency_2_workers": (">=", 0.9),
    "mpc_wbc_realtime_factor": (">=", 1.0),  # issue 11: fast enough to run on a robot
    "video_wall_per_sim_s": ("<=", 3.0),  # issue 15
}


def format_table(figures: dict) -> str:
    lines = [f"{'figure':44s} {'value':>14s}   goal"]
    for k in sorted(figures):
        v = figures[k]
        goal = GOALS.get(k)
        g = ""
        if goal and isinstance(v, float):
            ok = v <= goal[1] if goal[0] == "<=" else v >= goal[1]
            g = f"{goal[0]} {goal[1]:g}  {'met' if ok else 'NOT met'}"
        val = f"{v:14.4g}" if isinstance(v, float) else f"{str(v)[:60]}"
        lines.append(f"{k:44s} {val}   {g}")
    return "\n".join(lines)
