"""Episodes run on one BLAS thread: the same record whatever OPENBLAS_NUM_THREADS the environment sets."""

import os
import subprocess
import sys

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from pedibench.core.state import JointCommand
from pedibench.harness.episode import EpisodeSpec, run_episode
from pedibench.sim.world import Simulator, WorldConfig

# An mpc_wbc walk toward a far target: OpenBLAS with two threads changed its record's bits within 1 s.
_WALK = """
import hashlib, sys
import numpy as np  # loaded before pedibench, so the environment's thread count applies
from pedibench.control.protocol import make_controller
from pedibench.harness.episode import EpisodeSpec, run_episode
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig
spec = EpisodeSpec(world=WorldConfig(), duration_s=1.0, targets=((0.0, (1.2, -0.3, 0.1)),))
rec = run_episode(Simulator(spec.world), make_controller("mpc_wbc", load_robot("anymal_c")), spec)
print(hashlib.sha1(rec.error_m.tobytes() + rec.base_pos_world.tobytes()).hexdigest())
"""


def _blas_threads() -> list[int]:
    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


class _ThreadProbe:
    name, control_dt_s, target_frame = "probe", 0.02, "control"

    def reset(self, robot, state):
        self.q, self.seen = robot.nominal_joint_pos_rad.copy(), []

    def compute(self, state, target):
        self.seen.extend(_blas_threads())
        return JointCommand(joint_pos_target_rad=self.q)


def test_episode_limits_blas_to_one_thread_and_restores_it():
    probe = _ThreadProbe()
    with threadpool_limits(limits=2, user_api="blas"):
        run_episode(Simulator(WorldConfig()), probe, EpisodeSpec(duration_s=0.2))
        after = _blas_threads()
    assert probe.seen and set(probe.seen) == {1}
    assert set(after) == {2}  # the caller's setting is back


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="OpenBLAS caps its threads at the core count")
def test_walk_is_bit_identical_with_one_or_two_blas_threads():
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _WALK],
            env={**os.environ, "OPENBLAS_NUM_THREADS": str(n)},
            stdout=subprocess.PIPE,
            text=True,
        )
        for n in (1, 2)
    ]
    try:
        digests = [p.communicate(timeout=120)[0].strip() for p in procs]
    finally:
        for p in procs:
            p.kill()
    assert all(p.returncode == 0 for p in procs)
    assert digests[0] and digests[0] == digests[1]
    np.testing.assert_equal(len(digests[0]), 40)
