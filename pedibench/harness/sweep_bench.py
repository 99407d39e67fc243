"""``pedibench bench``'s sweep figures (entry point ``pedibench.bench: sweep``): the 1 → 2 worker
speed-up of a local pool and a local Ray run against it."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from pedibench.core.errors import PedibenchError
from pedibench.harness.executors import Executor, LocalExecutor, RayExecutor, import_ray
from pedibench.harness.experiment import load_experiment
from pedibench.harness.sweep import run_experiment


def _timed_sweep(exp, controllers: list[str], executor: Executor, out) -> float:
    t0 = time.perf_counter()
    run_experiment(exp, controllers, out, progress=False, executor=executor)
    return time.perf_counter() - t0


def bench(quick: bool = True) -> dict[str, float | str]:
    """Sweep figures: the speed-up from 1 to 2 local workers (/2), and a local Ray run against the pool.

    The sweep is ``close_range_tracking --quick`` with ``fixed_base_ik`` (16 episodes of 6 s), timed
    end to end through ``run_experiment`` (table, provenance and all), each run into a fresh folder;
    1- and 2-worker runs alternate so that both see the same load, medians are reported. Then a local
    Ray instance with 2 CPUs is started (``ray_local_start_s``) and the same sweep runs on it twice:
    ``_cold`` includes starting its workers (each imports pedibench and builds the controller),
    ``ray_vs_local_overhead_ratio`` is the second run against the 2-worker pool.
    """
    exp = load_experiment("close_range_tracking", quick=True)
    ctrls = ["fixed_base_ik"]
    reps = 1 if quick else 3
    one, two = [], []
    out: dict[str, float | str] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(reps):
            one.append(_timed_sweep(exp, ctrls, LocalExecutor(1), Path(tmp) / f"w1_{r}"))
            two.append(_timed_sweep(exp, ctrls, LocalExecutor(2), Path(tmp) / f"w2_{r}"))
        t1, t2 = sorted(one)[len(one) // 2], sorted(two)[len(two) // 2]
        out["sweep_s_1_worker"], out["sweep_s_2_workers"] = t1, t2
        out["sweep_scaling_efficiency_2_workers"] = t1 / t2 / 2.0
        try:
            import_ray()
        except PedibenchError as exc:
            out["sweep_ray_error"] = str(exc)
            return out
        ray_ex = RayExecutor(num_cpus=2)
        try:
            t0 = time.perf_counter()
            ray_ex.start()
            out["ray_local_start_s"] = time.perf_counter() - t0
            cold = _timed_sweep(exp, ctrls, ray_ex, Path(tmp) / "ray_cold")
            warm = [_timed_sweep(exp, ctrls, ray_ex, Path(tmp) / f"ray_{r}") for r in range(reps)]
        finally:
            ray_ex.close()
        t_ray = sorted(warm)[len(warm) // 2]
        out["sweep_s_ray_2_cpus_cold"], out["sweep_s_ray_2_cpus"] = cold, t_ray
        out["ray_vs_local_overhead_ratio"] = t_ray / t2
        out["ray_vs_local_overhead_ratio_cold"] = cold / t2
    return out
