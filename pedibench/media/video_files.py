"""Writing and reading video files: GIF (Pillow) and MP4 (imageio-ffmpeg), and a GIF within a size budget."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pedibench.media.video_config import VideoError, check_output_path

if TYPE_CHECKING:
    pass

MAX_GIF_BYTES = 2_000_000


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
