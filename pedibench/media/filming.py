"""Filming one episode: which episode (``choose_episode``), the camera, the target and trail overlay, the
caption, and ``film_episode``, which renders a frame from ``run_episode``'s ``on_control`` hook whenever the
simulated clock passes the next frame time. mujoco is imported only inside functions (``gl_backend``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pedibench.media.gl_backend import SYSTEM_PACKAGES, RenderBackendError, select_gl_backend
from pedibench.media.video_config import VideoConfig, VideoError

if TYPE_CHECKING:
    from pedibench.harness.episode import EpisodeRecord, EpisodeSpec
    from pedibench.harness.experiment import Experiment

TARGET_RGBA = (1.0, 0.1, 0.9, 1.0)
TRAIL_RGBA = (0.1, 0.85, 1.0, 1.0)
GRID_RGBA = (0.75, 0.8, 0.78, 1.0)
TARGET_RADIUS_M = 0.035
TRAIL_WIDTH_PX = 3.0  # drawn as lines: capsules cost ~0.3 ms each on a software rasteriser
CAMERA_DEADBAND_M = 0.08


# ------------------------------------------------------------------ choosing the episode
@dataclass(frozen=True)
class EpisodeChoice:
    experiment: str
    scenario: str
    index: int
    spec: EpisodeSpec
    target: tuple[float, float, float] | None  # in the experiment's target frame; None = hold the foot


def choose_episode(
    exp: Experiment,
    seed: int = 0,
    episode: int | None = None,
    target: tuple[float, float, float] | None = None,
    scenario: str | None = None,
) -> EpisodeChoice:
    """Episode ``episode`` of ``scenario`` (default: the first) exactly as ``pedibench run`` builds it,
    or, with ``target``, that scenario's first episode with its (last) target replaced."""
    from dataclasses import replace

    from pedibench.robots.model import load_robot

    if episode is not None and target is not None:
        raise VideoError("give --episode or --target, not both")
    eps = exp.episodes(load_robot(exp.robot), seed)
    names = list(dict.fromkeys(sc.name for sc, *_ in eps))
    sc_name = scenario if scenario is not None else names[0]
    if sc_name not in names:
        from pedibench.core.errors import UnknownNameError

        raise UnknownNameError("scenario", sc_name, names)
    mine = [(i, spec, p) for sc, i, spec, p in eps if sc.name == sc_name]
    if target is not None:
        i, spec, _ = mine[0]
        targets = spec.targets[:-1] + ((spec.targets[-1][0] if spec.targets else 0.0, target),)
        return EpisodeChoice(exp.name, sc_name, i, replace(spec, targets=targets), target)
    k = 0 if episode is None else episode
    if not 0 <= k < len(mine):
        raise VideoError(f"--episode {k} is out of range: {exp.name}/{sc_name} has episodes 0..{len(mine) - 1}")
    i, spec, p = mine[k]
    tgt = None if not np.all(np.isfinite(p)) else (float(p[0]), float(p[1]), float(p[2]))
    return EpisodeChoice(exp.name, sc_name, i, spec, tgt)


# ------------------------------------------------------------------ filming
@dataclass
class Film:
    """The frames of one controller's episode, (N, H, W, 3) uint8, and what the harness measured."""

    controller: str
    frames: np.ndarray
    frame_t_s: np.ndarray  # (N,) simulated time of each frame
    record: EpisodeRecord
    final_error_m: float  # the harness's final error (mean over the last final_window_s)


class _Camera:
    """Renders ``sim.data`` with the target, the foot trail and a caption."""

    def __init__(self, sim, cfg: VideoConfig, label: str):
        import mujoco

        self.mj = mujoco
        self.sim, self.cfg, self.label = sim, cfg, label
        vis = sim.model.vis.global_  # the offscreen buffer must hold the frame (visual setting only)
        vis.offwidth, vis.offheight = max(vis.offwidth, cfg.width), max(vis.offheight, cfg.height)
        try:
            self.renderer = mujoco.Renderer(sim.model, cfg.height, cfg.width)
        except Exception as exc:  # noqa: BLE001 - any GL failure becomes one clear line
            msg = str(exc).strip().splitlines()
            raise RenderBackendError(
                f"cannot render with MUJOCO_GL={os.environ.get('MUJOCO_GL', '')}: {type(exc).__name__}: "
                f"{msg[-1] if msg else ''} (system packages: apt-get install {SYSTEM_PACKAGES})"
            ) from None
        flags = self.renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0  # shadows cost 5x the frame time on a software rasteriser
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.azimuth = cfg.camera_azimuth_deg
        self.cam.elevation = cfg.camera_elevation_deg
        self.lookat: np.ndarray | None = None
        self.trail: list[np.ndarray] = []
        self.flat = sim.cfg.terrain.kind == "flat"
        self.font = _font(cfg.height)

    def close(self) -> None:
        self.renderer.close()

    def frame(
        self, t_s: float, base_world: np.ndarray, foot_world: np.ndarray, target_world: np.ndarray, fell: bool = False
    ) -> np.ndarray:
        mj, cfg = self.mj, self.cfg
        base, target = np.asarray(base_world, float), np.asarray(target_world, float)
        goal = np.array([*(0.5 * (base[:2] + target[:2])), 0.3])
        if self.lookat is None:
            self.lookat = goal
            reach = float(np.linalg.norm(target[:2] - base[:2]))
            auto = 2.0 + 0.9 * max(0.0, reach - 0.7)
            self.cam.distance = cfg.camera_distance_m if cfg.camera_distance_m is not None else auto
        elif np.linalg.norm(goal - self.lookat) > CAMERA_DEADBAND_M:  # glide over ~0.5 s, then hold still
            self.lookat = self.lookat + min(1.0, cfg.frame_dt_s / 0.5) * (goal - self.lookat)
        self.cam.lookat[:] = self.lookat
        self.trail.append(np.array(foot_world, float))
        keep = int(round(cfg.trail_s / cfg.frame_dt_s)) + 1
        del self.trail[:-keep]
        r = self.renderer
        r.update_scene(self.sim.data, camera=self.cam)
        scn = r.scene
        if self.flat:
            c = np.round(self.lookat[:2] / 0.5) * 0.5
            for k in range(-6, 7):
                for axis in (0, 1):
                    p0, p1 = np.array([c[0], c[1], 0.002]), np.array([c[0], c[1], 0.002])
                    p0[axis] += k * 0.5
                    p1[axis] += k * 0.5
                    p0[1 - axis] -= 3.0
                    p1[1 - axis] += 3.0
                    self._connector(scn, mj.mjtGeom.mjGEOM_LINE, 1.5, p0, p1, GRID_RGBA, emission=0.0)
        for p0, p1 in zip(self.trail[:-1], self.trail[1:], strict=True):
            if np.linalg.norm(p1 - p0) > 1e-5:
                self._connector(scn, mj.mjtGeom.mjGEOM_LINE, TRAIL_WIDTH_PX, p0, p1, TRAIL_RGBA, emission=0.5)
        # the target, and its mark on the ground under it with a line up to it: targets may lie in the
        # ground (the far-range box starts 0.1 m below it) or be hard to place in depth
        ground = self.sim.ground_height(float(target[0]), float(target[1])) + 0.003
        under = np.array([target[0], target[1], ground])
        self._geom(scn, mj.mjtGeom.mjGEOM_CYLINDER, [0.06, 0.06, 0.001], under, TARGET_RGBA, 0.3)
        if abs(target[2] - ground) > TARGET_RADIUS_M:
            self._connector(scn, mj.mjtGeom.mjGEOM_LINE, 1.5, under, target, TARGET_RGBA, emission=0.6)
        self._geom(scn, mj.mjtGeom.mjGEOM_SPHERE, [TARGET_RADIUS_M] * 3, target, TARGET_RGBA, 0.6)
        img = r.render()
        err = float(np.linalg.norm(np.asarray(foot_world) - np.asarray(target_world)))
        lines = [self.label, f"t {t_s:5.2f} s   error {err:.3f} m" + ("   FELL" if fell else "")]
        return _caption(img, lines, self.font)

    def _geom(self, scn, kind, size, pos, rgba, emission):
        if scn.ngeom >= scn.maxgeom:
            return
        g = scn.geoms[scn.ngeom]
        self.mj.mjv_initGeom(
            g, kind, np.asarray(size, float), np.asarray(pos, float), np.eye(3).ravel(), np.array(rgba, np.float32)
        )
        g.emission = emission
        scn.ngeom += 1

    def _connector(self, scn, kind, width, p0, p1, rgba, emission):
        if scn.ngeom >= scn.maxgeom:
            return
        g = scn.geoms[scn.ngeom]
        self.mj.mjv_initGeom(g, kind, np.zeros(3), np.zeros(3), np.zeros(9), np.array(rgba, np.float32))
        self.mj.mjv_connector(g, kind, width, np.asarray(p0, float), np.asarray(p1, float))
        g.emission = emission
        scn.ngeom += 1


def _font(height: int):
    from PIL import ImageFont

    size = max(8, height // 18)
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # Pillow without FreeType: the fixed bitmap font
        return ImageFont.load_default()


def _caption(img: np.ndarray, lines: Sequence[str], font) -> np.ndarray:
    """Draw ``lines`` at the top left of ``img`` on a dark band; returns a new (H, W, 3) uint8 array."""
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    d = ImageDraw.Draw(im, "RGBA")
    pad = max(2, img.shape[0] // 80)
    boxes = [d.textbbox((0, 0), s, font=font) for s in lines]
    line_h = max(b[3] - b[1] for b in boxes) + pad
    width = max(b[2] - b[0] for b in boxes) + 2 * pad
    d.rectangle([0, 0, min(width, img.shape[1]), line_h * len(lines) + pad], fill=(0, 0, 0, 150))
    for k, s in enumerate(lines):
        d.text((pad, pad + k * line_h - boxes[k][1]), s, font=font, fill=(255, 255, 255, 255))
    return np.asarray(im)


def film_episode(
    controller_name: str,
    spec: EpisodeSpec,
    cfg: VideoConfig = VideoConfig(),  # noqa: B008 - frozen dataclass, safe as a default
    progress: Callable[[int], None] | None = None,
    caption: str | None = None,
) -> Film:
    """Run one episode of ``controller_name`` with ``run_episode`` and film it (captioned with
    ``caption``, default the controller's name).

    A frame is taken at the first control call at or after each frame time k * ``cfg.frame_dt_s``;
    an episode that ends early (a fall) holds its last frame, so every film of ``spec`` has
    ``cfg.n_frames(spec.duration_s)`` frames. ``progress(n)`` is told of every n new frames.
    """
    select_gl_backend()
    from pedibench.control.protocol import make_controller
    from pedibench.harness import metrics
    from pedibench.harness.episode import run_episode
    from pedibench.sim.world import Simulator

    sim = Simulator(spec.world, spec.disturbances)
    ctrl = make_controller(controller_name, sim.robot)
    swing = sim.robot.spec.swing_index
    n = cfg.n_frames(spec.duration_s)
    cam = _Camera(sim, cfg, caption or controller_name)
    frames = np.empty((n, cfg.height, cfg.width, 3), np.uint8)
    times = np.empty(n)
    k = 0

    def on_control(state, target_world):
        nonlocal k
        if k < n and state.time_s + 1e-9 >= k * cfg.frame_dt_s:
            frames[k] = cam.frame(state.time_s, state.base_pos_world, state.foot_pos_world[swing], target_world)
            times[k] = state.time_s
            k += 1
            if progress is not None:
                progress(1)

    try:
        rec = run_episode(sim, ctrl, spec, on_control=on_control)
        if k < n:  # the episode ended early (a fall): hold the last picture, marked
            last = sim.state()
            tgt = rec.target_world[-1] if len(rec.target_world) else last.foot_pos_world[swing]
            still = cam.frame(last.time_s, last.base_pos_world, last.foot_pos_world[swing], tgt, fell=rec.fallen)
            frames[k:] = still
            times[k:] = last.time_s
            if progress is not None:
                progress(n - k)
    finally:
        cam.close()
    final = metrics.final_error(rec.error_m, rec.t_s, spec.final_window_s)
    return Film(controller_name, frames, times, rec, float(final))


def caption_of(controller: str, exp: Experiment, choice: EpisodeChoice) -> str:
    """The controller, and the scenario where the experiment has several (e.g. ``wbc_qp  push/+x/132N``)."""
    return f"{controller}  {choice.scenario}" if len(exp.scenarios) > 1 else controller


def tile(films: Sequence[Film]) -> np.ndarray:
    """Films of equal length side by side: (N, H, W * len(films), 3)."""
    return np.concatenate([f.frames for f in films], axis=2)
