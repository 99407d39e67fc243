"""Task scenes (experiment kind ``scene``): the paper's demos as scored tasks.

A scene experiment's ``[scene]`` table names the kind (``pedibench.sim.scene_config.SCENE_KINDS``), the
object's nominal pose and its per-episode randomisation, and may override the kind's parameters.
Per episode this module

- draws the object pose (seeded by the run seed and the episode index),
- scripts the foot-target schedule relative to the object, in the world frame: the same for every
  controller, like the paper's GUI/joystick waypoints (``script``),
- scores the recorded object motion (``score``; the detectors are pure functions of time series).

Targets lead the foot frame, the point every controller tracks; the foot sphere's centre may sit above
it (ANYmal C: its 3 cm sphere ~2 cm above the FOOT frame; ``RobotSpec.foot_frame_to_sphere_centre_m``), so
scripts aim the foot frame that far below where the sphere should be. A robot that falls fails the
episode, whatever the object did.

Scenes are written for ANYmal C. For another robot the whole scene is scaled (``SceneConfig.length_scale``
and ``mass_scale``, from the robot spec): its pose, its parameters by their unit (``SceneConfig.p``) and
the script's offsets, so that a smaller robot meets a proportionally smaller door.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from pedibench.core.errors import ExperimentFileError
from pedibench.harness.loco_metrics import contact_time_s, first_lift_s
from pedibench.sim.scene_config import SCENE_KINDS, SCENE_PARAMS, SceneConfig

SCRIPT_DT_S = 0.05  # ramps between waypoints are sampled this finely
BAG_OVER_AFTER_S = 8.0  # backpack_transport: the target moves from in front of the box to over it this late
WALKING_KINDS = ("backpack_transport",)  # only controllers that walk attempt these
NOMINAL_POSE = {  # (x m, y m, yaw deg) in the world frame; the robot starts at the origin facing +x
    "button_press": (0.75, -0.2, 0.0),
    "door_push": (0.65, -0.45, 0.0),
    "door_walk_through": (0.65, -0.55, 0.0),  # the 0.9 m doorway spans y -0.55 to 0.35: the robot stands in it
    "box_push": (0.58, -0.25, 0.0),
    "backpack_transport": (1.5, -0.25, 0.0),
    "fridge_pull": (0.8, 0.15, 0.0),
}


@dataclass(frozen=True)
class SceneSpec:
    """The ``[scene]`` table: what every episode of a scene experiment shares."""

    kind: str
    n_episodes: int = 10
    position_m: tuple[float, float] = (0.0, 0.0)
    yaw_deg: float = 0.0
    position_jitter_m: tuple[float, float] = (0.0, 0.0)  # uniform in +-
    yaw_jitter_deg: float = 0.0
    params: tuple[tuple[str, float], ...] = ()
    length_scale: float = 1.0  # the robot's (RobotSpec): positions are already scaled, SceneConfig scales the rest
    mass_scale: float = 1.0

    @property
    def needs_walking(self) -> bool:
        return self.kind in WALKING_KINDS

    def sample(self, seed: int, episode: int) -> SceneConfig:
        """The episode's scene: the nominal pose plus seeded uniform jitter."""
        rng = np.random.default_rng([seed, episode, 14])
        dx, dy = rng.uniform(-1, 1, 2) * np.array(self.position_jitter_m)
        dyaw = rng.uniform(-1, 1) * self.yaw_jitter_deg
        return SceneConfig(
            kind=self.kind,
            x_m=self.position_m[0] + float(dx),
            y_m=self.position_m[1] + float(dy),
            yaw_rad=math.radians(self.yaw_deg + float(dyaw)),
            params=self.params,
            length_scale=self.length_scale,
            mass_scale=self.mass_scale,
        )


def parse_scene_table(table: object, path: str, length_scale: float = 1.0, mass_scale: float = 1.0) -> SceneSpec:
    """Validate an experiment's ``[scene]`` table; errors name the field (``scene.FIELD``).

    ``length_scale`` / ``mass_scale``: the robot's (``RobotSpec``); the nominal position and its jitter
    are multiplied by ``length_scale`` here, the parameters when read (``SceneConfig.p``)."""

    def err(key, msg):
        return ExperimentFileError(path, f"scene.{key}", msg)

    if not isinstance(table, dict):
        raise ExperimentFileError(path, "scene", "must be a table")
    kind = table.get("kind")
    if kind not in SCENE_KINDS:
        raise err("kind", f"{kind!r} is not one of {', '.join(SCENE_KINDS)}")

    def num(key, default, lo=-math.inf, hi=math.inf):
        v = table.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise err(key, f"expected a finite number, got {v!r}")
        if not lo <= v <= hi:
            raise err(key, f"must be in [{lo:g}, {hi:g}], got {v}")
        return float(v)

    def pair(key, default, nonneg=False):
        v = table.get(key, list(default))
        ok = isinstance(v, list) and len(v) == 2
        ok = ok and all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v)
        if not ok or (nonneg and min(v) < 0):
            raise err(key, f"expected 2 {'non-negative ' if nonneg else ''}numbers [x, y] m, got {v!r}")
        return (float(v[0]), float(v[1]))

    n = table.get("n_episodes", 10)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise err("n_episodes", f"expected an integer >= 1, got {n!r}")
    x0, y0, yaw0 = NOMINAL_POSE[kind]
    fields = {"kind", "n_episodes", "position_m", "yaw_deg", "position_jitter_m", "yaw_jitter_deg"}
    params = []
    for key in sorted(set(table) - fields):
        if key not in SCENE_PARAMS[kind]:
            valid = ", ".join(sorted(fields | set(SCENE_PARAMS[kind])))
            raise err(key, f"unknown field for a {kind} scene; valid: {valid}")
        params.append((key, num(key, None, lo=0.0)))
    L = length_scale
    pos, jitter = pair("position_m", (x0, y0)), pair("position_jitter_m", (0.0, 0.0), nonneg=True)
    return SceneSpec(
        kind=kind,
        n_episodes=n,
        position_m=(pos[0] * L, pos[1] * L),
        yaw_deg=num("yaw_deg", yaw0, -180, 180),
        position_jitter_m=(jitter[0] * L, jitter[1] * L),
        yaw_jitter_deg=num("yaw_jitter_deg", 0.0, 0, 90),
        params=tuple(params),
        length_scale=length_scale,
        mass_scale=mass_scale,
    )


# ------------------------------------------------------------------------------------------- scripts
Point = tuple[float, float, float]
Schedule = tuple[tuple[float, Point], ...]


def _point(p) -> Point:
    a = np.asarray(p, float)
    return (float(a[0]), float(a[1]), float(a[2]))


def _ramps(waypoints: list[tuple[float, np.ndarray]]) -> Schedule:
    """Piecewise-linear moves between (time s, world point) waypoints, as a piecewise-constant schedule."""
    out = [(waypoints[0][0], _point(waypoints[0][1]))]
    for (t0, p0), (t1, p1) in zip(waypoints, waypoints[1:], strict=False):
        n = max(1, int(round((t1 - t0) / SCRIPT_DT_S)))
        for k in range(1, n + 1):
            a = k / n
            out.append((round(t0 + a * (t1 - t0), 6), _point((1 - a) * p0 + a * p1)))
    return tuple(out)


def script(
    sc: SceneConfig,
    foot_start_world: np.ndarray,
    start_s: float = 1.0,
    *,
    foot_to_sphere_m: float,
    sphere_radius_m: float,
) -> Schedule:
    """The scene's foot-target schedule ((time s, (3,) m world), ...), scripted relative to the object.

    Until ``start_s`` the target is the foot's start; then each kind's waypoints follow, with linear
    moves between them. It depends on the object's pose and the nominal start only, never on a controller.
    ``foot_to_sphere_m`` (the foot frame's distance below its sphere's centre) and ``sphere_radius_m`` are
    the robot's (``RobotSpec.foot_frame_to_sphere_centre_m``, ``RobotModel.foot_geoms``); the script's
    own offsets are ANYmal C's, scaled by ``sc.length_scale``.
    """
    f0 = np.asarray(foot_start_world, float)
    W = sc.to_world
    t = start_s
    L = sc.length_scale
    up = foot_to_sphere_m
    if sc.kind == "button_press":
        # The button face stands 0.02 m out of the wall; the sphere is pressed 3 mm past the end stop.
        if sc.p("shank_up") > 0.5:
            # A high button: the shank points up at it (ANYmal C's leg stretched up and forward), so the
            # foot frame sits ~`up` above the sphere's centre and ~0.01 m nearer the wall (x L).
            z = sc.p("height_m") + up
            press = -0.02 * L + sc.p("travel_m") + 0.003 * L - sphere_radius_m + 0.01 * L
        else:
            # A low button: pressing forward the shank points at it, so the foot frame is about the
            # sphere's tip, and the sphere's centre is `up` above the frame.
            z = sc.p("height_m") - up
            press = -0.02 * L + sc.p("travel_m") + 0.003 * L
        wp: list[tuple[float, Any]] = [(0.0, f0), (t, f0), (t + 0.8, f0 + [0, 0, 0.15 * L])]
        wp += [(t + 2.0, W([-0.15 * L, 0, z]))]
        hold = sc.p("press_hold_s")
        wp += [(t + 3.0, W([press, 0, z])), (t + 3.0 + hold, W([press, 0, z])), (t + 4.0 + hold, W([-0.15 * L, 0, z]))]
    elif sc.kind == "door_push":
        hh, r = sc.p("handle_height_m"), sc.p("push_radius_m")
        on_lever = hh + 0.012 * L + sphere_radius_m - up  # foot frame with the sphere resting on the lever top
        above = hh + 0.08 * L
        wp = [(0.0, f0), (t, f0), (t + 1.0, W([-0.20 * L, r, above])), (t + 1.8, W([-0.04 * L, r, above]))]
        wp += [(t + 3.0, W([-0.04 * L, r, on_lever - 0.09 * L])), (t + 3.5, W([-0.04 * L, r, on_lever - 0.09 * L]))]
        wp += [(t + 6.5, W([0.20 * L, r, on_lever - 0.09 * L]))]
    elif sc.kind == "door_walk_through":
        # As door_push (press the lever, push the door), then push it on along its arc to hold_deg, hold it
        # there, and move on through the doorway: the robot has to walk through beside the held door.
        hh, r = sc.p("handle_height_m"), sc.p("push_radius_m")
        z = hh + 0.012 * L + sphere_radius_m - up - 0.09 * L  # the door_push pushing height
        above = hh + 0.08 * L
        wp = [(0.0, f0), (t, f0), (t + 1.0, W([-0.20 * L, r, above])), (t + 1.8, W([-0.04 * L, r, above]))]
        wp += [(t + 3.0, W([-0.04 * L, r, z])), (t + 3.5, W([-0.04 * L, r, z])), (t + 6.5, W([0.20 * L, r, z]))]
        rho, a0 = math.hypot(0.20 * L, r), math.atan2(0.20 * L, r)  # the pushed point on the leaf
        for k, a in enumerate(np.linspace(a0, math.radians(sc.p("hold_deg")), 9)[1:], 1):
            wp.append((t + 6.5 + 0.4 * k, W([rho * math.sin(a), rho * math.cos(a), z])))
        t_hold = t + 6.5 + 0.4 * 8 + 1.5
        wp += [(t_hold, wp[-1][1])]
        end = W([1.25 * L, 0.3 * L, z])  # far enough through that a base behind the foot ends past_m beyond
        wp += [(t_hold + float(np.linalg.norm(end - np.asarray(wp[-1][1]))) / (0.25 * L), end)]
    elif sc.kind == "box_push":
        s, h = sc.p("side_m"), sc.p("height_m")
        z = 0.55 * h - up  # push below the box's centre: it slides rather than tips
        side = s / 2 + 0.06 * L  # start beside the +y face (object frame), clear of it
        above = h + 0.08 * L
        wp = [(0.0, f0), (t, f0), (t + 0.8, [f0[0], f0[1], above]), (t + 1.8, W([0, side, above]))]
        wp += [(t + 2.6, W([0, side, z])), (t + 5.6, W([0, -0.23 * L, z]))]
    elif sc.kind == "fridge_pull":
        w, th = sc.p("width_m"), sc.p("thickness_m")
        z = sc.p("pull_height_m") - up
        x_mid, y_press = th / 2, -w - sphere_radius_m + 0.04 * L  # sphere centre 4 cm into the free edge side face
        wp = [(0.0, f0), (t, f0), (t + 1.0, W([-0.15 * L, -w - 0.08 * L, z])), (t + 2.0, W([x_mid, -w - 0.08 * L, z]))]
        wp += [(t + 2.8, W([x_mid, y_press, z]))]
        # then along the arc the pressed point takes as the door swings open to 40 deg (about -z)
        for k, a in enumerate(np.radians(np.linspace(4, 40, 10)), 1):
            c, s_ = math.cos(a), math.sin(a)
            wp.append((t + 2.8 + 0.35 * k, W([x_mid * c + y_press * s_, -x_mid * s_ + y_press * c, z])))
    elif sc.kind == "backpack_transport":
        # Like the paper's joystick waypoints: first up in front of the box, clear of its rim, then over it.
        z = sc.p("box_height_m") + sc.p("carry_height_m")
        front = W([-(sc.p("box_inner_m") / 2 + 0.15 * L), 0, z])
        wp = [(0.0, f0), (t, front), (t + BAG_OVER_AFTER_S, W([0, 0, z]))]
        return tuple((tt, _point(p)) for tt, p in wp)
    else:  # pragma: no cover - SceneConfig validates the kind
        raise ValueError(sc.kind)
    return _ramps([(tt, np.asarray(p, float)) for tt, p in wp])


# ----------------------------------------------------------------------------------------- detectors
@dataclass(frozen=True)
class Outcome:
    success: bool
    time_to_success_s: float | None


def _first(t_s, mask) -> float | None:
    idx = np.flatnonzero(np.asarray(mask, bool))
    return float(np.asarray(t_s)[idx[0]]) if len(idx) else None


def button_success(t_s, travel_m, force_n, click_depth_m: float, force_limit_n: float) -> Outcome:
    """The button travelled past its click depth, and the contact force never exceeded the limit."""
    t = _first(t_s, np.asarray(travel_m) >= click_depth_m)
    gentle = float(np.max(force_n, initial=0.0)) <= force_limit_n
    return Outcome(t is not None and gentle, t if gentle else None)


def door_success(t_s, handle_rad, door_rad, latch_rad: float, open_rad: float) -> Outcome:
    """The handle passed the latch angle, and afterwards the door opened at least ``open_rad``."""
    t_s = np.asarray(t_s)
    t_latch = _first(t_s, np.asarray(handle_rad) >= latch_rad)
    if t_latch is None:
        return Outcome(False, None)
    t = _first(t_s, (t_s >= t_latch) & (np.asarray(door_rad) >= open_rad))
    return Outcome(t is not None, t)


def walk_through_success(t_s, door_rad, base_past_m, open_rad: float, past_m: float) -> Outcome:
    """The door was opened at least ``open_rad`` and the base ends at least ``past_m`` past the door plane;
    the time is when both first held (the base's last crossing of ``past_m``)."""
    t_s, past = np.asarray(t_s, float), np.asarray(base_past_m, float)
    t_open = _first(t_s, np.asarray(door_rad) >= open_rad)
    if t_open is None or not len(past) or past[-1] < past_m:
        return Outcome(False, None)
    short = np.flatnonzero(past < past_m)
    t_past = float(t_s[short[-1] + 1]) if len(short) else float(t_s[0])
    return Outcome(True, max(t_open, t_past))


def carried_without_touch(t_s, swing_contact, released) -> tuple[bool, float | None]:
    """backpack_transport's second criterion: the swing foot (carrying the bag) never touched anything between
    its first lift-off and the drop (the episode's end if the bag was never dropped). Returns (criterion,
    contact time between lift and drop s, None if the foot never lifted)."""
    t = np.asarray(t_s, float)
    lift = first_lift_s(t, swing_contact)
    if lift is None:
        return False, None
    rel = np.flatnonzero(np.asarray(released, bool))
    drop = float(t[rel[0]]) if len(rel) else math.inf
    touched = contact_time_s(t, swing_contact, lift, drop)
    return touched == 0.0, touched


def fridge_success(t_s, door_rad, open_rad: float) -> Outcome:
    """The fridge door, pulled by friction alone (it has no handle), opened at least ``open_rad``."""
    t = _first(t_s, np.asarray(door_rad) >= open_rad)
    return Outcome(t is not None, t)


def box_success(t_s, out_of_path_m, need_m: float) -> Outcome:
    """The box moved at least ``need_m`` out of the robot's path (sideways, world -y)."""
    t = _first(t_s, np.asarray(out_of_path_m) >= need_m)
    return Outcome(t is not None, t)


def backpack_success(t_s, bag_xyz_world, released, sc: SceneConfig) -> Outcome:
    """The backpack was released and lies inside the container: within its inner walls, below the rim."""
    p = np.asarray(bag_xyz_world, float).reshape(-1, 3)
    local = (p - [sc.x_m, sc.y_m, 0.0]) @ sc.rotation()
    half_in = sc.p("box_inner_m") / 2
    inside = (np.abs(local[:, 0]) < half_in) & (np.abs(local[:, 1]) < half_in) & (local[:, 2] < sc.p("box_height_m"))
    t = _first(t_s, inside & (local[:, 2] > 0) & np.asarray(released, bool))
    return Outcome(t is not None, t)


def object_series(sc: SceneConfig, reads: list[dict]) -> dict[str, np.ndarray]:
    """The plotted object state (SI units) from ``SceneRuntime.read`` samples."""
    col = {k: np.array([r[k] for r in reads], float) for k in reads[0]} if reads else {}
    if sc.kind == "box_push" and col:
        col["out_of_path_m"] = -(col["box_y_m"] - sc.y_m)
        col["displacement_m"] = np.hypot(col["box_x_m"] - sc.x_m, col["box_y_m"] - sc.y_m)
    if sc.kind == "backpack_transport" and col:
        col["bag_to_box_m"] = np.hypot(col["bag_x_m"] - sc.x_m, col["bag_y_m"] - sc.y_m)
    if sc.kind == "door_walk_through" and col:  # the base along the object's x: past the door plane when > 0
        c, s_ = math.cos(sc.yaw_rad), math.sin(sc.yaw_rad)
        col["base_past_door_m"] = (col["base_x_m"] - sc.x_m) * c + (col["base_y_m"] - sc.y_m) * s_
    return col


# What each scene's figure draws (series key, axis label, scale): the first is the headline.
PLOTTED = {
    "button_press": [("travel_m", "button travel [mm]", 1e3)],
    "door_push": [("handle_rad", "handle angle [deg]", 180 / math.pi), ("door_rad", "door angle [deg]", 180 / math.pi)],
    "door_walk_through": [
        ("door_rad", "door angle [deg]", 180 / math.pi),
        ("base_past_door_m", "base past the door plane [m]", 1.0),
    ],
    "box_push": [("out_of_path_m", "box moved out of the path [m]", 1.0)],
    "fridge_pull": [("door_rad", "fridge door angle [deg]", 180 / math.pi)],
    "backpack_transport": [
        ("bag_to_box_m", "backpack to box centre [m]", 1.0),
        ("bag_z_m", "backpack height [m]", 1.0),
    ],
}


def thresholds(sc: SceneConfig) -> dict[str, float]:
    """Success thresholds in the plotted units, per plotted series key."""
    if sc.kind == "button_press":
        return {"travel_m": sc.p("click_depth_m") * 1e3}
    if sc.kind == "door_push":
        return {"handle_rad": sc.p("latch_deg"), "door_rad": sc.p("open_deg")}
    if sc.kind == "door_walk_through":
        return {"door_rad": sc.p("open_deg"), "base_past_door_m": sc.p("past_m")}
    if sc.kind == "box_push":
        return {"out_of_path_m": sc.p("out_of_path_m")}
    if sc.kind == "fridge_pull":
        return {"door_rad": sc.p("open_deg")}
    return {"bag_z_m": sc.p("box_height_m")}


def score(
    sc: SceneConfig, t_s, reads: list[dict], fallen: bool, peak_force_n: float, swing_contact=None
) -> dict:
    """The scene metrics of one episode: ``success``, ``time_to_success_s``, ``peak_force_n``.

    ``swing_contact``: (t_s (K,), contact (K,) bool) of the swing foot at the record samples; for
    ``backpack_transport`` it gives ``carried_without_touch`` (``carried_without_touch``)."""
    col = object_series(sc, reads)
    t_s = np.asarray(t_s, float)
    if not len(t_s):
        out = Outcome(False, None)
    elif sc.kind == "button_press":
        out = button_success(t_s, col["travel_m"], col["force_n"], sc.p("click_depth_m"), sc.p("force_limit_n"))
    elif sc.kind == "fridge_pull":
        out = fridge_success(t_s, col["door_rad"], math.radians(sc.p("open_deg")))
    elif sc.kind == "door_push":
        out = door_success(
            t_s, col["handle_rad"], col["door_rad"], math.radians(sc.p("latch_deg")), math.radians(sc.p("open_deg"))
        )
    elif sc.kind == "door_walk_through":
        out = walk_through_success(
            t_s, col["door_rad"], col["base_past_door_m"], math.radians(sc.p("open_deg")), sc.p("past_m")
        )
    elif sc.kind == "box_push":
        out = box_success(t_s, col["out_of_path_m"], sc.p("out_of_path_m"))
    else:
        bag = np.stack([col["bag_x_m"], col["bag_y_m"], col["bag_z_m"]], 1)
        out = backpack_success(t_s, bag, col["released"], sc)
    if fallen:
        out = replace(out, success=False, time_to_success_s=None)
    extra: dict[str, Any] = {}
    if sc.kind == "door_walk_through" and col:
        extra["door_open_max_deg"] = float(np.degrees(np.max(col["door_rad"])))
        extra["base_past_door_m"] = float(col["base_past_door_m"][-1])
    if sc.kind == "backpack_transport" and swing_contact is not None and col:
        # the drop: the first record sample at or after the first read-out that says released
        t_rel = _first(t_s, np.asarray(col["released"], bool))
        t_rec, c_rec = (np.asarray(x) for x in swing_contact)
        released = t_rec >= t_rel - 1e-9 if t_rel is not None else np.zeros(len(t_rec), bool)
        ok, touched = carried_without_touch(t_rec, c_rec, released)
        extra["carried_without_touch"] = bool(ok and not fallen)
        extra["swing_contact_carrying_s"] = touched
    return {
        "success": bool(out.success),
        "time_to_success_s": out.time_to_success_s,
        "peak_force_n": float(peak_force_n),
        "scene_kind": sc.kind,
        "object_x_m": sc.x_m,  # the episode's (randomised) object pose, world frame
        "object_y_m": sc.y_m,
        "object_yaw_rad": sc.yaw_rad,
        **extra,
    }


def row_series(sc: SceneConfig, samples: list[tuple[float, dict]], dt_s: float) -> dict[str, list[float]]:
    """The object series stored in a results row: every ``dt_s``, forces max-pooled over each interval."""
    if not samples:
        return {}
    t = np.array([s[0] for s in samples])
    col = object_series(sc, [s[1] for s in samples])
    step = max(1, int(round(dt_s / max(float(np.diff(t).mean()) if len(t) > 1 else dt_s, 1e-9))))
    idx = np.arange(0, len(t), step)
    out = {"t_s": np.round(t[idx], 4).tolist()}
    for k, v in col.items():
        if k == "force_n":  # the peak of each interval, so the stored series keeps the episode's peak
            v = np.maximum.reduceat(v, idx)
        else:
            v = v[idx]
        out[k] = np.round(v, 5).tolist()
    return out
