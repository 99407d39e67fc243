"""Executors (pedibench/harness/executors.py): the local pool and Ray give the same rows; lost workers, killed drivers.

The Ray tests share one local Ray instance with 2 CPUs, started by a module fixture and shut down
at the end of the module.

Rows are compared whole (key, target, params, error, every metric) except the wall-clock metrics
``compute_us_median`` and ``compute_us_p99``: they time the controller calls with ``perf_counter``
and differ between any two runs, on any executor.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pedibench.core.errors import PedibenchError
from pedibench.harness.executors import LocalExecutor, RayExecutor, TasksLostError, make_executor
from pedibench.harness.experiment import load_experiment
from pedibench.harness.results import ResultsTable
from pedibench.harness.sweep import run_experiment

EXP = """
name = "executor_test"
kind = "tracking"
[episode]
duration_s = 1.5
settle_s = 0.5
[targets]
sampler = "box"
low = [0.45, -0.45, -0.35]
high = [0.75, -0.05, -0.15]
n = 5
[[scenario]]
name = "flat"
[[scenario]]
name = "rough"
terrain = "rough"
"""
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # tests (and CI) report nothing anywhere
CONTROLLERS = ["stand", "fixed_base_ik"]  # 2 x 2 x 5 = 20 episodes
WALL_CLOCK = {"compute_us_median", "compute_us_p99"}


def _rows(run_dir: Path) -> list[dict]:
    out = []
    for r in ResultsTable(run_dir / "results.jsonl", read_only=True).rows():
        r = dict(r)
        r["metrics"] = {k: v for k, v in (r["metrics"] or {}).items() if k not in WALL_CLOCK}
        out.append(r)
    return out


@pytest.fixture(scope="module")
def exp_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("exp") / "executor_test.toml"
    p.write_text(EXP)
    return p


@pytest.fixture(scope="module")
def local_reference(exp_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    run_dir = run_experiment(load_experiment(str(exp_path)), CONTROLLERS, out, progress=False, workers=1)
    rows = _rows(run_dir)
    assert len(rows) == 20 and all(r["error"] is None for r in rows)
    return rows


# ------------------------------------------------------------------------------------- local
def test_local_pool_gives_the_serial_rows(exp_path, local_reference, tmp_path):
    run_dir = run_experiment(
        load_experiment(str(exp_path)), CONTROLLERS, tmp_path, progress=False, executor=LocalExecutor(2)
    )
    assert _rows(run_dir) == local_reference


def _square(x):
    return x * x


def test_local_executor_yields_every_result():
    assert sorted(LocalExecutor(2).map_unordered(_square, list(range(7)))) == [x * x for x in range(7)]
    assert list(LocalExecutor(1).map_unordered(_square, [3, 4])) == [9, 16]  # serial keeps the order
    assert list(LocalExecutor(2).map_unordered(_square, [])) == []


def test_executor_choice_errors():
    with pytest.raises(PedibenchError, match="unknown executor"):
        make_executor("dask")
    with pytest.raises(PedibenchError, match="--address only applies"):
        make_executor("local", address="auto")


def test_ray_missing_is_a_one_line_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    with pytest.raises(PedibenchError, match=r"\[ray\] extra"):
        make_executor("ray")


def test_cli_address_without_ray_is_refused(exp_path, tmp_path, capsys):
    from pedibench.cli import main

    rc = main(["run", str(exp_path), "-c", "stand", "--out", str(tmp_path / "o"), "--address", "auto"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0 and "--address only applies" in err
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------------------- ray
@pytest.fixture(scope="module")
def ray_session():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_rows_equal_local_rows(exp_path, local_reference, ray_session, tmp_path):
    ex = RayExecutor()
    run_dir = run_experiment(load_experiment(str(exp_path)), CONTROLLERS, tmp_path, progress=False, executor=ex)
    ex.close()
    assert ray_session.is_initialized()  # a session this executor did not start is left running
    assert _rows(run_dir) == local_reference
    prov = json.loads((run_dir / "provenance.json").read_text())
    assert prov["history"][-1]["executor"] == "ray"


@pytest.mark.heavy  # 13-30 s alone on 2 cores (a Ray driver started, killed, resumed); test_sweep covers SIGKILL resume
def test_killed_ray_driver_resumes_to_the_local_rows(exp_path, local_reference, ray_session, tmp_path):
    address = ray_session.get_runtime_context().gcs_address
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "pedibench.cli", "run", str(exp_path), "--out", str(out), "--no-progress"]
    cmd += [a for c in CONTROLLERS for a in ("-c", c)] + ["--executor", "ray", "--address", address]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    results = out / "executor_test" / "results.jsonl"
    deadline = time.time() + 300  # a loaded 2-core machine can take minutes to start the Ray workers
    while time.time() < deadline and proc.poll() is None:
        if results.exists() and results.read_text().count("\n") >= 3:
            break
        time.sleep(0.02)
    assert proc.poll() is None, f"the driver ended before it could be killed: {proc.stderr.read().decode()[-2000:]}"
    os.killpg(proc.pid, signal.SIGKILL)
    assert results.exists(), "the driver wrote no row before the deadline"
    proc.wait()
    n_before = results.read_text().count("\n")
    assert 3 <= n_before < 20

    ex = RayExecutor()
    run_experiment(load_experiment(str(exp_path)), CONTROLLERS, out, progress=False, executor=ex)
    ex.close()
    lines = results.read_text().splitlines()
    assert len(lines) == 20  # nothing lost, nothing duplicated (a torn last line would have been cut)
    assert _rows(out / "executor_test") == local_reference


def test_a_task_lost_with_its_worker_is_retried(ray_session, tmp_path):
    def die_once(job):  # a closure: Ray ships it by value to the workers
        marker, value = job
        if not os.path.exists(marker):
            open(marker, "w").close()
            os._exit(1)  # the worker process dies mid-task, as if killed
        return value * 10

    jobs = [(str(tmp_path / f"m{i}"), i) for i in range(3)]
    got = sorted(RayExecutor(max_retries=1).map_unordered(die_once, jobs))
    assert got == [0, 10, 20]

    jobs = [(str(tmp_path / f"n{i}"), i) for i in range(2)]
    jobs.append((str(tmp_path / "m0"), 7))  # already marked: succeeds on the first try
    results = []
    with pytest.raises(TasksLostError) as e:
        for r in RayExecutor(max_retries=0).map_unordered(die_once, jobs):
            results.append(r)
    assert e.value.n_lost == 2 and results == [70]  # the others are still delivered before the error


def test_ray_address_that_does_not_answer_fails_before_writing(exp_path, tmp_path):
    """A fresh interpreter (no Ray session yet) pointed at a closed port: one line, exit 2, nothing written."""
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "pedibench.cli", "run", str(exp_path), "-c", "stand", "--out", str(out)]
    cmd += ["--executor", "ray", "--address", "127.0.0.1:9"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "pedibench: error: --executor ray: could not start or join Ray at 127.0.0.1:9" in r.stderr
    assert not out.exists()


def test_a_worker_rebuilds_a_stale_controller_and_refuses_another_file(monkeypatch):
    """Ray workers outlive a run: their cached controller must be the run's (checked by fingerprint)."""
    from pedibench.harness import sweep

    class Fake:
        def __init__(self, fp):
            self.fingerprint = fp

    on_disk = {"fp": "sha256:aaa"}
    built = []
    monkeypatch.setattr(sweep, "_CONTROLLERS", {})
    monkeypatch.setattr(
        sweep, "make_controller", lambda name, robot: built.append(on_disk["fp"]) or Fake(on_disk["fp"])
    )
    first = sweep._controller("learned", "anymal_c", "sha256:aaa")
    assert sweep._controller("learned", "anymal_c", "sha256:aaa") is first and built == ["sha256:aaa"]
    on_disk["fp"] = "sha256:bbb"  # the next run's driver saw a retrained policy
    assert sweep._controller("learned", "anymal_c", "sha256:bbb").fingerprint == "sha256:bbb"
    assert built == ["sha256:aaa", "sha256:bbb"]
    with pytest.raises(PedibenchError, match="every machine needs the same policy files"):
        sweep._controller("learned", "anymal_c", "sha256:ccc")  # this machine's file is not the driver's
