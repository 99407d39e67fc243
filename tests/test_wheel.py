"""An installed wheel, not the checkout, lists and runs experiments (they ship as package data).

The wheel is built from a copy of the sources in a temp dir (a stale ``build/`` in the checkout cannot leak
into it), installed into a bare venv whose only other path is this venv's site-packages (for the
dependencies; its editable-install hook is not run, so the checkout's ``pedibench`` is not importable),
and run from a temp working directory.
"""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "pedibench", "baselines", "learned", "experiments")


def _site_packages(venv: Path) -> Path:
    return venv / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"


@pytest.fixture(scope="module")
def wheel_python(tmp_path_factory) -> Path:
    pytest.importorskip("setuptools")
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in SOURCES:
        p = ROOT / name
        (shutil.copytree(p, src / name, ignore=ignore) if p.is_dir() else shutil.copy2(p, src / name))
    dist = tmp / "dist"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", dist, src], check=True)
    (whl,) = dist.glob("pedibench-*.whl")

    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", venv], check=True)
    site = _site_packages(venv)
    subprocess.run([*pip, "install", "--no-deps", "--no-compile", "--target", site, whl], check=True)
    # The dependencies come from this venv's site-packages, after the wheel's own (a .pth file is read after
    # the venv's site dir is on sys.path). Only cmeel's hook is replayed (pin's libraries live under its
    # prefix); the editable install's finder is deliberately not.
    deps = Path(sysconfig.get_paths()["purelib"])
    (site / "zz_deps.pth").write_text(f"{deps}\n" + ("import cmeel_pth\n" if (deps / "cmeel_pth.py").exists() else ""))
    return venv / "bin" / "python"


def _pedibench(python: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    return subprocess.run(
        [python, "-c", "import sys; from pedibench.cli import main; sys.exit(main(sys.argv[1:]))", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_the_wheel_is_what_gets_imported(wheel_python, tmp_path):
    code = "import pedibench, pedibench.harness.experiment as e; print(pedibench.__file__); print(e.EXPERIMENTS_DIR)"
    out = subprocess.run([wheel_python, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    module, experiments = (Path(line) for line in out.stdout.split())
    site = _site_packages(wheel_python.parents[1])
    assert module.is_relative_to(site) and not module.is_relative_to(ROOT)
    assert experiments == site / "pedibench" / "experiments"
    assert sorted(p.name for p in experiments.glob("*.toml")) == sorted(
        p.name for p in (ROOT / "experiments").glob("*.toml")
    )
    assert (site / "pedibench" / "learned" / "validation" / "push_132n.toml").is_file()


def test_an_installed_wheel_lists_and_runs_an_experiment(wheel_python, tmp_path):
    listed = _pedibench(wheel_python, tmp_path, "list")
    assert listed.returncode == 0, listed.stderr
    for name in ("stand_still", "close_range_tracking", "fridge_pull"):
        assert name in listed.stdout
    for name in ("stand", "wbc_qp", "learned"):  # the plugins' entry points come from the wheel's metadata
        assert name in listed.stdout

    ran = _pedibench(
        wheel_python, tmp_path, "run", "stand_still", "--quick", "-c", "stand", "--out", "out", "--workers", "1"
    )
    assert ran.returncode == 0, ran.stderr
    rows = [json.loads(line) for line in (tmp_path / "out" / "stand_still" / "results.jsonl").read_text().splitlines()]
    assert rows and {(r["key"]["experiment"], r["key"]["controller"]) for r in rows} == {("stand_still", "stand")}
    for r in rows:  # standing still on flat ground: no error, no fall, the stance kept
        assert r["error"] is None and r["metrics"]["fallen"] is False and r["metrics"]["stance_kept"] is True
