"""Every size and magnitude of an experiment file is bounded: the error names the field and the allowed range."""

import pytest

from pedibench.cli import MAX_EPISODES, main
from pedibench.core.errors import ExperimentFileError, PedibenchError
from pedibench.harness.experiment import (
    MAX_EPISODES_PER_RUN,
    MAX_FORCE_N,
    check_episode_budget,
    episodes_per_seed,
    list_experiments,
    load_experiment,
    parse_experiment,
)
from pedibench.robots.model import load_robot
from pedibench.robots.spec import ROBOTS

BASE = """
name = "bounds"
kind = "tracking"
[episode]
duration_s = {duration_s}
settle_s = 0.5
physics_dt_s = {dt}
[targets]
sampler = "box"
low = [0.45, -0.45, -0.35]
high = [0.75, -0.05, -0.15]
n = {n}
[[scenario]]
name = "flat"
friction = {friction}
payload_kg = {payload}
base_force_n = [{force}, 0.0, 0.0]
"""
OK = {"duration_s": 2.0, "dt": 0.0025, "n": 4, "friction": 1.0, "payload": 0.0, "force": 0.0}


def _write(tmp_path, **changes) -> str:
    p = tmp_path / "e.toml"
    p.write_text(BASE.format(**{**OK, **changes}))
    return str(p)


def _cli(capsys, *argv) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err


@pytest.mark.parametrize(
    ("change", "field", "allowed"),
    [
        ({"duration_s": 1e12}, "episode.duration_s", "allowed (0, 3600] s"),  # the issue's: a 364 TiB MemoryError
        ({"n": 1_000_000_000_000}, "targets.n", "allowed [1, 100000]"),  # the issue's: a traceback, exit 1
        ({"dt": 1e-9}, "episode.physics_dt_s", "allowed [0.0001, 0.01] s"),
        ({"force": 1e300}, "scenario[0].base_force_n", "allowed [-10000, 10000] N"),  # the divergence case
        ({"payload": 1e6}, "scenario[0].payload_kg", "allowed [0, 50] kg"),
        ({"friction": 1e9}, "scenario[0].friction", "allowed (0, 10]"),
    ],
)
def test_sizes_and_magnitudes_beyond_the_world_are_refused(tmp_path, capsys, change, field, allowed):
    path = _write(tmp_path, **change)
    with pytest.raises(ExperimentFileError) as exc:
        load_experiment(path)
    assert exc.value.field == field and allowed in exc.value.reason and "out of range" in exc.value.reason
    out = tmp_path / "out"
    code, err = _cli(capsys, "run", path, "--out", out, "--no-progress", "--workers", "1")
    assert code == 2 and err.count("\n") == 1 and f"{path}: {field}: " in err and allowed in err
    assert not out.exists()  # nothing written


def test_bounds_scale_with_the_robot():
    """Files are written for ANYmal C; on a lighter robot a force is scaled first, so the same file loads."""
    raw = {
        "name": "f",
        "kind": "disturbance",
        "episode": {"duration_s": 2.0, "settle_s": 0.5},
        "targets": {"sampler": "none"},
        "scenario": [{"name": "push", "base_force_n": [MAX_FORCE_N, 0.0, 0.0]}],
    }
    for robot in ROBOTS:
        exp = parse_experiment(raw, "f.toml", robot_override=robot)
        assert exp.scenarios[0].base_force_n[0] == pytest.approx(MAX_FORCE_N * ROBOTS[robot].mass_scale)
    raw["scenario"][0]["base_force_n"] = [MAX_FORCE_N * 1.01, 0.0, 0.0]
    for robot in ROBOTS:
        with pytest.raises(ExperimentFileError, match="base_force_n: x = 10100 N is out of range"):
            parse_experiment(raw, "f.toml", robot_override=robot)


def test_a_grid_too_fine_is_refused_before_it_is_built(tmp_path):
    p = tmp_path / "g.toml"
    p.write_text(
        BASE.format(**OK).replace('sampler = "box"', 'sampler = "grid"').replace("n = 4", "spacing_m = 0.0001")
    )
    with pytest.raises(ExperimentFileError) as exc:
        load_experiment(str(p))
    assert exc.value.field == "targets.spacing_m" and "a grid of 24" in exc.value.reason  # 24e9 targets
    assert "allowed [1, 100000] targets" in exc.value.reason


@pytest.mark.parametrize(
    ("sweep", "field"),
    [
        ('param = "base_force_n"\nmagnitudes_n = ["abc"]\ndirections = ["+x"]', "sweep.magnitudes_n[0]"),
        ('param = "base_force_n"\nmagnitudes_n = [1e300]\ndirections = ["+x"]', "sweep.magnitudes_n[0]"),
        ('param = "base_force_n"\nmagnitudes_n = [10.0]\ndirections = [[1]]', "sweep.directions"),
        ('param = "friction"\nvalues = [nan]', "sweep.values"),
        ('param = "payload_kg"\nvalues = [1e9]', "sweep.values"),
    ],
)
def test_sweeps_are_bounded_and_typed(tmp_path, sweep, field):
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(**OK) + "[sweep]\n" + sweep + "\n")
    with pytest.raises(ExperimentFileError) as exc:
        load_experiment(str(p))
    assert exc.value.field == field


def test_episodes_per_run_is_limited_and_the_flag_raises_it(tmp_path, capsys):
    path = _write(tmp_path, n=5000)
    exp = load_experiment(path)
    assert episodes_per_seed(exp) == (5000, "targets.n")
    with pytest.raises(ExperimentFileError) as exc:
        check_episode_budget(exp, n_seeds=20, n_controllers=1)
    assert exc.value.field == "targets.n"
    assert "x 20 seeds x 1 controllers = 100000 episodes: out of range, allowed [1, 50000]" in exc.value.reason
    assert "--max-episodes N" in exc.value.reason
    assert check_episode_budget(exp, 20, 1, max_episodes=100_000) == 100_000  # the explicit flag's way
    out = tmp_path / "out"
    code, err = _cli(capsys, "run", path, "--seeds", "0-19", "--out", out, "--no-progress")
    assert code == 2 and "targets.n: 5000 episodes per seed" in err and not out.exists()
    code, err = _cli(capsys, "run", path, "--seeds", "0-19", "--out", out, "--max-episodes", "0")
    assert code == 2 and "--max-episodes 0: must be an integer >= 1" in err
    code, err = _cli(capsys, "reproduce", "--out", out, "-e", "close_range_tracking", "--max-episodes", "5")
    assert code == 2 and "close_range_tracking" in err and "allowed [1, 5] per run" in err and not out.exists()
    assert MAX_EPISODES == MAX_EPISODES_PER_RUN


def test_every_shipped_experiment_is_within_bounds_and_counted_right():
    robot = load_robot("anymal_c")
    for name in list_experiments():
        for quick in (False, True):
            exp = load_experiment(name, quick=quick)
            assert episodes_per_seed(exp)[0] == len(exp.episodes(robot, 0)), name


def test_a_controller_without_settings_refuses_any(tmp_path, capsys):
    from pedibench.control.stand import make_stand

    with pytest.raises(PedibenchError, match="controller stand takes no settings, got 'foo=1'"):
        make_stand(load_robot("anymal_c"), "foo=1")
    out = tmp_path / "out"
    code, err = _cli(capsys, "run", "stand_still", "--quick", "-c", "stand:foo=1", "--out", out)
    assert code == 2 and err == "pedibench: error: controller stand takes no settings, got 'foo=1'\n"
    assert not out.exists()


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("speed_m_s = [0.2, 0.4]", "speed_m_s = [0.2, 1e6]", "targets.speed_m_s"),
        ("length_m = [1.5, 2.5]", "length_m = [1.5, 1e9]", "targets.length_m"),
    ],
)
def test_moving_targets_are_bounded(tmp_path, old, new, field):
    from pedibench.harness.experiment import EXPERIMENTS_DIR

    text = (EXPERIMENTS_DIR / "teleop_tracking.toml").read_text()
    assert old in text
    p = tmp_path / "t.toml"
    p.write_text(text.replace(old, new))
    with pytest.raises(ExperimentFileError) as exc:
        load_experiment(str(p))
    assert exc.value.field == field and "must lie in [" in exc.value.reason
