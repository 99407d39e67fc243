"""The headline experiments under both profiles: EXPERIMENT/ and EXPERIMENT.realistic/ side by side in
SUMMARY.md, the overview and --summary-only (pedibench.reproduce)."""

import json
import tomllib

import pytest

from pedibench.fidelity.profile import load_profile
from pedibench.harness.experiment import EXPERIMENTS_DIR, parse_experiment
from pedibench.harness.sweep import run_experiment
from pedibench.report.figures.overview import draw_overview, load_runs
from pedibench.report.summary import write_summary
from pedibench.reproduce import BOTH_PROFILES, rebuild_summary, summary_markdown, table_dirs


def _tiny(name: str):
    raw = tomllib.loads((EXPERIMENTS_DIR / f"{name}.toml").read_text())
    raw["episode"]["duration_s"] = 0.4
    raw["episode"]["settle_s"] = 0.1
    raw["targets"]["n"] = 1
    if "sweep" in raw:
        raw["sweep"]["values"] = raw["sweep"]["values"][:2]
    raw.pop("quick", None)
    return parse_experiment(raw, f"{name}.toml")


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    out = tmp_path_factory.mktemp("both")
    exp = _tiny("payload")
    for profile, name in ((None, None), (load_profile("realistic"), "payload.realistic")):
        run_dir = run_experiment(exp, ["fixed_base_ik"], out, workers=1, progress=False, profile=profile, run_name=name)
        write_summary(run_dir)
    return out


def test_the_headline_experiments_run_under_both_profiles():
    assert {"close_range_tracking", "far_range_tracking", "step_response", "base_disturbance", "payload"} <= set(
        BOTH_PROFILES
    )
    assert "sim_to_real" in BOTH_PROFILES and "teleop_tracking" in BOTH_PROFILES


def test_summary_gives_each_row_its_realistic_twin(both):
    assert [d.name for d in table_dirs(both)] == ["payload", "payload.realistic"]
    md = summary_markdown(both, quick=True, wall_s=1.0, timings={}, other="realistic")
    rows = [line for line in md.splitlines() if line.startswith("| payload: mean error")]
    assert len(rows) == 2 and "· realistic" in rows[1] and "· realistic" not in rows[0]
    assert "EXPERIMENT.realistic/" in md
    plain = summary_markdown(both, quick=True, wall_s=1.0, timings={})
    assert "· realistic" not in plain  # no second profile named: the table as before


def test_summary_only_keeps_both_tables_and_refuses_a_mix(both, tmp_path):
    import shutil

    out = tmp_path / "r"
    shutil.copytree(both, out)
    assert rebuild_summary(out).exists()  # ideal payload/ beside payload.realistic/ is no mix
    assert "· realistic" in (out / "SUMMARY.md").read_text()
    p = out / "payload" / "provenance.json"
    prov = json.loads(p.read_text())
    prov["config"]["profile"] = {**prov["config"]["profile"], "digest": "0" * 16}
    (out / "stand_still").mkdir()
    for f in ("results.jsonl", "provenance.json"):
        shutil.copy(out / "payload" / f, out / "stand_still" / f)
    p.write_text(json.dumps(prov))
    from pedibench.core.errors import PedibenchError

    with pytest.raises(PedibenchError, match="mix profiles"):  # payload/ is not ideal: it joins the others' check
        rebuild_summary(out)


def test_overview_draws_the_second_profile_beside_the_first(both):
    runs = load_runs(both)
    assert set(runs) == {"payload", "payload.realistic"}
    fig = draw_overview(runs)
    gids = {a.get_gid() for ax in fig.axes for a in ax.get_children() if a.get_gid()}
    assert any("profile=realistic" in g for g in gids)  # the realistic dot of panel (e)
    assert any(g.startswith("ctrl=fixed_base_ik") and "profile" not in g for g in gids)  # and the ideal one
    labels = [t.get_text() for ax in fig.axes for t in ax.get_xticklabels()]
    assert "payload realistic" in labels  # its fall-rate column
