"""Append-only, resumable results tables and their provenance.

A table is a JSON-lines file: one row per finished episode, keyed by
(experiment, controller, scenario, episode, seed). Rows are written whole
and fsync'ed as they arrive, so a killed sweep loses at most the episode in
flight; a torn last line (kill mid-write) is cut off when the table is
reopened. Summaries and provenance are written atomically (temp + rename).
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from pedibench.core.errors import PedibenchError

KEY_FIELDS = ("experiment", "controller", "scenario", "episode", "seed")


@dataclass(frozen=True, order=True)
class RowKey:
    experiment: str
    controller: str
    scenario: str
    episode: int
    seed: int

    def as_dict(self) -> dict:
        return {f: getattr(self, f) for f in KEY_FIELDS}

    @classmethod
    def from_dict(cls, d: dict) -> RowKey:
        return cls(*(d[f] for f in KEY_FIELDS))


def _json_default(x):
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x)}")


def _clean(x):
    """NaN/inf are not JSON: store them as null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


def dumps(obj) -> str:
    return json.dumps(_clean(json.loads(json.dumps(obj, default=_json_default))), sort_keys=True)


class ResultsTable:
    """Rows of one experiment run directory (``results.jsonl``)."""

    def __init__(self, path: str | Path, read_only: bool = False):
        self.path = Path(path)
        self.read_only = read_only
        if not read_only:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rows: dict[RowKey, dict] = {}
        self._load()

    def _load(self) -> None:
        if not self.path.exists():
            return
        raw = self.path.read_bytes()
        good_end = 0
        pos = 0
        for line in raw.splitlines(keepends=True):
            pos += len(line)
            if not line.endswith(b"\n"):
                break  # torn final write
            try:
                row = json.loads(line)
                key = RowKey.from_dict(row["key"])
            except (json.JSONDecodeError, KeyError, TypeError):
                break
            self._rows[key] = row
            good_end = pos
        if good_end != len(raw) and not self.read_only:
            if raw[good_end:].count(b"\n") > 1:  # damage before the last line is not a torn write
                raise PedibenchError(f"{self.path}: unreadable row at byte {good_end} followed by more rows")
            with open(self.path, "r+b") as f:
                f.truncate(good_end)

    def has(self, key: RowKey) -> bool:
        return key in self._rows

    def append(self, key: RowKey, values: dict) -> None:
        if self.read_only:
            raise PedibenchError(f"{self.path} was opened read-only")
        if key in self._rows:
            raise ValueError(f"duplicate row {key}")
        row = {"key": key.as_dict(), **values}
        line = dumps(row) + "\n"
        _append_whole(self.path, line.encode("utf-8"), len(self._rows))
        self._rows[key] = json.loads(line)

    def rows(self) -> Iterator[dict]:
        for key in sorted(self._rows):
            yield self._rows[key]

    def drop_controllers(self, names: set[str]) -> int:
        """Remove every row of these controllers (one atomic rewrite); returns how many went."""
        if self.read_only:
            raise PedibenchError(f"{self.path} was opened read-only")
        gone = [k for k in self._rows if k.controller in names]
        if gone:
            for k in gone:
                del self._rows[k]
            atomic_write_text(self.path, "".join(dumps(self._rows[k]) + "\n" for k in sorted(self._rows)))
        return len(gone)

    def __len__(self) -> int:
        return len(self._rows)


class ResultsWriteError(PedibenchError, OSError):
    """A results file that could not be written (disk full, read-only folder, no permission); ``path``, ``reason``.

    What was on disk before stays whole: a table keeps its complete rows (a partial one is cut off again), a
    file written atomically keeps its previous version, so the same command resumes once there is room."""

    def __init__(self, path: str | Path, exc: OSError, kept: str):
        self.path = str(path)
        self.reason = exc.strerror or str(exc)
        super().__init__(exc.errno, f"cannot write {path}: {self.reason}; {kept}")

    def __str__(self) -> str:  # OSError would print "[Errno N] ..." otherwise
        return self.args[1]


def _append_whole(path: Path, data: bytes, n_rows: int) -> None:
    """Append ``data`` (one row) and fsync it; if that fails, cut the file back so it ends on a whole row."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    except OSError as exc:
        raise ResultsWriteError(path, exc, f"the table keeps its {n_rows} rows") from None
    try:
        start = os.lseek(fd, 0, os.SEEK_END)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        except OSError as exc:
            try:
                os.ftruncate(fd, start)  # needs no space; if even this fails, reopening cuts the torn row
            except OSError:
                pass
            raise ResultsWriteError(
                path, exc, f"the table keeps its {n_rows} whole rows: make room and rerun the same command to resume"
            ) from None
    finally:
        os.close(fd)


def atomic_write_text(path: str | Path, text: str) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        raise ResultsWriteError(path, exc, "its previous version, if any, is kept") from None


def atomic_write_json(path: str | Path, obj) -> None:
    atomic_write_text(path, json.dumps(_clean(json.loads(dumps(obj))), indent=2, sort_keys=True) + "\n")


def provenance(config: dict) -> dict:
    """Git commit, package versions, platform and the resolved config of a run."""
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5
        ).stdout.strip()
        dirty = bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
                cwd=root,
                capture_output=True,
                text=True,
                timeout=5,
            ).stdout.strip()
        )
    except (OSError, subprocess.SubprocessError):
        commit, dirty = "unknown", False
    versions: dict[str, str | None] = {}
    for pkg in ("pedibench", "mujoco", "pin", "placo", "qpsolvers", "osqp", "numpy", "example-robot-data"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    return {
        "git_commit": commit,
        "git_dirty": dirty,
        "versions": versions,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "argv": sys.argv,
        "config": config,
    }
