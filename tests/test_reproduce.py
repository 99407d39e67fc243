"""Every experiment runs end to end on tiny sizes with `stand`; summaries, plots and SUMMARY.md follow."""

import json
import tomllib

import pytest

from pedibench.harness.experiment import EXPERIMENTS_DIR, list_experiments, parse_experiment
from pedibench.harness.sweep import run_experiment
from pedibench.report.figures.registry import plot_run
from pedibench.report.summary import write_summary
from pedibench.reproduce import summary_markdown

COMMON = {"n_episodes", "mean_error_m", "median_error_m", "p90_error_m", "fall_rate", "stance_kept_rate"}
EXTRA = {
    "close_range_workspace": {"n_samples", "n_reached", "volume_m3"},
    "close_range_tracking": {"reachable_fraction", "reachable_mean_error_m"},
    "base_disturbance": {"max_force_survived_n", "displacement_m_at_132n", "error_increase_m_at_132n"},
    "slippery": {"standing_rate", "stance_foot_slip_m_max"},
    "payload": {"by_param"},
    "step_response": {"by_target"},
    **{
        n: {"success_rate", "success_rate_ci95", "time_to_success_s", "peak_force_n"}
        for n in ("box_push", "door_push", "button_press", "button_press_low", "backpack_transport", "fridge_pull")
    },
    **{
        n: {"moving_error_mean_m_mean", "moving_error_mean_m_mean_ci95", "lag_s_mean", "swing_air_share"}
        | {"success_rate", "success_rate_ci95", "distance_walked_m_mean", "n_steps_mean"}
        for n in ("teleop_tracking", "carry")
    },
    "door_walk_through": {"success_rate", "success_rate_ci95", "door_open_max_deg_median", "base_past_door_m_median"},
}


def _tiny(name):
    raw = tomllib.loads((EXPERIMENTS_DIR / f"{name}.toml").read_text())
    raw["episode"]["duration_s"] = 0.6
    raw["episode"]["settle_s"] = min(raw["episode"].get("settle_s", 0.1), 0.1)
    tg = raw.get("targets", {})  # task scenes have none
    if tg.get("step_time_s"):
        tg["step_time_s"] = 0.2
    if "n" in tg:
        tg["n"] = 3
    if tg.get("sampler") == "random_path":  # moving targets: a short path that fits the 0.6 s
        z = [tg["start_low"][2], tg["start_high"][2]]
        tg.update(length_m=[0.05, 0.1], speed_m_s=[1.0, 2.0], hold_s=0.1, height_m=z)
        if "return_fraction" in tg:
            tg.update(return_fraction=[0.1, 0.2], return_hold_s=0.05)
    if "scene" in raw:
        raw["scene"]["n_episodes"] = 1
    for sc in raw["scenario"]:
        if "force_start_s" in sc:
            sc["force_start_s"] = 0.2
    if "sweep" in raw:
        sw = raw["sweep"]
        if "magnitudes_n" in sw:
            sw["magnitudes_n"] = [0, 132, 400]
            sw["directions"] = sw["directions"][:2]
        else:
            sw["values"] = sw["values"][:2]
    raw.pop("quick", None)
    return parse_experiment(raw, f"{name}.toml")


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    for name in list_experiments():
        run_dir = run_experiment(_tiny(name), ["stand"], out, workers=1, progress=False)
        write_summary(run_dir)
    return out


@pytest.mark.parametrize("name", sorted(set(list_experiments())))
def test_summary_has_documented_keys(tiny_runs, name):
    s = json.loads((tiny_runs / name / "summary.json").read_text())
    assert s["experiment"] == name
    c = s["controllers"]["stand"]
    assert COMMON | EXTRA.get(name, set()) <= set(c), name
    assert c["n_failed_episodes"] == 0
    if name == "base_disturbance":
        assert set(c["max_force_survived_n"]) == {"+x", "-x"}


@pytest.mark.parametrize("name", sorted(set(list_experiments())))
def test_plots_from_results_files(tiny_runs, name):
    paths = plot_run(tiny_runs / name)
    assert {p.suffix for p in paths} == {".png", ".pdf"}
    assert all(p.stat().st_size > 1000 for p in paths)


def test_workspace_oracle_file_and_summary_markdown(tiny_runs):
    o = json.loads((tiny_runs / "close_range_workspace" / "oracles.json").read_text())
    assert len(o["targets"]) == 3
    for layer in o["layers"].values():
        assert len(layer) == 3
    md = summary_markdown(tiny_runs, quick=True, wall_s=1.0, timings={})
    assert "| metric |" in md and "stand_still" in md and "0.037" in md


def _copy_tables(src, dst):
    """A reproduce folder with only its tables (rows, provenance, oracles): what --summary-only starts from."""
    import shutil

    for d in src.iterdir():
        if (d / "results.jsonl").exists():
            (dst / d.name).mkdir(parents=True)
            for f in ("results.jsonl", "provenance.json", "oracles.json"):
                if (d / f).exists():
                    shutil.copy(d / f, dst / d.name / f)
    return dst


def test_summary_only_rebuilds_everything_without_simulating(tiny_runs, tmp_path, monkeypatch):
    import pedibench.harness.sweep
    from pedibench.reproduce import rebuild_summary

    def no_sim(*a, **k):
        raise AssertionError("--summary-only simulated an episode")

    monkeypatch.setattr(pedibench.harness.sweep, "run_episode", no_sim)
    out = _copy_tables(tiny_runs, tmp_path / "r")
    path = rebuild_summary(out)
    md = path.read_text()
    assert "rebuilt from the tables without simulating" in md and "| metric |" in md
    assert "## Task scenes" in md and "n/a (does not walk)" not in md  # stand ran no walking scene
    for name in list_experiments():
        got = json.loads((out / name / "summary.json").read_text())
        want = json.loads((tiny_runs / name / "summary.json").read_text())
        assert got == want, name
        assert list((out / name).glob("*.png")) and list((out / name).glob("*.pdf")), name
    assert (out / "overview.png").exists()


def test_summary_only_refuses_mixed_modes_and_empty_folders(tiny_runs, tmp_path):
    from pedibench.core.errors import PedibenchError
    from pedibench.reproduce import rebuild_summary

    with pytest.raises(PedibenchError, match="holds no experiment table"):
        rebuild_summary(tmp_path)
    out = _copy_tables(tiny_runs, tmp_path / "r")
    p = out / "payload" / "provenance.json"
    prov = json.loads(p.read_text())
    prov["config"]["quick"] = not prov["config"]["quick"]
    p.write_text(json.dumps(prov))
    with pytest.raises(PedibenchError, match="mix quick and full"):
        rebuild_summary(out)
    assert not (out / "SUMMARY.md").exists()  # refused before anything was written


def test_summary_only_takes_one_profile_recorded_with_and_without_its_path(tiny_runs, tmp_path):
    # `run` records the default profile's file path, `reproduce` none: the same content (digest) is one
    # profile; another digest is a mix
    from pedibench.core.errors import PedibenchError
    from pedibench.reproduce import rebuild_summary

    out = _copy_tables(tiny_runs, tmp_path / "r")
    p = out / "payload" / "provenance.json"
    prov = json.loads(p.read_text())
    profile = prov["config"].get("profile") or {}
    assert profile.get("digest"), "tables record their profile's digest"
    prov["config"]["profile"] = {**profile, "path": "pedibench/profiles/ideal.toml"}
    p.write_text(json.dumps(prov))
    assert rebuild_summary(out).exists()
    prov["config"]["profile"] = {**profile, "path": "pedibench/profiles/ideal.toml", "digest": "0" * 16}
    p.write_text(json.dumps(prov))
    with pytest.raises(PedibenchError, match="mix profiles"):
        rebuild_summary(out)


def test_summary_only_cli_refuses_run_options(tmp_path, capsys):
    from pedibench.cli import main

    assert main(["reproduce", "--summary-only", "-c", "wbc_qp", "--out", str(tmp_path)]) == 2
    assert "takes no -c" in capsys.readouterr().err


def test_summary_only_names_a_table_without_provenance(tiny_runs, tmp_path):
    from pedibench.core.errors import ResultsFileError
    from pedibench.reproduce import rebuild_summary

    out = _copy_tables(tiny_runs, tmp_path / "r")
    (out / "payload" / "provenance.json").unlink()
    with pytest.raises(ResultsFileError, match="payload/provenance.json: missing"):
        rebuild_summary(out)


@pytest.mark.parametrize("opt", [["--profile", "realistic"], ["--seed", "3"], ["--workers", "2"], ["--full"]])
def test_summary_only_cli_refuses_every_option_that_chooses_a_run(tmp_path, capsys, opt):
    from pedibench.cli import main

    assert main(["reproduce", "--summary-only", *opt, "--out", str(tmp_path)]) == 2
    assert f"takes no {opt[0]}" in capsys.readouterr().err


def test_a_reproduce_of_some_controllers_keeps_the_not_applicable_labels_of_the_others(tmp_path, monkeypatch):
    """`reproduce -c learned` into a folder whose scene tables also hold a controller that does not walk:
    SUMMARY.md still marks it n/a for the walking scene (it used to drop the label until --summary-only)."""
    import pedibench.reproduce as rp

    out = tmp_path / "r"
    for name, ctrls in (("button_press", ["fixed_base_ik", "learned"]), ("backpack_transport", ["learned"])):
        write_summary(run_experiment(_tiny(name), ctrls, out, workers=1, progress=False))
    monkeypatch.setattr(rp, "run_experiment", lambda exp, *a, **k: out / exp.name)  # the table is there already
    md = rp.reproduce(out, quick=False, controllers=["learned"], experiments=["backpack_transport"]).read_text()
    row = next(line for line in md.splitlines() if line.startswith("| backpack_transport"))
    assert "n/a (does not walk)" in row, row
