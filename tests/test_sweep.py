"""Sweeps resume after SIGKILL without losing or duplicating rows."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pedibench.harness.experiment import load_experiment
from pedibench.harness.results import ResultsTable
from pedibench.harness.sweep import run_experiment
from pedibench.report.summary import write_summary

EXP = """
name = "kill_test"
kind = "tracking"
[episode]
duration_s = 1.5
settle_s = 0.5
[targets]
sampler = "box"
low = [0.45, -0.45, -0.35]
high = [0.75, -0.05, -0.15]
n = 12
[[scenario]]
name = "flat"
[[scenario]]
name = "rough"
terrain = "rough"
"""

# Timings differ from run to run; everything else must be identical.
VOLATILE = {"compute_us_median", "compute_us_p99"}


def _table(path: Path) -> list:
    rows = []
    for r in ResultsTable(path).rows():
        r = dict(r)
        r["metrics"] = {k: v for k, v in r["metrics"].items() if k not in VOLATILE}
        rows.append(r)
    return rows


def test_sigkill_and_resume_gives_the_uninterrupted_table(tmp_path):
    exp_path = tmp_path / "kill_test.toml"
    exp_path.write_text(EXP)
    ref_dir = run_experiment(load_experiment(str(exp_path)), ["stand"], tmp_path / "ref", workers=1, progress=False)
    reference = _table(ref_dir / "results.jsonl")
    assert len(reference) == 24

    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "pedibench.cli",
        "run",
        str(exp_path),
        "-c",
        "stand",
        "--out",
        str(out),
        "--workers",
        "2",
        "--no-progress",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    results = out / "kill_test" / "results.jsonl"
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None:
        if results.exists() and results.read_text().count("\n") >= 5:
            break
        time.sleep(0.02)
    # The kill must hit a running sweep: a run that already ended (or never got going) tests no resume.
    assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before the kill"
    os.killpg(proc.pid, signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL, "the run was not killed by the SIGKILL"
    n_before = results.read_text().count("\n")
    assert 5 <= n_before < 24, f"the kill should land mid-sweep ({n_before} of 24 rows)"

    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    resumed = _table(results)
    assert sorted(json.dumps(r, sort_keys=True) for r in resumed) == sorted(
        json.dumps(r, sort_keys=True) for r in reference
    )


def test_failed_episode_is_a_row_not_a_crash(tmp_path, monkeypatch):
    import pedibench.harness.sweep as sweep

    exp_path = tmp_path / "e.toml"
    exp_path.write_text(EXP.replace("n = 12", "n = 2").replace('[[scenario]]\nname = "rough"\nterrain = "rough"\n', ""))

    def boom(*a, **k):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(sweep, "run_episode", boom)
    run_dir = run_experiment(load_experiment(str(exp_path)), ["stand"], tmp_path, workers=1, progress=False)
    s = write_summary(run_dir)["controllers"]["stand"]
    assert s["n_failed_episodes"] == 2 and "RuntimeError: solver exploded" in s["errors"][0]


def test_provenance_lists_every_controller_of_the_table_after_a_partial_rerun(tmp_path):
    exp_path = tmp_path / "e.toml"
    exp_path.write_text(EXP.replace("n = 12", "n = 1").replace("duration_s = 1.5", "duration_s = 0.6"))
    exp = load_experiment(str(exp_path))
    run_dir = run_experiment(exp, ["stand", "fixed_base_ik"], tmp_path, workers=1, progress=False)
    run_experiment(exp, ["fixed_base_ik"], tmp_path, workers=1, progress=False, rerun=("fixed_base_ik",))
    prov = json.loads((run_dir / "provenance.json").read_text())
    assert prov["config"]["controllers"] == ["stand", "fixed_base_ik"] and len(prov["history"]) == 2
    run_experiment(exp, ["stand"], tmp_path, workers=1, progress=False, rerun=("fixed_base_ik",))
    prov = json.loads((run_dir / "provenance.json").read_text())
    assert prov["config"]["controllers"] == ["stand"] and "fixed_base_ik" not in prov["controller_fingerprints"]
    rows = ResultsTable(run_dir / "results.jsonl").rows()
    assert {r["key"]["controller"] for r in rows} == {"stand"}


def test_unknown_controller_writes_nothing(tmp_path):
    from pedibench.core.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match="valid controllers:.*stand"):
        run_experiment(load_experiment("stand_still"), ["nope"], tmp_path, progress=False)
    assert not any(tmp_path.iterdir())


def test_quick_and_full_runs_never_share_a_table(tmp_path):
    from pedibench.core.errors import PedibenchError

    exp = load_experiment("stand_still", quick=True)
    run_experiment(exp, ["stand"], tmp_path, workers=1, progress=False, quick=True)
    with pytest.raises(PedibenchError, match="choose another --out"):
        run_experiment(load_experiment("stand_still"), ["stand"], tmp_path, workers=1, progress=False, quick=False)
    prov = json.loads((tmp_path / "stand_still" / "provenance.json").read_text())
    run_experiment(exp, ["stand"], tmp_path, workers=1, progress=False, quick=True)
    assert len(json.loads((tmp_path / "stand_still" / "provenance.json").read_text())["history"]) == 2
    assert len(prov["history"]) == 1


def test_edited_definition_refuses_to_resume(tmp_path):
    from pedibench.core.errors import PedibenchError

    exp_path = tmp_path / "e.toml"
    exp_path.write_text(EXP.replace("n = 12", "n = 1"))
    run_experiment(load_experiment(str(exp_path)), ["stand"], tmp_path / "o", workers=1, progress=False)
    exp_path.write_text(EXP.replace("n = 12", "n = 1").replace("duration_s = 1.5", "duration_s = 1.0"))
    with pytest.raises(PedibenchError, match="different definition"):
        run_experiment(load_experiment(str(exp_path)), ["stand"], tmp_path / "o", workers=1, progress=False)


def test_reworded_or_resized_quick_pass_keeps_the_full_table_resumable(tmp_path):
    """A full run depends on the file without its [quick] overrides; a quick run on all of it."""
    from pedibench.core.errors import PedibenchError

    exp_path = tmp_path / "e.toml"
    base = EXP.replace("n = 12", "n = 1")
    exp_path.write_text(base + "[quick.targets]\nn = 1\n")
    run_experiment(load_experiment(str(exp_path)), ["stand"], tmp_path / "full", workers=1, progress=False)
    run_experiment(
        load_experiment(str(exp_path), quick=True), ["stand"], tmp_path / "q", workers=1, progress=False, quick=True
    )
    exp_path.write_text(
        base.replace('kind = "tracking"', 'kind = "tracking"\ndescription = "reworded"')
        + "[quick.episode]\nduration_s = 1.0\n"
    )
    run_experiment(load_experiment(str(exp_path)), ["stand"], tmp_path / "full", workers=1, progress=False)
    assert len(_table(tmp_path / "full" / "kill_test" / "results.jsonl")) == 2  # resumed: nothing added
    with pytest.raises(PedibenchError, match="different definition"):
        run_experiment(
            load_experiment(str(exp_path), quick=True), ["stand"], tmp_path / "q", workers=1, progress=False, quick=True
        )


def test_settling_time_counts_from_the_step():
    from pedibench.report.summary import _settling_time

    row = {"series": {"t_s": [0.0, 0.5, 1.0, 1.2, 1.4, 1.6], "error_m": [0.0, 0.0, 0.4, 0.2, 0.04, 0.01]}}
    assert _settling_time(row, 0.05, step_time_s=1.0) == pytest.approx(0.4)
    assert _settling_time({"series": {"t_s": [0.0, 1.0], "error_m": [0.0, 0.3]}}, 0.05, 0.5) is None


def test_another_policy_file_under_the_same_name_needs_a_rerun(tmp_path):
    """Rows of `learned:PATH` made with one file must not be passed off as another file's."""
    pytest.importorskip("pedibench.learned.policy")
    from pedibench.learned.policy import DEFAULT_POLICY_PATH, NumpyPolicy

    from pedibench.core.errors import PedibenchError

    exp_path = tmp_path / "e.toml"
    exp_path.write_text(EXP.replace("n = 12", "n = 1").replace("duration_s = 1.5", "duration_s = 1.2"))
    exp = load_experiment(str(exp_path))
    pol = NumpyPolicy.load(DEFAULT_POLICY_PATH)
    path = tmp_path / "p.npz"
    pol.save(path)
    name = f"learned:{path}"
    out = tmp_path / "o"
    run_dir = run_experiment(exp, [name, "stand"], out, workers=1, progress=False)
    run_experiment(exp, [name, "stand"], out, workers=1, progress=False)  # same file: resumes, nothing to do

    def rows_of(ctrl):
        return [r for r in ResultsTable(run_dir / "results.jsonl").rows() if r["key"]["controller"] == ctrl]

    stand_before, learned_before = rows_of("stand"), rows_of(name)
    pol.weights[-1] = (pol.weights[-1][0] * 0.5, pol.weights[-1][1])  # "retrained"
    pol.save(path)
    with pytest.raises(PedibenchError, match=f"--rerun {name}"):
        run_experiment(exp, [name, "stand"], out, workers=1, progress=False)
    run_experiment(exp, [name, "stand"], out, workers=1, progress=False, rerun=(name,))
    assert rows_of("stand") == stand_before  # untouched
    assert len(rows_of(name)) == len(learned_before) == 2  # one target, two scenarios, run again
    assert rows_of(name) != learned_before
    prov = json.loads((run_dir / "provenance.json").read_text())
    assert prov["controller_fingerprints"][name].startswith("sha256:")
    assert prov["controller_fingerprints"]["stand"] is None


def test_series_step_bounds_a_stored_series():
    from pedibench.harness.sweep import MAX_SERIES_SAMPLES, SERIES_DT_S, series_step

    for duration_s in (6.0, 8.0, 10.0):  # recorded every 20 ms: every 0.04 s up to 10 s (251 samples)
        t = np.arange(0.0, duration_s + 1e-9, 0.02)
        assert series_step(t) == 2 and len(t[::2]) <= MAX_SERIES_SAMPLES
    for duration_s in (12.0, 31.0, 120.0):  # longer episodes: coarser, never more than the bound
        t = np.arange(0.0, duration_s + 1e-9, 0.02)
        step = series_step(t)
        assert step >= round(SERIES_DT_S / 0.02) and len(t[::step]) <= MAX_SERIES_SAMPLES
        assert len(t[:: step - 1]) > MAX_SERIES_SAMPLES or step == round(SERIES_DT_S / 0.02)  # the finest that fits
    assert series_step(np.array([0.0])) == 1


def test_a_moving_target_is_stored_once_and_the_series_is_bounded(tmp_path):
    from pedibench.harness.experiment import parse_experiment
    from pedibench.harness.sweep import MAX_SERIES_SAMPLES

    d = {
        "name": "long_path",
        "kind": "loco",
        "record_series": True,
        "episode": {"duration_s": 12.0, "settle_s": 1.0},
        "targets": {
            "sampler": "path",
            "waypoints": [[0.5, -0.2, -0.3], [0.6, -0.2, -0.3]],
            "speeds_m_s": [0.05],
            "holds_s": [0.0, 8.0],
        },
        "scenario": [{"name": "flat"}],
    }
    run_dir = run_experiment(parse_experiment(d, "long_path.toml"), ["stand"], tmp_path, workers=1, progress=False)
    (row,) = ResultsTable(run_dir / "results.jsonl", read_only=True).rows()
    s, tr = row["series"], row["trace"]
    assert set(s) == {"t_s", "error_m", "target_m"}  # the base path is the trace's
    assert len(s["t_s"]) == len(s["error_m"]) == len(s["target_m"]) <= MAX_SERIES_SAMPLES
    assert len(s["t_s"]) >= MAX_SERIES_SAMPLES // 2  # as fine as the bound allows (12 s at 0.06 s: 201)
    assert s["target_m"][0] == pytest.approx([0.5, -0.2, -0.3], abs=1e-3)
    assert "target_m" not in tr and len(tr["base_xy_m"]) == len(tr["t_s"]) > 110  # the trace: 0.1 s, no target
