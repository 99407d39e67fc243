"""Doc tables between markers, generated from summary.json files (pedibench.report.doc_tables)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pedibench.core.errors import PedibenchError, UnknownNameError
from pedibench.report import doc_tables as D

ROOT = Path(__file__).resolve().parents[1]


def _summary(path: Path, kind: str, controllers: dict) -> None:
    path.mkdir(parents=True)
    (path / "summary.json").write_text(
        json.dumps({"kind": kind, "headline_terrain": "flat", "controllers": controllers})
    )


@pytest.fixture
def results(tmp_path) -> Path:
    res = tmp_path / "results"
    _summary(
        res / "far_range_tracking",
        "tracking",
        {
            "a": {
                "mean_error_m": 0.25,
                "mean_error_m_ci95": [0.2, 0.3],
                "fall_rate": 0.1,
                "fall_rate_ci95": [0.05, 0.2],
                "by_terrain": {"rough": {"mean_error_m": 0.5, "fall_rate": 0.25}},
            },
            "b": {"mean_error_m": 0.03125, "fall_rate": 0.0},
            "stand": {"mean_error_m": 1.0, "fall_rate": 0.0},
        },
    )
    _summary(res / "door_push", "scene", {"a": {"success_rate": 1.0}, "b": {"success_rate": 0.6}})
    _summary(res / "box_push", "scene", {"b": {"success_rate": 0.5, "success_rate_ci95": [0.2, 0.8]}})
    return res


def test_a_summary_table_has_the_summaries_numbers(results):
    assert D.render("summary:far_range_tracking:mean_error_m,fall_rate", results) == (
        "| controller | mean_error_m | fall_rate |\n"
        "|---|---|---|\n"
        "| a | 0.2500 [0.2000–0.3000] | 0.10 [0.05–0.20] |\n"
        "| b | 0.0312 | 0.00 |"
    )
    rough = D.render("summary:far_range_tracking@rough:mean_error_m", results)
    assert rough.splitlines()[2:] == ["| a | 0.5000 |", "| b | – |"]


def test_the_scenes_table_has_every_scene_and_every_controller(results):
    assert D.render("scenes", results).splitlines() == [
        "| controller | box_push | door_push |",
        "|---|---|---|",
        "| a | – | 1.00 |",
        "| b | 0.50 [0.20–0.80] | 0.60 |",
    ]


def test_fill_rewrites_only_between_the_markers_and_is_idempotent(results):
    text = (
        "# Title\nintro\n\n<!-- pedibench:table scenes -->\n| stale | table |\n|---|---|\n"
        "<!-- /pedibench:table -->\n\nafter\n"
    )
    new = D.fill(text, results)
    assert new.startswith("# Title\nintro\n\n<!-- pedibench:table scenes -->\n| controller | box_push | door_push |")
    assert new.endswith("| b | 0.50 [0.20–0.80] | 0.60 |\n<!-- /pedibench:table -->\n\nafter\n")
    assert "stale" not in new
    assert D.fill(new, results) == new


def test_update_and_check_docs(results, tmp_path):
    (tmp_path / "docs").mkdir()
    readme, page = tmp_path / "README.md", tmp_path / "docs" / "scenes.md"
    readme.write_text("no tables here\n")
    page.write_text("x\n<!-- pedibench:table summary:door_push:success_rate -->\nold\n<!-- /pedibench:table -->\n")
    assert D.marked_tables(tmp_path) == [(page, "summary:door_push:success_rate")]
    assert len(D.check_docs(tmp_path, results)) == 1
    assert D.update_docs(tmp_path, results) == [page]
    assert D.check_docs(tmp_path, results) == []
    assert readme.read_text() == "no tables here\n"
    assert "| b | 0.60 |" in page.read_text()


def test_bad_markers_and_names_are_one_line_errors(results):
    with pytest.raises(UnknownNameError, match="headline"):
        D.render("no_such_table", results)
    with pytest.raises(PedibenchError, match="no closing"):
        D.fill("<!-- pedibench:table scenes -->\n| x |\n", results, "page.md")
    with pytest.raises(PedibenchError, match="summary:EXPERIMENT"):
        D.render("summary:far_range_tracking", results)
    with pytest.raises(PedibenchError, match="no .*summary.json"):
        D.render("summary:missing:mean_error_m", results)


def test_summary_only_rewrites_the_tables_beside_the_results(tmp_path):
    """The CLI hook: `reproduce --summary-only --out DIR` rewrites DIR/../README.md's marked tables."""
    import shutil

    from pedibench.cli import main

    res = tmp_path / "results"
    shutil.copytree(ROOT / "results" / "box_push", res / "box_push")
    readme = tmp_path / "README.md"
    marker = "<!-- pedibench:table summary:box_push:success_rate -->"
    readme.write_text(f"{marker}\n| stale |\n{D.END}\n")
    assert main(["reproduce", "--summary-only", "--out", str(res)]) == 0
    rate = json.loads((res / "box_push" / "summary.json").read_text())["controllers"]["wbc_qp"]["success_rate"]
    text = readme.read_text()
    assert text.startswith(f"{marker}\n| controller | success_rate |\n") and text.endswith(f"\n{D.END}\n")
    assert f"| wbc_qp | {rate:.2f}" in text and "stale" not in text


def test_the_committed_docs_match_the_committed_results():
    """Every marked table in README.md and docs/*.md is what results/ gives."""
    if not D.marked_tables(ROOT):
        pytest.skip("no marked table in README.md or docs/*.md yet")
    assert D.check_docs(ROOT, ROOT / "results") == []


def test_the_headline_puts_each_controllers_realistic_row_under_its_ideal_one(tmp_path):
    res = tmp_path / "results"
    keys: dict[str, list[str]] = {}
    for c in D.HEADLINE:
        keys.setdefault(c.experiment, []).append(c.key)
    for exp, ks in keys.items():
        rows = {"a": dict.fromkeys(ks, 0.5), "b": dict.fromkeys(ks, 0.25), "b:variant": dict.fromkeys(ks, 0.1)}
        _summary(res / exp, "tracking", rows)
        _summary(res / f"{exp}.realistic", "tracking", {"a": dict.fromkeys(ks, 0.75)})
    lines = D.render("headline", res).splitlines()
    assert lines[0].startswith("| controller | profile | close-range mean error [m] |")
    assert [line.split(" | ")[:3] for line in lines[2:]] == [
        ["| a", "ideal", "0.5000"],
        ["| a", "realistic", "0.7500"],
        ["| b", "ideal", "0.2500"],
        ["| b", "realistic", "–"],
        ["| paper (learned, ANYmal D)", "simulation", "0.037"],  # the paper's figures close the table
    ]
    assert lines[-1].count(" | ") == len(D.HEADLINE) + 1  # a cell for every column, "–" where it gives none
