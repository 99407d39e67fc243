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

import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

# The parts live in gl_backend, video_config, filming and video_files; their names stay importable here.
from pedibench.media.filming import EpisodeChoice, Film, caption_of, choose_episode, film_episode, tile
from pedibench.media.gl_backend import (
    GL_BACKENDS,
    OFFSCREEN_BACKENDS,
    SYSTEM_PACKAGES,
    RenderBackendError,
    choose_gl_backend,
    probe_gl_backend,
    select_gl_backend,
)
from pedibench.media.video_config import FORMATS, VideoConfig, VideoError, check_output_path, parse_target
from pedibench.media.video_files import MAX_GIF_BYTES, read_video, write_gif_within, write_video

if TYPE_CHECKING:
    from pedibench.harness.experiment import Experiment

__all__ = [
    "FORMATS",
    "GL_BACKENDS",
    "MAX_GIF_BYTES",
    "OFFSCREEN_BACKENDS",
    "SYSTEM_PACKAGES",
    "VIDEO_DIR",
    "EpisodeChoice",
    "Film",
    "RenderBackendError",
    "VideoConfig",
    "VideoError",
    "bench",
    "check_output_path",
    "choose_episode",
    "choose_gl_backend",
    "film_episode",
    "make_video",
    "parse_target",
    "probe_gl_backend",
    "read_video",
    "reproduce_videos",
    "select_gl_backend",
    "tile",
    "videos_markdown",
    "write_gif_within",
    "write_video",
]


# ------------------------------------------------------------------ the command
def make_video(
    experiment: str,
    controllers: Sequence[str],
    out: str | os.PathLike,
    episode: int | None = None,
    target: tuple[float, float, float] | None = None,
    scenario: str | None = None,
    seed: int = 0,
    cfg: VideoConfig = VideoConfig(),  # noqa: B008 - frozen dataclass, safe as a default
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
            films.append(film_episode(c, choice.spec, cfg, progress=bar.update, caption=caption_of(c, exp, choice)))
    write_video(tile(films), out_path, cfg.fps)
    return out_path, films


# ------------------------------------------------------------------ reproduce --videos
VIDEO_DIR = "videos"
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
                film_episode(c, choice.spec, cfg, progress=bar.update, caption=caption_of(c, exp, choice))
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
