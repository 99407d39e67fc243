"""The moving-target experiments: they load and expand, bad paths are refused through the CLI (exit 2, one line,
nothing written), and short runs store the loco metrics, series and figures end to end."""

import json
import tomllib

import pytest

from pedibench.cli import main
from pedibench.core.errors import ExperimentFileError
from pedibench.harness.experiment import EXPERIMENTS_DIR, load_experiment, parse_experiment
from pedibench.harness.sweep import run_experiment
from pedibench.report.figures.registry import plot_run
from pedibench.report.summary import write_summary
from pedibench.robots.model import load_robot

LOCO = ("teleop_tracking", "carry")


@pytest.mark.parametrize("name", LOCO)
@pytest.mark.parametrize("quick", [False, True])
def test_loco_experiments_load_and_expand(name, quick):
    exp = load_experiment(name, quick=quick)
    eps = exp.episodes(load_robot("anymal_c"), seed=0)
    assert exp.kind == "loco" and eps
    for _sc, i, spec, target in eps:
        assert spec.path == exp.target_paths(0)[i]
        assert spec.duration_s == pytest.approx(spec.path.end_s) and spec.duration_s <= exp.duration_s
        assert spec.path.start_s == exp.settle_s and spec.targets == ()
        assert list(target) == list(spec.path.waypoints_m[-1])  # the row's target: where the path ends
    if name == "teleop_tracking":  # 40 paths full, 6 quick, shared out by the two grounds
        assert len(eps) == (6 if quick else 40)
        assert {sc.terrain for sc, *_ in eps} == {"flat", "rough"}


def test_door_walk_through_loads_and_every_controller_attempts_it():
    exp = load_experiment("door_walk_through")
    assert exp.scene is not None and exp.scene.kind == "door_walk_through" and not exp.scene.needs_walking
    eps = exp.episodes(load_robot("anymal_c"), seed=0)
    assert len(eps) == 10 and eps[0][2].targets[-1][0] < exp.duration_s  # the script ends inside the episode


def _base_path() -> dict:
    return {
        "name": "my_path",
        "kind": "loco",
        "episode": {"duration_s": 4.0, "settle_s": 1.0},
        "targets": {
            "sampler": "path",
            "waypoints": [[0.5, -0.2, -0.3], [0.8, -0.2, -0.3]],
            "speeds_m_s": [0.3],
            "holds_s": [0.0, 1.0],
        },
        "scenario": [{"name": "flat"}],
    }


def _toml(d: dict) -> str:
    """A tiny TOML writer for these definitions (tables, arrays of tables, numbers, strings, nan)."""

    def val(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float) and v != v:
            return "nan"
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    out = [f"{k} = {val(v)}" for k, v in d.items() if not isinstance(v, dict | list) or k == "x"]
    for k, v in d.items():
        if isinstance(v, dict):
            out += [f"[{k}]", *(f"{kk} = {val(vv)}" for kk, vv in v.items())]
    for sc in d.get("scenario", []):
        out += ["[[scenario]]", *(f"{kk} = {val(vv)}" for kk, vv in sc.items())]
    return "\n".join(out) + "\n"


def test_toml_writer_round_trips():
    assert tomllib.loads(_toml(_base_path())) == _base_path()


REFUSED = [
    ("no waypoints", {"waypoints": [], "speeds_m_s": [], "holds_s": []}, "targets.waypoints", "at least one"),
    ("zero speed", {"speeds_m_s": [0.0]}, "targets.speeds_m_s[0]", "> 0"),
    ("negative speed", {"speeds_m_s": [-0.3]}, "targets.speeds_m_s[0]", "> 0"),
    ("hold too long", {"holds_s": [0.0, 3.5]}, "targets.holds_s[1]", "longer than the episode"),
    ("NaN waypoint", {"waypoints": [[0.5, -0.2, float("nan")], [0.8, -0.2, -0.3]]}, "targets.waypoints[0]", "finite"),
    ("ends too late", {"speeds_m_s": [0.1]}, "targets.waypoints", "after episode.duration_s"),
    ("speeds per segment", {"speeds_m_s": [0.3, 0.3]}, "targets.speeds_m_s", "expected 1 numbers"),
]


@pytest.mark.parametrize("why,change,field,reason", REFUSED, ids=[r[0] for r in REFUSED])
def test_bad_paths_are_refused_through_the_cli(capsys, tmp_path, why, change, field, reason):
    d = _base_path()
    d["targets"].update(change)
    f = tmp_path / "bad.toml"
    f.write_text(_toml(d))
    out = tmp_path / "out"
    code = main(["run", str(f), "-c", "fixed_base_ik", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("pedibench: error: ") and err.count("\n") == 1
    assert f"{f}: {field}: " in err and reason in err, err
    assert not out.exists()  # nothing written


RANDOM = {
    "sampler": "random_path",
    "n": 2,
    "start_low": [0.45, -0.45, -0.35],
    "start_high": [0.75, -0.05, -0.15],
    "heading_deg": [-60.0, 60.0],
    "length_m": [0.2, 0.3],
    "speed_m_s": [0.2, 0.4],
    "height_m": [-0.3, -0.2],
    "hold_s": 0.5,
}


@pytest.mark.parametrize(
    "change,field,reason",
    [
        ({"speed_m_s": [0.0, 0.4]}, "targets.speed_m_s", "> 0"),
        ({"hold_s": 9.0}, "targets.hold_s", "longer than the episode"),
        ({"length_m": [0.3, 0.2]}, "targets.length_m", "must not exceed"),
        ({"heading_deg": [-200.0, 0.0]}, "targets.heading_deg", "must lie in"),
        ({"return_fraction": [0.5, 1.5]}, "targets.return_fraction", "must lie in"),
        ({"length_m": [2.0, 3.0]}, "targets.length_m", "after episode.duration_s"),
        ({"n": 0}, "targets.n", ">= 1"),
        ({"spacing_m": 0.1}, "targets.spacing_m", "unknown field"),
    ],
)
def test_bad_random_paths_are_refused(change, field, reason):
    d = _base_path()
    d["targets"] = {**RANDOM, **change}
    with pytest.raises(ExperimentFileError) as e:
        parse_experiment(d, "x.toml")
    assert e.value.field == field and reason in e.value.reason, str(e.value)


def test_moving_targets_belong_to_kind_loco():
    d = _base_path()
    d["kind"] = "tracking"
    with pytest.raises(ExperimentFileError, match="targets.sampler: moving targets"):
        parse_experiment(d, "x.toml")
    d = _base_path()
    d["targets"] = {"sampler": "box", "low": [0, 0, 0], "high": [1, 1, 1], "n": 2}
    with pytest.raises(ExperimentFileError, match="targets.sampler: a loco experiment moves its target"):
        parse_experiment(d, "x.toml")


def test_a_short_loco_run_stores_metrics_series_summary_and_figures(tmp_path):
    d = _base_path()
    d["record_series"] = True
    d["scenario"] = [{"name": "flat"}, {"name": "rough_s1", "terrain": "rough", "terrain_seed": 1}]
    exp = parse_experiment(d, "mine.toml")
    run_dir = run_experiment(exp, ["fixed_base_ik"], tmp_path, workers=1, progress=False)
    rows = [json.loads(ln) for ln in (run_dir / "results.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(r["error"] is None for r in rows)
    for r in rows:
        m = r["metrics"]
        assert m["duration_s"] == pytest.approx(1.0 + 1.0 + 1.0, abs=0.03)  # settle, 0.3 m at 0.3 m/s, hold
        # within the distance from the start foot to the path's far end (0.50 m)
        assert 0 < m["moving_error_mean_m"] <= m["moving_error_rms_m"] < 0.50
        assert 0 <= m["lag_s"] <= 1.0 and m["moving_end_s"] == pytest.approx(2.0)
        assert len(r["series"]["target_m"]) == len(r["series"]["t_s"])
        assert r["series"]["target_m"][-1] == pytest.approx([0.8, -0.2, -0.3], abs=1e-3)
        assert r["series"]["target_m"][0] == pytest.approx([0.5, -0.2, -0.3], abs=1e-3)
        assert "target_m" not in r["trace"]  # stored once
    s = write_summary(run_dir)
    fb = s["controllers"]["fixed_base_ik"]
    assert set(fb["by_terrain"]) == {"flat", "rough"}
    for k in ("moving_error_mean_m_mean", "lag_s_mean", "success_rate", "n_steps_mean", "distance_walked_m_mean"):
        assert k in fb["by_terrain"]["flat"], k
    assert fb["by_terrain"]["flat"]["success_rate_ci95"] is not None
    written = {p.name for p in plot_run(run_dir)}
    assert {"my_path.png", "my_path_map.png"} <= written


@pytest.mark.parametrize("name", ["door_walk_through", "backpack_transport"])
def test_scene_criteria_are_stored(tmp_path, name):
    raw = tomllib.loads((EXPERIMENTS_DIR / f"{name}.toml").read_text())
    raw["episode"]["duration_s"] = 1.5  # the start of the script only: the criteria are computed, not met
    raw["scene"]["n_episodes"] = 1
    raw.pop("quick", None)
    exp = parse_experiment(raw, f"{name}.toml")
    run_dir = run_experiment(exp, ["fixed_base_ik"], tmp_path, workers=1, progress=False)
    m = json.loads((run_dir / "results.jsonl").read_text().splitlines()[0])["metrics"]
    s = write_summary(run_dir)["controllers"]["fixed_base_ik"]
    if name == "door_walk_through":
        assert m["success"] is False and m["door_open_max_deg"] < 60 and m["base_past_door_m"] < 0
        assert s["door_open_max_deg_median"] == pytest.approx(m["door_open_max_deg"])
    else:
        assert "carried_without_touch" in m and s["carried_without_touch_rate"] in (0.0, 1.0)
        assert s["carried_without_touch_rate_ci95"] is not None
