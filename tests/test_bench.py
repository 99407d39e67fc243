"""``pedibench bench``'s goal column, the controller-call figures and the reproduce wall times it reads."""

import json
import math
import os
import subprocess
import sys
import time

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


def _burn_cpu(n: int) -> int:
    """About 20 ms of CPU, returning ``n`` squared."""
    t0 = time.process_time()
    while time.process_time() - t0 < 0.02:
        pass
    return n * n


def test_the_sweep_figures_account_each_workers_episode_cpu():
    from pedibench.harness.executors import LocalExecutor
    from pedibench.harness.sweep_bench import _CpuAccounting

    for workers in (1, 2):
        ex = _CpuAccounting(LocalExecutor(workers))
        c0 = time.process_time()
        assert sorted(ex.map_unordered(_burn_cpu, list(range(8)))) == [n * n for n in range(8)]
        assert ex.n_episodes == 8 and 1 <= len(ex.episode_cpu_s_by_pid) <= workers
        assert 0.16 <= sum(ex.episode_cpu_s_by_pid.values()) < 1.0  # 8 x 20 ms, measured where they ran
        if workers == 1:  # in process: the driver's CPU while mapping includes the episodes
            assert set(ex.episode_cpu_s_by_pid) == {os.getpid()}
            assert ex.driver_cpu_s_in_map >= sum(ex.episode_cpu_s_by_pid.values())
        else:
            assert os.getpid() not in ex.episode_cpu_s_by_pid
            assert ex.driver_cpu_s_in_map < time.process_time() - c0 + 1e-9


def test_the_cpu_scaling_efficiency_counts_serial_work_and_an_uneven_split():
    from pedibench.harness.sweep_bench import cpu_scaling_efficiency

    one = {"driver_cpu_s": 4.0}
    even = {
        "driver_cpu_s": 0.0,
        "driver_cpu_s_in_map": 0.0,
        "workers_used": 2.0,
        "busiest_worker_episode_cpu_s": 2.0,
        "episode_cpu_s": 4.0,
        "pool_cpu_s": 4.0,
    }
    assert cpu_scaling_efficiency(one, even) == pytest.approx(1.0, abs=1e-12)
    serial = {**even, "driver_cpu_s": 0.2}  # 0.2 s before or after the episodes
    assert cpu_scaling_efficiency(one, serial) == pytest.approx(4.0 / 2.2 / 2, abs=1e-12)
    uneven = {**even, "busiest_worker_episode_cpu_s": 3.0}
    assert cpu_scaling_efficiency(one, uneven) == pytest.approx(4.0 / 3.0 / 2, abs=1e-12)
    # the driver's row writing runs beside the workers and shares the 2 cores with them
    busy_driver = {**even, "driver_cpu_s": 0.4, "driver_cpu_s_in_map": 0.4}
    assert cpu_scaling_efficiency(one, busy_driver) == pytest.approx(4.0 / 2.2 / 2, abs=1e-12)
    pool_cost = {**even, "pool_cpu_s": 4.2}  # the pool's own CPU, shared between its workers
    assert cpu_scaling_efficiency(one, pool_cost) == pytest.approx(4.0 / 2.1 / 2, abs=1e-12)


def test_a_local_sweep_measures_its_driver_and_its_reaped_pool(tmp_path):
    from pedibench.harness.experiment import load_experiment
    from pedibench.harness.sweep_bench import SWEEP_CONTROLLER, SWEEP_EXPERIMENT, _local_sweep, cpu_scaling_efficiency

    exp = load_experiment(SWEEP_EXPERIMENT, quick=True)
    one = _local_sweep(exp, 1, tmp_path / "w1", seeds=(0,))
    two = _local_sweep(exp, 2, tmp_path / "w2", seeds=(0,))
    rows = (tmp_path / "w2" / SWEEP_EXPERIMENT / "results.jsonl").read_text().splitlines()
    assert one["episodes"] == two["episodes"] == len(rows) > 2
    assert all(json.loads(r)["key"]["controller"] == SWEEP_CONTROLLER for r in rows)
    assert one["pool_cpu_s"] < 0.05 and one["driver_cpu_s"] >= one["driver_cpu_s_in_map"] >= one["episode_cpu_s"] > 0
    # two workers: the episodes ran in the pool, whose processes were reaped (their CPU counted) by the end
    assert two["workers_used"] == 2 and two["pool_cpu_s"] >= 0.95 * two["episode_cpu_s"] > 0
    # accounting only: how the CPU splits between driver and workers, and so the efficiency, depends on the
    # machine's load (the fixed-figure tests above pin the arithmetic)
    assert 0 < two["busiest_worker_episode_cpu_s"] <= two["episode_cpu_s"]
    assert math.isfinite(cpu_scaling_efficiency(one, two)) and cpu_scaling_efficiency(one, two) > 0
