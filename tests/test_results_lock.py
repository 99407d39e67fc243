"""One writer per results folder: a second writer is refused naming the holder; a dead holder's lock is taken over."""

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pedibench.cli import main
from pedibench.harness.experiment import load_experiment
from pedibench.harness.lock import LOCK_NAME, ResultsLock, ResultsLockedError, holder
from pedibench.harness.results import ResultsTable
from pedibench.harness.sweep import run_experiment

EXP = """
name = "lock_test"
kind = "tracking"
[episode]
duration_s = {duration}
settle_s = 0.2
[targets]
sampler = "box"
low = [0.45, -0.45, -0.35]
high = [0.75, -0.05, -0.15]
n = {n}
[[scenario]]
name = "flat"
"""

HOLD = """
import sys, time
from pedibench.harness.lock import ResultsLock
lock = ResultsLock(sys.argv[1]).acquire()
print("held", flush=True)
sys.stdin.read()  # until the test closes our stdin
lock.release()
"""


def _exp(tmp_path, n=2, duration=0.5) -> Path:
    p = tmp_path / "e.toml"
    p.write_text(EXP.format(n=n, duration=duration))
    return p


def _hold(folder: Path) -> subprocess.Popen:
    """Another process holding ``folder``'s lock until its stdin is closed."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(folder)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "held"
    return proc


def _release(proc: subprocess.Popen) -> None:
    proc.stdin.close()
    proc.wait(timeout=30)


def test_a_second_run_into_the_same_table_is_refused_naming_the_first(tmp_path, capsys):
    """The issue's case: two `pedibench run` at once. Before the lock, both wrote every row (16 rows twice)."""
    exp = _exp(tmp_path, n=6, duration=1.0)
    out = tmp_path / "out"
    first = subprocess.Popen(
        [sys.executable, "-m", "pedibench.cli", "run", str(exp), "--out", str(out), "--workers", "1", "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lock_file = out / "lock_test" / LOCK_NAME
    deadline = time.time() + 60
    while holder(out / "lock_test") is None and first.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert first.poll() is None, first.communicate()  # still running: the lock is held now
    info = json.loads(lock_file.read_text())
    assert info["pid"] == first.pid and info["host"] == socket.gethostname() and "run" in info["argv"]
    code = main(["run", str(exp), "--out", str(out), "--workers", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert err.startswith(f"pedibench: error: {out / 'lock_test'} is being written by pid {first.pid} on ")
    assert socket.gethostname() in err and "one writer per results folder" in err
    _, first_err = first.communicate(timeout=120)
    assert first.returncode == 0, first_err
    keys = [json.dumps(r["key"], sort_keys=True) for r in ResultsTable(out / "lock_test" / "results.jsonl").rows()]
    raw = (out / "lock_test" / "results.jsonl").read_text().splitlines()
    assert len(raw) == len(keys) == len(set(keys)) == 6  # every episode once
    assert not lock_file.exists()  # released: the file goes with its holder


def test_a_lock_left_by_a_dead_holder_is_taken_over_with_a_note(tmp_path, capsys):
    exp = _exp(tmp_path, n=1)
    run_dir = tmp_path / "out" / "lock_test"
    run_dir.mkdir(parents=True)
    dead = {"pid": 4_000_000, "host": "node-7", "since_utc": "2026-01-01T00:00:00Z", "argv": ["pedibench", "run"]}
    (run_dir / LOCK_NAME).write_text(json.dumps(dead))  # killed -9: the file stayed, its flock went with it
    assert holder(run_dir) is None
    code = main(["run", str(exp), "--out", str(tmp_path / "out"), "--workers", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 0
    assert (
        f"pedibench: note: {run_dir}: took over the lock of pid 4000000 on node-7 (since 2026-01-01T00:00:00Z)" in err
    )
    assert len(ResultsTable(run_dir / "results.jsonl")) == 1 and not (run_dir / LOCK_NAME).exists()


def test_reproduce_holds_its_folder(tmp_path, capsys):
    out = tmp_path / "out"
    proc = _hold(out)
    try:
        code = main(["reproduce", "--out", str(out), "-e", "stand_still"])
        err = capsys.readouterr().err
        assert [p.name for p in out.iterdir()] == [LOCK_NAME]  # the holder's: refused before writing anything
    finally:
        _release(proc)
    assert code == 2 and f"is being written by pid {proc.pid}" in err and err.count("\n") == 1
    assert not out.exists()  # the holder made the folder and took it away again


def test_run_experiment_refuses_a_held_table_and_leaves_it_untouched(tmp_path):
    exp = load_experiment(str(_exp(tmp_path, n=1)))
    run_dir = run_experiment(exp, ["stand"], tmp_path / "out", workers=1, progress=False)
    before = (run_dir / "results.jsonl").read_bytes(), (run_dir / "provenance.json").read_bytes()
    proc = _hold(run_dir)
    try:
        with pytest.raises(ResultsLockedError) as exc:
            run_experiment(exp, ["stand"], tmp_path / "out", workers=1, progress=False, rerun=("stand",))
    finally:
        _release(proc)
    assert exc.value.holder["pid"] == proc.pid
    assert ((run_dir / "results.jsonl").read_bytes(), (run_dir / "provenance.json").read_bytes()) == before


def test_the_lock_is_per_open_file_and_a_refused_run_leaves_no_folder(tmp_path):
    folder = tmp_path / "a" / "b"
    with ResultsLock(folder) as lock:
        assert lock.held and holder(folder)["pid"] == os.getpid()
        with pytest.raises(ResultsLockedError, match=f"pid {os.getpid()} on "):
            ResultsLock(folder).acquire()  # a second writer in this process too (flock is per open file)
    assert holder(folder) is None and not (tmp_path / "a").exists()  # the folders it made went with it
    # a run refused before writing (an unknown controller) leaves no folder behind, lock or not
    exp = load_experiment(str(_exp(tmp_path, n=1)))
    with pytest.raises(Exception, match="unknown controller"):
        run_experiment(exp, ["nope"], tmp_path / "o", progress=False)
    assert not (tmp_path / "o").exists()


class _Watching:
    """An executor that runs another one and records, as each result arrives, who holds the run's lock."""

    def __init__(self, inner, run_dir: Path):
        self.inner, self.run_dir, self.seen = inner, run_dir, []
        self.name = inner.name

    def start(self):
        self.inner.start()

    def map_unordered(self, fn, jobs):
        for result in self.inner.map_unordered(fn, jobs):
            self.seen.append((holder(self.run_dir) or {}).get("pid"))
            yield result

    def close(self):
        self.inner.close()


def test_ray_runs_hold_the_lock_in_the_driver(tmp_path):
    pytest.importorskip("ray")
    from pedibench.harness.executors import RayExecutor

    exp = load_experiment(str(_exp(tmp_path, n=2)))
    ex = _Watching(RayExecutor(num_cpus=1), tmp_path / "out" / "lock_test")
    try:
        ex.start()
        run_dir = run_experiment(exp, ["stand"], tmp_path / "out", progress=False, executor=ex)
    finally:
        ex.close()
    assert ex.seen == [os.getpid(), os.getpid()]  # the driver held it while Ray's rows came back
    assert len(ResultsTable(run_dir / "results.jsonl")) == 2 and holder(run_dir) is None
