"""Where the time of a sweep goes: seconds per experiment, controller and phase, from instrumented code.

Off unless ``enable()`` is called (``pedibench reproduce --timing``); then each episode of the local
executor measures its own phases and hands them back with its row (``sweep._run_one``), and the
driver adds them up here. Worker processes forked after ``enable()`` inherit it; Ray workers do not
(their episodes report no phases).

Phases of an episode (seconds, wall clock, summed over the episodes):

- ``model_build``: the MuJoCo world of the episode (``Simulator``: model compile and data) and, once per
  worker process, the controller (its robot model, Pinocchio data, the stance it plans at construction);
- ``controller_reset``: ``Controller.reset``;
- ``landing``: controller calls during the drop onto the ground (``TimedController`` says how they are told);
- ``stance_plan``: the first controller call after each landing, where the model-based controllers plan
  their stance on the landed feet (``wbc_qp``, ``mpc_wbc``: ``stance_on_feet``; ``fixed_base_ik``,
  ``placo_wbik``: their stance solve) together with that step's command;
- ``controller``: every other controller call;
- ``physics``: ``Simulator.step`` (``mj_step`` and the PD loop);
- ``harness``: the rest of the episode loop (state read-out, frames, records, fidelity plant);
- ``metrics``: the row: metrics, trace, scene score and series.

Per experiment, outside the episodes: ``figures`` (summary and figures of its tables) and the wall time.
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from pedibench.control.landing import Landing

EPISODE_PHASES = (
    "model_build",
    "controller_reset",
    "landing",
    "stance_plan",
    "controller",
    "physics",
    "harness",
    "metrics",
)
PHASES = (*EPISODE_PHASES, "figures")

_enabled = False


def enable(on: bool = True) -> None:
    """Turn the per-episode measurement on (before the worker processes fork) or off."""
    global _enabled
    _enabled = on


def enabled() -> bool:
    return _enabled


class EpisodeClock:
    """Seconds per phase of one episode, measured from its start (construction) to ``attach``."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = dict.fromkeys(EPISODE_PHASES, 0.0)
        self._t = time.perf_counter()

    def add(self, phase: str, seconds: float) -> None:
        self.seconds[phase] += seconds

    def instrument(self, sim, controller):
        """Call once the episode's world and controller are built: that time is ``model_build``; then
        ``sim.step`` and the controller are timed. Returns the controller to run the episode with."""
        now = time.perf_counter()
        self.add("model_build", now - self._t)
        time_physics(sim, self)
        self._t = now
        return TimedController(controller, self)

    def episode_done(self) -> None:
        """After ``run_episode``: what its loop spent outside the controller and the physics is ``harness``."""
        now = time.perf_counter()
        inside = sum(self.seconds[p] for p in ("controller_reset", "landing", "stance_plan", "controller", "physics"))
        self.add("harness", max(0.0, now - self._t - inside))
        self._t = now

    def attach(self, values: dict) -> dict:
        """``values`` with ``timing`` (seconds per phase) added; the time since ``episode_done`` is ``metrics``."""
        self.add("metrics", time.perf_counter() - self._t)
        values["timing"] = dict(self.seconds)
        return values


def attach(values: dict, clock: EpisodeClock | None) -> dict:
    """``clock.attach(values)``, or ``values`` as they are when timing is off."""
    return values if clock is None else clock.attach(values)


class TimedController:
    """``inner`` with its ``reset`` and ``compute`` timed into ``clock``; everything else is ``inner``'s.

    A call is a landing call when it reports ``info["phase"] == "landing"`` or when the controller's own
    ``landing`` (a ``pedibench.control.landing.Landing``) is still under way after it; the first other call
    after a landing is the stance plan.
    """

    def __init__(self, inner, clock: EpisodeClock):
        self._inner = inner
        self._clock = clock
        self._after_landing = False

    def __getattr__(self, name):  # target_frame, control_dt_s, name, ...: the controller's own
        return getattr(self._inner, name)

    def reset(self, robot, state) -> None:
        t0 = time.perf_counter()
        self._inner.reset(robot, state)
        self._clock.add("controller_reset", time.perf_counter() - t0)
        self._after_landing = False

    def compute(self, state, target):
        t0 = time.perf_counter()
        cmd = self._inner.compute(state, target)
        dt = time.perf_counter() - t0
        own = getattr(self._inner, "landing", None)
        landing = (cmd.info is not None and cmd.info.get("phase") == "landing") or (
            isinstance(own, Landing) and not own.done
        )
        if landing:
            self._clock.add("landing", dt)
            self._after_landing = True
        elif self._after_landing:
            self._after_landing = False
            self._clock.add("stance_plan", dt)
        else:
            self._clock.add("controller", dt)
        return cmd


def time_physics(sim, clock: EpisodeClock) -> None:
    """Time ``sim.step`` into ``clock`` (this one simulator instance; the class stays as it is)."""
    step = sim.step

    def timed_step(n: int = 1):
        t0 = time.perf_counter()
        out = step(n)
        clock.add("physics", time.perf_counter() - t0)
        return out

    sim.step = timed_step


@dataclass
class TimeProfile:
    """Seconds per (experiment, controller, phase), episode counts and each experiment's wall time."""

    seconds: dict[tuple[str, str, str], float] = field(default_factory=lambda: defaultdict(float))
    episodes: dict[tuple[str, str], int] = field(default_factory=lambda: defaultdict(int))
    wall_s: dict[str, float] = field(default_factory=dict)
    workers: int | None = None
    quick: bool | None = None  # reproduce's mode (None: not from reproduce)

    def add_episode(self, experiment: str, controller: str, seconds: dict[str, float]) -> None:
        for phase, s in seconds.items():
            self.seconds[(experiment, controller, phase)] += s
        self.episodes[(experiment, controller)] += 1

    def add(self, experiment: str, controller: str, phase: str, seconds: float) -> None:
        self.seconds[(experiment, controller, phase)] += seconds

    def experiments(self) -> list[str]:
        return list(dict.fromkeys([*self.wall_s, *(e for e, _, _ in self.seconds)]))

    def as_dict(self) -> dict:
        """JSON-ready: per experiment, its wall time and per controller the episodes and seconds per phase."""
        out: dict = {"phases": list(PHASES), "workers": self.workers, "quick": self.quick, "experiments": {}}
        for exp in self.experiments():
            ctrls: dict[str, dict] = {}
            for (e, c, phase), s in self.seconds.items():
                if e != exp:
                    continue
                entry = ctrls.setdefault(c, {"episodes": self.episodes.get((e, c), 0), "seconds": {}})
                entry["seconds"][phase] = round(s, 6)
            wall = round(self.wall_s[exp], 3) if exp in self.wall_s else None  # None: run_experiment alone
            out["experiments"][exp] = {"wall_s": wall, "controllers": ctrls}
        out["total_wall_s"] = round(sum(self.wall_s.values()), 3)
        return out

    def write(self, path: Path) -> Path:
        path.write_text(json.dumps(self.as_dict(), indent=2, sort_keys=False) + "\n")
        return path

    def markdown(self) -> str:
        """Tables: seconds per phase for each experiment and controller, then the totals per phase."""
        cols = [p for p in PHASES if any(k[2] == p for k in self.seconds)]
        head = "| experiment | controller | episodes | " + " | ".join(cols) + " | sum |"
        lines = [
            "Seconds of process time per phase, summed over episodes (with several workers the sum exceeds",
            "the wall time); `figures` is the summary and figures of the experiment's tables.",
            "",
            head,
            "|" + "---|" * (head.count("|") - 1),
        ]
        totals: dict[str, float] = defaultdict(float)
        for exp in self.experiments():
            for c in sorted({c for e, c, _ in self.seconds if e == exp}):
                row = [self.seconds.get((exp, c, p), 0.0) for p in cols]
                for p, s in zip(cols, row, strict=True):
                    totals[p] += s
                n = self.episodes.get((exp, c), 0)
                lines.append(f"| {exp} | {c} | {n} | " + " | ".join(f"{s:.2f}" for s in row) + f" | {sum(row):.2f} |")
        total_row = " | ".join(f"{totals[p]:.2f}" for p in cols)
        lines.append(f"| **all** | | | {total_row} | {sum(totals.values()):.2f} |")
        lines += ["", "| experiment | wall s |", "|---|---|"]
        lines += [f"| {e} | {w:.1f} |" for e, w in self.wall_s.items()]
        lines.append(f"| **all** | {sum(self.wall_s.values()):.1f} |")
        return "\n".join(lines)


PROFILE = TimeProfile()  # the driver's: run_experiment adds the episodes' phases, reproduce the rest


def reset_profile(workers: int | None = None, quick: bool | None = None) -> TimeProfile:
    global PROFILE
    PROFILE = TimeProfile(workers=workers, quick=quick)
    return PROFILE
