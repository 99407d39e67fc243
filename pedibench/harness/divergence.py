"""Divergence detection for the episode loop: a simulation or a controller that stopped producing data.

MuJoCo does not stop on a numerical blow-up: when an acceleration, position or velocity becomes NaN,
infinite or huge it prints a warning, resets the simulation to its initial state and goes on. An
episode that ran on after that would end as a normal-looking row (the robot "stood" at its start
pose). ``DivergenceDetector`` is called by ``run_episode`` once per controller period and names the
first sign of divergence:

- ``simulator_warning``: MuJoCo flagged bad qacc / qpos / qvel (and reset the simulation) or a bad ctrl;
- ``nonfinite_state``: NaN or inf in the state (the true one, or what the controller sees under a profile);
- ``base_out_of_envelope``: the base left the region and speeds a legged robot can physically have
  (``Envelope``), e.g. launched by a force the world cannot represent;
- ``controller_output``: the controller returned NaN, inf or a wrong shape (``check_command``).

The episode then ends; its row is ``status: "diverged"`` with ``divergence`` = ``Divergence.as_dict()``
(time, reason, detail), never metrics. None of the checks changes the simulation, so an episode that
does not diverge runs exactly as without them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from pedibench.core.state import JointCommand, RobotState

REASONS = ("simulator_warning", "nonfinite_state", "base_out_of_envelope", "controller_output")

# MuJoCo's warnings that mean the state is no longer a simulation: it reset the data (QACC, QPOS, QVEL)
# or zeroed a non-finite control (CTRL).
_WARNINGS = {
    int(mujoco.mjtWarning.mjWARN_BADQACC): "bad qacc (NaN, inf or huge acceleration): MuJoCo reset the simulation",
    int(mujoco.mjtWarning.mjWARN_BADQPOS): "bad qpos (NaN, inf or huge position): MuJoCo reset the simulation",
    int(mujoco.mjtWarning.mjWARN_BADQVEL): "bad qvel (NaN, inf or huge velocity): MuJoCo reset the simulation",
    int(mujoco.mjtWarning.mjWARN_BADCTRL): "bad ctrl (NaN, inf or huge actuator control): MuJoCo zeroed it",
}
_WARNING_IDS = np.array(sorted(_WARNINGS))
_COMMAND_FIELDS = ("joint_pos_target_rad", "joint_vel_target_rad_s", "torque_ff_nm")
# check_state's envelope messages, in the order of DivergenceDetector._limits.
_ENVELOPE_TEXT = (
    "base moved {:.4g} m horizontally from its start",
    "base rose {:.4g} m above its start",
    "base dropped {:.4g} m below its start",
    "base speed {:.4g} m/s",
    "base angular speed {:.4g} rad/s",
)


@dataclass(frozen=True)
class Envelope:
    """Where a legged robot's base can physically be during an episode, relative to where it started.

    Far beyond anything a quadruped does by its own means or under the pushes an experiment may give
    (bounded in ``pedibench.harness.experiment``), so that only a simulation that went wrong leaves it.
    Distances are multiplied by the robot's ``length_scale``.
    """

    max_horizontal_m: float = 100.0  # from the start, in the episode durations allowed (<= 1 h)
    max_rise_m: float = 20.0  # above the start height
    max_drop_m: float = 5.0  # below the start height: through the ground
    max_lin_speed_m_s: float = 50.0
    max_ang_speed_rad_s: float = 200.0


@dataclass(frozen=True)
class Divergence:
    """The first sign of divergence: ``time_s`` (s, episode time: the start of the control period in which it
    showed, since MuJoCo's reset clears the simulation's own clock), ``reason`` (one of ``REASONS``) and
    ``detail`` (what was seen, in words, with the offending values)."""

    time_s: float
    reason: str
    detail: str

    def as_dict(self) -> dict:
        return {"time_s": float(self.time_s), "reason": self.reason, "detail": self.detail}

    def __str__(self) -> str:
        return f"{self.reason} at {self.time_s:.4g} s: {self.detail}"


def _short(values: np.ndarray, n: int = 6) -> str:
    flat = np.asarray(values).reshape(-1)
    shown = ", ".join(f"{x:.6g}" if np.isreal(x) else repr(x) for x in flat[:n])
    return f"[{shown}{', ...' if flat.size > n else ''}]"


def check_command(cmd: object, n_joints: int) -> str | None:
    """Why ``cmd`` is not a command the simulator can apply (None if it is): not a ``JointCommand``, a field
    that is not ``(n_joints,)`` numbers, or NaN / inf in one. The text shows what was returned."""
    if not isinstance(cmd, JointCommand):
        return f"returned {type(cmd).__name__} {cmd!r:.200}, not a JointCommand"
    for name in _COMMAND_FIELDS:
        value = getattr(cmd, name)
        if value is None:
            continue
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            return f"{name} is not numeric: {value!r:.200}"
        if arr.shape != (n_joints,):
            return f"{name} has shape {arr.shape}, expected ({n_joints},): {_short(arr)}"
        if math.isfinite(sum(arr.tolist())):  # the fast path (a few us per call matter at 400 Hz)
            continue
        bad = ~np.isfinite(arr)
        if bad.any():
            return f"{name} is not finite at joints {np.flatnonzero(bad).tolist()}: {_short(arr, n_joints)}"
    return None


def _finite_fast(state: RobotState, base: tuple[list, list, list] | None = None) -> bool:
    """True when every checked field is finite (a sum of plain floats: NaN and inf propagate; an overflow of
    huge finite values makes it False too, and ``_nonfinite_field`` then finds nothing). ``base``: the base
    position, linear and angular velocity as lists, where the caller has them already."""
    pos, lin, ang = base or (
        state.base_pos_world.tolist(),
        state.base_linvel_world.tolist(),
        state.base_angvel_base.tolist(),
    )
    total = (
        sum(pos)
        + sum(state.base_quat_wxyz.tolist())
        + sum(lin)
        + sum(ang)
        + sum(state.joint_pos_rad.tolist())
        + sum(state.joint_vel_rad_s.tolist())
        + sum(state.foot_pos_world.ravel().tolist())  # ndarray.sum costs ~1 us more on (4, 3)
    )
    return math.isfinite(total)


def _nonfinite_field(state: RobotState) -> str | None:
    for name in ("base_pos_world", "base_quat_wxyz", "base_linvel_world", "base_angvel_base"):
        if not np.all(np.isfinite(getattr(state, name))):
            return f"{name} = {_short(getattr(state, name))}"
    for name in ("joint_pos_rad", "joint_vel_rad_s", "foot_pos_world"):
        v = getattr(state, name)
        if not np.all(np.isfinite(v)):
            return f"{name} not finite at {np.flatnonzero(~np.isfinite(np.asarray(v).reshape(-1))).tolist()[:6]}"
    return None


class DivergenceDetector:
    """Watches one episode; built after ``Simulator.reset`` (which clears MuJoCo's warning counters).

    ``check_sim`` after every controller period's physics steps, ``check_state`` on each state read,
    ``check_command`` on each controller output; each returns a ``Divergence`` or None.
    """

    def __init__(self, data: mujoco.MjData, start: RobotState, length_scale: float = 1.0, envelope=Envelope()):
        self._data = data
        self._warning_count = data.warning.number  # a view into data, read at every check_sim
        warned0 = [int(n) for n in np.asarray(self._warning_count)[_WARNING_IDS]]  # 0 after a reset
        self._watch = tuple(zip(_WARNING_IDS.tolist(), warned0, strict=True))
        self._start_pos = tuple(float(v) for v in start.base_pos_world)
        self._env = envelope
        self._scale = float(length_scale)
        k = self._scale
        # The envelope's limits as plain floats, in check_state's order.
        self._limits = (
            envelope.max_horizontal_m * k,
            envelope.max_rise_m * k,
            envelope.max_drop_m * k,
            envelope.max_lin_speed_m_s,
            envelope.max_ang_speed_rad_s,
        )

    def check_sim(self, period_start_s: float) -> Divergence | None:
        """MuJoCo's warnings raised since the episode started (checked after each period's steps)."""
        count = self._warning_count.tolist()
        for w, n0 in self._watch:  # the first new warning, in _WARNING_IDS order
            if count[w] > n0:
                dof = int(self._data.warning[w].lastinfo)
                return Divergence(period_start_s, "simulator_warning", f"MuJoCo warning: {_WARNINGS[w]} (index {dof})")
        return None

    def check_state(self, state: RobotState, seen: RobotState | None = None) -> Divergence | None:
        """NaN/inf in the true state or in the controller's view of it; the base outside the ``Envelope``."""
        t = state.time_s
        # plain floats: numpy's per-call overhead would dominate on (3,) vectors
        pos, lin, ang = state.base_pos_world.tolist(), state.base_linvel_world.tolist(), state.base_angvel_base.tolist()
        if not _finite_fast(state, (pos, lin, ang)):
            bad = _nonfinite_field(state)
            if bad is not None:
                return Divergence(t, "nonfinite_state", f"simulated state: {bad}")
        if seen is not None and seen is not state and not _finite_fast(seen):
            bad = _nonfinite_field(seen)
            if bad is not None:
                return Divergence(t, "nonfinite_state", f"state the controller sees (profile): {bad}")
        x, y, z = pos
        x0, y0, z0 = self._start_pos
        vx, vy, vz = lin
        wx, wy, wz = ang
        values = (
            math.hypot(x - x0, y - y0),
            z - z0,
            z0 - z,
            math.sqrt(vx * vx + vy * vy + vz * vz),
            math.sqrt(wx * wx + wy * wy + wz * wz),
        )
        h, rise, drop, speed, spin = values
        l_h, l_rise, l_drop, l_speed, l_spin = self._limits
        if h <= l_h and rise <= l_rise and drop <= l_drop and speed <= l_speed and spin <= l_spin:
            return None  # the common case, without building the loop below
        for value, limit, what in zip(values, self._limits, _ENVELOPE_TEXT, strict=True):
            if value > limit:  # False for NaN, as before: a NaN here was reported above
                return Divergence(t, "base_out_of_envelope", f"{what.format(value)} (limit {limit:.4g})")
        return None

    def check_command(self, cmd: object, n_joints: int, t_s: float) -> Divergence | None:
        why = check_command(cmd, n_joints)
        return None if why is None else Divergence(t_s, "controller_output", f"controller {why}")
