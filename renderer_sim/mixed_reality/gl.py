"""The OpenGL plumbing that the mixed-reality GL code shares: the context and a few idioms.

:func:`create_context` makes the one kind of context every GL path here runs on: headless,
OpenGL 3.3 core, through EGL (Mesa's llvmpipe on a machine without a GPU, the vendor's
driver on one). Where that is impossible it raises :class:`GLUnavailable`, a
:class:`~renderer_sim._errors.SetupError` whose message says what to install.

The rest are the small idioms the rasteriser (:mod:`~renderer_sim.mixed_reality.raster`),
the calibration warp (:mod:`~renderer_sim.mixed_reality.calibration`) and the GPU ray caster
(:mod:`~renderer_sim.mixed_reality.raytrace`) would otherwise each repeat: the full-screen
quad, reading an 8-bit image back top row first, writing uniform arrays that the compiler
may have shortened, and leaving a shared context on its default framebuffer.
"""

from __future__ import annotations

from collections.abc import Container, Mapping
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from renderer_sim._errors import SetupError

if TYPE_CHECKING:
    import moderngl

__all__ = ["QUAD_VS", "GLUnavailable", "bind_default_framebuffer", "create_context",
           "quad_buffer", "read_rgb8", "write_uniform_arrays"]

_EGL_PACKAGES = "libegl1, libegl-mesa0 and libgl1-mesa-dri"


class GLUnavailable(SetupError):
    """No headless OpenGL context could be made (names the Debian packages it needs)."""


def create_context() -> moderngl.Context:
    """A headless moderngl context through EGL (Mesa llvmpipe here, the driver on a GPU).

    Raises
    ------
    GLUnavailable
        If moderngl is not installed (naming the ``render`` extra) or EGL offers no OpenGL
        3.3 context (naming the Debian packages that provide one).
    """
    try:
        # moderngl comes with the optional render extra: imported here, not at module level,
        # so that the numpy parts of mixed_reality work without it.
        import moderngl
    except ImportError as e:  # pragma: no cover - moderngl comes with the render extra
        raise GLUnavailable("moderngl is not installed: pip install 'latency-lab[render]'") \
            from e
    # moderngl's stub types **settings as dicts; the settings are passed through as they are.
    settings: dict[str, Any] = {"backend": "egl"}
    try:
        return moderngl.create_standalone_context(require=330, **settings)
    except Exception as e:
        raise GLUnavailable(f"no headless OpenGL 3.3 context through EGL ({e}); on Debian "
                            f"install {_EGL_PACKAGES}") from None


#: The vertex shader of a full-screen pass: draw :func:`quad_buffer` as a triangle strip.
QUAD_VS = """
#version 330
in vec2 pos;
void main() { gl_Position = vec4(pos, 0.0, 1.0); }
"""


def quad_buffer(ctx: moderngl.Context) -> moderngl.Buffer:
    """The four corners of clip space, ``2f`` each, in triangle-strip order (the ``pos``
    attribute of :data:`QUAD_VS`)."""
    return ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype="f4").tobytes())


def read_rgb8(fbo: moderngl.Framebuffer, width: int, height: int) -> np.ndarray:
    """A framebuffer's colour as a C-contiguous (H, W, 3) uint8 image, row 0 at the top
    (GL's rows run bottom-up)."""
    img = np.frombuffer(fbo.read(components=3), dtype=np.uint8).reshape(height, width, 3)
    return np.ascontiguousarray(img[::-1])


def write_uniform_arrays(prog: moderngl.Program, arrays: Mapping[str, np.ndarray],
                         names: Container[str]) -> None:
    """Write each array to the uniform of its name, where ``names`` (the program's members)
    has it. The compiler may shorten an array uniform to the part in use: only that many
    elements are written."""
    for name, arr in arrays.items():
        if name in names:
            uniform = cast("moderngl.Uniform", prog[name])
            uniform.write(arr[:uniform.array_length].tobytes())


def bind_default_framebuffer(ctx: moderngl.Context) -> None:
    """Bind the context's default framebuffer.

    moderngl re-binds its current framebuffer after making a new one; on a shared context
    that may be one its owner has released since. Call this before making framebuffers on a
    context you were given, and before releasing the framebuffer that is bound.
    """
    ctx.detect_framebuffer(0).use()
