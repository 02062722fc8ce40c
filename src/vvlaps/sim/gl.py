"""Headless OpenGL setup. Import this module before anything imports robosuite or mujoco's GL bindings."""

from __future__ import annotations

import logging
import os

from vvlaps.errors import GLUnavailableError

_BACKENDS = {"egl": "egl", "osmesa": "osmesa", "glfw": None}

# robosuite reads these at import; EGL is what works headless on these machines (docs/libero.md).
os.environ.setdefault("MUJOCO_GL", "egl")
if _BACKENDS.get(os.environ["MUJOCO_GL"]):
    os.environ.setdefault("PYOPENGL_PLATFORM", _BACKENDS[os.environ["MUJOCO_GL"]])
# Mesa's software rasteriser (llvmpipe) starts one render thread per CPU in every process. Our two 128x128
# cameras render as fast on one thread (18.4 vs 17.9 ms measured on 2 cores), and with one simulator per core
# (search workers, grid episodes) the extra threads only compete with the other processes. Set it to override.
os.environ.setdefault("LP_NUM_THREADS", "1")


class _DropMacroWarnings(logging.Filter):
    """robosuite warns about a missing private macro file on every import; it is harmless."""

    def filter(self, record: logging.LogRecord) -> bool:
        msg = record.getMessage()
        return not ("macro" in msg.lower() or "setup_macros" in msg)


logging.getLogger("robosuite_logs").addFilter(_DropMacroWarnings())

GL_FIX = (
    "set MUJOCO_GL=egl PYOPENGL_PLATFORM=egl (Debian: libegl1 libegl-mesa0 libgl1-mesa-dri) "
    "or MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa (Debian: libosmesa6)"
)


def check_backend() -> str:
    backend = os.environ.get("MUJOCO_GL", "")
    if backend not in _BACKENDS:
        raise GLUnavailableError(f"MUJOCO_GL={backend!r} is not a known OpenGL backend", GL_FIX)
    return backend


_PROBED = False


def probe() -> None:
    """Create and free a 1x1 context with MuJoCo's own bindings: a clean failure, unlike robosuite's."""
    global _PROBED
    if _PROBED:
        return
    backend = check_backend()
    try:
        import mujoco

        ctx = mujoco.GLContext(1, 1)
        ctx.make_current()
        ctx.free()
    except Exception as exc:  # EGL/OSMesa failures surface as ImportError, RuntimeError, ctypes errors …
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise GLUnavailableError(f"no usable OpenGL (MUJOCO_GL={backend}: {detail[:100]})", GL_FIX) from None
    _PROBED = True


def make_offscreen_context(sim, device_id: int = -1):
    """A robosuite offscreen render context for ``sim``, or a one-line `GLUnavailableError`."""
    probe()
    from robosuite.utils.binding_utils import MjRenderContextOffscreen

    return MjRenderContextOffscreen(sim, device_id=device_id)
