"""Episode metrics: small pure functions over recorded arrays.

Shapes: K samples at the record rate; ``t_s`` (K,), positions in m, world frame.
"""

from __future__ import annotations

import numpy as np


def tracking_error(foot_world: np.ndarray, target_world: np.ndarray) -> np.ndarray:
    """(K,) m: distance from the swing foot (K, 3) to the target (K, 3)."""
    return np.linalg.norm(np.asarray(foot_world) - np.asarray(target_world), axis=-1)


def final_error(error_m: np.ndarray, t_s: np.ndarray, window_s: float) -> float:
    """Mean error over the last ``window_s`` of the record (the paper's 'error at episode end')."""
    if len(error_m) == 0:
        return float("nan")
    mask = t_s >= t_s[-1] - window_s - 1e-9
    return float(np.mean(error_m[mask]))


def stance_contact(contact: np.ndarray, t_s: np.ndarray, stance: tuple[int, ...], after_s: float):
    """Whether every stance foot kept contact after ``after_s``.

    Returns (kept, first_lost_leg_index or None, time_s or None). ``contact`` is (K, n_legs) bool.
    """
    mask = t_s >= after_s
    c = np.asarray(contact)[mask][:, list(stance)]
    lost = ~c
    if not lost.any():
        return True, None, None
    k, j = np.argwhere(lost)[0]
    return False, int(stance[j]), float(t_s[mask][k])


def horizontal_displacement(pos_world: np.ndarray, t_s: np.ndarray, after_s: float = 0.0) -> float:
    """Largest horizontal distance (m) from the position at ``after_s``; (K, 3) or (K, n, 3)."""
    mask = t_s >= after_s
    p = np.asarray(pos_world)[mask]
    if len(p) == 0:
        return float("nan")
    d = np.linalg.norm(p[..., :2] - p[0, ..., :2], axis=-1)
    return float(d.max())


def height_change(pos_world: np.ndarray, t_s: np.ndarray, after_s: float = 0.0) -> float:
    """Largest |z - z(after_s)| (m) of a (K, 3) track."""
    mask = t_s >= after_s
    z = np.asarray(pos_world)[mask][:, 2]
    return float(np.abs(z - z[0]).max()) if len(z) else float("nan")


def stance_foot_slip(foot_world: np.ndarray, contact: np.ndarray, t_s: np.ndarray, stance, after_s: float) -> float:
    """Largest horizontal travel (m) of any stance foot after ``after_s`` (feet (K, n_legs, 3))."""
    return horizontal_displacement(np.asarray(foot_world)[:, list(stance)], t_s, after_s)


def percentile_summary(values: np.ndarray) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return {"mean": float("nan"), "median": float("nan"), "p90": float("nan")}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p90": float(np.percentile(v, 90))}


def friction_estimate(t_mu: np.ndarray, dt_s: float = 0.1) -> dict:
    """A controller's friction estimate over an episode, from its change points ``t_mu`` (n, 2) [time s, value].

    ``friction_mu_min`` and ``friction_mu_final`` (its last value), ``friction_mu_first_drop_s`` (the first time
    it fell below its first value; None if it never did) and ``friction_mu_series`` [[t s, value], ...]: the
    change points to 3 decimals, at most one per ``dt_s`` (the lowest in each) after the first.
    """
    tm = np.asarray(t_mu, float).reshape(-1, 2)
    if not len(tm):
        return {}
    t, mu = tm[:, 0], tm[:, 1]
    below = np.flatnonzero(mu < mu[0])
    series: list[list[float]] = [[round(float(t[0]), 3), round(float(mu[0]), 3)]]
    bins = np.floor((t - t[0]) / dt_s).astype(int)
    for b in np.unique(bins[1:]) if len(t) > 1 else []:
        idx = np.flatnonzero(bins == b)
        idx = idx[idx > 0]
        k = idx[np.argmin(mu[idx])]
        v = round(float(mu[k]), 3)
        if v != series[-1][1]:
            series.append([round(float(t[k]), 3), v])
    return {
        "friction_mu_min": float(mu.min()),
        "friction_mu_final": float(mu[-1]),
        "friction_mu_first_drop_s": float(t[below[0]]) if len(below) else None,
        "friction_mu_series": series,
    }
