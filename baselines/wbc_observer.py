"""Wrench observer of the whole-body controllers: what the model misses on the base and the load hanging at the
swing foot, from measured motion."""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

import numpy as np
from pedibench.baselines.wbc_tasks import BASE_NV

from pedibench.robots.model import RobotModel

G = 9.81  # m/s^2
_XYZ = np.arange(3)[None, :, None]  # _foot_forces' block gather: x, y, z of each foot's rows


@functools.cache
def _foot_rows(n: int) -> np.ndarray:
    """(n, 1, 1) foot indices of _foot_forces' block gather, built once per foot count."""
    return np.arange(n)[:, None, None]


if TYPE_CHECKING:
    from pedibench.baselines.wbc_config import WbcConfig


class BaseWrenchObserver:
    """Estimates the external generalized force on the base coordinates (6,) and the load at the swing foot (3,).

    From the joint rows of ``M qdd + h = S'tau + J_c'f + J_s'f_s``, with ``qdd`` by finite
    difference of the measured velocity and ``tau`` the applied torques, each foot's force
    follows from its own leg's (3, 3) Jacobian block (a leg's joints move only its foot): the
    stance feet's contact forces and, in the swing phase, the swing foot's external force ``f_s``.

    Of ``f_s`` only a *load* is kept: a mass ``m`` hanging at the foot, from the vertical
    component (world frame) ``f_z = -m (g + a_z)`` with ``a_z`` the foot's measured vertical
    acceleration, fitted by least squares over the filter's window; the load is its weight
    ``m g`` (straight down), clipped to ``[0, foot_load_max_n]``. Fitting the mass rather than
    filtering ``f_z`` keeps the inertia apart: the controller adds ``-m`` x the foot acceleration
    it commands, where a filtered ``-m a_z``, fed back with the filter's lag, makes the leg
    oscillate. The rest of ``f_s`` is what the foot presses on (a button, a door, a box; an
    upward push fits a negative mass, clipped to 0): fed back, it would be integral action
    against a rigid object (the estimate grows by what the leg adds, the leg pushes harder, and
    so on, up to the clip), so it stays out of the foot's model and, as before, shows only in
    the base wrench. The mass is fitted only while the swing foot touches nothing (in contact the
    object carries an unknown share of the load, and friction on a door adds a vertical force; the
    fit is held): not on the ground, and no horizontal force beyond ``foot_load_contact_n`` that the
    load's inertia does not explain, for ``foot_load_holdoff_s``. Before the first lift-off the
    controller raises the load by ``probe_load``: the ground carries it there, unseen.

    The base rows then leave the unexplained wrench, with the stance forces and the load's weight
    removed (the load enters the QP once, as a known force at the foot), low-pass filtered with
    ``observer_tau_s`` (as the mass fit is). Whatever the QP's model misses on the base (a push,
    contact offsets, the reaction of an object at the foot) is fed back as a known term of the
    base dynamics.

    **Noisy inputs** (``update(..., noisy=True)``: the state is an estimate, ``pedibench.fidelity``): a
    finite difference of measured velocities at 400 Hz is mostly noise (0.02 rad/s of joint velocity
    noise is 11 rad/s^2 of ``qdd``), and the mass fit multiplies two such signals, ``f_z`` and ``g +
    a_z``, so the noise's variance enters the fit as a bias (a spurious or lost mass that filtering
    the product does not remove). With ``noisy``, ``qdd`` and the applied torques are low-pass filtered
    alike (``acc_filter_tau_s``) before the residual is formed, so the residual is the filtered one,
    consistent in time, and the products are of smooth signals. Exact inputs (the ``ideal`` profile)
    take the unfiltered path, unchanged.
    """

    def __init__(self, robot: RobotModel, cfg: WbcConfig, acc_filter_tau_s: float = 0.05):
        self.robot, self.cfg = robot, cfg
        # (n_legs, 3) Pinocchio v columns of each leg's joints
        self.leg_cols = np.array(
            [robot.pin_v_index[list(robot.spec.leg_joint_indices(leg))] for leg in robot.spec.legs]
        )
        self.estimate = np.zeros(BASE_NV)  # (6,) generalized force on the base coordinates (Pinocchio's, base frame)
        self.foot_load_world_n = np.zeros(3)  # (3,) N, world frame: the load at the swing foot (z <= 0 only)
        self.foot_mass_kg = 0.0  # kg, the fitted load mass (its weight clipped to foot_load_max_n)
        self._touch_t_s = -np.inf  # s, when the swing foot last touched something
        self._free_xy = (0.0, 0.0)  # N, world: filtered horizontal swing-foot force the load does not explain
        self.foot_force_world_n = np.zeros(3)  # (3,) N, world: filtered external force at the swing foot (all of it)
        self._fit = np.zeros(2)  # filtered -f_z (g + a_z) (N m/s^2) and (g + a_z)^2 (m^2/s^4): the mass fit
        self._prev: tuple | None = None
        self.acc_filter_tau_s = float(acc_filter_tau_s)  # s, the low-pass of qdd and torques on noisy inputs
        self._qdd_f: np.ndarray | None = None  # filtered qdd (nv,) and applied torque (nv,), noisy inputs only
        self._tau_f: np.ndarray | None = None
        self._gathers: dict[tuple, tuple] = {}  # per contact set: _foot_forces_of's flat gather indices

    def update(self, v: np.ndarray, t_s: float, tau_applied_nm: np.ndarray, noisy: bool = False) -> np.ndarray:
        """Advance with the velocity (nv,) now and the torques (n_joints,) applied since the last call;
        ``noisy``: they are measured and estimated, not exact (the class doc)."""
        if self._prev is not None:
            v0, t0, M, nle, Jc, contacts, J_swing, drift_swing, swing_touching = self._prev
            dt = t_s - t0
            if dt > 0:
                cfg = self.cfg
                qdd = (v - v0) / dt
                tau = np.zeros(len(v))
                tau[self.robot.pin_v_index] = tau_applied_nm
                if noisy:
                    qdd, tau = self._smooth(qdd, tau, dt)
                r = M @ qdd
                r += nle
                r -= tau
                swing = J_swing is not None
                J = np.concatenate((Jc, J_swing)) if swing else Jc  # (3 n, nv): stance feet, then swing
                f = self._foot_forces_of(J, r, contacts, swing)
                a = min(1.0, dt / cfg.observer_tau_s)
                if swing:
                    # Fitted only while the foot touches nothing: a contact (the ground before
                    # lift-off, a button) carries an unknown part of the load, which is then held.
                    # The ground flag sees only the ground: an object shows as a horizontal force that
                    # the load's inertia does not explain (filtered, so noise does not trip it).
                    # The 2- and 3-vector arithmetic on Python floats, each component as numpy computes it.
                    ax, ay, az = (J_swing @ qdd + drift_swing).tolist()  # m/s^2, the foot's measured acceleration
                    fsx, fsy, fsz = f[-1].tolist()
                    g_a = G + az  # g + the foot's vertical acceleration
                    fit0, fit1 = self._fit.tolist()
                    fit0, fit1 = fit0 + a * (-fsz * g_a - fit0), fit1 + a * (g_a * g_a - fit1)
                    mass_kg = min(max(fit0 / max(fit1, 1.0), 0.0), cfg.foot_load_max_n / G)
                    free_x, free_y = fsx + mass_kg * ax, fsy + mass_kg * ay
                    ox, oy = self._free_xy
                    ox, oy = ox + a * (free_x - ox), oy + a * (free_y - oy)
                    self._free_xy = (ox, oy)
                    # the norms as np.linalg.norm computes a 2-vector's (tests/test_wbc_float_paths.py)
                    n_free = max(math.sqrt(free_x * free_x + free_y * free_y), math.sqrt(ox * ox + oy * oy))
                    touch = n_free > cfg.foot_load_contact_n
                    # the whole external force at the swing foot, filtered (the controller's foot hold reads it)
                    px, py, pz = self.foot_force_world_n.tolist()
                    self.foot_force_world_n[:] = (px + a * (fsx - px), py + a * (fsy - py), pz + a * (fsz - pz))
                    if swing_touching or touch:
                        self._touch_t_s = t_s
                    # a contact that has just ended may come back (a sliding foot): wait before refitting
                    elif t_s - self._touch_t_s > cfg.foot_load_holdoff_s:
                        self._fit = np.array([fit0, fit1])
                        self._set_mass(mass_kg)
                    # the load's weight leaves the base rows (the QP has it at the foot); the rest of the
                    # swing foot's force (the load's inertia, a push) stays in the base wrench
                    f[-1] = self.foot_load_world_n
                w = (r[:BASE_NV] - J[:, :BASE_NV].T @ f.ravel()).tolist()
                # clipped (min(max()) is np.clip's value, NaN passing through) and filtered on floats
                c_f, c_m = cfg.observer_max_force_n, cfg.observer_max_moment_nm
                lim = (c_f, c_f, c_f, c_m, c_m, c_m)
                est = self.estimate.tolist()
                self.estimate = np.array(
                    [e + a * (min(max(x, -c), c) - e) for e, x, c in zip(est, w, lim, strict=True)]
                )
        return self.estimate

    def _foot_forces_of(self, J: np.ndarray, r: np.ndarray, contacts: tuple[int, ...], swing: bool) -> np.ndarray:
        """``_foot_forces(J, r, leg_cols[legs])`` of the stance feet ``contacts`` (and the swing foot last where
        ``swing``), with the gathers' flat indices built once per contact set."""
        key = (contacts, swing)
        idx = self._gathers.get(key)
        if idx is None:
            legs = list(contacts) if not swing else [*contacts, self.robot.spec.swing_index]
            cols = self.leg_cols[legs]
            n, nv = len(legs), J.shape[1]
            # blocks_t[k, i, j] = J[3k + j, cols[k, i]]: the transposed (3, 3) Jacobian of foot k in its leg's joints
            rows_j = 3 * np.arange(n)[:, None, None] + np.arange(3)[None, None, :]
            idx = self._gathers[key] = (rows_j * nv + cols[:, :, None], cols.reshape(n, 3, 1), cols)
        flat, rhs_idx, cols = idx
        try:
            return np.linalg.solve(J.take(flat), r.take(rhs_idx))[..., 0]
        except np.linalg.LinAlgError:  # a singular leg: the general path (its least-squares fallback)
            return self._foot_forces(J, r, cols)

    def _smooth(self, qdd: np.ndarray, tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """First-order low-pass of ``qdd`` and ``tau`` alike (the same lag, so their residual is consistent)."""
        if self._qdd_f is None or self._tau_f is None:
            self._qdd_f, self._tau_f = qdd.copy(), tau.copy()
        else:
            b = dt / (dt + self.acc_filter_tau_s)
            self._qdd_f += b * (qdd - self._qdd_f)
            self._tau_f += b * (tau - self._tau_f)
        return self._qdd_f, self._tau_f

    def _set_mass(self, mass_kg: float) -> None:
        weight_n = min(max(mass_kg * G, 0.0), self.cfg.foot_load_max_n)  # np.clip's value on a float, faster
        self.foot_load_world_n = np.array([0.0, 0.0, -weight_n])
        self.foot_mass_kg = -self.foot_load_world_n[2] / G

    def probe_load(self, dt_s: float) -> None:
        """Raise the load by ``foot_load_probe_n_s`` x ``dt_s`` (up to ``foot_load_max_n``): called while the swing
        foot has not yet left the ground, where the load cannot be seen (the ground carries it) and, unmodelled,
        can keep a heavy foot down. The fit starts from the probed mass once the foot is free."""
        self._set_mass(self.foot_mass_kg + self.cfg.foot_load_probe_n_s * dt_s / G)
        self._fit = np.array([self.foot_mass_kg * G * G, G * G])

    @staticmethod
    def _foot_forces(J: np.ndarray, r: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(n, 3) foot forces from the leg rows ``r[cols] = J_leg' f`` of the residual, one batched 3x3 solve."""
        n = len(cols)
        # blocks[k] = J[3k:3k+3, cols[k]]: the (3, 3) Jacobian of foot k in its own leg's joints
        blocks = J.reshape(n, 3, -1)[_foot_rows(n), _XYZ, cols[:, None, :]]
        rhs = r[cols][..., None]
        try:
            return np.linalg.solve(blocks.transpose(0, 2, 1), rhs)[..., 0]
        except np.linalg.LinAlgError:  # an exactly singular leg (never in use: knees keep a bend)
            return np.stack([np.linalg.lstsq(b.T, y[:, 0], rcond=None)[0] for b, y in zip(blocks, rhs, strict=True)])

    def load_wrench_base(self) -> np.ndarray:
        """(6,) the load's generalized force on the base coordinates (with the last remembered swing Jacobian)."""
        if self._prev is None or self._prev[6] is None:
            return np.zeros(BASE_NV)
        return self._prev[6][:, :BASE_NV].T @ self.foot_load_world_n

    def remember(
        self,
        v: np.ndarray,
        t_s: float,
        M: np.ndarray,
        nle: np.ndarray,
        Jc: np.ndarray,
        contacts: tuple[int, ...],
        J_swing: np.ndarray | None = None,
        drift_swing: np.ndarray | None = None,
        swing_touching: bool = False,
    ) -> None:
        """Keep this step's velocity (nv,), mass matrix (nv, nv), nonlinear effects (nv,), contact Jacobian
        (3 n_c, nv) and, in the swing phase, the swing foot's Jacobian (3, nv) and drift ``Jdot v`` (3,)
        (world-aligned) and whether it touches something."""
        sw = None if J_swing is None else (J_swing.copy(), np.asarray(drift_swing, float).copy())
        self._prev = (v.copy(), t_s, M, nle, Jc, contacts, *(sw or (None, None)), bool(swing_touching))
