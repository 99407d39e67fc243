"""Several sampling seeds in one table: `run --seeds`, pooled summaries, oracles per seed."""

import json

import numpy as np
import pytest

from pedibench.cli import main
from pedibench.core.errors import PedibenchError
from pedibench.harness.experiment import load_experiment
from pedibench.harness.results import ResultsTable
from pedibench.harness.sweep import check_run_settings, parse_seeds, run_experiment
from pedibench.report.summary import oracle_masks, summarize, write_summary

EXP = """
name = "seeds_test"
kind = "tracking"
[episode]
duration_s = 0.3
settle_s = 0.1
[targets]
sampler = "box"
low = [0.45, -0.45, -0.35]
high = [0.75, -0.05, -0.15]
n = 2
[[scenario]]
name = "flat"
"""


@pytest.mark.parametrize(
    "text, seeds",
    [("0,1,2", (0, 1, 2)), ("3", (3,)), ("0-2,5", (0, 1, 2, 5)), (" 4 , 2 ", (4, 2)), ("7-7", (7,))],
)
def test_parse_seeds(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize(
    "text, why",
    [
        ("1,1", "given twice"),
        ("0-2,2", "given twice"),
        ("a", "not a seed"),
        ("3-1", "empty"),
        ("", "not a seed"),
        ("0-99999999", "more than 1000 seeds"),
    ],
)
def test_parse_seeds_refuses(text, why):
    with pytest.raises(PedibenchError, match=why):
        parse_seeds(text)


def test_check_run_settings_checks_every_seed(tmp_path):
    check_run_settings(tmp_path, (0, 1, 2**32 - 1), 1)
    with pytest.raises(PedibenchError, match=r"--seed -1"):
        check_run_settings(tmp_path, (0, -1), 1)
    with pytest.raises(PedibenchError, match="given twice"):
        check_run_settings(tmp_path, [2, 2], 1)


def test_several_seeds_go_into_one_table_and_a_rerun_adds_seeds(tmp_path):
    path = tmp_path / "e.toml"
    path.write_text(EXP)
    exp = load_experiment(str(path))
    run_dir = run_experiment(exp, ["stand"], tmp_path / "o", seed=(0, 1), workers=1, progress=False)
    rows = list(ResultsTable(run_dir / "results.jsonl").rows())
    assert sorted((r["key"]["seed"], r["key"]["episode"]) for r in rows) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    # Each seed samples its own targets, the same as a single-seed run of that seed would.
    single = run_experiment(exp, ["stand"], tmp_path / "s1", seed=1, workers=1, progress=False)
    t1 = {r["key"]["episode"]: r["target"] for r in ResultsTable(single / "results.jsonl").rows()}
    assert {r["key"]["episode"]: r["target"] for r in rows if r["key"]["seed"] == 1} == t1
    assert t1 != {r["key"]["episode"]: r["target"] for r in rows if r["key"]["seed"] == 0}

    run_experiment(exp, ["stand"], tmp_path / "o", seed=(1, 2), workers=1, progress=False)
    prov = json.loads((run_dir / "provenance.json").read_text())
    assert prov["config"]["seeds"] == [0, 1, 2]
    rows = list(ResultsTable(run_dir / "results.jsonl").rows())
    assert len(rows) == 6  # seed 1's rows were kept, not run twice

    s = write_summary(run_dir)["controllers"]["stand"]
    assert s["n_episodes"] == 6
    assert set(s["by_seed"]) == {"0", "1", "2"} and all(v["n_episodes"] == 2 for v in s["by_seed"].values())
    assert s["seed_spread"]["n_seeds"] == 3
    lo, hi = s["seed_spread"]["mean_error_m_range"]
    per_seed = [v["mean_error_m"] for v in s["by_seed"].values()]
    assert lo == pytest.approx(min(per_seed), abs=1e-12) and hi == pytest.approx(max(per_seed), abs=1e-12)


def test_cli_seeds_and_seed_are_exclusive(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "stand_still", "--seed", "1", "--seeds", "0,1", "--out", str(tmp_path)])
    assert e.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err
    assert main(["run", "stand_still", "--seeds", "0,0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "given twice" in err[0]
    assert not any(tmp_path.iterdir())


def _row(seed: int, episode: int, err_m: float) -> dict:
    return {
        "key": {"experiment": "w", "controller": "c", "scenario": "flat", "episode": episode, "seed": seed},
        "target": [0.5, -0.2, -0.2],
        "params": {},
        "error": None,
        "metrics": {
            "final_error_m": err_m,
            "fallen": False,
            "stance_kept": True,
            "base_displacement_m": 0.0,
            "stance_foot_slip_m": 0.0,
            "base_height_change_m": 0.0,
            "compute_us_median": 1.0,
        },
    }


def test_oracle_layers_are_looked_up_by_seed_and_episode():
    exp = {"name": "w", "kind": "workspace", "reach_tol_m": 0.05, "scenario": [{"name": "flat"}]}
    # Seed 0: episode 0 reachable, 1 not; seed 1: the other way round.
    oracles = {
        "targets": [[0, 0, 0]] * 2,
        "layers": {"fixed_base_ik": [True, False]},
        "errors": {},
        "by_seed": {
            "0": {"layers": {"fixed_base_ik": [True, False]}},
            "1": {"layers": {"fixed_base_ik": [False, True]}},
        },
    }
    rows = [_row(0, 0, 0.01), _row(0, 1, 0.50), _row(1, 0, 0.90), _row(1, 1, 0.03)]
    s = summarize(exp, rows, oracles)["controllers"]["c"]
    assert s["reachable_n_episodes"] == 2
    assert s["reachable_mean_error_m"] == pytest.approx(0.02, abs=1e-12)  # (0, 0) and (1, 1) only
    assert s["reachable_fraction"] == pytest.approx(0.5, abs=1e-12)
    # A one-seed file (the committed format) keys by episode alone.
    one = oracle_masks({"layers": {"fixed_base_ik": [True, False]}})
    assert one == {"fixed_base_ik": {(None, 0): True, (None, 1): False}}
    s1 = summarize(exp, rows[:2], {"layers": {"fixed_base_ik": [True, False]}})["controllers"]["c"]
    assert s1["reachable_mean_error_m"] == pytest.approx(0.01, abs=1e-12)
    assert np.isclose(s1["reachable_fraction"], 0.5)


def test_workspace_figure_keeps_each_seeds_targets(tmp_path):
    from pedibench.report.figures.data import load_run
    from pedibench.report.figures.registry import plot_run
    from pedibench.report.figures.workspace import workspace_targets

    path = tmp_path / "w.toml"
    path.write_text(EXP.replace('kind = "tracking"', 'kind = "workspace"\noracles = true').replace("n = 2", "n = 3"))
    run_dir = run_experiment(
        load_experiment(str(path)), ["stand"], tmp_path / "o", seed=(0, 1), workers=1, progress=False
    )
    oracles = json.loads((run_dir / "oracles.json").read_text())
    assert set(oracles["by_seed"]) == {"0", "1"} and oracles["targets"] == oracles["by_seed"]["0"]["targets"]
    write_summary(run_dir)
    keys, targets, layers = workspace_targets(load_run(run_dir))
    rows = {
        (r["key"]["seed"], r["key"]["episode"]): r["target"] for r in ResultsTable(run_dir / "results.jsonl").rows()
    }
    assert sorted(keys) == sorted(rows) and len(keys) == 6
    for k, p in zip(keys, targets, strict=True):
        assert np.allclose(p, rows[k], atol=1e-12)
    assert all(len(v) == 6 for v in layers.values()) and "fixed_base_ik" in layers
    assert plot_run(run_dir)
