"""Gaits for ``mpc_wbc``: contact schedule, footholds and swing-foot trajectories, blind.

A periodic clock gives every leg a phase in [0, 1); a leg is scheduled in stance
while its phase is below the duty factor. ``Gait`` turns that schedule into
per-leg modes with what the robot state says about contacts:

- a leg lifts off only when its clock crosses from stance into swing, only
  while walking is requested (a stop lets every swing finish and then keeps all
  feet down), and only once every leg of the other groups stands: a late
  touchdown delays the next lift-off instead of leaving too few feet down;
- touchdown comes from ``RobotState.foot_contact``: a swing foot that touches
  the ground after ``touchdown_min_s`` and half of its swing is a stance foot at
  once (early touchdown); one that has not touched down when its swing ends keeps
  descending at ``late_descent_m_s`` until it does (late touchdown), for at most
  ``late_max_s``. There is no height map: ``plan_footholds`` keeps the lift-off
  height, the caller may set another (``mpc_wbc``: below where the stance feet
  stand, on rough ground), and the ground decides the rest.

Footholds follow Raibert's heuristic: the nominal foot position under the hip,
predicted at touchdown from the commanded base velocity, plus half the stance
duration times the velocity, plus a feedback ``raibert_gain_s (v - v_cmd)``,
limited to ``max_step_m`` from the nominal position. Swing trajectories move
the foot from its lift-off position to the foothold along a minimum-jerk
profile with a ``swing_height_m`` bump on top.

The schedule is a per-leg table of (clock offset, stance fraction), after
Cheetah-Software's per-leg offset/duration tables: a leg whose stance fraction is
0 is a *lifted* leg, never in stance and never swung by the gait (the
pedipulating foot of the three-legged schedules, whose reference is the
caller's). Kinds:

- ``trot``: diagonal pairs half a period apart; ``crawl``: one leg at a time;
- ``walk3``: three legs, one swinging at a time, a third of a period apart, the
  lifted leg never in stance; between swings all three stand (the three-foot
  phase in which the CoM shifts toward the next two-foot line of support);
- ``hop3``: three legs in phase, a short flight when all three are up
  (the paper's "tripod hopping").

Legs are identified by index in the robot spec's order; the trot pairs and the
crawl order come from the nominal foot positions (diagonals have opposite
x and y signs), not from names; the lifted leg is given by index (the spec's
swing leg).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FOUR_LEG_KINDS = ("trot", "crawl")
THREE_LEG_KINDS = ("walk3", "hop3")
GAIT_KINDS = FOUR_LEG_KINDS + THREE_LEG_KINDS


@dataclass(frozen=True)
class GaitConfig:
    """Timing (s), heights (m) and gains of a periodic gait."""

    kind: str = "trot"  # one of GAIT_KINDS (the three-legged ones need a lifted leg)
    period_s: float = 0.5
    duty: float = 0.6  # stance fraction of the period
    swing_height_m: float = 0.1  # clears the paper's rough terrain (+-0.08 m) from a foot at mid height
    raibert_gain_s: float = 0.2
    max_step_m: float = 0.3  # foothold at most this far (horizontally) from the nominal foot position
    touchdown_min_s: float = 0.05  # contact earlier in a swing is ignored (the lift-off foot still touching)
    late_descent_m_s: float = 0.4
    late_max_s: float = 0.3  # late_descent_m_s x late_max_s = 12 cm below the expected ground

    def __post_init__(self):
        if self.kind not in GAIT_KINDS:
            raise ValueError(f"gait kind {self.kind!r}: expected one of {', '.join(GAIT_KINDS)}")
        if not (0.0 < self.duty < 1.0) or self.period_s <= 0:
            raise ValueError(f"gait duty {self.duty} / period {self.period_s} s out of range")

    @property
    def swing_s(self) -> float:
        return (1.0 - self.duty) * self.period_s

    @property
    def stance_s(self) -> float:
        return self.duty * self.period_s

    @property
    def three_legged(self) -> bool:
        return self.kind in THREE_LEG_KINDS


# crawl order: right hind, right fore, left hind, left fore (each leg lifts a quarter period after the last)
_CRAWL_ORDER = {(-1.0, -1.0): 0.0, (1.0, -1.0): 0.25, (-1.0, 1.0): 0.5, (1.0, 1.0): 0.75}


def phase_offsets(kind: str, nominal_feet_xy: np.ndarray, lifted_leg: int | None = None) -> np.ndarray:
    """(n_legs,) clock offsets: trot = diagonal pairs half a period apart; crawl = hind then fore, side by side;
    walk3 = the crawl order without ``lifted_leg``, a third of a period apart; hop3 = all in phase."""
    sx, sy = np.sign(nominal_feet_xy[:, 0]), np.sign(nominal_feet_xy[:, 1])
    if kind == "trot":
        return np.where(sx * sy > 0, 0.0, 0.5)
    crawl = np.array([_CRAWL_ORDER[(float(a), float(b))] for a, b in zip(sx, sy, strict=True)])
    if kind == "crawl":
        return crawl
    if lifted_leg is None:
        raise ValueError(f"gait kind {kind!r} walks on three legs: it needs a lifted leg")
    if kind == "hop3":
        return np.zeros(len(crawl))
    # walk3: the crawl's cyclic order starting after the lifted leg, one leg per third of a period
    rank = (crawl - crawl[lifted_leg]) % 1.0  # the lifted leg 0, the others in crawl order after it
    out = np.zeros(len(crawl))
    for k, i in enumerate(j for j in np.argsort(rank, kind="stable") if j != lifted_leg):
        out[i] = k / 3.0
    return out


def schedule_table(cfg: GaitConfig, nominal_feet_xy: np.ndarray, lifted_leg: int | None = None) -> np.ndarray:
    """(n_legs, 2) per-leg (clock offset, stance fraction of the period); the lifted leg has stance 0.

    The four-legged kinds ignore ``lifted_leg`` (every leg stands); the three-legged ones need it.
    """
    three = cfg.three_legged
    offsets = phase_offsets(cfg.kind, nominal_feet_xy, lifted_leg if three else None)
    duty = np.full(len(offsets), cfg.duty)
    if three:
        duty[lifted_leg] = 0.0
    return np.c_[offsets, duty]


def min_jerk(s: float) -> tuple[float, float, float]:
    """Min-jerk value, first and second derivative (per unit s) on [0, 1] (s clamped to it).

    The one min-jerk profile of the baselines: swing feet here, and wbc_qp's CoM shift and high-reach ramps.
    """
    s = min(max(s, 0.0), 1.0)
    return (
        10 * s**3 - 15 * s**4 + 6 * s**5,
        30 * s**2 - 60 * s**3 + 30 * s**4,
        60 * s - 180 * s**2 + 120 * s**3,
    )


def _bump(s: float) -> tuple[float, float, float]:
    """64 s^3 (1 - s)^3 (peak 1 at s = 0.5, flat at both ends) and its derivatives."""
    s = min(max(s, 0.0), 1.0)
    u = s * (1 - s)
    du = 1 - 2 * s
    return 64 * u**3, 192 * u**2 * du, 384 * u * du * du - 384 * u**2


@dataclass(frozen=True)
class SwingRef:
    """Swing-foot reference at one instant, world frame: position (m), velocity (m/s), acceleration (m/s^2)."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray


def swing_trajectory(
    p0: np.ndarray, pf: np.ndarray, height_m: float, t_s: float, duration_s: float, late_descent_m_s: float = 0.0
) -> SwingRef:
    """Reference ``t_s`` into a swing from ``p0`` to ``pf`` (3,) lasting ``duration_s``; past the end it descends."""
    if t_s >= duration_s:
        down = late_descent_m_s * (t_s - duration_s)
        return SwingRef(pf - np.array([0, 0, down]), np.array([0, 0, -late_descent_m_s]), np.zeros(3))
    s = t_s / duration_s
    m, dm, ddm = min_jerk(s)
    b, db, ddb = _bump(s)
    d = pf - p0
    ez = np.array([0.0, 0.0, 1.0])
    pos = p0 + m * d + height_m * b * ez
    vel = (dm * d + height_m * db * ez) / duration_s
    acc = (ddm * d + height_m * ddb * ez) / duration_s**2
    return SwingRef(pos, vel, acc)


class Gait:
    """Per-leg stance/swing modes from the clock, the walk/stop request and the measured contacts."""

    def __init__(self, cfg: GaitConfig, nominal_feet_base_xy: np.ndarray, lifted_leg: int | None = None):
        self.cfg = cfg
        self.nominal_xy = np.asarray(nominal_feet_base_xy, float)  # (n_legs, 2) foot offsets, heading frame
        self.n_legs = len(self.nominal_xy)
        self.table = schedule_table(cfg, self.nominal_xy, lifted_leg)  # (n_legs, 2) offset, stance fraction
        self.offsets = self.table[:, 0]
        self.duty = self.table[:, 1]
        self.lifted = self.duty == 0.0  # never in stance, never swung by the gait: the caller's foot
        self.reset(0.0)

    def reset(self, t_s: float) -> None:
        self.walking = False
        self.t_clock0 = t_s  # clock time origin
        self.swinging = np.zeros(self.n_legs, bool)
        self.swing_t0 = np.zeros(self.n_legs)
        self.swing_p0 = np.zeros((self.n_legs, 3))
        self.foothold = np.zeros((self.n_legs, 3))
        self._prev_sched = np.ones(self.n_legs, bool)
        self.pending = np.zeros(self.n_legs, bool)  # lift-offs due but waiting for the other legs to land
        self.n_early = 0
        self.n_late = 0

    # ------------------------------------------------------------------ clock
    def phase(self, t_s: float) -> np.ndarray:
        return ((t_s - self.t_clock0) / self.cfg.period_s + self.offsets) % 1.0

    def scheduled_stance(self, t_s: float) -> np.ndarray:
        return self.phase(t_s) < self.duty

    def start(self, t_s: float, first_leg: int | None = None) -> None:
        """Start walking: the clock is set so that ``first_leg``'s group (default: the first group) lifts off now."""
        if self.walking:
            return
        if first_leg is not None and self.lifted[first_leg]:
            first_leg = None
        first = float(np.min(self.offsets[~self.lifted])) if first_leg is None else float(self.offsets[first_leg])
        self.t_clock0 = t_s - (self.cfg.duty - first) * self.cfg.period_s - 1e-9
        self._prev_sched = np.ones(self.n_legs, bool)
        self.pending[:] = False
        self.walking = True

    def stop(self) -> None:
        """Stop walking: swings finish, no new lift-off."""
        self.walking = False
        self.pending[:] = False

    @property
    def all_down(self) -> bool:
        """No leg in a swing (a lifted leg is not a swing)."""
        return not bool(self.swinging.any())

    # ------------------------------------------------------------------ modes
    def update(self, t_s: float, foot_pos_world: np.ndarray, foot_contact: np.ndarray) -> np.ndarray:
        """Advance the modes to ``t_s``; returns (n_legs,) bool, True = stance (a contact for the WBC)."""
        cfg = self.cfg
        sched = self.scheduled_stance(t_s)
        self.pending |= self._prev_sched & ~sched & ~self.swinging & ~self.lifted
        self._prev_sched = sched
        self.pending &= ~sched  # a lift-off postponed past its clock swing is skipped
        if self.walking:
            for i in np.flatnonzero(self.pending):
                # only while every leg of the other groups stands: a late touchdown delays the lift-off
                others = (self.offsets != self.offsets[i]) & ~self.lifted
                if self.swinging[others].any():
                    continue
                self.pending[i] = False
                self.swinging[i] = True
                self.swing_t0[i] = t_s
                self.swing_p0[i] = foot_pos_world[i]
                self.foothold[i] = foot_pos_world[i]
        for i in np.flatnonzero(self.swinging):
            ts = t_s - self.swing_t0[i]
            if foot_contact[i] and ts >= cfg.touchdown_min_s and ts >= 0.5 * cfg.swing_s:
                self.swinging[i] = False
                if ts < cfg.swing_s - 0.02:
                    self.n_early += 1
            elif ts >= cfg.swing_s + cfg.late_max_s:
                self.swinging[i] = False
            elif ts >= cfg.swing_s and not foot_contact[i] and ts - 0.0025 < cfg.swing_s:
                self.n_late += 1
        return ~self.swinging & ~self.lifted

    def swing_ref(self, leg: int, t_s: float) -> SwingRef:
        cfg = self.cfg
        return swing_trajectory(
            self.swing_p0[leg],
            self.foothold[leg],
            cfg.swing_height_m,
            t_s - self.swing_t0[leg],
            cfg.swing_s,
            cfg.late_descent_m_s,
        )

    def swing_time_left(self, leg: int, t_s: float) -> float:
        return max(0.0, self.cfg.swing_s - (t_s - self.swing_t0[leg]))

    def contact_table(self, t_s: float, dt_s: float, n: int) -> np.ndarray:
        """(n, n_legs) predicted contacts at ``t_s + k dt_s``, k = 0..n-1 (row 0 = the current modes).

        A swinging leg is predicted down once its swing time is over; a leg lifts off again only at
        a clock swing that starts after ``t_s`` (an early touchdown keeps its foot down) and only
        while walking.
        """
        cfg = self.cfg
        out = np.zeros((n, self.n_legs), bool)
        out[0] = ~self.swinging & ~self.lifted
        for k in range(1, n):
            tk = t_s + k * dt_s
            ph = self.phase(tk)
            lift_t = tk - (ph - self.duty) * cfg.period_s  # start of the clock swing containing tk
            for i in range(self.n_legs):
                if self.lifted[i]:
                    out[k, i] = False
                elif self.swinging[i]:
                    landed = tk - self.swing_t0[i] >= cfg.swing_s
                    out[k, i] = landed and not (
                        self.walking and ph[i] >= self.duty[i] and lift_t[i] > self.swing_t0[i] + 1e-6
                    )
                elif self.walking and ph[i] >= self.duty[i]:
                    out[k, i] = lift_t[i] <= t_s
                else:
                    out[k, i] = True
        return out

    # ------------------------------------------------------------------ footholds
    def plan_footholds(
        self,
        t_s: float,
        base_xy: np.ndarray,
        yaw_rad: float,
        vel_xy: np.ndarray,
        vel_cmd_xy: np.ndarray,
        yaw_rate_cmd: float,
    ) -> None:
        """Raibert footholds (world) for the legs in swing; z stays at the lift-off height (blind)."""
        cfg = self.cfg
        for i in np.flatnonzero(self.swinging):
            t_left = self.swing_time_left(i, t_s)
            yaw_td = yaw_rad + yaw_rate_cmd * (t_left + 0.5 * cfg.stance_s)
            c, s = np.cos(yaw_td), np.sin(yaw_td)
            nominal = base_xy + vel_cmd_xy * t_left + np.array([[c, -s], [s, c]]) @ self.nominal_xy[i]
            step = 0.5 * cfg.stance_s * vel_xy + cfg.raibert_gain_s * (vel_xy - vel_cmd_xy)
            n = np.linalg.norm(step)
            if n > cfg.max_step_m:
                step *= cfg.max_step_m / n
            self.foothold[i, :2] = nominal + step
            self.foothold[i, 2] = self.swing_p0[i, 2]
