"""One BLAS thread while an episode runs, whatever the environment asks for.

OpenBLAS splits some products differently with more threads, so the same episode gave other bits with
``OPENBLAS_NUM_THREADS=2`` than with 1: an ``mpc_wbc`` walk differs after 1 s, and a chaotic rough-ground
episode can turn such a difference into a fall. Every matrix here is small (QPs of ~100 variables), so a
second thread only adds contention (docs/performance.md). The CLI defaults ``OPENBLAS_NUM_THREADS`` to one
before numpy loads, unless it is already set; this limit holds inside ``run_episode`` whatever it says, also
for scripts that import numpy first and in pool and Ray workers. Code that steps a controller itself (the
DAgger rollouts, the viewer, the benchmarks) runs on whatever the environment gives.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from threadpoolctl import ThreadpoolController

_controller: ThreadpoolController | None = None


def _threadpools() -> ThreadpoolController:
    # Built once a process (it scans the loaded libraries, ~0.2 ms): numpy's and scipy's OpenBLAS are both loaded
    # once harness.episode and sim.world are imported; a BLAS loaded later would not be limited.
    global _controller
    if _controller is None:
        _controller = ThreadpoolController()
    return _controller


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS libraries limited to one thread inside the block, restored after it."""
    with _threadpools().limit(limits=1, user_api="blas"):
        yield
