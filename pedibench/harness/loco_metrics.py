"""Loco-pedipulation metrics: following a moving target with the foot while walking (pure functions).

Inputs are the episode's record arrays (``t_s`` (K,) s at the 20 ms record rate, positions (K, 3) m in the
world frame, contact flags (K,) bool) and its compact trace (``pedibench.harness.episode.episode_trace``,
read with ``pedibench.harness.gait_trace``). docs/metrics.md defines each number.
"""

from __future__ import annotations

import math

import numpy as np

from pedibench.harness.gait_trace import trace_base_xy, walking_intervals

MAX_LAG_S = 5.0  # the lag search covers shifts up to this (and up to the length of the motion)
MIN_STEP_M = 0.03  # a touchdown this far from the leg's previous foothold is a step (summary.MIN_STEP_M)


def _window(t_s: np.ndarray, start_s: float, end_s: float) -> np.ndarray:
    t = np.asarray(t_s, float)
    return (t >= start_s - 1e-9) & (t <= end_s + 1e-9)


def error_while_moving(error_m: np.ndarray, t_s: np.ndarray, start_s: float, end_s: float) -> tuple[float, float]:
    """(mean, RMS) [m] of the foot-target distance over the samples in [``start_s``, ``end_s``]; NaN if none."""
    e = np.asarray(error_m, float)[_window(t_s, start_s, end_s)]
    if not len(e):
        return float("nan"), float("nan")
    return float(e.mean()), float(np.sqrt(np.mean(e * e)))


def lag_s(
    t_s: np.ndarray,
    foot_world: np.ndarray,
    target_world: np.ndarray,
    start_s: float,
    end_s: float,
    max_lag_s: float = MAX_LAG_S,
) -> tuple[float, float]:
    """(lag s, mean error at that lag m): the shift tau >= 0 that minimises the mean distance between the
    foot at t and the target at t - tau, over the samples t in [``start_s``, ``end_s``].

    The target at t - tau is interpolated in the recorded target track (held at its first sample before
    it). Shifts are tried on the record's own step, up to ``min(max_lag_s, end_s - start_s)``. A foot that
    follows the target's path late has a lag near its delay and a small error at it; a foot that never
    moves gets the longest shift tried (it is nearest where the target was longest ago). NaN if no sample.
    """
    t = np.asarray(t_s, float)
    foot, tgt = np.asarray(foot_world, float), np.asarray(target_world, float)
    w = _window(t, start_s, end_s)
    if not w.any() or len(t) < 2:
        return float("nan"), float("nan")
    dt = float(np.median(np.diff(t)))
    n_lag = int(math.floor(min(max_lag_s, max(end_s - start_s, 0.0)) / dt + 1e-9))
    tw, fw = t[w], foot[w]
    best = (float("inf"), 0.0)
    for k in range(n_lag + 1):
        tau = k * dt
        shifted = np.stack([np.interp(tw - tau, t, tgt[:, a]) for a in range(3)], axis=1)
        e = float(np.linalg.norm(fw - shifted, axis=1).mean())
        if e < best[0] - 1e-12:
            best = (e, tau)
    return float(best[1]), float(best[0])


def _sample_durations(t_s: np.ndarray) -> np.ndarray:
    """Each sample stands for the time to the next one (the last: the median step)."""
    t = np.asarray(t_s, float)
    if len(t) < 2:
        return np.zeros(len(t))
    d = np.diff(t)
    return np.r_[d, np.median(d)]


def contact_time_s(t_s: np.ndarray, contact: np.ndarray, start_s: float = 0.0, end_s: float = math.inf) -> float:
    """Time [s] with ``contact`` (K,) bool set, over [``start_s``, ``end_s``)."""
    t = np.asarray(t_s, float)
    c = np.asarray(contact, bool)
    w = (t >= start_s - 1e-9) & (t < end_s - 1e-9)
    return float(np.sum(_sample_durations(t)[w & c]))


def first_lift_s(t_s: np.ndarray, contact: np.ndarray, after_s: float = 0.0) -> float | None:
    """The foot's first lift-off at or after ``after_s`` (a sample out of contact right after one in contact);
    None if it never lifts. A foot that is never in contact counts as lifted at the first sample; one that
    starts a hair above the ground and settles onto it (the robot is dropped 2 mm at reset) has not lifted."""
    t = np.asarray(t_s, float)
    c = np.asarray(contact, bool)
    if len(t) and not c.any():
        return float(t[0])
    idx = np.flatnonzero(c[:-1] & ~c[1:]) + 1
    idx = idx[t[idx] >= after_s - 1e-9]
    return float(t[idx[0]]) if len(idx) else None


def contact_after_lift_s(
    t_s: np.ndarray, contact: np.ndarray, until_s: float = math.inf, after_s: float = 0.0
) -> tuple[float | None, float | None]:
    """(lift time s, contact time after it s): the foot's first lift-off (``first_lift_s``), then how long it
    touched anything (the ground or an object) between the lift and ``until_s``; (None, None) if it never lifts."""
    lift = first_lift_s(t_s, contact, after_s)
    if lift is None:
        return None, None
    return lift, contact_time_s(t_s, contact, lift, until_s)


def walking_and_swing_air_s(
    t_s: np.ndarray, swing_contact: np.ndarray, trace: dict, after_s: float = 0.0
) -> tuple[float, float]:
    """(walking time s, of it with the swing foot in the air s), from ``after_s`` on.

    Walking: some stance leg stepping (``gait_trace.walking_intervals`` on the trace's contact edges). The
    swing foot's air time is read from its contact flag at the record samples, so that a foot lifted before
    it ever touched the ground counts as in the air (it has no lift-off edge in the trace)."""
    walk = [(max(t0, after_s), t1) for t0, t1 in walking_intervals(trace) if t1 > after_s]
    walking = float(sum(t1 - t0 for t0, t1 in walk))
    t = np.asarray(t_s, float)
    up = ~np.asarray(swing_contact, bool)
    dur = _sample_durations(t)
    inside = np.zeros(len(t), bool)
    for t0, t1 in walk:
        inside |= (t >= t0 - 1e-9) & (t < t1 - 1e-9)
    return walking, min(walking, float(np.sum(dur[inside & up])))


def distance_walked_m(trace: dict, after_s: float = 0.0) -> float:
    """Length [m] of the base's horizontal path from ``after_s`` on, at the trace's 0.1 s sampling (so that
    standing sway adds little)."""
    xy = trace_base_xy(trace)
    t = np.asarray(trace["t_s"], float)
    xy = xy[t >= after_s - 1e-9]
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()) if len(xy) > 1 else 0.0


def steps(trace: dict, after_s: float = 0.0, min_step_m: float = MIN_STEP_M) -> int:
    """Stance-leg touchdowns from ``after_s`` on that land at least ``min_step_m`` from that leg's previous
    foothold (its start position before its first touchdown): re-touching in place is not a step."""
    swing = trace.get("swing_leg")
    start = trace.get("feet_xy_start_m")
    n = 0
    for leg, td in enumerate(trace["touchdown"]):
        if leg == swing:
            continue
        prev = np.asarray(start[leg], float) if start is not None else None
        for t, x, y in td:
            here = np.array([x, y], float)
            if t >= after_s - 1e-9 and prev is not None and np.linalg.norm(here - prev) >= min_step_m:
                n += 1
            prev = here
    return n


def episode_loco_metrics(
    t_s: np.ndarray,
    swing_foot_world: np.ndarray,
    target_world: np.ndarray,
    swing_contact: np.ndarray,
    trace: dict,
    moving_start_s: float,
    moving_end_s: float,
) -> dict:
    """The per-episode loco-pedipulation numbers (docs/metrics.md).

    ``moving_start_s``: the settle time (the first motion starts after it or at it); ``moving_end_s``: the end
    of the target's last motion. A fallen episode's record ends at the fall: its numbers cover what was run.
    """
    t = np.asarray(t_s, float)
    err = np.linalg.norm(np.asarray(swing_foot_world, float) - np.asarray(target_world, float), axis=1)
    mean, rms = error_while_moving(err, t, moving_start_s, moving_end_s)
    lag, lag_err = lag_s(t, swing_foot_world, target_world, moving_start_s, moving_end_s)
    walking, air = walking_and_swing_air_s(t, swing_contact, trace, moving_start_s)
    lift, touch_after = contact_after_lift_s(t, swing_contact)
    return {
        "moving_error_mean_m": mean,
        "moving_error_rms_m": rms,
        "lag_s": lag,
        "lag_error_mean_m": lag_err,
        "walking_s": walking,
        "swing_air_while_walking_s": air,
        "swing_air_share": air / walking if walking > 0 else None,
        "swing_ground_contact_s": contact_time_s(t, swing_contact, moving_start_s),
        "swing_lift_s": lift,
        "swing_contact_after_lift_s": touch_after,
        "distance_walked_m": distance_walked_m(trace, moving_start_s),
        "n_steps": steps(trace, moving_start_s),
        "moving_start_s": float(moving_start_s),
        "moving_end_s": float(moving_end_s),
    }
