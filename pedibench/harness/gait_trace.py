"""What the legs did in an episode, read from a row's compact trace (``pedibench.harness.episode.episode_trace``).

Walking intervals (some stance leg in the air), how far the base got, and whether the swing foot stayed
in the air while the robot walked (the paper's three-legged gait) or was put down to walk on four legs.
Times in s, positions in m in the episode's control frame; the trace times its contact edges to 20 ms.
"""

from __future__ import annotations

import numpy as np

MIN_AIR_S = 0.06  # a stance foot off the ground for less than this (a contact flicker) is not a step
MERGE_GAP_S = 0.3  # steps closer than this in time form one walking interval
MIN_WALKING_S = 0.5  # mean walking time per episode below which the swing-foot share is not reported (stumbles)
# An episode "walks on four legs" when its swing foot is down for more than half of its walking time
# (in the air for less than FOUR_LEGGED_AIR_SHARE of it). Why a
# count beside the pooled share: the share weighs episodes by walking time, so a few episodes that put the
# foot down and then step for 10 s outweigh many short three-legged walks (learned, far range, seed 0).
FOUR_LEGGED_AIR_SHARE = 0.5


def trace_base_xy(trace: dict) -> np.ndarray:
    """(n, 2) m base path in the control frame."""
    return np.array(trace["base_xy_m"], float).reshape(-1, 2)


def base_travel_m(trace: dict | None) -> float:
    """How far the base got from its start [m] (xy, at the trace's last sample); 0 without a trace."""
    if trace is None:
        return 0.0
    xy = trace_base_xy(trace)
    return float(np.linalg.norm(xy[-1] - xy[0])) if len(xy) else 0.0


def air_spells(trace: dict, leg: int, min_air_s: float = 0.0) -> list[tuple[float, float]]:
    """(lift-off s, next touchdown s or the trace's end) of ``leg``, the spells of at least ``min_air_s``.

    A foot already in the air at the first sample has no lift-off there, so that first spell is not listed.
    """
    t_end = float(trace["t_s"][-1])
    t_down = np.array([d[0] for d in trace["touchdown"][leg]], float)
    out = []
    for t_up in trace["liftoff_t_s"][leg]:
        later = t_down[t_down > t_up]
        t1 = float(later[0]) if len(later) else t_end
        if t1 - t_up >= min_air_s:
            out.append((float(t_up), t1))
    return out


def walking_intervals(trace: dict, min_air_s: float = MIN_AIR_S, merge_gap_s: float = MERGE_GAP_S) -> list[tuple]:
    """(start s, end s) intervals in which some stance leg (not the swing leg) is in the air, i.e. stepping.

    Each lift-off pairs with that leg's next touchdown (or the trace's end); airborne spells shorter than
    ``min_air_s`` are contact flickers, not steps; spells closer than ``merge_gap_s`` merge into one interval.
    """
    swing = trace.get("swing_leg")
    spells = [s for leg in range(len(trace["liftoff_t_s"])) if leg != swing for s in air_spells(trace, leg, min_air_s)]
    out: list[tuple] = []
    for t0, t1 in sorted(spells):
        if out and t0 - out[-1][1] < merge_gap_s:
            out[-1] = (out[-1][0], max(out[-1][1], t1))
        else:
            out.append((t0, t1))
    return out


def _overlap_s(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> float:
    return float(sum(max(0.0, min(a1, b1) - max(a0, b0)) for a0, a1 in a for b0, b1 in b))


def swing_air_while_walking_s(trace: dict, after_s: float = 0.0) -> tuple[float, float]:
    """(walking time, of it with the swing foot in the air) [s], counted from ``after_s`` on.

    Walking: ``walking_intervals``. A three-legged walk keeps the swing foot up through every step
    (second value equal to the first); a controller that puts it down to walk on four legs does not.
    """
    swing = trace.get("swing_leg")
    walk = [(max(t0, after_s), t1) for t0, t1 in walking_intervals(trace) if t1 > after_s]
    walking_s = float(sum(t1 - t0 for t0, t1 in walk))
    if swing is None or not walk:
        return walking_s, 0.0
    return walking_s, _overlap_s(walk, air_spells(trace, swing))


def gait_figures(traces: list[dict], after_s: float = 0.0) -> dict:
    """Per set of episodes (their traces, the fallen ones left out by the caller): base travel, walking
    time, the share of it with the swing foot in the air (None below MIN_WALKING_S of walking per episode),
    and how many of the episodes that walked (at least MIN_WALKING_S) did so mostly on four legs
    (swing foot in the air for less than FOUR_LEGGED_AIR_SHARE of their walking)."""
    if not traces:
        return {}
    pairs = [swing_air_while_walking_s(tr, after_s) for tr in traces]
    walking = float(sum(w for w, _ in pairs))
    walked = [(w, a) for w, a in pairs if w >= MIN_WALKING_S]
    return {
        "n_walked_episodes": len(walked),
        "n_four_legged_episodes": sum(a < FOUR_LEGGED_AIR_SHARE * w for w, a in walked),
        "base_travel_m_mean": float(np.mean([base_travel_m(tr) for tr in traces])),
        "walking_s_mean": walking / len(traces),
        "swing_air_while_walking": float(sum(a for _, a in pairs)) / walking
        if walking >= MIN_WALKING_S * len(traces)
        else None,
        "n_gait_episodes": len(traces),
    }
