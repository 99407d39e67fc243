"""Summaries from hand-made rows (no simulator): intervals, terrain groups, seeds."""

import numpy as np
import pytest

from pedibench.report.stats import bootstrap_ci, wilson_ci
from pedibench.report.summary import row_terrain, scenario_terrains, summarize


def _row(ctrl, scenario, episode, err, fallen=False, kept=True, seed=0, target=(0.6, -0.25, -0.25), params=None):
    return {
        "key": {"experiment": "x", "controller": ctrl, "scenario": scenario, "episode": episode, "seed": seed},
        "error": None,
        "target": list(target),
        "params": params or {},
        "metrics": {
            "final_error_m": err,
            "fallen": fallen,
            "stance_kept": kept,
            "base_displacement_m": 0.01,
            "stance_foot_slip_m": 0.001,
            "base_height_change_m": 0.002,
            "compute_us_median": 10.0,
            "info_counts": {},
        },
    }


FLAT_ERRS = [0.010, 0.020, 0.015, 0.030, 0.012, 0.018, 0.025, 0.011]
ROUGH_ERRS = [0.050, 0.070, 0.060, 0.080]


def _tracking(scenarios):
    return {"name": "x", "kind": "tracking", "scenario": scenarios, "targets": {"sampler": "box", "n": 8}}


def test_flat_only_figures_and_intervals():
    rows = [_row("a", "flat", i, e, fallen=(i == 7)) for i, e in enumerate(FLAT_ERRS)]
    s = summarize(_tracking([{"name": "flat"}]), rows, None)
    c = s["controllers"]["a"]
    standing = FLAT_ERRS[:7]  # the fallen episode's error is not an error figure
    assert s["headline_terrain"] == "flat"
    assert c["n_episodes"] == 8 and c["fall_rate"] == 1 / 8 and c["n_fallen"] == 1
    assert c["mean_error_m"] == pytest.approx(np.mean(standing), abs=1e-15)
    assert c["p90_error_m"] == pytest.approx(np.percentile(standing, 90), abs=1e-15)
    assert c["mean_error_m_ci95"] == list(bootstrap_ci(standing, "mean"))
    assert c["mean_error_m_ci95"][0] < c["mean_error_m"] < c["mean_error_m_ci95"][1]
    assert c["median_error_m_ci95"][0] <= c["median_error_m"] <= c["median_error_m_ci95"][1]
    assert c["fall_rate_ci95"] == list(wilson_ci(1, 8))
    assert c["stance_kept_rate_ci95"] == list(wilson_ci(7, 8))
    # one terrain: the by_terrain block repeats the top level
    assert set(c["by_terrain"]) == {"flat"}
    flat = c["by_terrain"]["flat"]
    for k in ("mean_error_m", "mean_error_m_ci95", "fall_rate", "fall_rate_ci95", "n_episodes"):
        assert flat[k] == c[k], k
    assert summarize(_tracking([{"name": "flat"}]), rows, None) == s  # deterministic


def test_mixed_terrain_headline_is_flat_and_rough_is_separate():
    exp = _tracking(
        [
            {"name": "flat"},
            {"name": "rough_s1", "terrain": "rough", "terrain_seed": 1, "target_stride": [2, 0]},
            {"name": "rough_s2", "terrain": "rough", "terrain_seed": 2, "target_stride": [2, 1]},
        ]
    )
    rows = [_row("a", "flat", i, e) for i, e in enumerate(FLAT_ERRS)]
    rows += [_row("a", "rough_s1", 2 * i, e) for i, e in enumerate(ROUGH_ERRS[:2])]  # targets 0, 2
    rows += [_row("a", "rough_s2", 2 * i + 1, e, fallen=(i == 1)) for i, e in enumerate(ROUGH_ERRS[2:])]  # 1, 3
    s = summarize(exp, rows, None)
    c = s["controllers"]["a"]
    assert s["headline_terrain"] == "flat"
    assert c["n_episodes"] == 8 and c["mean_error_m"] == pytest.approx(np.mean(FLAT_ERRS))
    r = c["by_terrain"]["rough"]
    assert r["n_episodes"] == 4 and r["fall_rate"] == 0.25
    assert r["mean_error_m"] == pytest.approx(np.mean(ROUGH_ERRS[:3]))
    assert r["mean_error_m_ci95"] == list(bootstrap_ci(ROUGH_ERRS[:3], "mean"))
    assert c["by_terrain"]["flat"]["mean_error_m"] == c["mean_error_m"]


def test_terrain_lookup_uses_base_scenario_name():
    exp = {"scenario": [{"name": "push"}, {"name": "rough_s1", "terrain": "rough"}]}
    t = scenario_terrains(exp)
    assert row_terrain({"key": {"scenario": "rough_s1/+x/132N"}}, t) == "rough"
    assert row_terrain({"key": {"scenario": "push/+x/132N"}}, t) == "flat"
    assert row_terrain({"key": {"scenario": "unlisted"}}, t) == "flat"


def test_workspace_counts_per_terrain_and_oracles():
    exp = {
        "name": "w",
        "kind": "workspace",
        "reach_tol_m": 0.05,
        "scenario": [{"name": "flat"}, {"name": "rough_s1", "terrain": "rough", "target_stride": [3, 0]}],
        "targets": {"sampler": "box", "low": [0, 0, 0], "high": [1, 2, 0.5], "n": 10},  # 1 m³
    }
    # flat: 6 of 10 reached (error <= 0.05, standing, stance kept); rough on targets 0, 3, 6, 9: 1 of 4
    flat = [_row("a", "flat", i, 0.01 if i < 6 else 0.2) for i in range(10)]
    flat[5]["metrics"]["stance_kept"] = False  # tracked but lost a stance foot: not reached
    flat[9]["metrics"]["final_error_m"] = 0.01  # ... and one more reached instead
    rough = [_row("a", "rough_s1", i, 0.01 if i == 0 else 0.3) for i in (0, 3, 6, 9)]
    oracles = {"targets": [[0, 0, 0]] * 10, "layers": {"fixed_base_ik": [True] * 3 + [False] * 7}}
    s = summarize(exp, flat + rough, oracles)
    c = s["controllers"]["a"]
    assert (c["n_reached"], c["n_samples"]) == (6, 10) and c["volume_m3"] == pytest.approx(0.6)
    assert c["reached_fraction_ci95"] == list(wilson_ci(6, 10))
    assert c["volume_m3_ci95"] == pytest.approx(list(wilson_ci(6, 10)))
    r = c["by_terrain"]["rough"]
    assert (r["n_reached"], r["n_samples"], r["reached_fraction"]) == (1, 4, 0.25)
    assert r["reachable_fraction"] == 0.25  # the oracle over the rough targets (0, 3, 6, 9): only 0
    assert c["reachable_fraction"] == 0.3  # over every target
    assert s["oracles"]["fixed_base_ik"]["n_reached"] == 3
    assert s["oracles_by_terrain"]["rough"]["fixed_base_ik"]["n_samples"] == 4


def test_disturbance_extras_do_not_mix_terrains():
    exp = {
        "name": "base_disturbance",
        "kind": "disturbance",
        "scenario": [{"name": "push"}, {"name": "rough_s1", "terrain": "rough"}],
        "targets": {"sampler": "list"},
    }
    rows = []
    for sc, fall_at in (("push", 176.0), ("rough_s1", 88.0)):
        for f in (0.0, 88.0, 132.0, 176.0):
            p = {"direction": "+x", "force_n": f}
            rows.append(_row("a", f"{sc}/+x/{f:.0f}N", 0, 0.02, fallen=f >= fall_at, params=p))
    c = summarize(exp, rows, None)["controllers"]["a"]
    assert c["max_force_survived_n"] == {"+x": 132.0}
    assert c["by_terrain"]["rough"]["max_force_survived_n"] == {"+x": 0.0}
    assert c["by_param"]["direction=+x,force_n=132.0"]["fall_rate_ci95"] == [0.0, pytest.approx(wilson_ci(0, 1)[1])]


def test_several_seeds_are_pooled_and_their_spread_reported():
    rows = [_row("a", "flat", i, e, seed=0) for i, e in enumerate(FLAT_ERRS[:4])]
    rows += [_row("a", "flat", i, e, seed=1) for i, e in enumerate(FLAT_ERRS[4:])]
    c = summarize(_tracking([{"name": "flat"}]), rows, None)["controllers"]["a"]
    assert c["n_episodes"] == 8 and c["mean_error_m"] == pytest.approx(np.mean(FLAT_ERRS))
    m0, m1 = np.mean(FLAT_ERRS[:4]), np.mean(FLAT_ERRS[4:])
    assert c["by_seed"]["0"]["mean_error_m"] == pytest.approx(m0)
    assert c["seed_spread"]["n_seeds"] == 2
    assert c["seed_spread"]["mean_error_m_sd"] == pytest.approx(np.std([m0, m1], ddof=1))
    one = summarize(_tracking([{"name": "flat"}]), rows[:4], None)["controllers"]["a"]
    assert "by_seed" not in one and "seed_spread" not in one


def test_step_response_pools_rough_scenarios_per_target():
    exp = {
        "name": "step_response",
        "kind": "step_response",
        "reach_tol_m": 0.05,
        "scenario": [{"name": "flat"}] + [{"name": f"rough_s{k}", "terrain": "rough"} for k in (1, 2, 3)],
        "targets": {"sampler": "list", "step_time_s": 1.0},
    }
    t = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]

    def row(sc, settle_at):  # error 0.3 m until settle_at, then 0.01 m (None: never settles)
        r = _row("a", sc, 0, 0.01)
        r["series"] = {"t_s": t, "error_m": [0.3 if settle_at is None or x < settle_at else 0.01 for x in t]}
        return r

    rows = [row("flat", 1.5), row("rough_s1", 2.0), row("rough_s2", 2.5), row("rough_s3", None)]
    c = summarize(exp, rows, None)["controllers"]["a"]
    assert c["by_target"] == {"0": {"final_error_m": 0.01, "settling_time_s": 0.5}}
    r = c["by_terrain"]["rough"]
    assert set(r["by_target"]) == {"rough_s1:0", "rough_s2:0", "rough_s3:0"}
    e = r["by_episode"]["0"]
    assert (e["n_episodes"], e["n_settled"], e["settling_time_s_median"]) == (3, 2, 1.25)
    assert e["settling_time_s_max"] is None  # one never settled


def test_summary_markdown_shows_flat_and_rough_rows_with_intervals(tmp_path):
    from pedibench.harness.results import atomic_write_json
    from pedibench.reproduce import summary_markdown

    exp = _tracking([{"name": "flat"}, {"name": "rough_s1", "terrain": "rough", "target_stride": [3, 0]}])
    exp["name"] = "close_range_tracking"
    rows = [_row("a", "flat", i, e) for i, e in enumerate(FLAT_ERRS)]
    rows += [_row("a", "rough_s1", i, e) for i, e in enumerate(ROUGH_ERRS)]
    s = summarize(exp, rows, None)
    atomic_write_json(tmp_path / "close_range_tracking" / "summary.json", s)
    md = summary_markdown(tmp_path, quick=True, wall_s=1.0, timings={})
    lines = {
        ln.split(" | ")[0].lstrip("| "): ln for ln in md.splitlines() if ln.startswith("| close-range mean error [m]")
    }
    assert set(lines) == {"close-range mean error [m], flat", "close-range mean error [m], rough"}
    flat = s["controllers"]["a"]
    lo, hi = flat["mean_error_m_ci95"]
    assert f"| {flat['mean_error_m']:.4f} [{lo:.4f}–{hi:.4f}] |" in lines["close-range mean error [m], flat"]
    assert f"| {np.mean(ROUGH_ERRS):.4f} [" in lines["close-range mean error [m], rough"]
    assert "0.037 (learned)" in lines["close-range mean error [m], flat"]  # the paper's number on the flat row only
    assert "0.037" not in lines["close-range mean error [m], rough"]


def test_plot_command_rebuilds_summaries_from_rows(tmp_path, capsys):
    import json

    from pedibench.cli import main
    from pedibench.harness.results import ResultsTable, RowKey

    run = tmp_path / "close_range_tracking"
    run.mkdir()
    exp = _tracking([{"name": "flat"}])
    exp["name"] = "close_range_tracking"
    (run / "provenance.json").write_text(json.dumps({"config": {"experiment": exp, "quick": True}}))
    table = ResultsTable(run / "results.jsonl")
    for i, e in enumerate(FLAT_ERRS):
        r = _row("a", "flat", i, e)
        table.append(RowKey.from_dict(r["key"]), {k: v for k, v in r.items() if k != "key"})
    (run / "summary.json").write_text(json.dumps({"experiment": "close_range_tracking", "stale": True}))
    assert main(["plot", str(tmp_path)]) == 0
    s = json.loads((run / "summary.json").read_text())
    assert "stale" not in s and s["controllers"]["a"]["mean_error_m"] == pytest.approx(np.mean(FLAT_ERRS))
    assert s["controllers"]["a"]["mean_error_m_ci95"] == list(bootstrap_ci(FLAT_ERRS, "mean"))
    assert "close_range_tracking.png" in capsys.readouterr().out


def _write_run(root, exp: dict, rows: list[dict]):
    """A results folder as ``pedibench run`` leaves it: provenance.json, results.jsonl; summary.json from them."""
    import json

    from pedibench.harness.results import ResultsTable, RowKey
    from pedibench.report.summary import write_summary

    run = root / exp["name"]
    run.mkdir(parents=True)
    (run / "provenance.json").write_text(json.dumps({"config": {"experiment": exp, "quick": True}}))
    table = ResultsTable(run / "results.jsonl")
    for r in rows:
        table.append(RowKey.from_dict(r["key"]), {k: v for k, v in r.items() if k != "key"})
    return write_summary(run)


def test_summary_markdown_from_a_results_folder(tmp_path):
    """SUMMARY.md from results files alone: a column per controller, intervals in brackets, a dash where a
    controller has no rows, failed episodes counted, skipped controllers named."""
    from pedibench.reproduce import summary_markdown

    close = _tracking([{"name": "flat"}])
    close["name"] = "close_range_tracking"
    rows = [_row("a", "flat", i, e, fallen=(i == 7)) for i, e in enumerate(FLAT_ERRS)]
    rows += [_row("b", "flat", i, 2 * e) for i, e in enumerate(FLAT_ERRS[:6])]
    rows.append({**_row("b", "flat", 6, 0.0), "error": "RuntimeError: solver blew up", "metrics": None})
    s_close = _write_run(tmp_path, close, rows)
    push = {"name": "base_disturbance", "kind": "disturbance", "scenario": [{"name": "push"}]}
    push["targets"] = {"sampler": "list"}
    p_rows = []
    for i, f in enumerate((0.0, 88.0, 132.0, 176.0)):
        p = {"direction": "+x", "force_n": f}
        p_rows.append(_row("a", f"push/+x/{f:.0f}N", i, 0.02, fallen=f > 132.0, params=p))
    _write_run(tmp_path, push, p_rows)  # controller b was not run here

    md = summary_markdown(
        tmp_path, quick=True, wall_s=12.0, timings={"close_range_tracking": 3.0}, skipped={"c": "no such extra"}
    )
    table = {ln.split(" | ")[0].lstrip("| "): ln.strip("| ").split(" | ") for ln in md.splitlines() if ln[:2] == "| "}
    assert table["metric"] == ["metric", "a", "b", "paper"]
    a, b = s_close["controllers"]["a"], s_close["controllers"]["b"]
    for c, cell in ((a, table["close-range mean error [m]"][1]), (b, table["close-range mean error [m]"][2])):
        lo, hi = c["mean_error_m_ci95"]
        assert cell == f"{c['mean_error_m']:.4f} [{lo:.4f}–{hi:.4f}]"
    lo, hi = wilson_ci(1, 8)  # a fell once in 8 episodes: the Wilson interval of the fall rate
    assert table["close-range fall rate"][1] == f"0.12 [{lo:.2f}–{hi:.2f}]"
    assert table["close-range fall rate"][2] == f"0.00 [0.00–{wilson_ci(0, 6)[1]:.2f}]"
    assert table["base push survived +x [N]"][1:] == ["132", "–", "≥ 132"]  # b has no rows: a dash, not 0
    assert "Brackets: 95 % intervals" in md
    assert "close_range_tracking: 1" in md  # b's failed episode
    assert "this pass took 12 s" in md and "close_range_tracking 3" in md
    assert "Controller `c` was not run: no such extra" in md


def test_workspace_counts_reaches_made_by_stepping_apart():
    """stance_kept starts at settle_s: a reach after walking in the settle time is counted apart."""
    from pedibench.report.summary import summarize

    exp = {"name": "w", "kind": "workspace", "reach_tol_m": 0.05, "scenario": [{"name": "flat"}]}

    def row(episode, n_touchdowns):
        r = _row("c", "flat", episode, 0.01)
        r["key"]["experiment"] = "w"
        td = [[[0.1 * k, 0.0, 0.0] for k in range(n_touchdowns)] for _ in range(4)]
        r["trace"] = {"t_s": [0.0, 0.1], "touchdown": td, "swing_leg": 1}
        return r

    s = summarize(exp, [row(0, 3), row(1, 0), row(2, 1)], None)["controllers"]["c"]
    assert (s["n_reached"], s["n_reached_stepping"]) == (3, 1)
    untraced = [_row("c", "flat", 0, 0.01)]
    untraced[0]["key"]["experiment"] = "w"
    assert "n_reached_stepping" not in summarize(exp, untraced, None)["controllers"]["c"]


def test_payload_figures_pick_the_papers_mass_scaled_to_the_robot():
    from pedibench.report.summary import PAPER_PAYLOAD_KG, payload_figures

    block = {"payload_kg=0.0": {"mean_error_m": 0.001}, "payload_kg=2.0": {"mean_error_m": 0.01}}
    assert payload_figures({"by_param": block}, PAPER_PAYLOAD_KG) == {"mean_error_m": 0.01}
    go2 = {"by_param": {"payload_kg=0.0": {}, "payload_kg=0.62": {"mean_error_m": 0.02}}}
    assert payload_figures(go2, PAPER_PAYLOAD_KG * 0.31) == {"mean_error_m": 0.02}  # 0.62 kg, within 1 %
    assert payload_figures({"by_param": {"payload_kg=1.0": {}}}, 2.0) == {}  # no such mass in the sweep
    assert payload_figures({"by_param": {"force_n=2.0": {"mean_error_m": 1.0}}}, 2.0) == {}  # another sweep
    assert payload_figures({}, 2.0) == {}


def test_lost_state_estimates_are_counted_under_an_estimating_profile_only():
    from pedibench.report.summary import ESTIMATE_LOST_M
    from pedibench.reproduce import estimate_lost_lines

    ideal = [_row("a", "flat", i, e) for i, e in enumerate(FLAT_ERRS)]
    assert "n_estimate_lost" not in summarize(_tracking([{"name": "flat"}]), ideal, None)["controllers"]["a"]
    estimated = [_row("a", "flat", i, e) for i, e in enumerate(FLAT_ERRS)]
    for i, r in enumerate(estimated):  # two episodes whose estimate ran off, one of them on the threshold only
        r["metrics"]["estimator_base_error_max_m"] = {2: 4.76, 5: ESTIMATE_LOST_M}.get(i, 0.02)
    c = summarize(_tracking([{"name": "flat"}]), estimated, None)["controllers"]["a"]
    assert c["n_estimate_lost"] == 1  # beyond the threshold, not at it
    assert c["estimate_lost"] == [{"scenario": "flat", "episode": 2, "seed": 0, "base_error_max_m": 4.76}]
    assert c["mean_error_m"] == summarize(_tracking([{"name": "flat"}]), ideal, None)["controllers"]["a"]["mean_error_m"]
    lines = estimate_lost_lines({"x.realistic": {"controllers": {"a": c, "b": {**c, "n_estimate_lost": 0}}}})
    assert "x.realistic: a 1" in lines[0] and "b 0" not in lines[0]
    assert estimate_lost_lines({"x": {"controllers": {"a": {"mean_error_m": 0.1}}}}) == []  # no estimating table
