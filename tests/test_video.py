"""pedibench video: backend choice, arguments, and real offscreen renders read back from the files.

MuJoCo fixes its GL backend when it is imported, and the test process has imported it already
(without one that renders offscreen), so everything that renders runs in one child process, the way
a user runs it (``pedibench video``); its files are read back here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types

import numpy as np
import pytest

from pedibench.cli import main
from pedibench.core.errors import PedibenchError, UnknownNameError
from pedibench.harness.experiment import load_experiment
from pedibench.media import video
from pedibench.media.video import (
    RenderBackendError,
    VideoConfig,
    VideoError,
    check_output_path,
    choose_episode,
    choose_gl_backend,
    parse_target,
)
from pedibench.robots.model import load_robot

W, H, FPS, DURATION_S = 96, 72, 10, 2.0
CAPTION_ROWS = 26  # the caption band at this height; the scene lies below it
TINY = f"""
name = "tiny_reach"
kind = "tracking"
[episode]
duration_s = {DURATION_S}
settle_s = 0.5
[targets]
sampler = "list"
frame = "control"
points = [[0.6, -0.25, -0.25]]
[[scenario]]
name = "flat"
"""

RENDER = """
import json, sys
from pedibench.cli import main
from pedibench.media.video import _bench_here
toml, gif, mp4 = sys.argv[1:4]
print("BENCH " + json.dumps(_bench_here(duration_s=1.0)))  # first: it must choose the backend before importing mujoco
size = ["--width", "{w}", "--height", "{h}", "--fps", "{fps}", "--no-progress"]
rc_gif = main(["video", toml, "-c", "fixed_base_ik", "-c", "stand", "--out", gif, *size])
rc_mp4 = main(["video", toml, "-c", "fixed_base_ik", "--out", mp4, *size])
sys.exit(10 * rc_gif + rc_mp4)
"""


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    if video.probe_gl_backend("egl") and video.probe_gl_backend("osmesa") and not os.environ.get("CI"):
        pytest.skip(f"no offscreen GL here (apt-get install {video.SYSTEM_PACKAGES}); CI installs it")
    d = tmp_path_factory.mktemp("video")
    toml = d / "tiny_reach.toml"
    toml.write_text(TINY)
    gif, mp4 = d / "reach.gif", d / "reach.mp4"
    script = RENDER.format(w=W, h=H, fps=FPS)
    p = subprocess.run(
        [sys.executable, "-c", script, str(toml), str(gif), str(mp4)], capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, p.stderr[-3000:]
    return types.SimpleNamespace(gif=gif, mp4=mp4, stdout=p.stdout)


def _gif_frames(path) -> np.ndarray:
    from PIL import Image

    out = []
    with Image.open(path) as im:
        for i in range(im.n_frames):
            im.seek(i)
            out.append(np.asarray(im.convert("RGB")))
    return np.stack(out)


def _magenta(img: np.ndarray) -> int:
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return int(np.sum((r > 150) & (b > 130) & (g < 90)))


# ------------------------------------------------------------------ rendered files
def test_gif_has_the_requested_length_size_and_tiles(rendered):
    frames = _gif_frames(rendered.gif)
    n = int(DURATION_S * FPS)
    assert frames.shape == (n, H, 2 * W, 3)
    count, secs = video.read_video(rendered.gif)
    assert count == n and secs == pytest.approx(DURATION_S, abs=1e-6)
    assert "fixed_base_ik    final error" in rendered.stdout and "stand            final error" in rendered.stdout


def test_frames_are_not_blank_and_show_the_target(rendered):
    frames = _gif_frames(rendered.gif)
    for tile in (frames[:, :, :W], frames[:, :, W:]):
        first = tile[0, CAPTION_ROWS:]
        assert first.std() > 10  # a picture, not a flat colour
        assert _magenta(first) >= 3  # the target marker (nothing else in the scene is magenta)
    assert _magenta(frames[0, :CAPTION_ROWS, :W]) == 0  # and the caption band is not


def test_the_foot_moves_between_first_and_last_frame_of_a_reach(rendered):
    frames = _gif_frames(rendered.gif).astype(float)
    scene = slice(CAPTION_ROWS, None)
    reach = np.abs(frames[-1, scene, :W] - frames[0, scene, :W]).mean()
    held = np.abs(frames[-1, scene, W:] - frames[0, scene, W:]).mean()  # `stand` holds its pose
    assert reach > 1.0
    assert reach > 3 * held
    # and consecutive frames differ while the foot travels
    assert (
        np.mean([np.abs(frames[k + 1, scene, :W] - frames[k, scene, :W]).mean() for k in range(len(frames) - 1)]) > 0.1
    )


def test_mp4_is_readable_with_the_requested_length(rendered):
    count, secs = video.read_video(rendered.mp4)
    assert count == int(DURATION_S * FPS)
    assert secs == pytest.approx(DURATION_S, abs=0.15)


def test_bench_figures_have_their_documented_shape(rendered):
    line = next(ln for ln in rendered.stdout.splitlines() if ln.startswith("BENCH "))
    figures = json.loads(line[6:])
    assert set(figures) == {"video_render_fps", "video_wall_per_sim_s"}
    assert all(np.isfinite(v) and v > 0 for v in figures.values())


# ------------------------------------------------------------------ GL backend
def test_no_working_backend_is_one_line_and_exit_2(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MUJOCO_GL"] = "glx"  # needs an X display: cannot work here
    out = tmp_path / "x.gif"
    p = subprocess.run(
        [sys.executable, "-m", "pedibench.cli", "video", "close_range_tracking", "-c", "stand", "--out", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pedibench: error: no OpenGL backend can render offscreen")
    assert "MUJOCO_GL=glx" in lines[0] and "libegl1" in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_backend_fallback_order_and_failure_message():
    tried = []

    def probe(b):
        tried.append(b)
        return None if b == "osmesa" else "EGL: no device"

    assert choose_gl_backend(None, probe) == "osmesa" and tried == ["egl", "osmesa"]
    tried.clear()
    assert choose_gl_backend("osmesa", probe) == "osmesa" and tried == ["osmesa"]  # a request is not overridden
    with pytest.raises(RenderBackendError) as e:
        choose_gl_backend(None, lambda b: f"{b} is missing")
    msg = str(e.value)
    assert "\n" not in msg and "MUJOCO_GL=egl: egl is missing" in msg and "MUJOCO_GL=osmesa: osmesa is missing" in msg
    assert isinstance(e.value, PedibenchError)


def test_mujoco_imported_without_an_offscreen_backend_is_refused(monkeypatch):
    from pedibench.media import gl_backend

    monkeypatch.setattr(gl_backend, "_CHOSEN", [])
    monkeypatch.delenv("DISPLAY", raising=False)
    fake = types.SimpleNamespace(_MUJOCO_GL="")
    monkeypatch.setitem(sys.modules, "mujoco.rendering.classic.gl_context", fake)
    with pytest.raises(RenderBackendError, match="set MUJOCO_GL=egl"):
        video.select_gl_backend(probe=lambda b: pytest.fail("must not probe once mujoco is imported"))
    fake._MUJOCO_GL = "egl"
    assert video.select_gl_backend() == "egl"


# ------------------------------------------------------------------ arguments
def test_config_and_frame_count():
    assert VideoConfig().n_frames(6.0) == 150
    assert VideoConfig(fps=25, speed=2.0).n_frames(12.0) == 150
    assert VideoConfig(fps=10).n_frames(0.05) == 1
    for bad in (dict(width=321), dict(height=8), dict(fps=0), dict(speed=float("nan"))):
        with pytest.raises(VideoError):
            VideoConfig(**bad)


def test_parse_target():
    assert parse_target("0.5, -0.2,0.3") == (0.5, -0.2, 0.3)
    for bad in ("1,2", "a,b,c", "nan,0,0", "1,2,3,4", ""):
        with pytest.raises(VideoError):
            parse_target(bad)


def test_output_path_checks(tmp_path):
    assert check_output_path(tmp_path / "a.mp4") == tmp_path / "a.mp4"
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for bad in (tmp_path / "a.avi", tmp_path / "missing" / "a.gif", blocker / "a.gif", "/proc/pedibench.gif"):
        with pytest.raises(VideoError):
            check_output_path(bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # the write probe leaves nothing


def test_choose_episode_matches_the_experiment():
    exp = load_experiment("step_response")
    eps = exp.episodes(load_robot(exp.robot), 0)
    c = choose_episode(exp, 0, episode=1)
    assert c.spec == eps[1][2] and c.target == tuple(eps[1][3])
    own = choose_episode(exp, 0, target=(0.5, -0.2, -0.3))
    assert own.spec.targets[-1] == (exp.targets.step_time_s, (0.5, -0.2, -0.3))  # the step time is kept
    assert own.spec.targets[:-1] == eps[0][2].targets[:-1]
    with pytest.raises(VideoError, match="out of range"):
        choose_episode(exp, 0, episode=len(eps))
    with pytest.raises(UnknownNameError):
        choose_episode(load_experiment("base_disturbance"), 0, scenario="push/+x/1N")


@pytest.fixture
def no_gl(monkeypatch):
    """Bad arguments must be refused before anything renders: pretend a backend is there."""
    monkeypatch.setattr(video, "select_gl_backend", lambda probe=None: "egl")


@pytest.mark.parametrize(
    "extra, message",
    [
        (["-c", "nope"], "unknown controller 'nope'"),
        (["-c", "stand", "--episode", "100"], "--episode 100 is out of range"),
        (["-c", "stand", "--target", "1,2"], "--target '1,2' must be three"),
        (["-c", "stand", "--width", "33"], "--width must be an even number"),
        (["-c", "stand", "--scenario", "icy"], "unknown scenario 'icy'"),
    ],
)
def test_bad_arguments_exit_2_and_write_nothing(capsys, tmp_path, no_gl, extra, message):
    out = tmp_path / "v.gif"
    assert main(["video", "close_range_tracking", *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("out", ["/proc/v.gif", "{tmp}/no/such/dir/v.gif", "{tmp}/v.webm"])
def test_unwritable_or_wrong_output_exits_2(capsys, tmp_path, no_gl, out):
    assert main(["video", "close_range_tracking", "-c", "stand", "--out", out.format(tmp=tmp_path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_gif_within_budget_drops_frames_then_shrinks(tmp_path):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (12, 64, 64, 3), dtype=np.uint8)  # noise: incompressible
    full = video.write_video(frames, tmp_path / "full.gif", 10).stat().st_size
    small = video.write_gif_within(frames, tmp_path / "small.gif", 10, max_bytes=full // 2)
    count, secs = video.read_video(small)
    assert small.stat().st_size <= full // 2 and count < 12 and secs == pytest.approx(1.2, abs=0.05)
    with pytest.raises(VideoError):
        video.write_gif_within(frames, tmp_path / "never.gif", 10, max_bytes=10)
    assert not (tmp_path / "never.gif").exists()


def test_summary_links_the_videos(tmp_path):
    assert video.videos_markdown(tmp_path) == ""
    (tmp_path / "videos").mkdir()
    (tmp_path / "videos" / "payload.gif").write_bytes(b"GIF89a")
    assert "[payload](videos/payload.gif)" in video.videos_markdown(tmp_path)
