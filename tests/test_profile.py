"""Fidelity profiles: loading, validation (errors name the field), provenance and mixed-profile refusal."""

import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pedibench.cli import main
from pedibench.control.stand import make_stand
from pedibench.core.errors import PedibenchError, UnknownNameError
from pedibench.fidelity.profile import IDEAL, ProfileFileError, list_profiles, load_profile
from pedibench.harness.episode import EpisodeSpec, run_episode
from pedibench.harness.experiment import load_experiment
from pedibench.harness.sweep import run_experiment
from pedibench.sim.world import Simulator, WorldConfig

ROOT = Path(__file__).resolve().parent.parent


def test_builtin_profiles():
    assert {"ideal", "realistic"} <= set(list_profiles())
    ideal = load_profile("ideal")
    assert ideal.is_ideal and ideal.values() == IDEAL.values() and ideal.digest() == IDEAL.digest()
    real = load_profile("realistic")
    assert not real.is_ideal
    assert real.estimator.kind == "kinematic_kf"
    assert real.actuation.velocity_limit_rad_s == 7.5  # the URDF's limit, now enforced
    assert real.actuation.drive_in_python and real.digest() != IDEAL.digest()
    assert load_profile(None) is IDEAL


def test_the_slip_gate_enters_the_digest_of_filter_profiles_only():
    # The committed ideal tables were written before the gate existed: their digest must not move.
    assert IDEAL.digest() == "ad793c7034827bb2"
    gt_off = replace(IDEAL, estimator=replace(IDEAL.estimator, slip_gate_chi2=0.0))
    assert gt_off.digest() == IDEAL.digest()  # without the filter the gate does nothing
    real = load_profile("realistic")
    off = replace(real, estimator=replace(real.estimator, slip_gate_chi2=0.0))
    assert off.digest() != real.digest()  # with it, a table under another gate is another profile
    assert "slip_gate_chi2" in real.values()["estimator"]  # provenance records it either way


def test_the_estimator_timing_fields_are_profile_values_in_provenance(tmp_path):
    real = load_profile("realistic")
    est = real.values()["estimator"]
    for key in ("touchdown_trust_delay_s", "landing_trust_s", "slip_gate_chi2", "vertical_leg_velocity"):
        assert key in est and key in real.provenance()["values"]["estimator"]
    assert est["touchdown_trust_delay_s"] == 0.12 and est["latency_compensation"] is True
    # A field at the value the filter had before it was a field leaves the digest as it was: profiles (and
    # results folders) made before keep theirs; another value is another profile.
    src = (ROOT / "pedibench" / "profiles" / "realistic.toml").read_text()
    old = tmp_path / "old.toml"
    old.write_text(src.replace("touchdown_trust_delay_s = 0.12", "").replace("landing_trust_s = 0.2", ""))
    at_legacy = tmp_path / "legacy.toml"
    at_legacy.write_text(src.replace("touchdown_trust_delay_s = 0.12", "touchdown_trust_delay_s = 0.06"))
    assert load_profile(str(old)).digest() == load_profile(str(at_legacy)).digest() != real.digest()
    assert IDEAL.values()["estimator"]["latency_compensation"] is False


def test_profiles_are_package_data():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "profiles/*.toml" in cfg["tool"]["setuptools"]["package-data"]["pedibench"]


def test_a_copy_loads_from_a_path_with_the_same_digest(tmp_path):
    src = ROOT / "pedibench" / "profiles" / "realistic.toml"
    p = tmp_path / "mine.toml"
    p.write_text(src.read_text().replace('name = "realistic"', 'name = "mine"'))
    mine = load_profile(str(p))
    assert mine.name == "mine" and mine.path == str(p)
    assert mine.digest() == load_profile("realistic").digest()  # the values decide, not the name


@pytest.mark.parametrize(
    ("text", "field", "reason"),
    [
        ('name = "x"\n[sensing]\ngyro_noise_rad_s = -1.0\n', "sensing.gyro_noise_rad_s", ">= 0"),
        ('name = "x"\n[sensing]\nlatency_s = "5 ms"\n', "sensing.latency_s", "expected a number"),
        ('name = "x"\n[actuation]\nvelocity_limit = 7.5\n', "actuation.velocity_limit", "unknown field"),
        ('name = "x"\n[estimator]\nkind = "oracle"\n', "estimator.kind", "not one of"),
        (
            'name = "x"\n[actuation]\nvelocity_limit_rad_s = 7.5\nfull_torque_speed_rad_s = 8.0\n',
            "actuation.full_torque_speed_rad_s",
            "must be in",
        ),
        ('name = "x"\n[actuation]\nfull_torque_speed_rad_s = 2.0\n', "actuation.full_torque_speed_rad_s", "needs"),
        ('name = "x"\nsensing = 3\n', "sensing", "must be a table"),
        ('name = "x"\n[sensors]\n', "sensors", "unknown field"),
        ("[sensing]\n", "name", "required"),
        ('name = "x"\n[sensing]\naccel_bias_m_s2 = nan\n', "sensing.accel_bias_m_s2", "finite"),
        ('name = "x"\n[estimator]\ntouchdown_trust_delay_s = -0.01\n', "estimator.touchdown_trust_delay_s", ">= 0"),
        ('name = "x"\n[estimator]\nlanding_trust_s = -1\n', "estimator.landing_trust_s", ">= 0"),
        ('name = "x"\n[estimator]\nground_height_noise_m = nan\n', "estimator.ground_height_noise_m", "finite"),
        ('name = "x"\n[estimator]\nslip_gate_chi2 = inf\n', "estimator.slip_gate_chi2", "finite"),
        ('name = "x"\n[estimator]\nlatency_compensation = 1\n', "estimator.latency_compensation", "true or false"),
        ('name = "x"\n[estimator]\nvertical_leg_velocity = "no"\n', "estimator.vertical_leg_velocity", "true or false"),
        ('name = "x"\n[estimator]\nslip_gate_chi2 = true\n', "estimator.slip_gate_chi2", "expected a number"),
    ],
)
def test_profile_file_errors_name_the_field(tmp_path, text, field, reason):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ProfileFileError) as exc:
        load_profile(str(p))
    assert exc.value.field == field and exc.value.path == str(p)
    assert reason in str(exc.value) and str(p) in str(exc.value)


def test_unknown_names_and_files(tmp_path):
    with pytest.raises(UnknownNameError, match="realistic"):
        load_profile("nope")
    with pytest.raises(ProfileFileError, match="file not found"):
        load_profile(str(tmp_path / "missing.toml"))
    (tmp_path / "broken.toml").write_text("name = \n")
    with pytest.raises(ProfileFileError, match="not valid TOML"):
        load_profile(str(tmp_path / "broken.toml"))


def test_cli_bad_profile_is_one_line_exit_2(tmp_path, capsys):
    assert main(["run", "stand_still", "--quick", "--profile", "nope", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown profile 'nope'" in err[0]
    assert not any(tmp_path.iterdir())  # nothing written


def test_the_ideal_file_runs_the_default_episode_bit_identically():
    spec = EpisodeSpec(world=WorldConfig(), duration_s=0.6, targets=((0.0, (0.6, -0.25, -0.25)),))
    robot = Simulator(spec.world).robot
    recs = []
    for s in (spec, replace(spec, profile=load_profile("ideal"))):
        recs.append(run_episode(Simulator(s.world), make_stand(robot), s))
    a, b = recs
    assert np.array_equal(a.swing_foot_world, b.swing_foot_world) and np.array_equal(a.base_pos_world, b.base_pos_world)
    assert b.estimated_base_pos_world is None  # no plant at all under ideal


TINY = """
name = "tiny"
kind = "tracking"
[episode]
duration_s = 0.2
settle_s = 0.1
[targets]
sampler = "list"
points = [[0.6, -0.25, -0.25]]
[[scenario]]
name = "flat"
"""


def test_a_results_table_refuses_mixed_profiles(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    exp = load_experiment(str(p))
    out = tmp_path / "out"
    run_dir = run_experiment(exp, ["stand"], out, workers=1, progress=False)
    import json

    prov = json.loads((run_dir / "provenance.json").read_text())
    assert prov["config"]["profile"]["name"] == "ideal" and prov["config"]["profile"]["digest"] == IDEAL.digest()
    with pytest.raises(PedibenchError, match="profile 'ideal'.*'realistic'.*another --out"):
        run_experiment(exp, ["stand"], out, workers=1, progress=False, profile=load_profile("realistic"))
    run_experiment(exp, ["stand"], out, workers=1, progress=False)  # the same profile resumes
    # One experiment, one table per profile: run_name keeps them apart.
    real_dir = run_experiment(
        exp, ["stand"], out, workers=1, progress=False, profile=load_profile("realistic"), run_name="tiny.realistic"
    )
    rows = [json.loads(line) for line in (real_dir / "results.jsonl").read_text().splitlines()]
    assert len(rows) == 1 and rows[0]["error"] is None
    m = rows[0]["metrics"]
    assert "estimator_base_error_max_m" in m  # the estimator's error is recorded
    # the height alone, never above the 3-D error it is part of
    assert 0.0 < m["estimator_height_error_max_m"] <= m["estimator_base_error_max_m"] + 1e-12
    from pedibench.report.summary import _base

    assert _base(rows)["estimator_height_error_max_m_max"] == pytest.approx(
        m["estimator_height_error_max_m"], abs=1e-15
    )
    ideal_rows = [json.loads(line) for line in (run_dir / "results.jsonl").read_text().splitlines()]
    assert "estimator_base_error_max_m" not in ideal_rows[0]["metrics"]  # ideal rows keep their old shape
    assert "estimator_height_error_max_m" not in ideal_rows[0]["metrics"]
    assert "estimator_height_error_max_m_max" not in _base(ideal_rows)  # ideal summaries keep their old fields
    with pytest.raises(PedibenchError, match="profile 'realistic'"):
        run_experiment(exp, ["stand"], out, workers=1, progress=False, run_name="tiny.realistic")
