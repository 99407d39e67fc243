"""The time profile (``reproduce --timing``): phases measured per episode, added up per experiment and
controller, and never written into the rows."""

import json
import time

import numpy as np
import pytest

from pedibench.core.state import JointCommand
from pedibench.harness import timing
from pedibench.harness.experiment import load_experiment
from pedibench.harness.results import ResultsTable
from pedibench.harness.sweep import run_experiment

EXP = """
name = "timing_test"
kind = "tracking"
[episode]
duration_s = 1.0
settle_s = 0.5
[targets]
sampler = "box"
low = [0.45, -0.45, -0.35]
high = [0.75, -0.05, -0.15]
n = 2
[[scenario]]
name = "flat"
"""


class _SleepyController:
    """Fake controller: 3 calls that report the landing phase, then ordinary ones; each sleeps a known time."""

    target_frame = "control"
    control_dt_s = None
    name = "sleepy"

    def __init__(self):
        self.n = 0

    def reset(self, robot, state):
        time.sleep(0.01)
        self.n = 0

    def compute(self, state, target):
        self.n += 1
        time.sleep(0.002 if self.n <= 3 else 0.001)
        return JointCommand(torque_ff_nm=np.zeros(12), info={"phase": "landing"} if self.n <= 3 else {})


def test_timed_controller_splits_calls_by_the_phase_they_report():
    clock = timing.EpisodeClock()
    ctrl = timing.TimedController(_SleepyController(), clock)
    assert ctrl.name == "sleepy" and ctrl.control_dt_s is None  # the inner controller's attributes
    ctrl.reset(None, None)
    for _ in range(8):
        ctrl.compute(None, None)
    s = clock.seconds
    # sleeps are lower bounds; the upper bounds leave room for a loaded machine
    assert 0.01 <= s["controller_reset"] < 0.1
    assert 0.006 <= s["landing"] < 0.1  # 3 calls of 2 ms
    assert 0.001 <= s["stance_plan"] < 0.05  # the first call after the landing
    assert 0.004 <= s["controller"] < 0.1  # the other 4 calls of 1 ms


def test_profile_adds_episodes_and_formats_every_phase():
    p = timing.TimeProfile(workers=2)
    p.add_episode("e", "c", {"physics": 1.0, "controller": 2.0})
    p.add_episode("e", "c", {"physics": 0.5, "controller": 0.25})
    p.add("e", "(tables)", "figures", 0.125)
    p.wall_s["e"] = 4.0
    d = p.as_dict()
    assert d["experiments"]["e"]["controllers"]["c"] == {"episodes": 2, "seconds": {"physics": 1.5, "controller": 2.25}}
    assert d["total_wall_s"] == 4.0 and d["workers"] == 2
    md = p.markdown()
    assert "| e | c | 2 |" in md and "| **all** | 4.0 |" in md
    assert "| **all** | | | 2.25 | 1.50 | 0.12 | 3.88 |" in md  # controller, physics, figures, sum


@pytest.fixture
def profiled_run(tmp_path):
    exp_path = tmp_path / "timing_test.toml"
    exp_path.write_text(EXP)
    timing.enable()
    profile = timing.reset_profile(1)
    try:
        t0 = time.perf_counter()
        run_dir = run_experiment(load_experiment(str(exp_path)), ["stand"], tmp_path / "o", workers=1, progress=False)
        wall = time.perf_counter() - t0
    finally:
        timing.enable(False)
    return run_dir, profile, wall


def test_a_profiled_sweep_measures_each_phase_and_keeps_the_rows_clean(profiled_run):
    run_dir, profile, wall = profiled_run
    rows = list(ResultsTable(run_dir / "results.jsonl").rows())
    assert len(rows) == 2 and all("timing" not in r for r in rows)
    c = profile.as_dict()["experiments"]["timing_test"]["controllers"]["stand"]
    assert c["episodes"] == 2
    s = c["seconds"]
    assert set(timing.EPISODE_PHASES) <= set(s)
    assert s["physics"] > 0 and s["controller"] > 0 and s["model_build"] > 0 and s["harness"] > 0
    assert sum(s.values()) <= wall  # one worker: the phases are parts of the run
    assert json.loads(json.dumps(profile.as_dict())) == profile.as_dict()


def test_timing_is_off_by_default(tmp_path):
    assert not timing.enabled()
    exp_path = tmp_path / "timing_test.toml"
    exp_path.write_text(EXP)
    profile = timing.reset_profile()
    run_experiment(load_experiment(str(exp_path)), ["stand"], tmp_path / "o", workers=1, progress=False)
    assert not profile.episodes


def test_reproduce_timing_writes_the_profile_and_the_cli_refuses_it_with_summary_only(tmp_path, capsys):
    from pedibench.cli import main
    from pedibench.reproduce import reproduce

    exp_path = tmp_path / "timing_test.toml"
    exp_path.write_text(EXP)
    out = tmp_path / "r"
    reproduce(out, controllers=["fixed_base_ik"], experiments=[str(exp_path)], workers=1, timing=True)
    assert not timing.enabled()  # off again after the run
    d = json.loads((out / "timing.json").read_text())
    e = d["experiments"]["timing_test"]
    assert e["wall_s"] > 0 and e["controllers"]["fixed_base_ik"]["episodes"] == 2
    assert e["controllers"]["fixed_base_ik"]["seconds"]["landing"] > 0  # fixed_base_ik lands first
    assert e["controllers"]["(tables)"]["seconds"]["figures"] > 0
    assert "| timing_test | fixed_base_ik | 2 |" in (out / "timing.md").read_text()
    assert main(["reproduce", "--summary-only", "--timing", "--out", str(out)]) == 2
    assert "--timing" in capsys.readouterr().err
