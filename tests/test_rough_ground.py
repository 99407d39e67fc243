"""Model-based controllers on the paper's rough terrain: they plan from where the feet landed.

The wbc_qp checks cover the three committed terrain seeds at their frictions; the PD-posture
controllers (fixed_base_ik, placo_wbik) are checked on one seed, since on the steepest facets
of the others their stance feet can slide (see README, "Rough ground").
"""

from __future__ import annotations

import pytest

from pedibench.control.protocol import make_controller
from pedibench.harness.episode import EpisodeSpec, episode_metrics, run_episode
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, TerrainConfig, WorldConfig

ROBOT = load_robot("anymal_c")
TARGET = (0.6, -0.25, -0.25)  # control frame, inside the close-range box


def _episode(name: str, seed: int, friction: float, duration_s: float = 3.5) -> dict:
    world = WorldConfig(terrain=TerrainConfig(kind="rough", seed=seed), friction=friction)
    spec = EpisodeSpec(world=world, duration_s=duration_s, targets=((0.0, TARGET),), settle_s=2.0)
    rec = run_episode(Simulator(world), make_controller(name, ROBOT), spec)
    return episode_metrics(rec, spec, ROBOT.spec.stance_indices)


@pytest.mark.parametrize("seed, friction", [(1, 0.6), (2, 0.8), (3, 1.0)])
def test_wbc_qp_on_rough_ground(seed, friction):
    solver = "daqp"
    m = _episode(f"wbc_qp:{solver}", seed, friction)
    assert not m["fallen"] and m["stance_kept"]
    assert m["info_counts"].get("qp_failed", 0) == 0
    assert m["final_error_m"] < 0.005


@pytest.mark.parametrize("name", ["fixed_base_ik", "placo_wbik"])
def test_pd_posture_controllers_on_rough_ground(name):
    m = _episode(name, 1, 0.8, duration_s=5.0)
    assert not m["fallen"]  # (placo's lightly loaded LH may lose contact for a moment as RF swings out)
    assert m["final_error_m"] < 0.05  # the paper's workspace criterion (reached within 5 cm)
