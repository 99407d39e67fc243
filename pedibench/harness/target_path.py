"""Moving targets: a path of waypoints the target travels along, like an operator's joystick.

A ``TargetPath`` holds the target at its first waypoint until ``start_s``; then, for each waypoint in
turn, it holds there for that waypoint's hold and moves in a straight line to the next waypoint at that
segment's speed. After the last waypoint's hold the path ends (the episode ends with it). Points are
(3,) m in the episode's target frame (the control frame: origin the base at the start, x its heading,
z up). ``target_at(t_s)`` is the target at time t; the episode runner asks it at every controller call.

``PathSampler`` draws random paths (the teleoperation and carrying experiments): a start point uniform
in a box, then a move of a random length on a random heading at a random speed to an end point at a
random height, a hold, and optionally a way back of a random fraction of the move and a second hold.
``sample(seed, episode)`` is seeded by the episode's key only, so every controller meets the same path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Point = tuple[float, float, float]


@dataclass(frozen=True)
class TargetPath:
    """Waypoints (n, 3) m, one speed per segment (n - 1) m/s, one hold per waypoint (n) s, from ``start_s``."""

    waypoints_m: tuple[Point, ...]
    speeds_m_s: tuple[float, ...]
    holds_s: tuple[float, ...]
    start_s: float = 0.0

    def __post_init__(self):
        n = len(self.waypoints_m)
        if n < 1:
            raise ValueError("a target path needs at least one waypoint")
        if len(self.speeds_m_s) != n - 1:
            raise ValueError(f"{n} waypoints need {n - 1} segment speeds, got {len(self.speeds_m_s)}")
        if len(self.holds_s) != n:
            raise ValueError(f"{n} waypoints need {n} holds, got {len(self.holds_s)}")
        if not np.all(np.isfinite(np.asarray(self.waypoints_m, float))):
            raise ValueError(f"waypoints must be finite, got {self.waypoints_m}")
        if not all(math.isfinite(v) and v > 0 for v in self.speeds_m_s):
            raise ValueError(f"segment speeds must be finite and > 0, got {self.speeds_m_s}")
        if not all(math.isfinite(h) and h >= 0 for h in self.holds_s):
            raise ValueError(f"holds must be finite and >= 0, got {self.holds_s}")
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ValueError(f"start_s must be finite and >= 0, got {self.start_s}")

    # ------------------------------------------------------------------ timing
    def knots(self) -> tuple[np.ndarray, np.ndarray]:
        """(times (m,) s, points (m, 3) m): the target is linear between knots and the path's ends."""
        p = np.asarray(self.waypoints_m, float)
        times, points = [0.0], [p[0]]
        t = self.start_s
        for i in range(len(p)):
            t += self.holds_s[i]
            times.append(t)
            points.append(p[i])
            if i + 1 < len(p):
                t += float(np.linalg.norm(p[i + 1] - p[i])) / self.speeds_m_s[i]
                times.append(t)
                points.append(p[i + 1])
        return np.array(times), np.array(points)

    @property
    def end_s(self) -> float:
        """When the last hold ends: the path's (and its episode's) end."""
        return float(self.knots()[0][-1])

    @property
    def motion_end_s(self) -> float:
        """When the target reaches the last waypoint (the end of its last motion)."""
        return self.end_s - self.holds_s[-1]

    @property
    def length_m(self) -> float:
        p = np.asarray(self.waypoints_m, float)
        return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())

    def target_at(self, t_s: float | np.ndarray) -> np.ndarray:
        """The target at ``t_s`` ((3,) m, or (k, 3) for k times); before 0 the start, after the end the last point."""
        times, pts = self.knots()
        t = np.asarray(t_s, float)
        out = np.stack([np.interp(t, times, pts[:, a]) for a in range(3)], axis=-1)
        return out

    def speed_at(self, t_s: float | np.ndarray) -> np.ndarray:
        """The target's speed [m/s] at ``t_s``: the segment's speed while it moves, 0 while it holds."""
        times, pts = self.knots()
        t = np.atleast_1d(np.asarray(t_s, float))
        seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
        dt = np.diff(times)[seg]
        dist = np.linalg.norm(np.diff(pts, axis=0), axis=1)[seg]
        v = np.where((dt > 0) & (t >= times[0]) & (t < times[-1]), dist / np.where(dt > 0, dt, 1.0), 0.0)
        return v if np.ndim(t_s) else v[:1].reshape(())

    def scaled(self, length_scale: float) -> TargetPath:
        """The path for a robot ``length_scale`` times ANYmal C's size: points and speeds scaled, times kept."""
        L = length_scale
        return TargetPath(
            waypoints_m=tuple(_point(np.asarray(p) * L) for p in self.waypoints_m),
            speeds_m_s=tuple(v * L for v in self.speeds_m_s),
            holds_s=self.holds_s,
            start_s=self.start_s,
        )


def _point(p) -> Point:
    a = np.asarray(p, float)
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class PathSampler:
    """Random paths: ranges are (low, high), drawn uniformly; lengths m, speeds m/s, angles deg, times s.

    ``start_low``/``start_high``: the start point's box (control frame). ``heading_deg``: the move's
    direction in the ground plane, 0 = the robot's heading, positive to its left. ``length_m``: the move's
    horizontal length. ``height_m``: the end point's z (control frame). ``hold_s``: the hold at the end of
    the move (and the hold at the start, ``start_hold_s``). ``return_fraction``: the way back, a fraction of
    the move towards the start (horizontally and in height), held ``return_hold_s``; (0, 0) = no way back.
    """

    start_low: Point
    start_high: Point
    heading_deg: tuple[float, float]
    length_m: tuple[float, float]
    speed_m_s: tuple[float, float]
    height_m: tuple[float, float]
    hold_s: float
    start_hold_s: float = 0.0
    return_fraction: tuple[float, float] = (0.0, 0.0)
    return_hold_s: float = 0.0

    @property
    def has_return(self) -> bool:
        return self.return_fraction[1] > 0

    def sample(self, seed: int, episode: int, start_s: float) -> TargetPath:
        """Episode ``episode``'s path under sampling seed ``seed`` (the same for every controller)."""
        rng = np.random.default_rng([seed, episode, 30])
        start = rng.uniform(self.start_low, self.start_high)
        heading = math.radians(rng.uniform(*self.heading_deg))
        length = rng.uniform(*self.length_m)
        speed = rng.uniform(*self.speed_m_s)
        z_end = rng.uniform(*self.height_m)
        end = start + [length * math.cos(heading), length * math.sin(heading), 0.0]
        end[2] = z_end
        waypoints, speeds, holds = [start, end], [speed], [self.start_hold_s, self.hold_s]
        if self.has_return:
            frac = rng.uniform(*self.return_fraction)
            back = end + frac * (start - end)
            waypoints.append(back)
            speeds.append(rng.uniform(*self.speed_m_s))
            holds.append(self.return_hold_s)
        return TargetPath(tuple(_point(p) for p in waypoints), tuple(speeds), tuple(holds), start_s)

    def longest_s(self, start_s: float) -> float:
        """An upper bound of a sampled path's end time [s] (the episode must last that long)."""
        z_span = max(abs(self.height_m[1] - self.start_low[2]), abs(self.start_high[2] - self.height_m[0]))
        move = math.hypot(self.length_m[1], z_span)
        t = start_s + self.start_hold_s + move / self.speed_m_s[0] + self.hold_s
        if self.has_return:
            t += self.return_fraction[1] * move / self.speed_m_s[0] + self.return_hold_s
        return t

    def scaled(self, length_scale: float) -> PathSampler:
        """For a robot ``length_scale`` times ANYmal C's size: lengths, heights and speeds scaled."""
        L = length_scale

        def s3(p: Point) -> Point:
            return (p[0] * L, p[1] * L, p[2] * L)

        return PathSampler(
            start_low=s3(self.start_low),
            start_high=s3(self.start_high),
            heading_deg=self.heading_deg,
            length_m=(self.length_m[0] * L, self.length_m[1] * L),
            speed_m_s=(self.speed_m_s[0] * L, self.speed_m_s[1] * L),
            height_m=(self.height_m[0] * L, self.height_m[1] * L),
            hold_s=self.hold_s,
            start_hold_s=self.start_hold_s,
            return_fraction=self.return_fraction,
            return_hold_s=self.return_hold_s,
        )
