"""The display side of the renderer simulator: getting rendered frames out, by sink name.

The renderer produces frames as numpy ``uint8`` arrays: grey frames of shape ``(H, W)`` or RGB
frames of shape ``(H, W, 3)`` (red/green anaglyph stereo uses R and G), rows top to bottom
(:mod:`renderer_sim.frames`). They go to one of four *sinks*, all driven the same way through
:class:`Sink` (``present(frame) -> PresentInfo`` and ``close()``):

* :class:`Window` (:mod:`renderer_sim.window`) -- a real window (pyglet for the window,
  moderngl for drawing) that presents each frame at the monitor's refresh, with host and GPU
  timestamps of every present, and key presses timestamped on the same clock.
* :class:`PngSink` over :class:`PngSequenceWriter` (:mod:`renderer_sim.images`) -- numbered
  PNG files, encoded by Pillow; :func:`read_png` reads them back.
* :class:`VideoSink` over :class:`VideoWriter` (:mod:`renderer_sim.video`) -- a video file
  through imageio-ffmpeg; :func:`read_video_frames` reads one back.
* :class:`HeadlessSink` (:mod:`renderer_sim.sinks`) -- keeps frames in memory, for headless
  runs and tests.

This module holds :func:`open_sink`, which makes any of them by name, and gathers the public
names of those modules in one place (``from renderer_sim.display import Window, read_png``).

The optional dependencies (pyglet and moderngl for the window, imageio-ffmpeg for video) are
imported when a class that needs them is used, never at import time, so
``import renderer_sim.display`` works without them; a missing one raises
:class:`~renderer_sim.MissingDependencyError` (an ``ImportError``) with the line that installs
it.

Time is integer nanoseconds from an injected ``clock`` (default :func:`time.monotonic_ns`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

from renderer_sim._errors import RendererInputError
from renderer_sim.frames import check_frame, fit_rect
from renderer_sim.images import PngSequenceWriter, encode_png, read_png
from renderer_sim.sinks import Clock as Clock  # the sinks' clock type, importable here as before
from renderer_sim.sinks import HeadlessSink, PngSink, PresentInfo, Sink, VideoSink
from renderer_sim.video import VideoWriter, read_video_frames
from renderer_sim.window import DisplayUnavailable, Window, key_name

__all__ = [
    "DisplayUnavailable",
    "HeadlessSink",
    "PngSequenceWriter",
    "PngSink",
    "PresentInfo",
    "Sink",
    "VideoSink",
    "VideoWriter",
    "Window",
    "check_frame",
    "encode_png",
    "fit_rect",
    "key_name",
    "open_sink",
    "read_png",
    "read_video_frames",
]

_SINKS: dict[str, Callable[..., Sink]] = {
    "window": Window, "png": PngSink, "video": VideoSink, "headless": HeadlessSink,
}


def open_sink(kind: Literal["window", "png", "video", "headless"], **kwargs: Any) -> Sink:
    """Make a sink by name.

    Parameters
    ----------
    kind : {"window", "png", "video", "headless"}
        :class:`Window`, :class:`PngSink`, :class:`VideoSink` or :class:`HeadlessSink`.
    **kwargs
        The chosen class's arguments, e.g. ``open_sink("png", folder="out")``,
        ``open_sink("video", path="out.mp4", fps=60)``, ``open_sink("window", width=800,
        height=600)``.

    Returns
    -------
    Sink

    Raises
    ------
    RendererInputError
        If ``kind`` is not one of the four names.
    """
    try:
        cls = _SINKS[kind]
    except (KeyError, TypeError):
        raise RendererInputError(f"kind must be one of {', '.join(map(repr, _SINKS))}, got "
                                 f"{kind!r}") from None
    return cls(**kwargs)
