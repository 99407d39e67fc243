import copy
import math
import tomllib

import pytest

from pedibench.core.errors import ExperimentFileError, UnknownNameError
from pedibench.harness.experiment import EXPERIMENTS_DIR, list_experiments, load_experiment, parse_experiment
from pedibench.robots.model import load_robot

PAPER_EXPERIMENTS = {
    "stand_still",
    "close_range_workspace",
    "close_range_tracking",
    "far_range_tracking",
    "step_response",
    "base_disturbance",
    "slippery",
    "payload",
}


def test_all_experiments_listed():
    scenes = {"box_push", "door_push", "button_press", "button_press_low", "backpack_transport", "fridge_pull"}
    scenes |= {"door_walk_through"}
    loco = {"teleop_tracking", "carry"}  # moving targets (tests/test_loco_experiments.py)
    extra = {"sim_to_real", "far_range_low_friction"}  # ideal vs realistic; far range on mu = 0.3, untold
    assert set(list_experiments()) == PAPER_EXPERIMENTS | extra | scenes | loco


@pytest.mark.parametrize("name", sorted(PAPER_EXPERIMENTS))
@pytest.mark.parametrize("quick", [False, True])
def test_each_file_loads_and_expands(name, quick):
    exp = load_experiment(name, quick=quick)
    eps = exp.episodes(load_robot("anymal_c"), seed=0)
    assert eps and exp.name == name
    for _sc, _i, spec, _target in eps:
        assert spec.duration_s == exp.duration_s and 0 <= spec.settle_s < spec.duration_s


def test_quick_is_smaller():
    full, quick = load_experiment("base_disturbance"), load_experiment("base_disturbance", quick=True)
    assert len(quick.scenarios) < len(full.scenarios)
    assert {s.params for s in quick.scenarios} <= {s.params for s in full.scenarios}


def test_quick_scenarios_keeps_the_named_grounds_with_their_full_episodes():
    full, quick = load_experiment("step_response"), load_experiment("step_response", quick=True)
    assert [s.name for s in quick.scenarios] == ["flat", "rough_s1"]
    assert [s for s in full.scenarios if s.name in ("flat", "rough_s1")] == list(quick.scenarios)
    robot = load_robot("anymal_c")
    kept = [(sc.name, list(t)) for sc, _i, _spec, t in full.episodes(robot, 0) if sc.name in ("flat", "rough_s1")]
    assert [(sc.name, list(t)) for sc, _i, _spec, t in quick.episodes(robot, 0)] == kept


@pytest.mark.parametrize(
    "names, why",
    [
        (["flat", "ice"], "unknown scenario 'ice'"),
        (["flat", "flat"], "named twice"),
        ([], "non-empty list"),
        ("flat", "list"),
    ],
)
@pytest.mark.parametrize("quick", [False, True])
def test_bad_quick_scenarios_are_refused_in_both_modes(names, why, quick):
    raw = tomllib.loads((EXPERIMENTS_DIR / "step_response.toml").read_text())
    raw["quick"] = {"scenarios": names}
    with pytest.raises(ExperimentFileError, match=why) as e:
        parse_experiment(raw, "x.toml", quick=quick)
    assert e.value.field == "quick.scenarios" and "x.toml" in str(e.value)


@pytest.mark.parametrize("quick", [False, True])
def test_a_malformed_scenario_is_reported_as_itself_under_quick_scenarios(quick):
    raw = tomllib.loads((EXPERIMENTS_DIR / "step_response.toml").read_text())
    del raw["scenario"][1]["name"]
    with pytest.raises(ExperimentFileError) as e:
        parse_experiment(raw, "x.toml", quick=quick)
    assert e.value.field == "scenario[1].name"
    raw = tomllib.loads((EXPERIMENTS_DIR / "step_response.toml").read_text())
    raw["scenario"][2] = "rough_s2"
    with pytest.raises(ExperimentFileError) as e:
        parse_experiment(raw, "x.toml", quick=quick)
    assert e.value.field.startswith("scenario")


def test_close_range_box_is_fixed():
    exp = load_experiment("close_range_tracking")
    assert exp.targets.low == (0.45, -0.45, -0.35) and exp.targets.high == (0.75, -0.05, -0.15)
    sizes = [h - lo for lo, h in zip(exp.targets.low, exp.targets.high, strict=True)]
    assert sizes == pytest.approx([0.3, 0.4, 0.2])


def test_sweep_expansion_names_and_forces():
    exp = load_experiment("base_disturbance")
    sc = {s.name: s for s in exp.scenarios}
    assert sc["push/-y/132N"].base_force_n == (0.0, -132.0, 0.0)
    assert dict(sc["push/-y/132N"].params) == {"direction": "-y", "force_n": 132.0}


def _raw():
    return tomllib.loads((EXPERIMENTS_DIR / "close_range_tracking.toml").read_text())


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda r: r.pop("name"), "name"),
        (lambda r: r.update(kind="dance"), "kind"),
        (lambda r: r["episode"].update(duration_s="long"), "episode.duration_s"),
        (lambda r: r["episode"].update(duration_s=-1.0), "episode.duration_s"),
        (lambda r: r["episode"].update(duration_s=math.nan), "episode.duration_s"),
        (lambda r: r["targets"].update(low=[0, 0]), "targets.low"),
        (lambda r: r["targets"].update(low=[0, 0, math.inf]), "targets.low"),
        (lambda r: r["targets"].update(low=[1, 1, 1]), "targets.low"),
        (lambda r: r["targets"].update(sampler="sobol"), "targets.sampler"),
        (lambda r: r["targets"].update(n=0), "targets.n"),
        (lambda r: r["scenario"][0].update(terrain="lava"), "scenario[0].terrain"),
        (lambda r: r["scenario"][0].update(frictoin=0.3), "scenario[0].frictoin"),
        (lambda r: r.update(scenario=[]), "scenario"),
        (lambda r: r.update(robot="spot"), "robot"),
        (lambda r: r.update(extra_field=1), "extra_field"),
        (lambda r: r.update(sweep={"param": "gravity", "values": [1]}), "sweep.param"),
    ],
)
def test_malformed_definitions_name_the_field(mutate, field):
    raw = copy.deepcopy(_raw())
    mutate(raw)
    with pytest.raises(ExperimentFileError) as e:
        parse_experiment(raw, "x.toml")
    assert e.value.field == field
    assert str(e.value).startswith(f"x.toml: {field}:")


def test_bad_toml_and_unknown_names(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("name = [unclosed")
    with pytest.raises(ExperimentFileError, match="not valid TOML"):
        load_experiment(str(p))
    with pytest.raises(ExperimentFileError, match="file not found"):
        load_experiment(str(tmp_path / "missing.toml"))
    with pytest.raises(UnknownNameError, match="valid experiments: backpack_transport, base_disturbance"):
        load_experiment("close_range")


def test_target_stride_shares_out_targets():
    exp = load_experiment("close_range_tracking")
    eps = exp.episodes(load_robot("anymal_c"), seed=0)
    by_scenario: dict[str, list[int]] = {}
    for sc, i, _spec, _target in eps:
        by_scenario.setdefault(sc.name, []).append(i)
    rough = [by_scenario[f"rough_s{k}"] for k in (1, 2, 3)]
    assert by_scenario["flat"] == list(range(100))
    assert sorted(i for r in rough for i in r) == list(range(100))  # each target once on rough ground
    assert all(i % 3 == k for k, r in enumerate(rough) for i in r)
    worlds = {sc.name: spec.world for sc, _i, spec, _t in eps}
    assert [(w.terrain.kind, w.terrain.seed, w.friction) for n, w in sorted(worlds.items())] == [
        ("flat", 0, 1.0),
        ("rough", 1, 0.6),
        ("rough", 2, 0.8),
        ("rough", 3, 1.0),
    ]


@pytest.mark.parametrize("bad", [[3], [3, 3], [0, 0], [3, -1], ["3", 0], [True, 0]])
def test_target_stride_validated(bad):
    raw = tomllib.loads((EXPERIMENTS_DIR / "close_range_tracking.toml").read_text())
    raw["scenario"][1]["target_stride"] = bad
    with pytest.raises(ExperimentFileError, match="target_stride"):
        parse_experiment(raw, "x.toml")
