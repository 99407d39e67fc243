"""Friction estimate of the whole-body controllers: the ground's friction coefficient, from what the robot senses.

A stance foot the QP holds still (zero acceleration) moves only if the ground cannot carry the force
the QP asked of it. So a stance foot that slides tells two things at once: the ground is more slippery
than the QP's cone assumed, and its friction coefficient is at most the ratio of tangential to normal
force that the QP asked for that foot when the slide began (the ground gave way at it). This follows
Focchi et al., "Slip Detection and Recovery for Quadruped Robots" (HyQ): slip from the stance feet's
velocity, proprioception only; the coefficient from the contact forces at slip; the whole-body
controller's cones updated with it.

Inputs per control step (``FrictionEstimator.update``), per stance foot:

- its horizontal speed (m/s) from the state the controller gets (``J_foot v``): exact under the
  ``ideal`` profile, from the state estimate under ``realistic``;
- the ratio ``|f_t| / f_z`` of the force the QP asked for it at the previous step;
- whether it carries load (touches the ground and was asked for more than the minimum normal force).

The rule:

- a foot **slips** once its speed has been above ``slip_speed_m_s`` for ``slip_steps`` control steps in a
  row (a single noisy sample does not count), moving against the tangential force the QP asked the ground
  to give it (within 60 deg, ``slides_against``: a foot the ground cannot hold is pushed the other way by
  its leg; a foot that rolls on its sphere or moves as the body tips goes anyhow);
- at slip the estimate drops to ``margin`` x the force ratio asked of that foot when its speed first
  crossed the threshold (never below ``min_mu``, never up). While a foot keeps slipping it drops again
  by the factor ``margin`` every ``drop_interval_s``: a foot that slides has lost static friction, so the
  ratio asked of it meanwhile says nothing about the ground (kinetic friction carries what the ground
  gives), and the time between drops lets the lower cone stop the slide;
- the slides bracket the coefficient: ``upper``, the lowest ratio known to slide (asked at an onset, or
  the estimate a foot kept sliding at), and ``lower``, the highest estimate known to hold (no slip for
  ``recover_delay_s`` at it). Both are ratios the QP asked, so the bracket includes what the model gets
  wrong about the forces the feet really carry;
- once no foot has slipped for ``recover_delay_s`` and the bracket is wider than ``bracket_tol``, the
  estimate steps up to its geometric middle (a probe): a slide there lowers ``upper`` and sends the
  estimate back to ``lower``, which held. So the estimate converges to within ``bracket_tol`` below the
  ratio at which the ground gives way, instead of staying ``margin`` below it;
- after ``forget_s`` without a slip the bracket is forgotten and the estimate rises back toward the
  nominal value, slowly (``recover_tau_s``): a floor that became less slippery is found again, and one
  that did not shows it by the next slip.

While nothing slips the estimate is exactly ``nominal_mu``: on ground the controller's assumed friction
holds, the controller does what it did without the estimator, to the bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pedibench.core.errors import PedibenchError


@dataclass(frozen=True)
class FrictionEstimateConfig:
    """Settings of ``FrictionEstimator`` (speeds m/s, times s, coefficients dimensionless)."""

    nominal_mu: float = 0.6  # the estimate while nothing slips (the controller's assumed friction)
    min_mu: float = 0.05  # the estimate never goes lower
    # A stance foot held still by the QP creeps by < 5 mm/s in MuJoCo's soft contacts (ideal state); from the
    # realistic profile's state estimate it seems to move by 1.4 cm/s (median), 4 cm/s (p99), 12 cm/s (max) on
    # mu = 1 ground, in spikes; a slide on mu = 0.1 ground is 0.05-0.5 m/s, sustained.
    slip_speed_m_s: float = 0.05
    slip_steps: int = 8  # consecutive control steps above the speed before a foot counts as slipping (20 ms)
    margin: float = 0.8  # the estimate goes to this fraction of the force ratio asked at slip
    drop_interval_s: float = 0.1  # while a foot keeps slipping, the next drop comes this long after the last
    recover_delay_s: float = 1.0  # no slip for this long at an estimate: it holds (and the next probe may come)
    bracket_tol: float = 0.1  # probes stop once the lowest ratio that slid is within this fraction above the estimate
    forget_s: float = 5.0  # no slip for this long: the bracket is forgotten and the estimate rises toward nominal
    recover_tau_s: float = 10.0  # time constant of that rise

    def __post_init__(self):
        for name in ("nominal_mu", "min_mu", "slip_speed_m_s", "drop_interval_s", "recover_tau_s", "bracket_tol"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise PedibenchError(f"friction estimate setting {name}={v!r}: must be finite and > 0")
        if not self.min_mu <= self.nominal_mu:
            raise PedibenchError(f"friction estimate: min_mu={self.min_mu!r} must be <= nominal_mu={self.nominal_mu!r}")
        if not 0 < self.margin <= 1:
            raise PedibenchError(f"friction estimate setting margin={self.margin!r}: must be in (0, 1]")
        if not (isinstance(self.slip_steps, int) and self.slip_steps >= 1):
            raise PedibenchError(f"friction estimate setting slip_steps={self.slip_steps!r}: must be an integer >= 1")
        if not (math.isfinite(self.recover_delay_s) and self.recover_delay_s >= 0):
            raise PedibenchError(f"friction estimate setting recover_delay_s={self.recover_delay_s!r}: must be >= 0")
        if not (math.isfinite(self.forget_s) and self.forget_s >= self.recover_delay_s):
            raise PedibenchError(
                f"friction estimate setting forget_s={self.forget_s!r}: must be >= recover_delay_s"
                f"={self.recover_delay_s!r}"
            )


class FrictionEstimator:
    """The ground's friction coefficient as the controller sees it (``mu``), updated once per control step.

    Feet are indexed by leg (``n_legs``); per step only the given stance feet take part. ``slip_events``
    counts the drops, ``slipping`` (n_legs,) marks the feet that slipped at the last update; ``lower`` and
    ``upper`` are the bracket (None where unknown), ``probes`` counts the steps up.
    """

    def __init__(self, n_legs: int, cfg: FrictionEstimateConfig | None = None):
        self.cfg = cfg or FrictionEstimateConfig()
        self.n_legs = n_legs
        self.reset()

    def reset(self) -> None:
        self.mu = self.cfg.nominal_mu
        self._fast = [0] * self.n_legs  # consecutive steps above the slip speed, per leg (Python ints: read per leg)
        self._ratio_at_onset = np.zeros(self.n_legs)  # the ratio asked when the speed first crossed the threshold
        self.slipping = np.zeros(self.n_legs, bool)
        self.any_slipping = False  # slipping.any(), as a bool
        self._t_drop = -math.inf  # s, the last drop
        self._t_slip = -math.inf  # s, the last step any foot slipped
        self._t_prev: float | None = None
        self._t_held = -math.inf  # s, since when the estimate has been what it is without a slip
        self.slip_events = 0
        self.lower: float | None = None  # the highest estimate known to hold
        self.upper: float | None = None  # the lowest asked ratio known to slide
        self.probes = 0

    def _lower_upper(self, slid_ratio: float) -> None:
        """A slide at ``slid_ratio``: the lowest ratio known to slide; what held above it is not known to hold."""
        self.upper = slid_ratio if self.upper is None else min(self.upper, slid_ratio)
        if self.lower is not None and self.lower >= self.upper:
            self.lower = None

    def update(
        self,
        t_s: float,
        legs: tuple[int, ...] | list[int],
        speed_m_s: np.ndarray,
        force_ratio: np.ndarray,
        loaded: np.ndarray,
        against_force: np.ndarray | None = None,
    ) -> float:
        """Advance to time ``t_s`` with, per foot of ``legs``: its horizontal speed (m/s), the ratio
        ``|f_t| / f_z`` the QP asked of it at the previous step, whether it carried load then and (if given)
        whether it moves against the tangential force asked of it (``slides_against``). Returns the estimate."""
        cfg = self.cfg
        dt = 0.0 if self._t_prev is None else max(0.0, t_s - self._t_prev)
        self._t_prev = t_s
        self.slipping[:] = False
        # per foot on Python scalars (a few legs: numpy's per-element indexing costs more than the logic)
        fast = self._fast
        active = [False] * self.n_legs
        loaded_k = _as_list(loaded)
        speed_k = _as_list(speed_m_s)
        against_k = None if against_force is None else _as_list(against_force)
        any_slip = False
        for k, leg in enumerate(legs):
            if not loaded_k[k]:
                continue
            active[leg] = True
            if speed_k[k] > cfg.slip_speed_m_s and (against_k is None or against_k[k]):
                if fast[leg] == 0:
                    self._ratio_at_onset[leg] = force_ratio[k]
                fast[leg] += 1
                if fast[leg] >= cfg.slip_steps:
                    self.slipping[leg] = True
                    any_slip = True
            else:
                fast[leg] = 0
        for leg in range(self.n_legs):
            if not active[leg]:
                fast[leg] = 0  # a foot that is lifted or unloaded starts again
        self.any_slipping = any_slip
        if any_slip:
            self._t_slip = t_s
            # a foot that has just begun to slip: the ratio asked at its onset bounds the ground's friction
            onset = [self._ratio_at_onset[leg] for leg in range(self.n_legs) if self._fast[leg] == cfg.slip_steps]
            if onset:
                r = min(onset)
                self._lower_upper(r)
                new = cfg.margin * r
                if self.lower is not None:
                    new = max(new, self.lower)  # back to what held (a failed probe)
            elif t_s - self._t_drop >= cfg.drop_interval_s - 1e-9:
                self._lower_upper(self.mu)  # it kept sliding at the estimate
                new = cfg.margin * self.mu
            else:
                new = self.mu
            new = max(cfg.min_mu, new)
            if new < self.mu:
                self.mu = new
                self.slip_events += 1
                self._t_drop = t_s
            self._t_held = t_s
        elif self.mu < cfg.nominal_mu:
            quiet = t_s - self._t_slip
            if self.upper is not None and quiet >= cfg.forget_s:
                self.lower = self.upper = None  # the ground may have changed: search upward again
            if self.upper is None:
                if quiet >= cfg.recover_delay_s:
                    # exact for any step (a controller that updates it only now and then, mpc_wbc between reaches)
                    self.mu += (cfg.nominal_mu - self.mu) * -math.expm1(-dt / cfg.recover_tau_s)
            elif t_s - self._t_held >= cfg.recover_delay_s:
                self.lower = self.mu if self.lower is None else max(self.lower, self.mu)
                if self.upper > (1.0 + cfg.bracket_tol) * self.mu:
                    self.mu = min(cfg.nominal_mu, math.sqrt(self.mu * self.upper))
                    self.probes += 1
                    self._t_held = t_s
        return self.mu


def _as_list(x) -> list:
    return x.tolist() if isinstance(x, np.ndarray) else list(x)


def slide_against(vx: float, vy: float, fx: float, fy: float, cos_min: float = 0.5) -> bool:
    """``slides_against`` of one foot on floats, to the bit: velocity ``(vx, vy)`` m/s, asked force ``(fx, fy)`` N."""
    nv, nf = math.sqrt(vx * vx + vy * vy), math.sqrt(fx * fx + fy * fy)
    return nv > 0 and nf > 0 and -(vx * fx + vy * fy) >= cos_min * nv * nf


def slides_against(vel_xy_m_s: np.ndarray, force_t_xy_n: np.ndarray, cos_min: float = 0.5) -> np.ndarray:
    """(n,) whether each foot's horizontal velocity (n, 2) points against the tangential force (n, 2) the QP asked
    the ground to give it, within ``acos(cos_min)`` (60 deg). A foot the ground cannot hold is pushed by its leg
    the other way than the force it was to get, so it slides that way; a foot that rolls or tips moves anyhow."""
    v = np.asarray(vel_xy_m_s, float)
    f = np.asarray(force_t_xy_n, float)
    # the row norms as np.linalg.norm(axis=1) computes them (sqrt of the summed squares), without its overhead
    vv, ff = v * v, f * f
    nv, nf = np.sqrt(vv[:, 0] + vv[:, 1]), np.sqrt(ff[:, 0] + ff[:, 1])
    dot = -(v * f).sum(axis=1)
    return (nv > 0) & (nf > 0) & (dot >= cos_min * nv * nf)


FORCE_RATIO_EPS_N = 1e-6  # N: a contact force with f_z at or below this has no ratio (0)


def foot_force_ratios(forces_world_n: np.ndarray, eps_n: float = FORCE_RATIO_EPS_N) -> np.ndarray:
    """(n,) ``|f_t| / f_z`` of contact forces (n, 3) N, world frame (ground normal z); 0 where ``f_z <= eps_n``."""
    f = np.asarray(forces_world_n, float)
    fz = f[:, 2]
    return np.where(fz > eps_n, np.hypot(f[:, 0], f[:, 1]) / np.maximum(fz, eps_n), 0.0)


__all__ = ["FrictionEstimateConfig", "FrictionEstimator", "foot_force_ratios", "slide_against", "slides_against"]
