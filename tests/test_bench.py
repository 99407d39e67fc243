"""``pedibench bench``'s goal column, the controller-call figures and the reproduce wall times it reads."""

import json
import subprocess
import sys

import pytest

from pedibench.core.errors import PedibenchError
from pedibench.harness import timing
from pedibench.harness.bench import GOALS, call_bench, format_table, timing_figures


def test_the_table_puts_goal_ratio_and_verdict_beside_each_figure_with_a_goal():
    table = format_table({"wbc_qp_call_ms_median": 0.3, "mpc_wbc_mpc_solve_ms_median": 0.15, "other": 1.0})
    lines = {line.split()[0]: line for line in table.splitlines()[1:]}
    assert lines["wbc_qp_call_ms_median"].split()[-4:] == ["0.2", "1.50", "NOT", "met"]
    assert lines["mpc_wbc_mpc_solve_ms_median"].split()[-3:] == ["0.3", "0.50", "met"]
    assert lines["other"].split() == ["other", "1"]
    # the targets all have a goal
    for k in ("reproduce_quick_wall_s", "reproduce_full_wall_s", "sweep_scaling_efficiency_2_workers"):
        assert k in GOALS


def test_call_figures_are_milliseconds_per_call_of_both_controllers():
    out = call_bench(duration_s=1.5)
    assert set(out) == {f"{c}_call_ms_{s}" for c in ("wbc_qp", "mpc_wbc") for s in ("median", "p99")}
    for c in ("wbc_qp", "mpc_wbc"):
        assert 0.0 < out[f"{c}_call_ms_median"] <= out[f"{c}_call_ms_p99"] < 1e3


def test_reproduce_wall_times_come_from_a_timing_file(tmp_path):
    p = timing.TimeProfile(workers=2, quick=True)
    p.wall_s.update({"a": 100.0, "b": 50.5})
    path = p.write(tmp_path / "timing.json")
    assert timing_figures(path) == {"reproduce_quick_wall_s": 150.5, "reproduce_quick_from": str(path)}
    with pytest.raises(PedibenchError, match="no such file"):
        timing_figures(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text(json.dumps({"total_wall_s": 1.0}))  # no mode: not reproduce's
    with pytest.raises(PedibenchError, match="not a timing.json"):
        timing_figures(tmp_path / "bad.json")
    r = subprocess.run(
        [sys.executable, "-m", "pedibench.cli", "bench", "--only", "none", "--timing-file", str(tmp_path / "bad.json")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and r.stderr.startswith("pedibench: error: --timing-file")
