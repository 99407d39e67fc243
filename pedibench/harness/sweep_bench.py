"""``pedibench bench``'s sweep figures (entry point ``pedibench.bench: sweep``): the 1 → 2 worker
speed-up of a local pool, measured both in wall time and in CPU time, and a local Ray run against it."""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from pedibench.core.errors import PedibenchError
from pedibench.harness.executors import Executor, LocalExecutor, RayExecutor, import_ray
from pedibench.harness.experiment import load_experiment
from pedibench.harness.sweep import run_experiment

SWEEP_EXPERIMENT = "close_range_tracking"  # its quick pass: 16 episodes of 6 s per seed
SWEEP_CONTROLLER = "fixed_base_ik"  # the cheapest controller: the sweep measures the harness and the pool
# Ten seeds: 80 episodes, about 5 s of episode work on this machine, so that the serial part of a run
# (controller build, provenance, the workspace oracles: about 0.1 s) costs the 2-worker run under 3 %.
SWEEP_SEEDS = tuple(range(10))


class _CpuTimed:
    """A sweep's job function that also returns the CPU seconds it took and the process that ran it."""

    def __init__(self, fn: Callable[[Any], Any]):
        self.fn = fn

    def __call__(self, job: Any) -> tuple[Any, int, float]:
        c0 = time.process_time()
        result = self.fn(job)
        return result, os.getpid(), time.process_time() - c0


class _CpuAccounting:
    """An executor around another that sums each episode's CPU seconds per worker process."""

    def __init__(self, inner: Executor):
        self.inner = inner
        self.name = inner.name
        self.episode_cpu_s_by_pid: dict[int, float] = {}
        self.n_episodes = 0
        self.driver_cpu_s_in_map = 0.0  # the driver's CPU while episodes ran (rows written as they came)

    def start(self) -> None:
        self.inner.start()

    def map_unordered(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> Iterator[Any]:
        c0 = time.process_time()
        try:
            for result, pid, cpu_s in self.inner.map_unordered(_CpuTimed(fn), jobs):
                self.episode_cpu_s_by_pid[pid] = self.episode_cpu_s_by_pid.get(pid, 0.0) + cpu_s
                self.n_episodes += 1
                yield result
        finally:
            self.driver_cpu_s_in_map += time.process_time() - c0

    def close(self) -> None:
        self.inner.close()


def _children_cpu_s() -> float:
    t = os.times()
    return t.children_user + t.children_system


def _timed_sweep(exp, executor: Executor, out, seeds: Sequence[int] = SWEEP_SEEDS) -> float:
    t0 = time.perf_counter()
    run_experiment(exp, [SWEEP_CONTROLLER], out, seed=list(seeds), progress=False, executor=executor)
    return time.perf_counter() - t0


def _local_sweep(exp, workers: int, out, seeds: Sequence[int] = SWEEP_SEEDS) -> dict[str, float]:
    """One local sweep: its wall time, the driver's CPU time (all of it, and the part while the episodes ran),
    the pool processes' CPU time, and the CPU time of each worker's episodes (the driver's own for one worker,
    which runs them in process)."""
    ex = _CpuAccounting(LocalExecutor(workers))
    c0, k0 = time.process_time(), _children_cpu_s()
    wall = _timed_sweep(exp, ex, out, seeds)
    driver, pool = time.process_time() - c0, _children_cpu_s() - k0  # the pool's workers are reaped on exit
    by_pid = ex.episode_cpu_s_by_pid
    return {
        "wall_s": wall,
        "driver_cpu_s": driver,
        "driver_cpu_s_in_map": ex.driver_cpu_s_in_map,
        "pool_cpu_s": pool,
        "episode_cpu_s": sum(by_pid.values()),
        "busiest_worker_episode_cpu_s": max(by_pid.values(), default=0.0),
        "workers_used": float(len(by_pid)),
        "episodes": float(ex.n_episodes),
    }


def cpu_scaling_efficiency(one: dict[str, float], two: dict[str, float]) -> float:
    """The 1 → 2 worker efficiency a pool would reach on 2 free cores, from the CPU seconds of a 1-worker
    and a 2-worker run (``_local_sweep``'s dicts): the 1-worker run's CPU over twice the 2-worker run's
    predicted wall, which is the driver's serial CPU (before and after the episodes) plus the longer of the
    busiest worker (its episodes and its share of the pool's other CPU) and the whole CPU while the episodes
    ran, driver's included, spread over the 2 cores."""
    serial = two["driver_cpu_s"] - two["driver_cpu_s_in_map"]
    n = max(two["workers_used"], 1.0)
    busiest = two["busiest_worker_episode_cpu_s"] + max(two["pool_cpu_s"] - two["episode_cpu_s"], 0.0) / n
    spread = (two["driver_cpu_s_in_map"] + two["pool_cpu_s"]) / 2.0
    return one["driver_cpu_s"] / (serial + max(busiest, spread)) / 2.0


def _median(values: list[float]) -> float:
    return sorted(values)[len(values) // 2]


def bench(quick: bool = True) -> dict[str, float | str]:
    """Sweep figures: the speed-up from 1 to 2 local workers (/2), and a local Ray run against the pool.

    The sweep is ``close_range_tracking --quick`` with ``fixed_base_ik`` over ``SWEEP_SEEDS`` (80 episodes
    of 6 s, about 5 s of work), timed end to end through ``run_experiment`` (table, provenance and all),
    each run into a fresh folder; 1- and 2-worker runs alternate so that both see the same load (1 pair, or
    3 with ``--full``; medians are reported), after a one-seed warm-up run. Every process's CPU time is
    measured too.

    - ``sweep_scaling_efficiency_2_workers``: wall time, 1 worker / (2 × 2 workers). On a machine whose
      cores run other jobs the second worker has no core of its own, and this figure measures that load.
    - ``sweep_scaling_efficiency_2_workers_cpu``: the same ratio predicted for 2 free cores from CPU
      seconds, which waiting for a core does not inflate (``cpu_scaling_efficiency``). It counts the serial
      part, the driver's row writing, the pool's own cost and an uneven split; contention for caches and
      memory shows in it as CPU time (``sweep_episode_cpu_ratio_pool_vs_serial``: CPU per episode in the
      pool against in one process).
    - ``sweep_episode_cpu_s``, ``sweep_serial_cpu_s`` (1 worker: the driver's CPU besides the episodes),
      ``sweep_serial_cpu_s_2_workers`` (before and after the pool's episodes).
    - ``sweep_cpu_cores_used_2_workers``: CPU seconds of the 2-worker run (driver and pool) per wall second:
      2 when the pool had both cores to itself; less is the share other jobs took.
    - ``sweep_load_avg_1min``: the machine's 1-minute load average when the measurement started.

    Then a local Ray instance with 2 CPUs is started (``ray_local_start_s``) and the same sweep runs on it:
    ``_cold`` includes starting its workers (each imports pedibench and builds the controller),
    ``ray_vs_local_overhead_ratio`` is the warm run against the 2-worker pool.
    """
    exp = load_experiment(SWEEP_EXPERIMENT, quick=True)
    reps = 1 if quick else 3
    one, two = [], []
    out: dict[str, float | str] = {"sweep_load_avg_1min": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        # A first run pays one-off costs (imports, caches) that would count as the 1-worker run's serial part.
        _timed_sweep(exp, LocalExecutor(1), Path(tmp) / "warm_up", seeds=SWEEP_SEEDS[:1])
        for r in range(reps):
            one.append(_local_sweep(exp, 1, Path(tmp) / f"w1_{r}"))
            two.append(_local_sweep(exp, 2, Path(tmp) / f"w2_{r}"))
        t1, t2 = _median([s["wall_s"] for s in one]), _median([s["wall_s"] for s in two])
        out["sweep_episodes"] = one[0]["episodes"]
        out["sweep_s_1_worker"], out["sweep_s_2_workers"] = t1, t2
        out["sweep_episode_cpu_s"] = _median([s["episode_cpu_s"] for s in one])
        out["sweep_serial_cpu_s"] = _median([s["driver_cpu_s"] - s["episode_cpu_s"] for s in one])
        out["sweep_scaling_efficiency_2_workers"] = t1 / t2 / 2.0
        out["sweep_scaling_efficiency_2_workers_cpu"] = _median(
            [cpu_scaling_efficiency(a, b) for a, b in zip(one, two, strict=True)]
        )
        out["sweep_serial_cpu_s_2_workers"] = _median([s["driver_cpu_s"] - s["driver_cpu_s_in_map"] for s in two])
        out["sweep_episode_cpu_ratio_pool_vs_serial"] = _median([s["episode_cpu_s"] for s in two]) / _median(
            [s["episode_cpu_s"] for s in one]
        )
        out["sweep_cpu_cores_used_2_workers"] = _median(
            [(s["driver_cpu_s"] + s["pool_cpu_s"]) / s["wall_s"] for s in two]
        )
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
            cold = _timed_sweep(exp, ray_ex, Path(tmp) / "ray_cold")
            warm = [_timed_sweep(exp, ray_ex, Path(tmp) / f"ray_{r}") for r in range(reps)]
        finally:
            ray_ex.close()
        t_ray = _median(warm)
        out["sweep_s_ray_2_cpus_cold"], out["sweep_s_ray_2_cpus"] = cold, t_ray
        out["ray_vs_local_overhead_ratio"] = t_ray / t2
        out["ray_vs_local_overhead_ratio_cold"] = cold / t2
    return out
