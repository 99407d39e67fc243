"""``wbc_qp``'s settings: ``WbcConfig``, the robot scaling of its lengths and forces, and its range check.

A leaf module (no other ``wbc_*`` import) so that the QP (``wbc_problem``), the observer (``wbc_observer``)
and the controller (``wbc_qp``) all read the settings without importing each other.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, replace

from pedibench.baselines.drive_model import check_drive_model

from pedibench.core.errors import PedibenchError, UnknownNameError
from pedibench.robots.model import RobotModel


@dataclass(frozen=True)
class WbcConfig:
    """Gains (1/s^2, 1/s), weights (dimensionless), limits and timing of the controller."""

    # DAQP: the fastest installed solver that passes the accuracy tests (docs/performance.md); OSQP,
    # quadprog, proxqp and clarabel stay selectable as ``wbc_qp:<solver>`` or ``wbc_qp:solver=<name>``.
    solver: str = "daqp"
    # Friction coefficient of the QP's cones (ground is 1.0 by default). With ``friction_estimate`` on (the
    # default) it is the estimate's nominal value, where it starts and where it returns to; ``wbc_qp:mu=X``
    # alone fixes the cones at X (the estimate off, unless ``friction_estimate=true`` is given too).
    mu: float = 0.6
    # Friction estimate (baselines/friction_estimate.py): stance feet that slide lower the cones.
    friction_estimate: bool = True
    friction_min_mu: float = 0.05
    friction_slip_speed_m_s: float = 0.05
    friction_slip_steps: int = 8
    friction_level_slope: float = 0.3  # |v_z| / |v_xy| of a slide that counts (17 deg)
    # While the observer's unexplained force on the base exceeds this (a hard push, a door pulled at 200 N),
    # the stance forces the QP asks are not what the ground carries: slides then do not count.
    friction_trust_force_n: float = 60.0
    f_min_n: float = 10.0  # minimum normal force of a stance foot
    f_max_n: float = 600.0
    torque_limit_nm: float = 80.0
    joint_limit_horizon_s: float = 0.1  # joint limits become qdd bounds over this horizon
    qdd_max_rad_s2: float = 1000.0
    knee_min_bend_rad: float = 0.05
    # hard CoM constraint in the swing phase: the CoM, extrapolated over the horizon, stays this
    # far inside the LF-LH-RH triangle, whatever the foot task asks (the soft CoM task aims deeper)
    com_hard_margin_m: float = 0.03
    com_hard_horizon_s: float = 0.25
    com_hard_acc_max_m_s2: float = 5.0
    # timing
    shift_duration_s: float = 1.0  # four-foot phase: CoM shift, then RF unloading
    unload_start_s: float = 0.5
    swing_ref_omega_rad_s: float = 6.0  # bandwidth of the swing reference filter
    reach_radius_m: float = 0.65  # swing goal kept within this distance of the starting hip (HFE)
    swing_min_height_m: float = 0.03  # swing goal at least this far above the stance feet
    over_back_m: float = 0.1  # goals this far inward of / behind the hip are at most this far above it
    unreachable_tol_m: float = 0.02  # settled foot farther than this from the target: "unreachable"
    # High reach (baselines/wbc_high_reach.py): a target out of the reach ball and above the hip by
    # this much plans a whole-body pose (base raised, rolled and pitched) and ramps the base there.
    # Far targets near the hip's height are left to the clamp: raising the hip does little for them,
    # and the far sideways poses it plans there lost a stance foot (far_range_tracking, docs/scenes.md).
    high_reach: bool = True
    high_reach_above_hip_m: float = 0.15
    high_reach_ramp_s: float = 0.7  # min-jerk ramp of the base references to each planned pose
    high_reach_replan_m: float = 0.05  # re-plan once the target has moved this far from the planned one
    high_reach_knee_min_rad: float = 0.1  # the pose's least knee bend (the QP's own bound is knee_min_bend_rad)
    high_reach_tilt_max_rad: float = 0.7  # |roll|, |pitch| of the planned base
    high_reach_extra_margin_m: float = 0.01  # the pose's CoM margin beyond com_hard_margin_m
    high_reach_max_error_m: float = 0.02  # a pose whose foot falls farther short of the target is not used
    # foot_ki while the mode is engaged: a stretched leg pressing a spring needs its force built
    # within a press's time
    high_reach_foot_ki: float = 3000.0
    # task gains
    foot_kp: float = 400.0
    foot_kd: float = 40.0
    foot_err_max_m: float = 0.1  # saturates the position error so far targets don't explode
    foot_fade_m: float = 0.05  # beyond this error the foot weight fades as (fade / error)^2
    # Integral of the foot error (1/s^3): the legs are light, so the acceleration-level PD is a
    # soft spring in force terms (a 2 kg payload would make it sag ~15 cm); the integral removes that.
    foot_ki: float = 800.0
    foot_int_max_m_s2: float = 50.0
    com_kp: float = 100.0
    com_kd: float = 20.0
    base_z_kp: float = 100.0
    base_z_kd: float = 20.0
    ori_kp: float = 100.0
    ori_kd: float = 20.0
    posture_kp: float = 30.0
    posture_kd: float = 10.0
    # external base wrench observer (a sustained push would otherwise be unmodelled)
    observer: bool = True
    observer_tau_s: float = 0.05  # low-pass time constant of the estimate
    observer_max_force_n: float = 300.0
    observer_max_moment_nm: float = 100.0
    # Largest load (N, straight down) the observer attributes to a mass hanging at the swing foot and
    # feeds to the QP as a known foot force: 3.5 kg covers the payload experiment (up to 3 kg) and the
    # 2 kg backpack. Only the downward vertical part counts: a push on a button, door or box is not
    # compensated (wbc_observer says why); 0 turns the load off.
    foot_load_max_n: float = 35.0
    # The load's inertia (fitted mass x the QP's foot acceleration) is part of the known foot force:
    # without it a 2 kg load makes the foot oscillate by a few cm (a lighter leg in the model).
    foot_load_inertia: bool = True
    # Until the swing foot first leaves the ground the load is invisible (the ground carries it) and a
    # heavy one keeps the foot down: meanwhile the assumed load rises at this rate (N/s, 0.5 s to the max).
    foot_load_probe_n_s: float = 70.0
    # The mass is fitted only while the foot touches nothing; the contact flag sees only the ground, so an
    # object (door, box, button) is told by a horizontal foot force the load does not explain, beyond this.
    foot_load_contact_n: float = 8.0
    foot_load_holdoff_s: float = 0.2  # and the fit waits this long after the last contact
    # Foot hold: a foot that held its goal and is then pushed off it (> foot_hold_push_m from its reference,
    # the goal unchanged) by an external force beyond foot_hold_min_n holds against that force, up to
    # foot_hold_max_n: the joints add the observer's estimate of it (as for the load), until the goal moves.
    # A foot blocked short of its goal by an object never held it, so is not pressed harder (no wind-up).
    foot_hold: bool = True
    foot_hold_settle_s: float = 0.3  # the goal unchanged this long, its reference within foot_hold_ref_m
    foot_hold_ref_m: float = 0.06
    foot_hold_tol_m: float = 0.01  # and the foot within this of the reference: the foot holds its goal
    foot_hold_push_m: float = 0.015
    foot_hold_min_n: float = 8.0
    foot_hold_max_n: float = 40.0
    # Brace (baselines/brace.py): while the held foot is pushed, the CoM reference moves to the nearest point
    # at which the stance feet carry brace_safety x the push within the (estimated) friction, brace_margin_m
    # inside the support triangle, at up to brace_speed_m_s. Where friction is ample it does not move at all.
    # The push it braces against is the foot hold's estimate, so it needs foot_hold (brace without it is refused).
    brace: bool = True
    brace_safety: float = 1.15
    brace_margin_m: float = 0.05
    brace_speed_m_s: float = 0.2
    com_ref: str = "incenter"  # CoM target in the LF-LH-RH triangle: "incenter" (largest margin) or "centroid"
    # The joints' damping and friction in the model (baselines/drive_model.py): "auto" (identified values on an
    # estimated state, ideal joints on an exact one), "identified" or "off"
    drive_model: str = "auto"
    lean_gain: float = 0.5  # CoM shifts against the estimated push: this fraction of the CoP shift it causes
    contact_kd: float = 0.0  # optional damping of stance-foot velocity (0: exact zero acceleration)
    # task weights
    w_foot: float = 100.0
    w_com: float = 50.0
    w_base_z: float = 10.0
    w_ori: float = 10.0
    w_posture: float = 0.5
    w_qdd: float = 1e-4
    w_force: float = 1e-5
    osqp_eps: float = 1e-6

    def __post_init__(self):
        check_ranges(self)  # every construction (presets, for_robot, replace, overrides) is in range


# Lower bounds of the numeric settings (a user may set any field as ``wbc_qp:field=value``):
# ">0" strictly positive, ">=0" non-negative; fields not named here are free.
_POSITIVE = (
    "mu friction_min_mu friction_slip_speed_m_s friction_trust_force_n"
    " f_max_n torque_limit_nm joint_limit_horizon_s qdd_max_rad_s2 com_hard_horizon_s com_hard_acc_max_m_s2"
    " shift_duration_s swing_ref_omega_rad_s reach_radius_m unreachable_tol_m foot_err_max_m foot_fade_m"
    " foot_hold_settle_s foot_hold_ref_m foot_hold_tol_m foot_hold_push_m foot_hold_max_n"
    " observer_tau_s osqp_eps high_reach_ramp_s high_reach_replan_m high_reach_tilt_max_rad"
    " brace_safety brace_speed_m_s"
).split()


# Settings in metres are ANYmal C's sizes (the robot the controller was tuned on): on another robot
# they are multiplied by its ``RobotSpec.length_scale`` (exactly 1.0 for ANYmal C, whose settings so
# stay as written). ``unreachable_tol_m`` is an accuracy, like the benchmark's error metric: not scaled.
LENGTH_SETTINGS = (
    "reach_radius_m",
    "swing_min_height_m",
    "over_back_m",
    "foot_err_max_m",
    "foot_fade_m",
    "com_hard_margin_m",
    "high_reach_above_hip_m",
    "high_reach_replan_m",
    "high_reach_extra_margin_m",
    "high_reach_max_error_m",
    "brace_margin_m",
)


# The foot-load settings are forces sized for ANYmal C's payloads; the experiments scale payloads by the
# robot's ``mass_scale`` (experiments/README.md, Robots), so these scale with it (exactly 1.0 for ANYmal C).
FORCE_SETTINGS = ("foot_load_max_n", "foot_load_probe_n_s", "foot_load_contact_n")


def setting_value(default, text: str):
    """``text`` as a value of ``default``'s type (a ``field=value`` override). A bool takes true/false/1/0
    only: ``bool("false")`` is True. Raises ValueError."""
    if isinstance(default, bool):
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError(text)
        return text.lower() in ("true", "1")
    return type(default)(text)


def for_robot(cfg: WbcConfig, robot: RobotModel) -> WbcConfig:
    """``cfg`` with its ``LENGTH_SETTINGS`` and ``FORCE_SETTINGS`` scaled to ``robot`` (unchanged for ANYmal C)."""
    length, mass = robot.spec.length_scale, robot.spec.mass_scale
    if length == 1.0 and mass == 1.0:
        return cfg
    scaled = {k: getattr(cfg, k) * length for k in LENGTH_SETTINGS}
    return replace(cfg, **scaled, **{k: getattr(cfg, k) * mass for k in FORCE_SETTINGS})


def check_ranges(cfg: WbcConfig) -> None:
    """Raise ``PedibenchError`` naming the first setting out of its range (``_POSITIVE``: > 0, others >= 0) or
    the first inconsistent choice; ``WbcConfig`` runs it at construction."""
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if isinstance(v, bool) or not isinstance(v, int | float):
            continue
        if not math.isfinite(v) or (f.name in _POSITIVE and v <= 0) or (f.name not in _POSITIVE and v < 0):
            need = "> 0" if f.name in _POSITIVE else ">= 0"
            raise PedibenchError(f"wbc_qp setting {f.name}={v!r}: must be finite and {need}")
    if not 0 <= cfg.unload_start_s < cfg.shift_duration_s:
        raise PedibenchError(f"wbc_qp setting unload_start_s={cfg.unload_start_s!r}: must be in [0, shift_duration_s)")
    if cfg.friction_min_mu > cfg.mu:
        raise PedibenchError(f"wbc_qp setting friction_min_mu={cfg.friction_min_mu!r}: must be <= mu={cfg.mu!r}")
    if cfg.brace_safety < 1.0:
        raise PedibenchError(f"wbc_qp setting brace_safety={cfg.brace_safety!r}: must be >= 1")
    if cfg.com_ref not in ("incenter", "centroid"):
        raise UnknownNameError("wbc_qp com_ref", cfg.com_ref, ["incenter", "centroid"])
    check_drive_model(cfg.drive_model, "wbc_qp")
    if cfg.brace and not cfg.foot_hold:
        raise PedibenchError("wbc_qp setting brace=true needs foot_hold=true (the push it braces); set brace=false too")
