"""`pedibench compare` on hand-made results folders: planted differences, identical runs, bad input."""

import json
from pathlib import Path

import numpy as np
import pytest

from pedibench.cli import main
from pedibench.core.errors import PedibenchError
from pedibench.harness.results import ResultsTable, RowKey, dumps
from pedibench.report.compare import compare, format_report, pair_rows

EXP = {
    "name": "close_range_tracking",
    "kind": "tracking",
    "scenario": [
        {"name": "flat"},
        {"name": "rough_s1", "terrain": "rough", "target_stride": [3, 0]},
    ],  # rough: targets 0, 3, ..
    "targets": {"sampler": "box", "n": 60},
}
N = 60


def _errors(seed=0):
    rng = np.random.default_rng(seed)
    return rng.exponential(0.02, N)  # per-target difficulty, shared by every controller


def _write(run_dir: Path, ctrl_errors: dict, seed=0, exp=EXP, falls=None, target_shift=0.0):
    """One results folder; ``ctrl_errors``: controller -> (N,) final errors on the flat scenario."""
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "provenance.json").write_text(json.dumps({"config": {"experiment": exp, "quick": False}}))
    lines = []  # written in one go (ResultsTable.append fsyncs every row)
    rng = np.random.default_rng(seed + 100)
    targets = rng.uniform(-0.3, 0.3, (N, 3))
    for ctrl, errs in ctrl_errors.items():
        fell = (falls or {}).get(ctrl, set())
        scen = [("flat", range(N)), ("rough_s1", range(0, N, 3))]
        for sc, eps in scen:
            for i in eps:
                e = float(errs[i]) + (0.05 if sc == "rough_s1" else 0.0)
                lines.append(
                    {
                        "key": RowKey(exp["name"], ctrl, sc, i, seed).as_dict(),
                        "target": (targets[i] + target_shift).tolist(),
                        "params": {},
                        "error": None,
                        "metrics": {
                            "final_error_m": e,
                            "fallen": sc == "flat" and i in fell,
                            "stance_kept": True,
                        },
                    }
                )
    (run_dir / "results.jsonl").write_text("".join(dumps(r) + "\n" for r in lines))
    return run_dir


@pytest.fixture
def folder(tmp_path):
    base = _errors()
    rng = np.random.default_rng(7)
    return _write(
        tmp_path / "run",
        {
            "good": base + rng.normal(0, 0.001, N),
            "bad": base + 0.003 + rng.normal(0, 0.001, N),  # 3 mm worse on every target
            "twin": base + rng.normal(0, 0.001, N),  # same distribution as good
        },
        falls={"bad": set(range(0, 60, 5)), "good": set()},  # bad falls on 12 flat targets, good never
    )


def test_planted_difference_is_found_and_stated(folder):
    rep = compare(folder, controllers=["good", "bad"])
    (pair,) = rep["pairs"]
    flat, rough = pair["results"]
    assert (flat["terrain"], rough["terrain"]) == ("flat", "rough")
    assert flat["n_shared"] == 60 and rough["n_shared"] == 20
    fe = flat["final_error_m"]
    assert fe["n_pairs"] == 48  # the 12 episodes in which bad fell are not error pairs
    assert fe["significant"] and fe["mean_diff_ci95"][0] < -0.003 < fe["mean_diff_ci95"][1] < 0
    assert fe["verdict"].startswith("good is better than bad by 3.")
    assert flat["fell"]["count_a"] == 0 and flat["fell"]["count_b"] == 12
    assert flat["fell"]["mcnemar_p"] == pytest.approx(2 / 2**12)
    assert flat["fell"]["verdict"].startswith("bad falls more often than good")
    assert "caveat" in fe and "caveat" not in rough["final_error_m"]  # no falls on rough: like for like
    assert rough["final_error_m"]["significant"]  # 20 rough pairs, same shift
    text = format_report(rep)
    assert "good is better than bad by 3." in text and "[rough]" in text


def test_noise_and_identical_runs_show_no_difference(folder, tmp_path):
    rep = compare(folder, controllers=["good", "twin"])
    fe = rep["pairs"][0]["results"][0]["final_error_m"]
    assert not fe["significant"] and fe["verdict"].startswith("no detectable difference")
    # the same folder twice, same controller: every difference is zero
    rep = compare(folder, folder, controllers=["good"])
    for r in rep["pairs"][0]["results"]:
        assert r["final_error_m"]["mean_diff"] == 0.0 and r["final_error_m"]["wilcoxon_p"] == 1.0
        assert r["final_error_m"]["verdict"].startswith("no detectable difference")
        assert r["fell"]["verdict"].startswith("neither fell")


def test_two_folders_pair_by_key_and_target(folder, tmp_path):
    other = _write(tmp_path / "other", {"mine": _errors() - 0.002})
    rep = compare(folder, other, controllers=["good", "mine"])
    assert rep["pairs"][0]["results"][0]["final_error_m"]["verdict"].startswith("mine is better than good by")
    # same keys but other targets: nothing is paired
    moved = _write(tmp_path / "moved", {"good": _errors()}, target_shift=0.01)
    rows_a = list(ResultsTable(folder / "results.jsonl", read_only=True).rows())
    rows_b = list(ResultsTable(moved / "results.jsonl", read_only=True).rows())
    pairs, mismatched = pair_rows([r for r in rows_a if r["key"]["controller"] == "good"], rows_b)
    assert pairs == [] and mismatched == 80
    with pytest.raises(PedibenchError, match="no shared episodes"):
        compare(folder, moved, controllers=["good"])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["compare", "{tmp}/missing", "-c", "a", "-c", "b"], "no such results folder"),
        (["compare", "{run}", "-c", "good", "-c", "teleop"], "unknown controller 'teleop'; valid controllers: bad"),
        (["compare", "{run}", "-c", "good"], "name two or more controllers"),
        (["compare", "{run}", "{seed1}", "-c", "good"], "no shared episodes between"),
        (["compare", "{run}", "-c", "good", "-c", "bad", "-e", "payload"], "unknown experiment 'payload'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(folder, tmp_path, capsys, args, message):
    seed1 = _write(tmp_path / "seed1", {"good": _errors(1)}, seed=1)  # other sampling seed: no shared keys
    argv = [a.format(tmp=tmp_path, run=folder, seed1=seed1) for a in args]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


def test_cli_text_and_json_agree(folder, capsys):
    assert main(["compare", str(folder), "-c", "good", "-c", "bad", "-c", "twin"]) == 0
    text = capsys.readouterr().out
    assert main(["compare", str(folder), "-c", "good", "-c", "bad", "-c", "twin", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert [(p["a"]["controller"], p["b"]["controller"]) for p in rep["pairs"]] == [("good", "bad"), ("good", "twin")]
    for p in rep["pairs"]:
        for r in p["results"]:
            assert r["final_error_m"]["verdict"] in text


def test_committed_results_compare_within_one_folder():
    root = Path(__file__).resolve().parent.parent / "results" / "close_range_tracking"
    rep = compare(root, controllers=["wbc_qp", "placo_wbik"])
    (r,) = [x for x in rep["pairs"][0]["results"] if x["terrain"] == "flat"]
    assert r["n_shared"] >= 8 and {"final_error_m", "fell", "stance_kept"} <= set(r)
    assert r["final_error_m"]["n_pairs"] + r["n_failed"] <= r["n_shared"]


def test_disagreeing_interval_and_test_name_the_p_value_once():
    from pedibench.report.compare import error_verdict
    from pedibench.report.stats import PairedDifference

    d = PairedDifference(40, 0.20, 0.22, -0.02, (-0.05, 0.01), -0.01, 0.03)
    assert d.tests_disagree and not d.significant
    verdict = error_verdict(d, "a", "b")
    assert verdict == "no clear difference: a - b = -20.0 mm [-50.0, +10.0] (interval and test disagree)"
    rep = {
        "pairs": [
            {
                "a": {"label": "a"},
                "b": {"label": "b"},
                "results": [
                    {
                        "experiment": "x",
                        "terrain": "flat",
                        "n_shared": 40,
                        "final_error_m": {**d.as_dict(), "verdict": verdict},
                        "fell": {"verdict": "neither fell"},
                        "n_failed": 0,
                    }
                ],
                "skipped": [],
                "notes": [],
            }
        ]
    }
    text = format_report(rep)
    assert text.count("signed-rank p = 0.03") == 1
