"""Episode videos: re-run one episode through the harness and film it offscreen.

``pedibench video EXPERIMENT -c CTRL [-c CTRL2 ...] --out FILE.gif|FILE.mp4`` builds the episode
exactly as ``pedibench run`` does (``Experiment.episodes``), runs it with ``run_episode`` and
renders a frame from ``run_episode``'s ``on_control`` hook whenever the simulated clock passes the
next frame time, so the video shows what was measured. Several controllers are filmed one after the
other on the same episode and tiled side by side.

Rendering is headless (``mujoco.Renderer``): EGL, or OSMesa when EGL does not work. MuJoCo picks
its GL backend from ``MUJOCO_GL`` when ``mujoco`` is *imported*, and a broken choice can make the
import itself fail, so ``select_gl_backend`` tries each backend in a short child process and sets
``MUJOCO_GL`` before this process imports mujoco. This module therefore imports mujoco (and
everything that imports it) only inside functions.

The picture: the target (magenta sphere), the swing foot's trail (cyan), a grid on flat ground,
and a caption with the controller's name, the simulated time and the current foot error.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pedibench.core.errors import PedibenchError

if TYPE_CHECKING:
    from pedibench.harness.episode import EpisodeRecord, EpisodeSpec
    from pedibench.harness.experiment import Experiment

GL_BACKENDS = ("egl", "osmesa")  # tried in this order when MUJOCO_GL is not set
OFFSCREEN_BACKENDS = ("egl", "osmesa")
SYSTEM_PACKAGES = "libegl1 libgl1 libosmesa6"
FORMATS = (".gif", ".mp4")

TARGET_RGBA = (1.0, 0.1, 0.9, 1.0)
TRAIL_RGBA = (0.1, 0.85, 1.0, 1.0)
GRID_RGBA = (0.75, 0.8, 0.78, 1.0)
TARGET_RADIUS_M = 0.035
TRAIL_WIDTH_PX = 3.0  # drawn as lines: capsules cost ~0.3 ms each on a software rasteriser
CAMERA_DEADBAND_M = 0.08


class RenderBackendError(PedibenchError, RuntimeError):
    """No OpenGL backend can render offscreen (or mujoco was imported with one that cannot)."""


class VideoError(PedibenchError, ValueError):
    """Bad video arguments: output path, size, frame rate, episode index, target."""


# ------------------------------------------------------------------ GL backend
_PROBE = (
    "import mujoco\n"
    "c = mujoco.GLContext(16, 16)\n"
    "c.make_current()\n"
    "m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\"1\"/></worldbody></mujoco>')\n"
    "r = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100)\n"
    "print('ok')\n"
)


def probe_gl_backend(backend: str, timeout_s: float = 60.0) -> str | None:
    """None if ``MUJOCO_GL=backend`` can create a GL context in a fresh process, else why not (one line)."""
    env = dict(os.environ, MUJOCO_GL=backend)
    if backend in OFFSCREEN_BACKENDS:
        env["PYOPENGL_PLATFORM"] = backend
    try:
        out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return f"no answer within {timeout_s:g} s"
    if out.returncode == 0 and out.stdout.strip().endswith("ok"):
        return None
    lines = [ln.strip() for ln in (out.stderr or out.stdout).splitlines() if ln.strip()]
    return lines[-1] if lines else f"exit code {out.returncode}"


def choose_gl_backend(requested: str | None, probe: Callable[[str], str | None]) -> str:
    """The first backend that ``probe`` accepts: ``requested`` alone if given, else EGL then OSMesa."""
    candidates = (requested,) if requested else GL_BACKENDS
    failures = {}
    for b in candidates:
        why = probe(b)
        if why is None:
            return b
        failures[b] = why
    tried = "; ".join(f"MUJOCO_GL={b}: {why}" for b, why in failures.items())
    raise RenderBackendError(
        f"no OpenGL backend can render offscreen ({tried}); install the system packages "
        f"(apt-get install {SYSTEM_PACKAGES}) or set MUJOCO_GL to a backend that works"
    )


_CHOSEN: list[str] = []


def select_gl_backend(probe: Callable[[str], str | None] = probe_gl_backend) -> str:
    """Choose the GL backend for this process and put it in ``MUJOCO_GL``; returns its name.

    Call it before anything imports mujoco. If mujoco is already imported, its choice stands: it is
    returned when it can render offscreen, and a ``RenderBackendError`` says how to fix it otherwise.
    """
    if _CHOSEN:
        return _CHOSEN[0]
    ctx = sys.modules.get("mujoco.rendering.classic.gl_context")
    if ctx is not None or "mujoco" in sys.modules:
        active = str(getattr(ctx, "_MUJOCO_GL", os.environ.get("MUJOCO_GL", ""))).lower()
        if active in OFFSCREEN_BACKENDS or (active in ("", "glfw", "glx") and os.environ.get("DISPLAY")):
            _CHOSEN.append(active or "glfw")
            return _CHOSEN[0]
        raise RenderBackendError(
            f"mujoco was imported with MUJOCO_GL={active or '(unset: glfw)'}, which cannot render without a "
            "display; set MUJOCO_GL=egl (or osmesa) before mujoco is imported"
        )
    backend = choose_gl_backend(os.environ.get("MUJOCO_GL") or None, probe)
    os.environ["MUJOCO_GL"] = backend
    if backend in OFFSCREEN_BACKENDS:
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    _CHOSEN.append(backend)
    return backend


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
    cfg: VideoConfig = VideoConfig(),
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


def _caption_of(controller: str, exp: Experiment, choice: EpisodeChoice) -> str:
    """The controller, and the scenario where the experiment has several (e.g. ``wbc_qp  push/+x/132N``)."""
    return f"{controller}  {choice.scenario}" if len(exp.scenarios) > 1 else controller


def tile(films: Sequence[Film]) -> np.ndarray:
    """Films of equal length side by side: (N, H, W * len(films), 3)."""
    return np.concatenate([f.frames for f in films], axis=2)


# ------------------------------------------------------------------ writing
def write_video(frames: np.ndarray, path: str | os.PathLike, fps: float) -> Path:
    """Write (N, H, W, 3) uint8 frames as a GIF (one shared 256-colour palette) or an H.264 MP4.

    The file appears complete or not at all (written next to it, then renamed).
    """
    p = check_output_path(path)
    frames = np.ascontiguousarray(frames, dtype=np.uint8)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=p.suffix, dir=p.parent if str(p.parent) else ".")
    os.close(fd)
    try:
        if p.suffix.lower() == ".gif":
            _write_gif(frames, tmp, fps)
        else:
            _write_mp4(frames, tmp, fps)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes the file private; give it the usual permissions
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def _write_gif(frames: np.ndarray, path: str, fps: float) -> None:
    from PIL import Image

    # one palette for the whole clip (from a few frames), so colours do not flicker between frames
    sample = frames[np.linspace(0, len(frames) - 1, min(len(frames), 6)).astype(int)]
    pal = Image.fromarray(np.concatenate(list(sample), axis=0)).quantize(255, method=Image.Quantize.MEDIANCUT)
    ims = [Image.fromarray(f).quantize(palette=pal, dither=Image.Dither.NONE) for f in frames]
    ims[0].save(path, format="GIF", save_all=True, append_images=ims[1:], duration=1000.0 / fps, loop=0, optimize=False)


def _write_mp4(frames: np.ndarray, path: str, fps: float) -> None:
    try:
        import imageio_ffmpeg
    except ImportError:
        raise VideoError("MP4 needs imageio-ffmpeg (pip install imageio-ffmpeg); or write a .gif") from None
    h, w = frames.shape[1:3]
    writer = imageio_ffmpeg.write_frames(
        path,
        (w, h),
        fps=fps,
        codec="libx264",
        pix_fmt_out="yuv420p",
        quality=7,
        macro_block_size=2,
        ffmpeg_log_level="error",
        output_params=["-f", "mp4"],
    )
    writer.send(None)
    for f in frames:
        writer.send(f)
    writer.close()


def read_video(path: str | os.PathLike) -> tuple[int, float]:
    """(number of frames, seconds) of a GIF or MP4 written by ``write_video``."""
    p = Path(path)
    if p.suffix.lower() == ".gif":
        from PIL import Image

        with Image.open(p) as im:
            n = int(getattr(im, "n_frames", 1))
            total_ms = 0.0
            for i in range(n):
                im.seek(i)
                total_ms += im.info.get("duration", 0)
        return n, total_ms / 1000.0
    import imageio_ffmpeg

    n, secs = imageio_ffmpeg.count_frames_and_secs(str(p))
    return int(n), float(secs)


# ------------------------------------------------------------------ the command
def make_video(
    experiment: str,
    controllers: Sequence[str],
    out: str | os.PathLike,
    episode: int | None = None,
    target: tuple[float, float, float] | None = None,
    scenario: str | None = None,
    seed: int = 0,
    cfg: VideoConfig = VideoConfig(),
    quick: bool = False,
    progress: bool = True,
) -> tuple[Path, list[Film]]:
    """Film one episode of ``experiment`` for each controller, tiled, into ``out``. Everything is
    validated (names, indices, path, GL backend) before the first step is simulated."""
    out_path = check_output_path(out)
    if not controllers:
        raise VideoError("give at least one controller (-c)")
    select_gl_backend()
    from tqdm import tqdm

    from pedibench.control.protocol import make_controller
    from pedibench.harness.experiment import load_experiment
    from pedibench.robots.model import load_robot

    exp = load_experiment(experiment, quick=quick)
    choice = choose_episode(exp, seed, episode, target, scenario)
    robot = load_robot(exp.robot)
    for c in controllers:
        make_controller(c, robot)  # an unknown name or a controller that cannot be built fails before filming
    n = cfg.n_frames(choice.spec.duration_s)
    films = []
    with tqdm(total=n * len(controllers), unit="frame", desc=f"video {exp.name}", disable=not progress) as bar:
        for c in controllers:
            films.append(film_episode(c, choice.spec, cfg, progress=bar.update, caption=_caption_of(c, exp, choice)))
    write_video(tile(films), out_path, cfg.fps)
    return out_path, films


# ------------------------------------------------------------------ reproduce --videos
VIDEO_DIR = "videos"
MAX_GIF_BYTES = 2_000_000
REPRODUCE_CFG = VideoConfig(width=240, height=180, fps=12.5)
REPRODUCE_MAX_VIDEO_S = 6.0  # longer episodes play faster
# (scenario, episode) filmed per experiment; a scenario the run does not have falls back to the first
REPRODUCE_EPISODES: dict[str, tuple[str | None, int]] = {
    "close_range_tracking": (None, 0),
    "far_range_tracking": (None, 2),  # 1.3 m ahead, 0.6 m left, 0.6 m above the ground
    "close_range_workspace": (None, 0),
    "step_response": (None, 1),
    "base_disturbance": ("push/+x/132N", 0),
    "slippery": ("mu0.1/+x/30N", 0),
    "payload": ("flat/payload_kg=2", 0),
    "stand_still": ("rough", 0),
}


def write_gif_within(frames: np.ndarray, path: str | os.PathLike, fps: float, max_bytes: int = MAX_GIF_BYTES) -> Path:
    """Write a GIF of at most ``max_bytes``: drop frames (same duration, lower rate), then halve the size."""
    p = check_output_path(path)
    for step, scale in ((1, 1), (2, 1), (3, 1), (2, 2), (4, 2), (6, 4)):
        sub = frames[::step]
        if scale > 1:
            from PIL import Image

            h, w = frames.shape[1] // scale // 2 * 2, frames.shape[2] // scale // 2 * 2
            sub = np.stack([np.asarray(Image.fromarray(f).resize((w, h), Image.Resampling.BOX)) for f in sub])
        write_video(sub, p, fps / step)
        if p.stat().st_size <= max_bytes:
            return p
    p.unlink()
    raise VideoError(f"cannot fit a GIF of {len(frames)} frames into {max_bytes} bytes")


def reproduce_videos(
    out: Path, runs: dict[str, list[str]], seed: int = 0, quick: bool = True, progress: bool = True
) -> dict[str, Path]:
    """Film the chosen episode (``REPRODUCE_EPISODES``) of each experiment in ``runs`` (name -> the
    controllers it ran) into ``out/videos/EXPERIMENT.gif``, at most ``MAX_GIF_BYTES`` each."""
    from tqdm import tqdm

    from pedibench.harness.experiment import load_experiment

    select_gl_backend()
    (out / VIDEO_DIR).mkdir(parents=True, exist_ok=True)
    written = {}
    for name, ctrls in runs.items():
        if not ctrls:
            continue
        exp = load_experiment(name, quick=quick)
        scenario, index = REPRODUCE_EPISODES.get(name, (None, 0))
        if scenario is not None and scenario not in {sc.name for sc in exp.scenarios}:
            scenario = None
        choice = choose_episode(exp, seed, episode=index if index < _n_targets(exp, seed) else 0, scenario=scenario)
        speed = max(1.0, choice.spec.duration_s / REPRODUCE_MAX_VIDEO_S)
        cfg = VideoConfig(REPRODUCE_CFG.width, REPRODUCE_CFG.height, REPRODUCE_CFG.fps, speed)
        n = cfg.n_frames(choice.spec.duration_s)
        with tqdm(total=n * len(ctrls), unit="frame", desc=f"video {name}", disable=not progress) as bar:
            films = [
                film_episode(c, choice.spec, cfg, progress=bar.update, caption=_caption_of(c, exp, choice))
                for c in ctrls
            ]
        written[name] = write_gif_within(tile(films), out / VIDEO_DIR / f"{name}.gif", cfg.fps)
        print(f"{name}: wrote {written[name]} ({written[name].stat().st_size / 1e6:.2f} MB)", flush=True)
    return written


def _n_targets(exp: Experiment, seed: int) -> int:
    from pedibench.robots.model import load_robot

    return len(exp.target_points(load_robot(exp.robot), seed))


def videos_markdown(out: Path) -> str:
    """The SUMMARY.md block that links every GIF in ``out/videos/`` (empty when there is none)."""
    d = out / VIDEO_DIR
    gifs = sorted(d.glob("*.gif")) if d.is_dir() else []
    if not gifs:
        return ""
    links = ", ".join(f"[{g.stem}]({VIDEO_DIR}/{g.name})" for g in gifs)
    return (
        "Videos (one episode per experiment, every controller side by side; `pedibench reproduce --videos`, "
        f"or `pedibench video` for any episode): {links}\n"
    )


# ------------------------------------------------------------------ benchmark
def bench(quick: bool = True) -> dict[str, float]:
    """``video_render_fps`` and ``video_wall_per_sim_s`` of a 6 s ``stand`` episode at 320 x 240, 25 fps.

    Runs in a child process: the parent (``pedibench bench``) has already imported mujoco without
    choosing an offscreen backend.
    """
    import json

    code = "import json; from pedibench.media.video import _bench_here; print(json.dumps(_bench_here()))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    if out.returncode != 0:
        lines = out.stderr.strip().splitlines()
        raise RenderBackendError(lines[-1] if lines else f"video bench exited with {out.returncode}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _bench_here(duration_s: float = 6.0) -> dict[str, float]:
    import time

    select_gl_backend()  # before the imports below bring in mujoco
    from pedibench.harness.episode import EpisodeSpec
    from pedibench.sim.world import WorldConfig

    spec = EpisodeSpec(world=WorldConfig(), duration_s=duration_s)
    cfg = VideoConfig()
    t0 = time.perf_counter()
    film = film_episode("stand", spec, cfg)
    wall = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as d:
        t1 = time.perf_counter()
        write_video(film.frames, Path(d) / "bench.gif", cfg.fps)
        gif_s = time.perf_counter() - t1
    return {
        "video_render_fps": len(film.frames) / wall,
        "video_wall_per_sim_s": (wall + gif_s) / spec.duration_s,
    }
