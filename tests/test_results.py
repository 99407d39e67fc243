import json

import pytest

from pedibench.harness.results import ResultsTable, RowKey, atomic_write_json, provenance


def _key(i):
    return RowKey("exp", "ctrl", "flat", i, 0)


def test_append_has_and_reload(tmp_path):
    t = ResultsTable(tmp_path / "r.jsonl")
    t.append(_key(0), {"metrics": {"x": 1.0}})
    t.append(_key(1), {"metrics": {"x": float("nan")}})
    assert t.has(_key(0)) and not t.has(_key(2))
    t2 = ResultsTable(tmp_path / "r.jsonl")
    assert len(t2) == 2
    rows = list(t2.rows())
    assert rows[1]["metrics"]["x"] is None  # NaN stored as null, the file stays valid JSON
    with pytest.raises(ValueError, match="duplicate"):
        t2.append(_key(0), {})


def test_torn_last_line_is_cut_on_reopen(tmp_path):
    p = tmp_path / "r.jsonl"
    t = ResultsTable(p)
    t.append(_key(0), {"metrics": {}})
    good = p.read_bytes()
    with open(p, "ab") as f:
        f.write(b'{"key": {"experiment": "exp", "contr')  # killed mid-write
    t2 = ResultsTable(p)
    assert len(t2) == 1 and p.read_bytes() == good
    t2.append(_key(1), {"metrics": {}})
    assert [r["key"]["episode"] for r in ResultsTable(p).rows()] == [0, 1]


def test_atomic_json_and_provenance(tmp_path):
    p = tmp_path / "a" / "s.json"
    atomic_write_json(p, {"v": float("inf"), "ok": 1})
    assert json.loads(p.read_text()) == {"v": None, "ok": 1}
    assert not list(p.parent.glob(".*tmp*"))
    prov = provenance({"a": 1})
    assert prov["config"] == {"a": 1} and prov["versions"]["mujoco"] and len(prov["git_commit"]) >= 7


def test_read_only_never_truncates_and_mid_file_damage_is_an_error(tmp_path):
    from pedibench.core.errors import PedibenchError

    p = tmp_path / "r.jsonl"
    t = ResultsTable(p)
    t.append(_key(0), {"metrics": {}})
    with open(p, "ab") as f:
        f.write(b'{"torn')
    before = p.read_bytes()
    assert len(ResultsTable(p, read_only=True)) == 1 and p.read_bytes() == before
    with pytest.raises(PedibenchError, match="read-only"):
        ResultsTable(p, read_only=True).append(_key(1), {})
    with open(p, "ab") as f:
        f.write(b"\n" + (p.read_bytes().splitlines(keepends=True)[0]))
    with pytest.raises(PedibenchError, match="followed by more rows"):
        ResultsTable(p)
