"""A video's settings (``VideoConfig``) and the checks of what a user gives: output path, target."""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from pedibench.core.errors import PedibenchError

if TYPE_CHECKING:
    pass

FORMATS = (".gif", ".mp4")


class VideoError(PedibenchError, ValueError):
    """Bad video arguments: output path, size, frame rate, episode index, target."""


# ------------------------------------------------------------------ configuration
@dataclass(frozen=True)
class VideoConfig:
    """How to film: tile size (px), frame rate (frames per second of video), playback speed
    (simulated seconds per video second), foot-trail length (s, simulated) and the camera
    (distance m, azimuth and elevation deg). The camera looks at the point midway between the base
    and the target and follows it when it moves more than ``CAMERA_DEADBAND_M`` (a still background
    keeps GIFs small)."""

    width: int = 320
    height: int = 240
    fps: float = 25.0
    speed: float = 1.0
    trail_s: float = 4.0
    camera_distance_m: float | None = None  # None: 2 m, more for targets far from the base
    camera_azimuth_deg: float = 135.0  # from the front right, where the swing foot works
    camera_elevation_deg: float = -20.0

    def __post_init__(self):
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 16 or v > 4096 or v % 2:
                raise VideoError(f"--{name} must be an even number of pixels in [16, 4096], got {v}")
        for name in ("fps", "speed"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and 0 < v <= 1000):
                raise VideoError(f"--{name} must be a positive number, got {v}")
        if not 0 <= self.trail_s < math.inf:
            raise VideoError(f"trail_s must be >= 0, got {self.trail_s}")

    @property
    def frame_dt_s(self) -> float:
        """Simulated seconds between two frames."""
        return self.speed / self.fps

    def n_frames(self, duration_s: float) -> int:
        """Frames of a ``duration_s`` episode: one every ``frame_dt_s`` from t = 0, the end excluded."""
        return max(1, int(math.floor(duration_s / self.frame_dt_s + 1e-6)))


def check_output_path(path: str | os.PathLike) -> Path:
    """The output path as a Path, or a ``VideoError`` if it has the wrong suffix or cannot be written."""
    p = Path(path)
    if p.suffix.lower() not in FORMATS:
        raise VideoError(f"output {p} must end in {' or '.join(FORMATS)}")
    if p.is_dir():
        raise VideoError(f"output {p} is a directory")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise VideoError(f"cannot write {p}: directory {parent} does not exist")
    if p.exists() and not os.access(p, os.W_OK):
        raise VideoError(f"cannot write {p}: permission denied")
    try:  # the only sure test (root, read-only mounts, /proc): create a file there, and remove it
        with tempfile.NamedTemporaryFile(dir=parent, prefix=f".{p.name}.", suffix=".probe"):
            pass
    except OSError as exc:
        raise VideoError(f"cannot write {p}: {exc.strerror or exc}") from None
    return p


def parse_target(text: str) -> tuple[float, float, float]:
    """``"X,Y,Z"`` (m) -> a finite 3-tuple, or ``VideoError``."""
    parts = [s.strip() for s in str(text).split(",")]
    try:
        vals = tuple(float(s) for s in parts)
    except ValueError:
        raise VideoError(f"--target {text!r} must be three numbers X,Y,Z in metres") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise VideoError(f"--target {text!r} must be three finite numbers X,Y,Z in metres")
    return (vals[0], vals[1], vals[2])
