"""A full disk or a read-only folder: one-line error, the table keeps whole rows only, and the rerun resumes."""

import errno
import json
import os

import pytest

from pedibench.cli import main
from pedibench.harness import results as results_mod
from pedibench.harness.experiment import load_experiment
from pedibench.harness.results import ResultsTable, ResultsWriteError, atomic_write_json
from pedibench.harness.sweep import run_experiment

EXP = """
name = "disk_test"
kind = "tracking"
[episode]
duration_s = 0.6
settle_s = 0.2
[targets]
sampler = "box"
low = [0.45, -0.45, -0.35]
high = [0.75, -0.05, -0.15]
n = 4
[[scenario]]
name = "flat"
"""
VOLATILE = {"compute_us_median", "compute_us_p99"}  # timings differ between runs; nothing else may


def _path_of(fd: int) -> str:
    return os.readlink(f"/proc/self/fd/{fd}")


@pytest.fixture
def disk_fills_after(monkeypatch):
    """``disk_fills_after(k)``: the k+1-th row written to any results.jsonl gets half its bytes out, then ENOSPC."""

    def arm(k: int):
        real_write = os.write
        state = {"rows": 0}

        def write(fd, data):
            if not _path_of(fd).endswith("results.jsonl"):
                return real_write(fd, data)
            if state["rows"] >= k:
                real_write(fd, bytes(data[: len(data) // 2]))  # a partial write reaches the disk first
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            state["rows"] += 1
            return real_write(fd, data)

        monkeypatch.setattr(results_mod.os, "write", write)
        return monkeypatch

    return arm


def _rows(path) -> list[dict]:
    out = []
    for r in ResultsTable(path, read_only=True).rows():
        r = dict(r, metrics={k: v for k, v in r["metrics"].items() if k not in VOLATILE})
        out.append(r)
    return out


def test_a_full_disk_leaves_whole_rows_and_the_rerun_resumes(tmp_path, capsys, disk_fills_after):
    exp_path = tmp_path / "e.toml"
    exp_path.write_text(EXP)
    reference = run_experiment(load_experiment(str(exp_path)), ["stand"], tmp_path / "ref", workers=1, progress=False)
    out = tmp_path / "out"
    patch = disk_fills_after(2)
    code = main(["run", str(exp_path), "--out", str(out), "--workers", "1", "--no-progress"])
    err = capsys.readouterr().err
    patch.undo()
    table = out / "disk_test" / "results.jsonl"
    assert code == 2 and err.count("\n") == 1
    assert err.startswith(f"pedibench: error: cannot write {table}: No space left on device; the table keeps its 2")
    raw = table.read_bytes()
    assert raw.endswith(b"\n") and len(raw.splitlines()) == 2  # the half row was cut off again
    assert all(json.loads(line)["metrics"] for line in raw.splitlines())
    assert not (out / "disk_test" / ".pedibench.lock").exists()  # released on the way out
    code = main(["run", str(exp_path), "--out", str(out), "--workers", "1", "--no-progress"])
    assert code == 0
    assert _rows(table) == _rows(reference / "results.jsonl")  # resumed: the same 4 rows as a run that never stopped


def test_a_torn_row_left_when_even_the_cut_fails_is_cut_on_reopening(tmp_path, monkeypatch):
    t = ResultsTable(tmp_path / "results.jsonl")
    from pedibench.harness.results import RowKey

    t.append(RowKey("e", "c", "s", 0, 0), {"metrics": {"x": 1}})
    real_write = os.write

    def half(fd, data):
        real_write(fd, bytes(data[:7]))
        raise OSError(errno.ENOSPC, "No space left on device")

    def no_truncate(fd, n):
        raise OSError(errno.EIO, "I/O error")

    monkeypatch.setattr(results_mod.os, "write", half)
    monkeypatch.setattr(results_mod.os, "ftruncate", no_truncate)
    with pytest.raises(ResultsWriteError, match="keeps its 1 whole rows"):
        t.append(RowKey("e", "c", "s", 1, 0), {"metrics": {"x": 2}})
    monkeypatch.undo()
    assert not (tmp_path / "results.jsonl").read_bytes().endswith(b"\n")  # torn on disk
    again = ResultsTable(tmp_path / "results.jsonl")  # a rerun opens it: the torn row goes
    assert len(again) == 1 and (tmp_path / "results.jsonl").read_bytes().endswith(b"}\n")


def test_an_atomic_write_that_fails_keeps_the_old_file_and_no_temp(tmp_path, monkeypatch):
    p = tmp_path / "provenance.json"
    atomic_write_json(p, {"v": 1})
    real_fsync = os.fsync

    def full(fd):
        if ".tmp" in _path_of(fd):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_fsync(fd)

    monkeypatch.setattr(results_mod.os, "fsync", full)
    with pytest.raises(ResultsWriteError, match=f"cannot write {p}: No space left on device"):
        atomic_write_json(p, {"v": 2})
    assert json.loads(p.read_text()) == {"v": 1} and sorted(x.name for x in tmp_path.iterdir()) == [p.name]


def test_a_read_only_output_folder_is_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
    exp_path = tmp_path / "e.toml"
    exp_path.write_text(EXP)
    out = tmp_path / "ro"
    out.mkdir()
    real_open = os.open

    def read_only(path, flags, *a, **k):  # chmod is no guard when the tests run as root: refuse as EROFS does
        if str(path).startswith(str(out)) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real_open(path, flags, *a, **k)

    monkeypatch.setattr(os, "open", read_only)
    code = main(["run", str(exp_path), "--out", str(out), "--workers", "1", "--no-progress"])
    err = capsys.readouterr().err
    monkeypatch.undo()
    assert code == 2 and err == f"pedibench: error: cannot write to {out / 'disk_test'}: Read-only file system\n"
    assert not (out / "disk_test").exists()
