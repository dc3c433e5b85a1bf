"""Resource estimates made before the work: memory of light fields and framebuffers, OpenGL
size limits, triangle counts of primitives.

Work whose cost can be computed from its arguments is estimated first, and refused at once
with a :class:`ResourceLimitError` (a :class:`~renderer_sim.RendererInputError`) that names
the estimate and the limit, rather than running for minutes into a ``MemoryError`` or an
incomplete framebuffer. The byte limit is a parameter (default :data:`DEFAULT_MAX_BYTES`);
an application lets its user raise it (``latency-lab render --max-memory-gb``).
"""

from __future__ import annotations

import contextlib
import contextvars
import math
from collections.abc import Iterator, Mapping
from typing import Any

from renderer_sim._errors import RendererInputError

__all__ = ["DEFAULT_MAX_BYTES", "MAX_TRIANGLES", "ResourceLimitError", "check_bytes",
           "check_gl_size", "check_triangles", "format_bytes", "gl_max_size",
           "lightfield_bytes", "max_triangles", "triangle_limit", "view_framebuffer_bytes"]

#: The memory a render may plan to use unless told otherwise: 4 GiB.
DEFAULT_MAX_BYTES = 4 * 2**30

#: The most triangles a mesh may have, built or tessellated (as :mod:`.mesh` enforces),
#: unless :func:`max_triangles` raises it.
MAX_TRIANGLES = 8_000_000

_TRIANGLE_LIMIT: contextvars.ContextVar[int | None] = contextvars.ContextVar(
    "latency_lab_triangle_limit", default=None)


def triangle_limit() -> int:
    """The triangle limit in force: :data:`MAX_TRIANGLES`, or what :func:`max_triangles`
    set for the current context."""
    n = _TRIANGLE_LIMIT.get()
    return MAX_TRIANGLES if n is None else n


@contextlib.contextmanager
def max_triangles(limit: int) -> Iterator[None]:
    """Within the block, meshes built or tessellated may have up to ``limit`` triangles
    (``latency-lab render --max-triangles``); the limit of the enclosing context returns
    after it. Context-local, so threads and tasks keep their own."""
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise RendererInputError(f"the triangle limit must be an integer >= 1, got {limit!r}")
    token = _TRIANGLE_LIMIT.set(int(limit))
    try:
        yield
    finally:
        _TRIANGLE_LIMIT.reset(token)


class ResourceLimitError(RendererInputError):
    """Work whose estimated cost exceeds a limit; ``estimate`` and ``limit`` are numbers in
    ``unit`` (``"bytes"``, ``"pixels"``, ``"triangles"``)."""

    def __init__(self, message: str, *, estimate: float, limit: float, unit: str):
        super().__init__(message)
        self.estimate = estimate
        self.limit = limit
        self.unit = unit


def format_bytes(n: float) -> str:
    """``1536`` -> ``"1.5 KiB"``; binary units up to TiB, three significant figures."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} bytes"


def lightfield_bytes(n_views: int, width: int, height: int) -> int:
    """Bytes of a light field of ``n_views`` RGB8 views of ``width`` x ``height``."""
    return int(n_views) * int(width) * int(height) * 3


def view_framebuffer_bytes(width: int, height: int) -> int:
    """GPU bytes of one ``width`` x ``height`` view's framebuffer: RGBA8 colour, a 32-bit
    depth buffer, and the RGB8 copy read back."""
    return int(width) * int(height) * (4 + 4 + 3)


def check_bytes(what: str, parts: Mapping[str, int], max_bytes: float | None) -> int:
    """The sum of ``parts`` (bytes by name); :class:`ResourceLimitError` if it exceeds
    ``max_bytes`` (None: no limit), naming ``what``, the estimate and its largest part."""
    total = int(sum(parts.values()))
    if max_bytes is not None:
        if not (isinstance(max_bytes, int | float) and max_bytes > 0):
            raise RendererInputError(f"max_bytes must be > 0, got {max_bytes!r}")
        if total > max_bytes:
            named = ", ".join(f"{k} {format_bytes(v)}" for k, v in  # the parts that matter
                              sorted(parts.items(), key=lambda kv: -kv[1]) if v >= total / 100)
            raise ResourceLimitError(
                f"{what} needs about {format_bytes(total)} of memory ({named}), over the "
                f"limit of {format_bytes(max_bytes)}",
                estimate=total, limit=float(max_bytes), unit="bytes")
    return total


def gl_max_size(info: Mapping[str, Any]) -> int:
    """The largest width or height a texture, renderbuffer and viewport all allow, from a
    moderngl context's ``info``."""
    sizes = [info.get("GL_MAX_TEXTURE_SIZE"), info.get("GL_MAX_RENDERBUFFER_SIZE")]
    dims = info.get("GL_MAX_VIEWPORT_DIMS")
    if isinstance(dims, tuple | list):
        sizes.extend(dims)
    known = [int(s) for s in sizes if isinstance(s, int) and s > 0]
    return min(known) if known else 16384


def check_gl_size(what: str, width: int, height: int, info: Mapping[str, Any]) -> None:
    """:class:`ResourceLimitError` if a ``width`` x ``height`` framebuffer or texture exceeds
    the GL context's limits (``info`` is ``ctx.info``)."""
    limit = gl_max_size(info)
    if width > limit or height > limit:
        raise ResourceLimitError(
            f"{what} of {width}x{height} exceeds this OpenGL's largest framebuffer, "
            f"{limit}x{limit}", estimate=max(width, height), limit=limit, unit="pixels")


def check_triangles(what: str, count: float, remedy: str, limit: int | None = None) -> None:
    """:class:`ResourceLimitError` if ``count`` triangles exceed ``limit`` (default: the
    limit in force, :func:`triangle_limit`)."""
    if limit is None:
        limit = triangle_limit()
    if count > limit or not math.isfinite(count):
        raise ResourceLimitError(
            f"{what} would have {count:.3g} triangles, over the limit of {limit}; {remedy}",
            estimate=count, limit=limit, unit="triangles")
