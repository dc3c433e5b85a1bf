"""Sinks: anything frames are presented to, behind one interface.

A :class:`Sink` takes a frame (see :mod:`renderer_sim.frames`) in ``present(frame)`` and
returns a :class:`PresentInfo`, when the frame went out on the sink's clock (integer
nanoseconds, from an injected ``clock``, default :func:`time.monotonic_ns`). This module holds
the interface and the sinks that need no display: :class:`HeadlessSink` (frames kept in
memory), :class:`PngSink` (a :class:`~renderer_sim.images.PngSequenceWriter`) and
:class:`VideoSink` (a :class:`~renderer_sim.video.VideoWriter`). The window sink is
:class:`renderer_sim.window.Window`.
"""

from __future__ import annotations

import collections
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.frames import check_frame
from renderer_sim.images import PngSequenceWriter
from renderer_sim.video import VideoWriter

__all__ = ["Clock", "HeadlessSink", "PngSink", "PresentInfo", "Sink", "VideoSink"]

Clock = Callable[[], int]
"""A monotonic clock: a call returns the time in integer nanoseconds."""


@dataclass(frozen=True)
class PresentInfo:
    """When a frame was presented, on the sink's clock.

    Attributes
    ----------
    index : int
        0-based number of the present on its sink.
    t_submit_ns : int
        Clock when ``present`` was called, ns.
    t_flip_done_ns : int
        Clock when the frame was out: for a :class:`~renderer_sim.window.Window`, after the
        buffer swap returned (and, with ``finish=True``, after the GL pipeline drained, which
        with vsync on a real display is the vertical blank that shows it); for file sinks,
        after the write returned; for :class:`HeadlessSink`, after the copy.
    gpu_elapsed_ns : int or None
        GPU time from before the texture upload to the end of the draw, ns, from GL timestamp
        queries; None where unavailable (no ARB_timer_query, or not a window).
    t_gpu_done_ns : int or None
        When the GPU finished the draw, converted to the sink's clock, ns (GL_TIMESTAMP of a
        query after the draw, shifted by the offset between GL time and the clock sampled
        just after the present); None where unavailable.
    """

    index: int
    t_submit_ns: int
    t_flip_done_ns: int
    gpu_elapsed_ns: int | None = None
    t_gpu_done_ns: int | None = None


@runtime_checkable
class Sink(Protocol):
    """Anything that frames can be presented to: a window, a file writer, memory."""

    def present(self, frame: np.ndarray) -> PresentInfo:
        """Send one frame out; returns when and how it went."""
        ...

    def close(self) -> None:
        """Release the sink; safe to call more than once."""
        ...


class HeadlessSink:
    """A sink that keeps the last frames in memory and counts the rest.

    Parameters
    ----------
    keep : int or None, optional
        How many of the newest frames to keep (copies); default 1, 0 keeps none (only
        counts), None keeps all.
    clock : callable, optional
        Monotonic clock in ns; default :func:`time.monotonic_ns`.

    Attributes
    ----------
    frames : list of ndarray
        The kept frames, oldest first.
    infos : list of PresentInfo
        The :class:`PresentInfo` of the kept frames, oldest first.
    """

    def __init__(self, *, keep: int | None = 1, clock: Clock = time.monotonic_ns):
        if keep is not None and (isinstance(keep, bool) or not isinstance(keep, int)
                                 or keep < 0):
            raise RendererInputError(f"keep must be None or a non-negative integer, got "
                                     f"{keep!r}")
        self._clock = clock
        self._frames: collections.deque[tuple[np.ndarray, PresentInfo]] = (
            collections.deque(maxlen=keep))
        self._count = 0
        self._closed = False

    @property
    def count(self) -> int:
        """Number of frames presented so far."""
        return self._count

    @property
    def frames(self) -> list[np.ndarray]:
        return [f for f, _ in self._frames]

    @property
    def infos(self) -> list[PresentInfo]:
        return [i for _, i in self._frames]

    @property
    def last(self) -> np.ndarray | None:
        """The newest kept frame, or None."""
        return self._frames[-1][0] if self._frames else None

    def present(self, frame: np.ndarray) -> PresentInfo:
        """Record a frame (a copy; the caller may reuse its buffer)."""
        t0 = self._clock()
        if self._closed:
            raise RuntimeError("HeadlessSink is closed")
        frame = check_frame(frame)
        kept = frame.copy() if self._frames.maxlen != 0 else frame
        info = PresentInfo(self._count, t0, self._clock())
        self._frames.append((kept, info))
        self._count += 1
        return info

    def close(self) -> None:
        """Stop accepting frames; the kept ones stay readable."""
        self._closed = True

    def __enter__(self) -> HeadlessSink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _FrameWriter(Protocol):
    """What :class:`_WriterSink` drives: :class:`PngSequenceWriter` or :class:`VideoWriter`."""

    @property
    def count(self) -> int: ...

    def write(self, frame: np.ndarray) -> object: ...

    def close(self) -> None: ...


class _WriterSink:
    """A frame writer (PNG sequence or video) presented through the :class:`Sink` interface:
    ``t_submit_ns`` is when the frame was handed over, ``t_flip_done_ns`` when the writer
    had taken it (written the file, or passed it to ffmpeg)."""

    writer: _FrameWriter
    _clock: Clock

    def present(self, frame: np.ndarray) -> PresentInfo:
        t0 = self._clock()
        index = self.writer.count
        self.writer.write(frame)
        return PresentInfo(index, t0, self._clock())

    def close(self) -> None:
        self.writer.close()

    def __enter__(self) -> _WriterSink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class PngSink(_WriterSink):
    """:class:`PngSequenceWriter` as a :class:`Sink`.

    Parameters
    ----------
    folder, prefix, start, overwrite, compress_level
        As for :class:`PngSequenceWriter`.
    clock : callable, optional
        Monotonic clock in ns; default :func:`time.monotonic_ns`.

    Attributes
    ----------
    writer : PngSequenceWriter
    """

    writer: PngSequenceWriter

    def __init__(self, folder: str | os.PathLike[str], *, prefix: str = "frame_",
                 start: int = 0, overwrite: bool = False, compress_level: int = 6,
                 clock: Clock = time.monotonic_ns):
        self.writer = PngSequenceWriter(folder, prefix=prefix, start=start,
                                        overwrite=overwrite, compress_level=compress_level)
        self._clock = clock


class VideoSink(_WriterSink):
    """:class:`VideoWriter` as a :class:`Sink`.

    Parameters
    ----------
    path, fps, codec, quality, pix_fmt_out, output_params, overwrite
        As for :class:`VideoWriter`.
    clock : callable, optional
        Monotonic clock in ns; default :func:`time.monotonic_ns`.

    Attributes
    ----------
    writer : VideoWriter
    """

    writer: VideoWriter

    def __init__(self, path: str | os.PathLike[str], *, fps: float, codec: str = "libx264",
                 quality: float | None = None, pix_fmt_out: str = "yuv420p",
                 output_params: Sequence[str] = (), overwrite: bool = False,
                 clock: Clock = time.monotonic_ns):
        self.writer = VideoWriter(path, fps=fps, codec=codec, quality=quality,
                                  pix_fmt_out=pix_fmt_out, output_params=output_params,
                                  overwrite=overwrite)
        self._clock = clock
