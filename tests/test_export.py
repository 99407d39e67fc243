"""Tidy exports (pedibench/report/export.py): every format gives back exactly the rows of results.jsonl."""

import csv
import json
import math
from pathlib import Path

import pytest

from pedibench.cli import main
from pedibench.core.errors import PedibenchError
from pedibench.harness.results import KEY_FIELDS, ResultsTable
from pedibench.report.export import export, load_results, tidy_rows

ROOT = Path(__file__).resolve().parent.parent
# Two committed runs: payload has scenario params (payload_kg) and nested info counts;
# stand_still has no targets (target None) and the stand controller's metrics.
RUNS = ("payload", "stand_still")


@pytest.fixture(scope="module")
def results_tree(tmp_path_factory):
    """A copy of two committed runs, plus one failed row (an episode that raised) in a third."""
    root = tmp_path_factory.mktemp("tree")
    for name in RUNS:
        (root / name).mkdir()
        (root / name / "results.jsonl").write_bytes((ROOT / "results" / name / "results.jsonl").read_bytes())
    failed = root / "nested" / "crashy"
    failed.mkdir(parents=True)
    (failed / "results.jsonl").write_text(
        json.dumps(
            {
                "key": {"experiment": "crashy", "controller": "x", "scenario": "flat", "episode": 0, "seed": 3},
                "metrics": None,
                "target": [0.5, -0.2, -0.3],
                "params": {"force_n": 44.0, "direction": "+x"},
                "error": "QPFailure: infeasible",
                "traceback": "...",
            }
        )
        + "\n"
    )
    return root


def _expected(root: Path) -> list[dict]:
    rows = []
    for f in sorted(root.glob("**/results.jsonl")):
        rows.extend(ResultsTable(f, read_only=True).rows())
    return rows


def _as_written(v, kind):
    """A list metric (a thinned series such as ``friction_mu_series``) is one JSON text cell."""
    return json.loads(v) if kind is list and isinstance(v, str) else v


def _check_row(tidy: dict, row: dict, read=_as_written) -> None:
    """``tidy`` (as read back through ``read``) holds exactly the values of the results.jsonl ``row``."""
    for f in KEY_FIELDS:
        assert read(tidy[f], type(row["key"][f])) == row["key"][f]
    assert read(tidy["error"], str) == row["error"]
    for i, c in enumerate(("target_x_m", "target_y_m", "target_z_m")):
        assert read(tidy[c], float) == (None if row["target"] is None else row["target"][i])
    for k, v in row["params"].items():
        assert read(tidy[f"param.{k}"], type(v)) == v
    metrics = row["metrics"] or {}
    flat = {}
    for k, v in metrics.items():
        if isinstance(v, dict):
            flat.update({f"{k}.{s}": x for s, x in v.items()})
        else:
            flat[k] = v
    for k, v in flat.items():
        assert read(tidy[k], type(v)) == v, (k, tidy[k], v)
    # the committed tables are ANYmal C's (their provenance names no other robot)
    assert read(tidy["robot"], str) == "anymal_c"
    # every other metric column is empty for this row
    others = [c for c in tidy if c not in flat and c not in row["key"] and not c.startswith(("param.", "target_"))]
    assert all(read(tidy[c], float) is None for c in others if c not in ("error", "robot"))


def test_tidy_rows_cover_every_row_and_metric(results_tree):
    columns, rows = tidy_rows(results_tree)
    expected = _expected(results_tree)
    n_committed = sum((ROOT / "results" / r / "results.jsonl").read_text().count("\n") for r in RUNS)
    assert len(rows) == len(expected) == n_committed + 1
    assert columns[:9] == [*KEY_FIELDS, "error", "target_x_m", "target_y_m", "target_z_m"]
    assert "param.payload_kg" in columns and "info_counts.in_transition" in columns and "series" not in columns
    for t, r in zip(rows, expected, strict=True):
        _check_row(t, r)


def _csv_read(v, kind):
    if v == "":
        return None
    if kind is list:
        return _as_written(v, kind)
    if kind is bool:
        return {"True": True, "False": False}[v]
    if kind is int:
        return int(v)
    if kind is float:
        return float(v)
    return v


def test_csv_reads_back_bit_for_bit(results_tree, tmp_path):
    path, n = export(results_tree, tmp_path / "all.csv")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    expected = _expected(results_tree)
    assert n == len(rows) == len(expected)
    for t, r in zip(rows, expected, strict=True):
        _check_row(t, r, _csv_read)


def test_jsonl_reads_back(results_tree, tmp_path):
    path, n = export(results_tree, tmp_path / "all.out", fmt="jsonl")
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    assert n == len(rows)
    for t, r in zip(rows, _expected(results_tree), strict=True):
        _check_row(t, r)


def _pandas_read(v, kind):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
    if kind is list:
        return _as_written(v, kind)
    if kind is bool:
        return bool(v)
    if kind is int:
        return int(v)
    return v


def test_parquet_and_load_results_give_the_same_frame(results_tree, tmp_path):
    pd = pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    path, n = export(results_tree, tmp_path / "all.parquet")
    df = pd.read_parquet(path)
    frame = load_results(results_tree)
    assert len(df) == len(frame) == n
    assert list(df.columns) == list(frame.columns)
    for t, r in zip(df.to_dict("records"), _expected(results_tree), strict=True):
        _check_row(t, r, _pandas_read)
    # one experiment folder on its own works too, and is one slice of the tree
    one = load_results(results_tree / "payload")
    assert len(one) == int((frame["experiment"] == "payload").sum())


def test_cli_export_and_its_errors(results_tree, tmp_path, capsys):
    assert main(["export", str(results_tree / "payload"), "--out", str(tmp_path / "p.csv")]) == 0
    assert "rows" in capsys.readouterr().out
    n_rows = (tmp_path / "p.csv").read_text().count("\n") - 1
    assert n_rows == len(ResultsTable(results_tree / "payload" / "results.jsonl", read_only=True))
    assert main(["export", str(results_tree), "--out", str(tmp_path / "p.xlsx")]) == 2
    assert "valid: csv, parquet, jsonl" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "nothing"), "--out", str(tmp_path / "q.csv")]) == 2
    assert not (tmp_path / "q.csv").exists()
    with pytest.raises(PedibenchError, match="no results.jsonl"):
        tidy_rows(tmp_path)


def test_parquet_without_the_extra_is_a_one_line_error(results_tree, tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pandas", None)  # `import pandas` now raises ImportError
    with pytest.raises(PedibenchError, match=r"\[export\] extra"):
        export(results_tree, tmp_path / "x.parquet")
    with pytest.raises(PedibenchError, match=r"\[export\] extra"):
        load_results(results_tree)
    assert not (tmp_path / "x.parquet").exists()
    assert export(results_tree, tmp_path / "x.csv")[1] > 0  # csv needs no extra
