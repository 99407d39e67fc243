"""``learned``: the shipped PPO policy as a pedibench controller, numpy only (no torch).

Frames: the controller declares ``target_frame = Frame.WORLD``. At every call
it turns the world target into the *current* base frame with the state, as
the training env does each policy step (the paper's command is also fixed in
the world/control frame and re-expressed in B for the observation).

Start: the policy was trained from the three-leg stance
(``pedibench.control.stance.three_leg_stance``), while benchmark episodes start in
the nominal four-leg stance. So for the first ``duration_s`` (1.0 s) after
``reset`` the controller plays the scripted ``StanceTransition`` (CoM shift,
then swing-foot lift, with gravity feed-forward) and only then hands over to the
policy. This prelude is part of the controller; see learned/README.md.

Command: ``q_target = default + scale * clip(a)``, with a constant stance
gravity feed-forward torque, PD gains from the robot spec, at 50 Hz.

Non-finite values: a NaN/inf observation or policy output is never sent on.
MuJoCo would treat a bad ``ctrl`` by zeroing *all* controls, so the robot
would collapse and the episode would read as an ordinary fall. Instead the
controller holds the last finite action (zeros after ``reset``, i.e. the
default pose) and reports ``info["nonfinite"] = True`` (counted by the
episode runner in ``info_counts``), like ``wbc_qp``'s ``qp_failed``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pedibench.core.errors import PolicyFileError
from pedibench.core.frames import Frame
from pedibench.core.state import JointCommand, RobotState
from pedibench.robots.model import RobotModel

from .observations import obs_slices, observation_from_state
from .policy import DEFAULT_POLICY_PATH, NumpyPolicy, validate_meta


class PolicyController:
    """Runs any ``policy(obs (n_obs,)) -> action (n_joints,)`` under the pedibench policy contract.

    Args:
        policy: callable on an (n_obs,) observation (``observations.obs_dim``).
        meta: ``PolicyMeta`` of the policy (joint order, default pose, scales, start posture).
        name: registry name.
        robot: the robot; its joint names must equal the policy's.
    """

    target_frame = Frame.WORLD
    walks = True  # the paper's policy steps towards far targets (task scenes that need walking)

    def __init__(self, policy, meta, name: str, robot: RobotModel, fingerprint: str | None = None):
        validate_meta(meta.raw, name)  # the loaders check too; this covers policies built in memory
        if tuple(meta.joint_names) != tuple(robot.joint_names):
            raise PolicyFileError(
                name, f"joint order {meta.joint_names} does not match the robot's {robot.joint_names}"
            )
        self.name = name
        self.fingerprint = fingerprint  # results tables keep rows of one policy file apart from another's
        self.policy = policy
        self.meta = meta
        self.control_dt_s: float | None = meta.policy_dt_s
        self._default = meta.default_joint_pos_rad
        self._ff = meta.torque_ff_nm
        self._scale = meta.action_scale
        self._clip = meta.action_clip
        self._transition = None
        start = meta.raw["start"]
        if start["posture"] == "three_leg_stance":
            from pedibench.control.stance import stance_transition

            self._transition = stance_transition(
                robot,
                start["lift_m"],
                start["margin_m"],
                shift_s=start.get("transition_shift_s", 0.6),
                lift_s=start.get("transition_lift_s", 0.4),
            )
        self._t0 = 0.0
        self._last_action = np.zeros(len(self._default))

    def reset(self, robot: RobotModel, state: RobotState) -> None:
        self._t0 = float(state.time_s)
        self._last_action = np.zeros(len(self._default))

    def compute(self, state: RobotState, target: np.ndarray) -> JointCommand:
        """``target`` (3,) m, world frame -> joint targets + feed-forward."""
        t = float(state.time_s) - self._t0
        if self._transition is not None and t < self._transition.duration_s - 1e-9:
            q, tau = self._transition.at(t)
            return JointCommand(joint_pos_target_rad=q, torque_ff_nm=tau, info={"phase": "stance_transition"})
        obs = observation_from_state(state, target, self._last_action, self._default)
        info: dict = {"phase": "policy", "nonfinite": False}
        if not np.all(np.isfinite(obs)):
            bad = [blk for blk, sl in obs_slices(len(self._default)).items() if not np.all(np.isfinite(obs[sl]))]
            info.update(nonfinite=True, nonfinite_in=f"observation {', '.join(bad)}")
        else:
            raw = np.asarray(self.policy(obs), float).reshape(-1)
            if np.all(np.isfinite(raw)):  # checked before clipping: clip(inf) would look finite
                self._last_action = np.clip(raw, -self._clip, self._clip)
            else:
                info.update(nonfinite=True, nonfinite_in="action")
        a = self._last_action  # after a non-finite call: the last finite action, so the command is held
        return JointCommand(joint_pos_target_rad=self._default + self._scale * a, torque_ff_nm=self._ff, info=info)


def make_learned(robot: RobotModel, arg: str | None = None) -> PolicyController:
    """Controller ``learned`` (the shipped ``learned/policy.npz``) or ``learned:PATH`` (another .npz)."""
    path = Path(arg) if arg else DEFAULT_POLICY_PATH
    pol = NumpyPolicy.load(path, robot.joint_names)
    name = "learned" if arg is None else f"learned:{arg}"
    return PolicyController(pol, pol.meta, name, robot, file_fingerprint(path))


def file_fingerprint(path: str | Path) -> str:
    """``sha256:<first 16 hex digits>`` of a policy file's bytes."""
    import hashlib

    return "sha256:" + hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
