"""``mpc_wbc``'s settings: ``MpcWbcConfig``, the gait presets, their scaling to a robot and the parsing of
``mpc_wbc:field=value,...``."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, replace

from pedibench.baselines.convex_mpc import MpcConfig
from pedibench.baselines.gait import FOUR_LEG_KINDS, THREE_LEG_KINDS, GaitConfig
from pedibench.baselines.tripod import THREE_LEG_POLICIES, FootFilterConfig
from pedibench.baselines.wbc_config import WbcConfig, setting_value
from pedibench.baselines.wbc_config import for_robot as wbc_for_robot

from pedibench.core.errors import PedibenchError, UnknownNameError
from pedibench.robots.model import RobotModel

THREE_LEG_MODES = ("walk3", "stopping3", "hold3")  # the planner's modes with the foot kept up, the gait on three legs

# The three-legged schedule walked when the user names none (docs/mpc_wbc.md: measured)
DEFAULT_THREE_LEG_GAIT = "walk3"

# Timing of the three-legged schedules (docs/mpc_wbc.md: how each was measured):
# walk3: each stance leg swings 0.2 s, then 0.1 s on all three (the CoM shift), 0.9 s a cycle;
# hop3: the three in phase, 0.25 s stance and a 0.1 s flight
THREE_LEG_TIMING = {
    "walk3": {"period_s": 0.9, "duty": 1.0 - 0.2 / 0.9, "swing_height_m": 0.08},
    "hop3": {"period_s": 0.35, "duty": 0.25 / 0.35, "swing_height_m": 0.06},
}


def _three_leg_gait() -> GaitConfig:
    return GaitConfig(kind=DEFAULT_THREE_LEG_GAIT, **THREE_LEG_TIMING[DEFAULT_THREE_LEG_GAIT])


# ... and the one walked with a load at the foot: carry --quick, seeds 0-3 (8 episodes), 2 kg: hop3 no fall and
# 7 reached, walk3 3 falls and 4 reached (its two-foot phases hold the load at the torque limit)
LOADED_THREE_LEG_GAIT = "hop3"


def _loaded_three_leg_gait() -> GaitConfig:
    return GaitConfig(kind=LOADED_THREE_LEG_GAIT, **THREE_LEG_TIMING[LOADED_THREE_LEG_GAIT])


def _walk_wbc() -> WbcConfig:
    # While walking the MPC forces set the base motion: the CoM task only damps the velocity error.
    return WbcConfig(solver="daqp", f_min_n=5.0, w_com=5.0, com_kp=0.0, com_kd=10.0, w_posture=0.2, w_ori=1.0)


def _walk3_wbc() -> WbcConfig:
    # On three legs each swing leaves a line of support and the trunk tips toward the lifted corner:
    # the orientation task weighs 20 (trot: 1). Largest tilt in a 4.5 s walk3 test walk: 14.9 deg at
    # w_ori 1, 9.5 at 10, 8.2 at 20 (hop3: 15.7, 9.5, 8.6).
    return replace(_walk_wbc(), w_ori=20.0)


@dataclass(frozen=True)
class MpcWbcConfig:
    """Planner limits (m, m/s, rad), timing (s) and the configs of the three parts."""

    mpc: MpcConfig = field(default_factory=MpcConfig)
    gait: GaitConfig = field(default_factory=GaitConfig)  # four legs (the foot put down)
    gait3: GaitConfig = field(default_factory=_three_leg_gait)  # three legs (the foot kept up)
    gait3_load: GaitConfig = field(default_factory=_loaded_three_leg_gait)  # three legs, a load at the foot
    foot3: FootFilterConfig = field(default_factory=FootFilterConfig)  # the lifted foot's reference
    # on three legs, with the foot above its hip's abduction axis, the foot's goal stays where the abduction
    # reaches it (foot3_haa_margin_rad inside its range) with the trunk rolled at most foot3_roll_max_rad
    # (tripod.LevelLegReach). Without it a high, outward target in teleop_tracking put RF's HAA at its end
    # stop and the foot task rolled the trunk 14 deg in 0.7 s: a fall. 0.12 rad: flat teleop final error
    # 0.0071 m (0.0093 with 0.07)
    foot3_level_reach: bool = True
    foot3_haa_margin_rad: float = 0.0
    foot3_roll_max_rad: float = 0.12
    # when to walk on three legs (baselines/tripod.py): "off", "auto" (the foot already up or loaded),
    # "always" (a standing start too: the foot lifts first)
    three_legs: str = "auto"
    reach_radius3_m: float = 0.35  # on three legs the base goal keeps the target this far from RF's hip
    v3_max_m_s: float = 0.45  # forward speed limit on three legs (sideways: v_lat_max_m_s)
    # a moving target: its velocity (finite differences low-passed over target_vel_tau_s; a step faster
    # than target_speed_max_m_s is a jump and ignored) feeds the walk on three legs forward, and the walk
    # starts once the target will be out of reach target_lead_s ahead
    target_speed_max_m_s: float = 1.0
    target_vel_tau_s: float = 0.2
    target_lead_s: float = 0.5
    target_still_m_s: float = 0.05  # a walk on three legs stops at its goal only once the target is this slow
    lift_wait_s: float = 0.3  # "always": the foot is this long into wbc_qp's swing before the walk starts
    # weighing the foot (tripod.weigh_first): it rises this far above where it stood and stays there weigh_s
    # (within weigh_tol_m) while wbc_qp's observer fits the load, at most weigh_max_s into wbc_qp's swing.
    # The fit holds while the foot moves (backpack_transport: 0.44 kg of a 2 kg bag swinging on a moving foot;
    # still, 1.65 kg 0.45 s into the swing)
    weigh_lift_m: float = 0.15
    weigh_tol_m: float = 0.04
    weigh_s: float = 0.3
    weigh_max_s: float = 1.2
    # a walk on three legs from wbc_qp's reach (the base raised and tilted by its pose, RF still swinging): the
    # three feet first stand this long under the locomotion QP before the first lift-off (without a load the
    # velocity command is braked to rest meanwhile)
    walk3_settle_s: float = 0.3
    wbc_walk: WbcConfig = field(default_factory=_walk_wbc)
    wbc_walk3: WbcConfig = field(default_factory=_walk3_wbc)  # the whole-body QP on three legs
    wbc_reach: WbcConfig = field(default_factory=WbcConfig)
    mpc_period_s: float = 0.02  # MPC re-solved this often (the WBC runs every physics step)
    v_max_m_s: float = 0.6  # forward
    v_lat_max_m_s: float = 0.25
    rough_spread_m: float = 0.03  # foot heights spread more than this: slow down, fully at twice it
    rough_speed_factor: float = 0.5
    # on rough ground (the same spread test) a swing aims this far below the height where the feet stand: a
    # foot that meets a higher cell touches down early (which ends its swing), one over a lower cell no
    # longer descends late while its diagonal holds the trunk alone. 5 cm: about one standard deviation of
    # a cell's height less the mean of four others on the paper's terrain (+-8 cm uniform); measured 3-5 cm
    rough_touchdown_drop_m: float = 0.05
    yaw_rate_max_rad_s: float = 0.6
    acc_max_m_s2: float = 0.6  # the velocity command ramps at this rate
    pos_gain_1_s: float = 2.0  # velocity command <= gain x distance to the goal
    dec_m_s2: float = 0.3  # and <= the speed that brakes at this rate to the goal
    yaw_gain_1_s: float = 1.5
    goal_tol_m: float = 0.06  # stop walking within this of the base goal
    near_m: float = 0.15  # within this of the goal, stop as soon as the target is comfortably reachable
    stall_s: float = 1.5  # within 2 near_m, stop if the distance has not shrunk by stall_progress_m for this long
    stall_progress_m: float = 0.02
    heading_dist_m: float = 0.3  # farther than this from the goal, the heading points at it
    goal_yaw_tol_rad: float = 0.1
    settle_s: float = 0.25  # then wbc_qp's own landing phase waits for rest on all four feet
    com_lead_max_m: float = 0.1  # the MPC's position reference runs at most this far from the CoM
    replan_tol_m: float = 0.05
    # reach placement: the target ends up this far in front of RF's hip (horizontally, heading
    # frame), from a comfortable reach radius and the target's height, and this far outward
    reach_radius_m: float = 0.45
    reach_fwd_min_m: float = 0.15
    reach_fwd_max_m: float = 0.4
    reach_out_m: float = 0.08
    # Walk or not: a target that wbc_qp's own swing goal from the current stance (wbc_qp.clamp_target)
    # misses by at most this is reached without walking. The benchmark's reach criterion (workspace
    # reach_tol_m), not scaled with the robot: an accuracy, like wbc_qp's unreachable_tol_m.
    stance_reach_tol_m: float = 0.05
    # Stop a walk early, near its goal, only once the target is comfortably inside wbc_qp's reach:
    # this far inside its reach ball, in front of the hip, and at least over_back_margin_m from its
    # over-the-back zone (the base goal puts the target there; stopping early must not cost accuracy).
    over_back_margin_m: float = 0.04
    reachable_margin_m: float = 0.08
    walk_min_m: float = 0.15  # walking must bring the target at least this much closer
    # A walk that stops on a footprint admitting no three-leg stance steps in place this many times at
    # most (then reach is entered anyway and the stance error reaches the caller)
    replant_max: int = 2
    # ... and once it has stepped, until the stance triangle's inradius is at least this share of the
    # nominal footprint's (one that barely admits the stance leaves the CoM a few mm beyond the margin)
    replant_inradius_frac: float = 0.5
    # The walk's stance feet feed wbc_qp's friction estimate too (off: only the reaches do, as before): a
    # trot that starts on ice before any reach has found it lowers its cones at the first slides
    walk_friction_estimate: bool = True
    # a walking stance foot feeds it only this long after it became a contact: under `realistic` the estimated
    # speed of a foot that has just touched down reads 0.14 m/s on mu = 0.8 (a slide, 23 ms after touchdown,
    # lowered the estimate to 0.095 and a far-range episode fell)
    walk_friction_settle_s: float = 0.06
    # After a walk with a load (below), a target this much higher than the swing foot is approached by
    # lifting first: the foot rises in place to the target's height, then moves over (wbc_qp's swing goes
    # straight at its goal, through whatever stands between, like a box's rim the walk stopped in front of)
    lift_first_min_m: float = 0.15
    lift_first_tol_m: float = 0.05  # ... until the foot is this close to the point above where it stood
    lift_first_max_s: float = 3.0  # ... or this long after the reach began (its landing and CoM shift included)
    # ... only while carrying at least this load (x the robot's mass_scale), as fitted by wbc_qp's
    # observer in the reach the walk interrupted: the bag hangs on the shank around the foot, and the
    # extra second of a lift costs unloaded reaches in 5 s workspace episodes (218 vs 226 of 300)
    lift_first_min_load_kg: float = 0.5
    hang_s: float = 0.03  # a stance foot without contact this long probes down instead of being a contact
    probe_depth_m: float = 0.01  # ... toward a point this far below where it hangs
    w_force_track: float = 1.0  # WBC weight on |f - f_mpc|^2 (per N^2)
    w_swing: float = 100.0
    swing_kp: float = 600.0
    swing_kd: float = 50.0

    def __post_init__(self):
        # parse_arg turns these into PedibenchErrors that name the setting
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float):
                continue
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"{f.name}={v}: expected a finite value >= 0")
        if not self.replant_inradius_frac <= 1.0:
            raise ValueError(f"replant_inradius_frac={self.replant_inradius_frac}: expected a share in [0, 1]")
        # divisors (rough_spread_m: mpc_wbc_walk's slow-down on rough ground) and periods
        for name in ("mpc_period_s", "v_max_m_s", "goal_tol_m", "rough_spread_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}={getattr(self, name)}: expected a value > 0")
        if self.three_legs not in THREE_LEG_POLICIES:
            raise ValueError(f"three_legs={self.three_legs!r}: expected one of {', '.join(THREE_LEG_POLICIES)}")
        if self.gait.kind not in FOUR_LEG_KINDS or {self.gait3.kind, self.gait3_load.kind} - set(THREE_LEG_KINDS):
            raise ValueError(
                f"gait {self.gait.kind!r} must be four-legged, gait3 {self.gait3.kind!r} and gait3_load "
                f"{self.gait3_load.kind!r} three-legged"
            )


# Planner settings in metres are ANYmal C's sizes: on another robot they are multiplied by its
# ``RobotSpec.length_scale`` (exactly 1.0 for ANYmal C), as the whole-body settings are (wbc_qp.for_robot).
LENGTH_SETTINGS = (
    "rough_spread_m",
    "rough_touchdown_drop_m",
    "goal_tol_m",
    "near_m",
    "stall_progress_m",
    "heading_dist_m",
    "com_lead_max_m",
    "replan_tol_m",
    "lift_first_min_m",
    "lift_first_tol_m",
    "reach_radius_m",
    "reach_radius3_m",
    "reach_fwd_min_m",
    "reach_fwd_max_m",
    "reach_out_m",
    "over_back_margin_m",
    "reachable_margin_m",
    "walk_min_m",
    "probe_depth_m",
    "weigh_lift_m",
    "weigh_tol_m",
)


def scale_gait(cfg: GaitConfig, length_scale: float) -> GaitConfig:
    """A gait for a robot ``length_scale`` times ANYmal C's size: heights and steps scaled with it, the
    period with its square root (a pendulum's time: dynamically similar walking at the same duty)."""
    return replace(
        cfg,
        period_s=cfg.period_s * math.sqrt(length_scale),
        swing_height_m=cfg.swing_height_m * length_scale,
        max_step_m=cfg.max_step_m * length_scale,
    )


def for_robot(cfg: MpcWbcConfig, robot: RobotModel) -> MpcWbcConfig:
    """``cfg`` with its ``LENGTH_SETTINGS`` and both whole-body configs scaled to ``robot`` (unchanged for ANYmal C)."""
    scale = robot.spec.length_scale
    if scale == 1.0:
        return cfg
    return replace(
        cfg,
        wbc_walk=wbc_for_robot(cfg.wbc_walk, robot),
        wbc_walk3=wbc_for_robot(cfg.wbc_walk3, robot),
        gait3=scale_gait(cfg.gait3, scale),
        gait3_load=scale_gait(cfg.gait3_load, scale),
        wbc_reach=wbc_for_robot(cfg.wbc_reach, robot),
        **{k: getattr(cfg, k) * scale for k in LENGTH_SETTINGS},
    )


_NESTED = ("gait", "gait3", "gait3_load", "foot3", "wbc_walk", "wbc_walk3", "wbc_reach")


# whole-body QP configs whose scalars ``GROUP.FIELD=value`` sets: walking on four legs, on three, reaching
_WBC_GROUPS = ("wbc_walk", "wbc_walk3", "wbc_reach")


def parse_arg(arg: str | None) -> MpcWbcConfig:
    """Config from ``field=value`` overrides (planner fields; ``gait=crawl`` picks the gait kind;
    ``wbc_reach.foot_fade_m=0.3`` one scalar of the walking or reaching QP's config)."""
    cfg = MpcWbcConfig()
    if not arg:
        return cfg
    fields = {f.name: f for f in dataclasses.fields(MpcWbcConfig) if not dataclasses.is_dataclass(f.default)}
    fields.pop("mpc", None)
    changes: dict = {}
    for tok in (t.strip() for t in arg.split(",") if t.strip()):
        key, sep, val = tok.partition("=")
        if key == "gait" and sep:
            # the one gait to walk with: a four-legged one (the foot put down, three_legs off) or a
            # three-legged one (also from a standing start)
            try:
                if val in THREE_LEG_KINDS:
                    changes["gait3"] = changes["gait3_load"] = replace(cfg.gait3, kind=val, **THREE_LEG_TIMING[val])
                    changes["three_legs"] = "always"
                else:
                    changes["gait"] = replace(cfg.gait, kind=val)
                    changes["three_legs"] = "off"
            except ValueError as exc:
                raise PedibenchError(f"mpc_wbc: {exc}") from None
            continue
        group, dot, sub = key.partition(".")
        if dot and sep and group in _WBC_GROUPS:  # one scalar of a whole-body QP's config, e.g. wbc_reach.foot_fade_m
            wbc = changes.get(group, getattr(cfg, group))
            scalars = {
                f.name
                for f in dataclasses.fields(wbc)
                if isinstance(getattr(wbc, f.name), int | float | str) and not isinstance(getattr(wbc, f.name), bool)
            }
            if sub not in scalars:
                raise UnknownNameError(f"mpc_wbc {group} setting", sub, sorted(scalars))
            default = getattr(wbc, sub)
            try:
                value = setting_value(default, val)
            except ValueError:
                raise PedibenchError(f"mpc_wbc setting {key}={val!r}: expected {type(default).__name__}") from None
            try:
                changes[group] = replace(wbc, **{sub: value})  # WbcConfig checks its ranges
            except PedibenchError as exc:
                raise PedibenchError(f"mpc_wbc {group}: {exc}") from None
            continue
        if not sep or key not in fields or key in _NESTED:
            valid = ["gait", *(k for k in fields if k not in _NESTED), *(f"{g}.FIELD" for g in _WBC_GROUPS)]
            raise UnknownNameError("mpc_wbc setting", key, valid)
        default = getattr(cfg, key)
        try:
            changes[key] = setting_value(default, val)
        except ValueError:
            raise PedibenchError(f"mpc_wbc setting {key}={val!r}: expected {type(default).__name__}") from None
    try:
        return replace(cfg, **changes)
    except ValueError as exc:
        raise PedibenchError(f"mpc_wbc: {exc}") from None
