"""The command line: one-line errors, exit code 2, nothing written on bad input."""

import json
import subprocess
import sys

import mujoco
import pytest

from pedibench.cli import main


def _run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize(
    "argv, message",
    [
        (("run", "stand_still", "-c", "teleop"), "unknown controller 'teleop'; valid controllers:"),
        (("run", "nosuch"), "unknown experiment 'nosuch'; valid experiments:"),
        (("export-model", "spot", "--out", "{tmp}/m.xml"), "unknown robot 'spot'; valid robots: anymal_c"),
    ],
)
def test_bad_names(capsys, tmp_path, argv, message):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv] + ["--out", str(tmp_path / "o")] * (argv[0] == "run")
    code, _, err = _run(capsys, *argv)
    assert code == 2
    assert err.startswith("pedibench: error: ") and message in err and err.count("\n") == 1
    assert not list(tmp_path.iterdir())


def test_malformed_experiment_file(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nkind = "tracking"\n[episode]\nduration_s = "ten"\n')
    code, _, err = _run(capsys, "run", str(bad), "--out", str(tmp_path / "o"))
    assert code == 2 and "episode.duration_s: expected float" in err
    assert not (tmp_path / "o").exists()


def test_timing_that_does_not_divide(capsys, tmp_path):
    f = tmp_path / "t.toml"
    f.write_text(
        'name = "t"\nkind = "tracking"\n[episode]\nduration_s = 2.0\nphysics_dt_s = 0.003\n'
        '[targets]\nsampler = "none"\n[[scenario]]\nname = "flat"\n'
    )
    code, _, err = _run(capsys, "run", str(f), "--out", str(tmp_path / "o"), "--workers", "1")
    assert code == 2 and "not a whole multiple of the physics step" in err
    assert not (tmp_path / "o").exists()


def test_run_writes_summary_and_list(capsys, tmp_path):
    code, out, _ = _run(
        capsys, "run", "stand_still", "-c", "stand", "--out", str(tmp_path), "--workers", "1", "--no-progress", "--plot"
    )
    assert code == 0
    s = json.loads((tmp_path / "stand_still" / "summary.json").read_text())
    assert set(s["controllers"]["stand"]) >= {
        "n_episodes",
        "mean_error_m",
        "median_error_m",
        "p90_error_m",
        "fall_rate",
        "stance_kept_rate",
    }
    assert s["controllers"]["stand"]["fall_rate"] == 0.0
    assert (tmp_path / "stand_still" / "stand_still.png").stat().st_size > 1000
    code, out, _ = _run(capsys, "plot", str(tmp_path))
    assert code == 0 and "stand_still.pdf" in out
    code, out, _ = _run(capsys, "list")
    assert "anymal_c" in out and "stand" in out and "close_range_tracking" in out


def test_export_model_loads_in_mujoco(capsys, tmp_path):
    out = tmp_path / "anymal.xml"
    code, _, _ = _run(capsys, "export-model", "anymal_c", "--out", str(out), "--terrain", "rough")
    assert code == 0
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nu == 24 and m.njnt == 13 and m.nhfield == 1
    assert abs(sum(m.body_mass) - 52.13485) < 1e-4  # MJCF text keeps ~6 significant digits


def test_bench_json_has_the_core_figures():
    p = subprocess.run(
        [sys.executable, "-m", "pedibench.cli", "bench", "--json", "--only", "core"],
        capture_output=True,
        text=True,
        check=True,
    )
    figures = json.loads(p.stdout)
    assert set(figures) == {"mj_step_per_s_raw", "harness_steps_per_s_stand", "harness_overhead_ratio"}
    assert figures["harness_overhead_ratio"] == pytest.approx(
        figures["mj_step_per_s_raw"] / figures["harness_steps_per_s_stand"]
    )


def test_help_reads_like_documentation(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = capsys.readouterr().out
    assert "resume" in out and "--controller" in out and "--quick" in out


@pytest.mark.parametrize("prefix", ["learned", "onnx"])
def test_corrupt_policy_file(capsys, tmp_path, prefix):
    from pedibench.control.protocol import available_controllers

    if prefix not in available_controllers():
        pytest.skip(f"{prefix} not installed")
    bad = tmp_path / "policy.bin"
    bad.write_bytes(b"\x00garbage")
    code, _, err = _run(capsys, "run", "close_range_tracking", "-c", f"{prefix}:{bad}", "--out", str(tmp_path / "o"))
    assert code == 2 and err.startswith(f"pedibench: error: policy file {bad}")
    assert not (tmp_path / "o").exists()


def test_grid_sampler(tmp_path):
    from pedibench.harness.experiment import parse_experiment
    from pedibench.robots.model import load_robot

    raw = {
        "name": "g",
        "kind": "workspace",
        "episode": {"duration_s": 1.0, "settle_s": 0.1},
        "targets": {"sampler": "grid", "low": [0, 0, 0], "high": [0.2, 0.1, 0.1], "spacing_m": 0.1},
        "scenario": [{"name": "flat"}],
    }
    pts = parse_experiment(raw, "g.toml").target_points(load_robot("anymal_c"), 0)
    assert pts.shape == (3 * 2 * 2, 3) and pts.max(0).tolist() == pytest.approx([0.2, 0.1, 0.1])


@pytest.mark.parametrize(
    "extra, message",
    [
        (("-c", "wbc_qp:mu=-3"), "wbc_qp setting mu=-3.0: must be finite and > 0"),
        (("-c", "wbc_qp:f_min_n=nan"), "wbc_qp setting f_min_n=nan: must be finite and >= 0"),
        (("-c", "fixed_base_ik:fast"), "fixed_base_ik takes no argument"),
        (("--seed", "-1"), "--seed -1: must be an integer in [0, 2^32)"),
        (("--workers", "0"), "--workers 0: must be an integer in [1, 1024]"),
    ],
)
def test_out_of_range_settings_refused(capsys, tmp_path, extra, message):
    code, _, err = _run(capsys, "run", "stand_still", "--quick", "--out", str(tmp_path / "o"), *extra)
    assert code == 2 and message in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_out_naming_a_file_is_refused(capsys, tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    for out in (f, f / "sub"):
        code, _, err = _run(capsys, "run", "stand_still", "--quick", "--out", str(out))
        assert code == 2 and f"{f} is a file, not a folder" in err and err.count("\n") == 1
    assert f.read_text() == "x" and sorted(tmp_path.iterdir()) == [f]


@pytest.mark.parametrize("name", ["../../x", "a/b", "..", "", "x y"])
def test_experiment_name_must_be_a_plain_file_name(capsys, tmp_path, name):
    exp = tmp_path / "e.toml"
    exp.write_text(
        f'name = "{name}"\nkind = "tracking"\n[episode]\nduration_s = 1.0\n'
        '[targets]\nsampler = "none"\n[[scenario]]\nname = "flat"\n'
    )
    out = tmp_path / "deep" / "out"
    code, _, err = _run(capsys, "run", str(exp), "--out", str(out))
    assert code == 2 and "name: " in err and "plain file name" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.toml"]
