"""A diverged simulation or controller ends the episode as a `diverged` row, never as data."""

import re
from dataclasses import replace

import numpy as np
import pytest
from fakes import standing_state

from pedibench.control import protocol
from pedibench.control.stand import StandController, make_stand
from pedibench.core.frames import Frame
from pedibench.core.state import JointCommand
from pedibench.harness import episode as episode_mod
from pedibench.harness.divergence import REASONS, DivergenceDetector, Envelope, check_command
from pedibench.harness.episode import EpisodeSpec, run_episode
from pedibench.harness.experiment import load_experiment
from pedibench.harness.results import ResultsTable
from pedibench.harness.sweep import run_experiment
from pedibench.report.summary import write_summary
from pedibench.reproduce import diverged_lines
from pedibench.robots.model import load_robot
from pedibench.sim.world import ForceDisturbance, Simulator

EXP = """
name = "div_test"
kind = "tracking"
[episode]
duration_s = 1.0
settle_s = 0.2
[targets]
sampler = "list"
points = [[0.6, -0.25, -0.25], [0.6, 0.25, -0.25], [0.6, -0.3, -0.25]]
[[scenario]]
name = "flat"
"""


@pytest.fixture(scope="module")
def robot():
    return load_robot("anymal_c")


def _episode(robot, ctrl, force_n=None, duration_s=1.0):
    dist = () if force_n is None else (ForceDisturbance("base", (force_n, 0.0, 0.0)),)
    spec = EpisodeSpec(duration_s=duration_s, disturbances=dist)
    return run_episode(Simulator(spec.world, spec.disturbances), ctrl, spec)


def test_a_1e300_newton_push_is_a_simulator_divergence_not_a_standing_robot(robot):
    # The issue's case: MuJoCo resets the simulation each step and the robot "stood" at its start pose.
    rec = _episode(robot, make_stand(robot), force_n=1e300, duration_s=2.0)
    assert rec.divergence is not None
    assert rec.divergence.reason == "simulator_warning" and "qacc" in rec.divergence.detail
    assert rec.divergence.time_s == pytest.approx(0.0, abs=0.021)  # the first control period
    assert rec.n_calls == 1


def test_a_finite_but_huge_push_leaves_the_envelope(robot):
    # 1e6 N on a 50 kg base: the simulation stays finite, the base flies off at hundreds of m/s
    rec = _episode(robot, make_stand(robot), force_n=1e6)
    assert rec.divergence is not None and rec.divergence.reason == "base_out_of_envelope"
    assert "base speed" in rec.divergence.detail and rec.divergence.time_s < 0.1


def test_normal_episodes_are_untouched_by_the_detector(robot, monkeypatch):
    """Same record, sample for sample, with every check switched off; a 132 N push included."""

    class Off(DivergenceDetector):
        def check_state(self, *a):
            return None

        def check_sim(self, *a):
            return None

        def check_command(self, *a):
            return None

    for force in (None, 132.0):
        on = _episode(robot, make_stand(robot), force_n=force)
        monkeypatch.setattr(episode_mod, "DivergenceDetector", Off)
        off = _episode(robot, make_stand(robot), force_n=force)
        monkeypatch.undo()
        assert on.divergence is None and off.divergence is None
        assert on.n_calls == off.n_calls == 50
        for name in ("t_s", "swing_foot_world", "base_pos_world", "feet_world", "foot_contact"):
            np.testing.assert_array_equal(getattr(on, name), getattr(off, name))


class _Returns(StandController):
    """``stand``, but its command is replaced by ``bad`` when the target's y (control frame) is negative."""

    target_frame = Frame.CONTROL

    def __init__(self, robot, bad):
        super().__init__(robot)
        self._bad = bad

    def compute(self, state, target):
        cmd = super().compute(state, target)
        return self._bad(cmd) if target[1] < 0 else cmd


def _nan_torque(cmd):
    tau = cmd.torque_ff_nm.copy()
    tau[2] = np.nan
    return replace(cmd, torque_ff_nm=tau)


@pytest.mark.parametrize(
    ("bad", "expected"),
    [
        (_nan_torque, r"torque_ff_nm is not finite at joints \[2\]: \[.*nan"),
        (lambda c: replace(c, joint_pos_target_rad=np.full(12, np.inf)), r"joint_pos_target_rad is not finite"),
        (lambda c: replace(c, torque_ff_nm=np.zeros(7)), r"torque_ff_nm has shape \(7,\), expected \(12,\)"),
        (lambda c: None, r"returned NoneType None, not a JointCommand"),
    ],
)
def test_a_bad_controller_output_is_recorded_and_the_other_episodes_go_on(tmp_path, monkeypatch, bad, expected):
    monkeypatch.setattr(protocol, "_builtin", lambda: {"stand": make_stand, "bad": lambda r, a=None: _Returns(r, bad)})
    exp_path = tmp_path / "e.toml"
    exp_path.write_text(EXP)
    run_dir = run_experiment(load_experiment(str(exp_path)), ["bad"], tmp_path / "out", workers=1, progress=False)
    rows = {r["key"]["episode"]: r for r in ResultsTable(run_dir / "results.jsonl").rows()}
    assert sorted(rows) == [0, 1, 2]
    for e in (0, 2):  # y < 0: the controller's output is refused at its first call
        r = rows[e]
        assert r["status"] == "diverged" and r["metrics"] is None
        assert r["divergence"]["reason"] == "controller_output" and r["divergence"]["time_s"] == 0.0
        assert r["divergence"]["n_calls"] == 1
        assert re.search(expected, r["divergence"]["detail"]), r["divergence"]["detail"]
        assert r["error"].startswith("Diverged: controller_output at 0 s")
    assert rows[1].get("status") is None and rows[1]["metrics"]["n_calls"] == 50  # a normal row, whole
    s = write_summary(run_dir)["controllers"]["bad"]
    assert (s["n_episodes"], s["n_diverged_episodes"], s["n_failed_episodes"], s["errors"]) == (1, 2, 0, [])
    assert [(d["episode"], d["reason"]) for d in s["diverged"]] == [(0, "controller_output"), (2, "controller_output")]


def test_the_issue_experiment_row_and_summary(tmp_path):
    """A 1e300 N push with `stand` (built past the file bounds, which refuse it): a diverged row, counted apart."""
    exp_path = tmp_path / "e.toml"
    exp_path.write_text(EXP.replace("[0.6, 0.25, -0.25], [0.6, -0.3, -0.25]", "[0.6, 0.25, -0.25]"))
    exp = load_experiment(str(exp_path))
    huge = replace(exp.scenarios[0], name="huge", base_force_n=(1e300, 0.0, 0.0))
    exp = replace(exp, scenarios=(exp.scenarios[0], huge))
    run_dir = run_experiment(exp, ["stand"], tmp_path / "out", workers=1, progress=False)
    rows = list(ResultsTable(run_dir / "results.jsonl").rows())
    diverged = [r for r in rows if r.get("status") == "diverged"]
    assert [r["key"]["scenario"] for r in diverged] == ["huge", "huge"]
    assert all(r["metrics"] is None and r["divergence"]["reason"] == "simulator_warning" for r in diverged)
    s = write_summary(run_dir)["controllers"]["stand"]
    assert (s["n_episodes"], s["n_diverged_episodes"], s["n_failed_episodes"], s["n_fallen"]) == (2, 2, 0, 0)
    summary = {"div_test": write_summary(run_dir)}
    md = "\n".join(diverged_lines(summary))
    assert "per experiment: div_test: 2" in md
    assert "- div_test / stand / huge #0 seed 0: simulator_warning at 0 s: MuJoCo warning: bad qacc" in md


def test_detector_reads_nonfinite_and_out_of_envelope_states(robot):
    sim = Simulator(EpisodeSpec().world)
    start = sim.state()
    det = DivergenceDetector(sim.data, start, robot.spec.length_scale)
    assert det.check_state(start) is None and det.check_sim(0.0) is None
    nan_vel = replace(start, joint_vel_rad_s=np.r_[np.zeros(5), np.nan, np.zeros(6)])
    d = det.check_state(nan_vel)
    assert d.reason == "nonfinite_state" and "joint_vel_rad_s not finite at [5]" in d.detail
    # what the controller sees (an estimator under a profile) is checked too
    d = det.check_state(start, replace(start, base_pos_world=np.array([np.inf, 0.0, 0.5])))
    assert d.reason == "nonfinite_state" and "controller sees" in d.detail
    up = replace(start, base_pos_world=start.base_pos_world + [0.0, 0.0, Envelope().max_rise_m + 0.1])
    assert "rose" in det.check_state(up).detail
    far = replace(start, base_pos_world=start.base_pos_world + [70.0, 80.0, 0.0])
    assert "horizontally" in det.check_state(far).detail
    spin = replace(start, base_angvel_base=np.array([0.0, 0.0, 250.0]))
    assert "angular speed 250" in det.check_state(spin).detail
    assert set(REASONS) == {"simulator_warning", "nonfinite_state", "base_out_of_envelope", "controller_output"}


def test_detector_sees_a_warning_raised_after_it_was_built(robot):
    """check_sim reads MuJoCo's warning counters through a view: a warning counted after the detector
    was built is reported, with its name and index; one counted before is not."""
    import mujoco

    sim = Simulator(EpisodeSpec().world)
    qvel = int(mujoco.mjtWarning.mjWARN_BADQVEL)
    sim.data.warning[qvel].number += 1  # before the detector: its baseline
    det = DivergenceDetector(sim.data, sim.state(), robot.spec.length_scale)
    assert det.check_sim(0.1) is None
    sim.data.warning[int(mujoco.mjtWarning.mjWARN_BADCTRL)].number += 1
    sim.data.warning[qvel].number += 1
    sim.data.warning[qvel].lastinfo = 7
    d = det.check_sim(0.2)
    # the first new one in MuJoCo's numbering (qpos, qvel, qacc, ctrl): qvel before ctrl
    assert d.reason == "simulator_warning" and d.time_s == 0.2 and "bad qvel" in d.detail and "(index 7)" in d.detail


def test_check_command_accepts_what_the_simulator_takes(robot):
    st = standing_state(robot)
    cmd = make_stand(robot).compute(st, np.zeros(3))
    assert check_command(cmd, 12) is None
    assert check_command(JointCommand(torque_ff_nm=np.zeros(12)), 12) is None  # a torque controller
    assert check_command(JointCommand(), 12) is None  # nothing at all: zero torque
    assert "not numeric" in check_command(JointCommand(torque_ff_nm=["a"] * 12), 12)
    assert "shape (3, 4)" in check_command(JointCommand(torque_ff_nm=np.zeros((3, 4))), 12)


def test_run_prints_the_diverged_count_and_the_first_one(capsys):
    from pedibench.cli import _print_summary

    first = {"scenario": "huge", "episode": 0, "seed": 0, "time_s": 0.0, "reason": "simulator_warning", "detail": "bad"}
    _print_summary(
        {
            "experiment": "e",
            "kind": "tracking",
            "controllers": {"stand": {"n_episodes": 1, "n_diverged_episodes": 2, "diverged": [first, first]}},
        }
    )
    out = capsys.readouterr().out
    assert "2 episodes diverged (left out of every figure), first: huge #0 seed 0: simulator_warning at 0 s: bad" in out
