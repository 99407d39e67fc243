"""Where a sweep's episodes run: a local process pool, or a Ray cluster.

An executor maps a job function over jobs and yields the results as they
finish, in any order. It never writes anything: the sweep's driver appends
each result to its ``ResultsTable`` as it arrives, so the table stays the one
resumable, append-only file whichever executor ran the episodes, and a killed
driver resumes like a local run (the finished rows are already on disk). The
driver holds the results folder's lock meanwhile (``pedibench.harness.lock``):
one writer per table, on a cluster too.

- ``LocalExecutor(workers)``: the fork-based ``multiprocessing`` pool (serial
  for one worker or one job).
- ``RayExecutor(address)``: each job is one Ray task. A task whose worker dies
  (killed, out of memory, node lost) is retried ``max_retries`` times; one still
  lost after that is left out of the table and reported, so rerunning the same
  command runs it again. ``address=None`` starts a local Ray instance for the
  run; ``"auto"`` or ``"HOST:PORT"`` joins a running cluster (``ray start``).
  Ray is the optional extra ``[ray]``; see docs/cluster.md.

``pedibench bench``'s sweep figures are ``harness/sweep_bench.py`` (it runs sweeps, so it sits above
``sweep.py``, which imports this module).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol

from pedibench.core.errors import PedibenchError

EXECUTORS = ("local", "ray")
RAY_EXTRA_HINT = "pip install -c constraints.txt -e '.[ray]'"


class Executor(Protocol):
    """Runs ``fn`` over ``jobs`` and yields ``fn(job)`` for each, in completion order."""

    name: str

    def start(self) -> None:
        """Connect now (a bad address fails here, before a sweep writes anything)."""

    def map_unordered(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> Iterator[Any]: ...

    def close(self) -> None: ...


class LocalExecutor:
    """The local process pool: ``workers`` forked processes (default: all cores)."""

    name = "local"

    def __init__(self, workers: int | None = None):
        self.workers = workers or os.cpu_count() or 1

    def start(self) -> None:
        pass

    def map_unordered(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> Iterator[Any]:
        if self.workers <= 1 or len(jobs) <= 1:
            for job in jobs:
                yield fn(job)
            return
        # fork: the workers inherit the driver's already-built controllers and loaded robot models.
        with mp.get_context("fork").Pool(min(self.workers, len(jobs))) as pool:
            yield from pool.imap_unordered(fn, jobs, chunksize=1)

    def close(self) -> None:
        pass


class TasksLostError(PedibenchError):
    """Ray tasks still lost with their workers after every retry; their rows were not written."""

    def __init__(self, n_lost: int, first_error: str):
        self.n_lost = n_lost
        super().__init__(
            f"{n_lost} episode(s) were lost with their Ray workers after every retry (first: {first_error}); "
            "the other rows are written: run the same command again to run the lost ones"
        )


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Refuse a ``HOST:PORT`` (or ``ray://HOST:PORT``) that accepts no TCP connection within ``timeout_s``."""
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise PedibenchError(f"--address {address!r}: expected 'auto' or HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise PedibenchError(
            f"--executor ray: could not start or join Ray at {address}: nothing answers there ({exc}); "
            "is the head node up (`ray start --head`)?"
        ) from None


def import_ray():
    try:
        import ray
    except ImportError as exc:
        raise PedibenchError(f"--executor ray needs the [ray] extra ({RAY_EXTRA_HINT}): {exc}") from None
    return ray


class RayExecutor:
    """Each job is a Ray task (1 CPU); results come back to the driver as they finish.

    ``address``: None starts a local Ray instance with ``num_cpus`` CPUs (default: all
    cores) that ``close`` shuts down; ``"auto"`` or ``"HOST:PORT"`` joins a running
    cluster, which ``close`` leaves running. If Ray is already initialised in this
    process (e.g. by a test), that session is used and left alone.
    ``max_retries``: how often a task lost with its worker process is run again.
    ``max_in_flight``: tasks submitted at once (default: twice the cluster's CPUs),
    so a sweep of thousands of episodes does not queue them all in the object store.
    """

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = None,
        max_retries: int = 3,
        max_in_flight: int | None = None,
    ):
        if not isinstance(max_retries, int) or max_retries < 0:
            raise PedibenchError(f"max_retries {max_retries!r}: must be an integer >= 0")
        self.address = address
        self.num_cpus = num_cpus
        self.max_retries = max_retries
        self.max_in_flight = max_in_flight
        self._started_here = False
        self._ray: Any = None

    def _ensure_started(self):
        if self._ray is not None:
            return self._ray
        ray = import_ray()
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if self.address is None:
                kwargs["num_cpus"] = self.num_cpus or os.cpu_count() or 1
            elif self.address != "auto":
                _check_reachable(self.address)  # ray.init would retry a dead address for minutes
            try:
                ray.init(address=self.address, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = self.address or "a new local instance"
                raise PedibenchError(f"--executor ray: could not start or join Ray at {where}: {exc}") from None
            self._started_here = True
        self._ray = ray
        return ray

    def start(self) -> None:
        self._ensure_started()

    def cluster_cpus(self) -> int:
        ray = self._ensure_started()
        return max(1, int(ray.cluster_resources().get("CPU", 1)))

    def map_unordered(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> Iterator[Any]:
        if not jobs:
            return
        ray = self._ensure_started()
        # retry_exceptions=False: an exception raised by ``fn`` is its result (the sweep stores failed
        # episodes as rows); only a worker that dies is retried.
        task = ray.remote(num_cpus=1, max_retries=self.max_retries, retry_exceptions=False)(fn)
        limit = self.max_in_flight or 2 * self.cluster_cpus()
        pending = list(jobs)[::-1]
        running: list = []
        lost: list[str] = []
        while pending or running:
            while pending and len(running) < limit:
                running.append(task.remote(pending.pop()))
            done, running = ray.wait(running, num_returns=1)
            try:
                result = ray.get(done[0])
            except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError) as exc:
                lost.append(f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
                continue
            except ray.exceptions.RayTaskError as exc:  # fn raised: not a lost worker, a bug to see
                raise exc.as_instanceof_cause() from None
            yield result
        if lost:
            raise TasksLostError(len(lost), lost[0])

    def close(self) -> None:
        if self._ray is not None and self._started_here:
            self._ray.shutdown()
        self._ray = None
        self._started_here = False


def make_executor(
    name: str = "local", workers: int | None = None, address: str | None = None, max_retries: int = 3
) -> Executor:
    """The executor ``--executor NAME`` names.

    ``workers``: the local pool's processes; with Ray, the CPUs of the local instance it starts, or
    with ``address`` the most tasks this run keeps on the cluster at once (default: twice its CPUs).
    """
    if name == "local":
        if address is not None:
            raise PedibenchError("--address only applies to --executor ray")
        return LocalExecutor(workers)
    if name == "ray":
        import_ray()  # fail before anything is written
        # A local Ray gets --workers CPUs; on a cluster --workers caps the tasks this run has in flight.
        in_flight = workers if address is not None else None
        return RayExecutor(address=address, num_cpus=workers, max_retries=max_retries, max_in_flight=in_flight)
    raise PedibenchError(f"unknown executor {name!r}; valid: {', '.join(EXECUTORS)}")
