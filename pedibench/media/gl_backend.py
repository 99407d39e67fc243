"""The offscreen OpenGL backend (EGL, else OSMesa), chosen before anything imports mujoco.

MuJoCo picks its GL backend from ``MUJOCO_GL`` when ``mujoco`` is *imported*, and a broken choice can make
the import itself fail, so ``select_gl_backend`` tries each backend in a short child process and sets
``MUJOCO_GL`` before this process imports mujoco.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

from pedibench.core.errors import PedibenchError

if TYPE_CHECKING:
    pass

GL_BACKENDS = ("egl", "osmesa")  # tried in this order when MUJOCO_GL is not set
OFFSCREEN_BACKENDS = ("egl", "osmesa")
SYSTEM_PACKAGES = "libegl1 libgl1 libosmesa6"


class RenderBackendError(PedibenchError, RuntimeError):
    """No OpenGL backend can render offscreen (or mujoco was imported with one that cannot)."""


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
