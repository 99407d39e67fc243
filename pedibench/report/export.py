"""Tidy exports: every episode of a results folder as one flat row, for pandas, polars or a spreadsheet.

One row per episode (per ``results.jsonl`` row), columns in this order:

- the key: ``experiment``, ``controller``, ``scenario``, ``episode``, ``seed``;
- ``error``: the exception text of an episode that raised (its metrics are then empty), else empty;
- ``target_x_m``, ``target_y_m``, ``target_z_m``: the foot target (m, control frame), empty when the
  experiment has none;
- ``robot``: the robot the run folder's episodes ran on (its provenance; ``run --robot``), so that a
  tree holding several robots' tables (``results/`` and ``results/go2/``) stays apart;
- ``param.NAME``: the scenario's parameters (e.g. ``param.force_n``, ``param.direction``);
- every metric under its own name (``final_error_m``, ``fallen``, ...); a nested metric becomes
  ``NAME.SUB`` (``info_counts.in_transition``). A value an episode did not report (e.g. an info count
  that never occurred) is left empty, not 0.

Stored time series (``series``) and tracebacks are not exported: they are not one value per episode.
``csv`` and ``jsonl`` need only the standard library; ``parquet`` and ``load_results`` (a
``pandas.DataFrame``) need the ``[export]`` extra (pandas, pyarrow).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from pedibench.core.errors import PedibenchError
from pedibench.harness.results import KEY_FIELDS, ResultsTable, atomic_write_text
from pedibench.robots.spec import DEFAULT_ROBOT

FORMATS = ("csv", "parquet", "jsonl")
TARGET_COLUMNS = ("target_x_m", "target_y_m", "target_z_m")
EXPORT_EXTRA_HINT = "pip install -c constraints.txt -e '.[export]'"


def results_files(root: str | Path) -> list[Path]:
    """The ``results.jsonl`` of one run folder, or of every run folder below ``root`` (sorted)."""
    root = Path(root)
    if (root / "results.jsonl").exists():
        return [root / "results.jsonl"]
    if not root.is_dir():
        raise PedibenchError(f"{root}: no such folder")
    files = sorted(root.glob("**/results.jsonl"))
    if not files:
        raise PedibenchError(f"no results.jsonl found under {root}")
    return files


def _flatten(prefix: str, d: dict, out: dict[str, Any]) -> None:
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            _flatten(f"{name}.", v, out)
        elif isinstance(v, list):
            out[name] = json.dumps(v)  # not one value (e.g. friction_mu_series): one JSON text cell
        else:
            out[name] = v


def tidy_row(row: dict) -> dict[str, Any]:
    """One ``results.jsonl`` row as a flat dict (see the module docstring for the columns)."""
    out: dict[str, Any] = {f: row["key"][f] for f in KEY_FIELDS}
    out["error"] = row.get("error")
    target = row.get("target")
    for i, c in enumerate(TARGET_COLUMNS):
        out[c] = None if target is None else target[i]
    _flatten("param.", row.get("params") or {}, out)
    _flatten("", row.get("metrics") or {}, out)
    return out


def run_robot(results_file: Path) -> str:
    """The robot a run folder's rows are for: its provenance's experiment definition says (default robot if not)."""
    p = results_file.parent / "provenance.json"
    if not p.exists():
        return DEFAULT_ROBOT
    exp = (json.loads(p.read_text(encoding="utf-8")).get("config") or {}).get("experiment") or {}
    return str(exp.get("robot", DEFAULT_ROBOT))


def tidy_rows(root: str | Path) -> tuple[list[str], list[dict[str, Any]]]:
    """(columns, rows) of every episode under ``root``; rows in table order, run folders sorted by path."""
    rows = [
        {**tidy_row(r), "robot": run_robot(f)}
        for f in results_files(root)
        for r in ResultsTable(f, read_only=True).rows()
    ]
    fixed = [*KEY_FIELDS, "error", *TARGET_COLUMNS, "robot"]
    seen: dict[str, None] = {}
    for r in rows:
        for k in r:
            seen.setdefault(k, None)
    params = sorted(k for k in seen if k.startswith("param."))
    metrics = sorted(k for k in seen if k not in fixed and not k.startswith("param."))
    return [*fixed, *params, *metrics], rows


def _csv_value(v: Any) -> Any:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return v  # floats are written with repr(): they read back bit for bit


def write_csv(columns: list[str], rows: Iterable[dict], path: Path) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: _csv_value(r.get(c)) for c in columns})
    atomic_write_text(path, buf.getvalue())


def write_jsonl(columns: list[str], rows: Iterable[dict], path: Path) -> None:
    atomic_write_text(path, "".join(json.dumps({c: r.get(c) for c in columns}) + "\n" for r in rows))


def _pandas():
    try:
        import pandas as pd
    except ImportError as exc:
        raise PedibenchError(f"parquet and load_results need the [export] extra ({EXPORT_EXTRA_HINT}): {exc}") from None
    return pd


def load_results(root: str | Path):
    """Every episode under ``root`` as a ``pandas.DataFrame``, one row each (columns: module docstring).

    Missing values are ``None``/NaN; boolean metrics with a missing value are ``object`` columns.
    """
    pd = _pandas()
    columns, rows = tidy_rows(root)
    return pd.DataFrame.from_records([[r.get(c) for c in columns] for r in rows], columns=columns)


def export(root: str | Path, out: str | Path, fmt: str | None = None) -> tuple[Path, int]:
    """Write the tidy table of ``root`` to ``out`` as csv, parquet or jsonl; returns (path, number of rows).

    ``fmt`` defaults to ``out``'s suffix. Nothing is written if the format is unknown or an extra is missing.
    """
    out = Path(out)
    fmt = fmt or out.suffix.lstrip(".").lower()
    if fmt not in FORMATS:
        raise PedibenchError(f"export format {fmt!r} (from --format or --out's suffix): valid: {', '.join(FORMATS)}")
    if out.is_dir():
        raise PedibenchError(f"--out {out}: is a folder, give a file name")
    if fmt == "parquet":
        pd = _pandas()
        try:
            import pyarrow  # noqa: F401
        except ImportError as exc:
            raise PedibenchError(f"parquet needs the [export] extra ({EXPORT_EXTRA_HINT}): {exc}") from None
    columns, rows = tidy_rows(root)
    if fmt == "csv":
        write_csv(columns, rows, out)
    elif fmt == "jsonl":
        write_jsonl(columns, rows, out)
    else:
        df = pd.DataFrame.from_records([[r.get(c) for c in columns] for r in rows], columns=columns)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.tmp")
        df.to_parquet(tmp, index=False)
        tmp.replace(out)
    return out, len(rows)
