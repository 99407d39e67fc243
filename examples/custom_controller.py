"""A controller of your own, run through the pedibench harness without registering it.

    python examples/custom_controller.py

It holds the stand pose and nudges the RF foot's knee: a template for the two
methods a controller needs. To make it appear in `pedibench list` and in every
experiment, expose `make_mine(robot, arg)` under the `pedibench.controllers`
entry-point group of your own package.
"""

import numpy as np

from pedibench.control.stand import StandController
from pedibench.core.frames import Frame
from pedibench.core.state import JointCommand
from pedibench.harness.episode import EpisodeSpec, episode_metrics, run_episode
from pedibench.sim.world import Simulator, WorldConfig


class KneeWiggle:
    name = "knee_wiggle"
    target_frame = Frame.BASE  # targets arrive in the moving base frame (what a policy would see)
    control_dt_s = 0.02  # 50 Hz

    def reset(self, robot, state):
        self._stand = StandController(robot)
        self._q = robot.nominal_joint_pos_rad.copy()

    def compute(self, state, target_in_base):
        cmd = self._stand.compute(state, target_in_base)
        q = self._q.copy()
        q[5] += 0.05 * np.sin(2 * np.pi * state.time_s)  # RF_KFE
        return JointCommand(joint_pos_target_rad=q, torque_ff_nm=cmd.torque_ff_nm)


if __name__ == "__main__":
    spec = EpisodeSpec(world=WorldConfig(), duration_s=3.0, targets=((0.0, (0.6, -0.25, -0.25)),))
    sim = Simulator(spec.world)
    record = run_episode(sim, KneeWiggle(), spec)
    print(episode_metrics(record, spec, stance=(0, 2, 3)))
