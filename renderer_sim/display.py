"""The display side of the renderer simulator: getting rendered frames out.

The renderer produces frames as numpy ``uint8`` arrays: grey frames of shape ``(H, W)`` or RGB
frames of shape ``(H, W, 3)`` (red/green anaglyph stereo uses R and G), rows top to bottom.
This module sends them to one of four *sinks*, all driven the same way through
:class:`Sink` (``present(frame) -> PresentInfo`` and ``close()``):

* :class:`Window` -- a real window (pyglet for the window, moderngl for drawing) that presents
  each frame at the monitor's refresh, with host and GPU timestamps of every present, and
  key presses timestamped on the same clock.
* :class:`PngSink` over :class:`PngSequenceWriter` -- numbered PNG files, written by a small
  PNG encoder of this module (zlib only); :func:`read_png` reads them back.
* :class:`VideoSink` over :class:`VideoWriter` -- a video file through imageio-ffmpeg;
  :func:`read_video_frames` reads one back.
* :class:`HeadlessSink` -- keeps frames in memory, for headless runs and tests.

:func:`open_sink` makes any of them by name.

The optional dependencies (pyglet and moderngl for the window, imageio-ffmpeg for video) are
imported when a class that needs them is used, never at import time, so
``import renderer_sim.display`` works without them; a missing one raises ``ImportError`` with
the line that installs it.

Time is integer nanoseconds from an injected ``clock`` (default :func:`time.monotonic_ns`).
"""

from __future__ import annotations

import collections
import ctypes
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from renderer_sim.frames import check_frame, fit_rect
from renderer_sim.images import PngSequenceWriter, encode_png, read_png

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

Clock = Callable[[], int]

_VIDEO_HINT = "pip install 'latency-lab[video]'"
_WINDOW_HINT = "pip install 'latency-lab[window]'"


def _require(module: str, package: str, hint: str, what: str) -> Any:
    """Import ``module`` or raise ImportError naming ``package`` and how to install it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(f"{what} needs {package}, which is not installed: {hint}") from exc


# --------------------------------------------------------------------------------------------
# Video
# --------------------------------------------------------------------------------------------

# Chroma subsampling of common output pixel formats: the frame size must be a multiple of
# these (width, height) for the encoder to accept it.
_CHROMA_BLOCK = {
    "yuv420p": (2, 2), "yuvj420p": (2, 2), "nv12": (2, 2), "nv21": (2, 2),
    "yuv420p10le": (2, 2), "yuv422p": (2, 1), "yuvj422p": (2, 1), "yuv422p10le": (2, 1),
    "yuyv422": (2, 1), "uyvy422": (2, 1),
}


class VideoWriter:
    """Write frames to a video file through imageio-ffmpeg (its own ffmpeg binary).

    Parameters
    ----------
    path : str or path-like
        The video file; the container follows the extension (``.mp4``, ``.mkv``, ``.avi``,
        ...: anything ffmpeg writes).
    fps : float
        Frame rate stored in the file, frames per second, > 0.
    codec : str, optional
        ffmpeg encoder; default ``"libx264"`` (H.264).
    quality : float, optional
        imageio-ffmpeg's quality, 1 (worst) to 10 (best); for libx264 it sets the CRF
        (``crf = int((1 - quality / 10) * 51)``). Default None: the encoder's default
        (CRF 23 for libx264).
    pix_fmt_out : str, optional
        Pixel format stored in the file; default ``"yuv420p"``, which every player reads.
    output_params : sequence of str, optional
        Extra ffmpeg output options, e.g. ``("-qp", "0")``.
    overwrite : bool, optional
        Replace an existing file. Default False: ``FileExistsError`` if ``path`` exists.

    Notes
    -----
    The first frame fixes the size and kind: grey frames go to ffmpeg as ``gray`` input,
    RGB frames as ``rgb24``; a later frame of another size or kind raises ``ValueError``.

    libx264 with ``yuv420p`` (chroma subsampled by 2 both ways) needs an even width and
    height, and other subsampled formats (``yuv422p``, ``nv12``, ...) likewise. Frames of an
    odd size are padded here by one black column on the right and/or one black row at the
    bottom, never rescaled; :attr:`padded_size` is the size in the file, and a reader gets
    the frame back at the top-left. Formats without subsampling (``yuv444p``, ``rgb24``) are
    written unpadded.

    For a lossless file, e.g. to check presented frames bit for bit, use
    ``codec="libx264rgb", pix_fmt_out="rgb24", output_params=("-qp", "0")``: frames read
    back as RGB are exactly the frames written (grey ones as R = G = B).

    The file is written when the first frame arrives; closing a writer that got no frame
    writes no file. ffmpeg's messages go to the process's stderr.
    """

    def __init__(self, path: str | os.PathLike[str], *, fps: float, codec: str = "libx264",
                 quality: float | None = None, pix_fmt_out: str = "yuv420p",
                 output_params: Sequence[str] = (), overwrite: bool = False):
        if isinstance(fps, bool) or not isinstance(fps, int | float) or not (
                np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be a positive finite number, got {fps!r}")
        if quality is not None and (isinstance(quality, bool)
                                    or not isinstance(quality, int | float)
                                    or not 1 <= quality <= 10):
            raise ValueError(f"quality must be None or a number in 1..10, got {quality!r}")
        if not isinstance(codec, str) or not codec:
            raise ValueError(f"codec must be an ffmpeg encoder name, got {codec!r}")
        if not isinstance(pix_fmt_out, str) or not pix_fmt_out:
            raise ValueError(f"pix_fmt_out must be an ffmpeg pixel format, got {pix_fmt_out!r}")
        if isinstance(output_params, str) or not all(
                isinstance(p, str) for p in output_params):
            raise ValueError(f"output_params must be a sequence of str, got {output_params!r}")
        self._ffmpeg = _require("imageio_ffmpeg", "imageio-ffmpeg", _VIDEO_HINT, "VideoWriter")
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"{self.path} exists; pass overwrite=True to replace it")
        if not self.path.parent.is_dir():
            raise FileNotFoundError(f"{self.path.parent} is not a folder (for {self.path})")
        self.fps = float(fps)
        self.codec = codec
        self.quality = quality
        self.pix_fmt_out = pix_fmt_out
        self.output_params = list(output_params)
        self._gen: Any = None
        self._shape: tuple[int, ...] | None = None
        self._padded: tuple[int, int] | None = None
        self._count = 0
        self._closed = False

    @property
    def count(self) -> int:
        """Number of frames written so far."""
        return self._count

    @property
    def padded_size(self) -> tuple[int, int] | None:
        """``(width, height)`` of the frames in the file, pixels; None before the first."""
        return self._padded

    def _start(self, frame: np.ndarray) -> None:
        h, w = frame.shape[:2]
        bw, bh = _CHROMA_BLOCK.get(self.pix_fmt_out, (1, 1))
        self._padded = (-(-w // bw) * bw, -(-h // bh) * bh)
        self._shape = frame.shape
        gen = self._ffmpeg.write_frames(
            str(self.path), self._padded, pix_fmt_in="gray" if frame.ndim == 2 else "rgb24",
            pix_fmt_out=self.pix_fmt_out, fps=self.fps, quality=self.quality,
            codec=self.codec, macro_block_size=1, output_params=list(self.output_params),
            ffmpeg_log_level="error")
        gen.send(None)  # starts ffmpeg
        self._gen = gen

    def write(self, frame: np.ndarray) -> None:
        """Encode the next frame.

        Raises
        ------
        ValueError
            If ``frame`` is not a valid frame, or its size or kind differs from the first.
        OSError
            If ffmpeg stopped (its messages are on stderr).
        RuntimeError
            If the writer is closed.
        """
        if self._closed:
            raise RuntimeError("VideoWriter is closed")
        frame = check_frame(frame)
        if self._gen is None:
            self._start(frame)
        elif frame.shape != self._shape:
            raise ValueError(f"frame must keep the video's shape {self._shape}, got "
                             f"{frame.shape}")
        assert self._padded is not None
        pw, ph = self._padded
        h, w = frame.shape[:2]
        if (pw, ph) != (w, h):
            padded = np.zeros((ph, pw, *frame.shape[2:]), dtype=np.uint8)
            padded[:h, :w] = frame
            frame = padded
        self._gen.send(frame)
        self._count += 1

    def close(self) -> None:
        """Finish the file: ffmpeg flushes the encoder and exits. Safe to call twice.

        Raises
        ------
        OSError
            If frames were written but ffmpeg left no file.
        """
        if self._closed:
            return
        self._closed = True
        if self._gen is not None:
            gen, self._gen = self._gen, None
            gen.close()  # waits for ffmpeg to exit
            if not self.path.exists() or self.path.stat().st_size == 0:
                raise OSError(f"ffmpeg wrote no video to {self.path}; see its messages on "
                              "stderr")

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_video_frames(path: str | os.PathLike[str]) -> Iterator[np.ndarray]:
    """Decode a video file frame by frame, as RGB.

    Parameters
    ----------
    path : str or path-like
        The video file.

    Yields
    ------
    (H, W, 3) uint8 ndarray
        Each frame, rows top to bottom, at the size stored in the file (see
        :attr:`VideoWriter.padded_size`).

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    OSError
        If ffmpeg cannot decode the file (with ffmpeg's message).

    Notes
    -----
    This runs imageio-ffmpeg's ffmpeg binary directly, decoding to a stream of PPM images
    (each carries its own size), rather than through ``imageio_ffmpeg.read_frames``: that
    generator leaves ffmpeg's pipes open when ffmpeg has already exited at the end of the
    file, a ``ResourceWarning`` for every video read.
    """
    import subprocess
    import tempfile

    ffmpeg = _require("imageio_ffmpeg", "imageio-ffmpeg", _VIDEO_HINT, "read_video_frames")
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such video file")
    cmd = [ffmpeg.get_ffmpeg_exe(), "-nostdin", "-v", "error", "-i", str(path),
           "-f", "image2pipe", "-vcodec", "ppm", "-pix_fmt", "rgb24", "-"]
    with tempfile.TemporaryFile() as err, subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err) as proc:
        assert proc.stdout is not None
        try:
            while True:
                frame = _read_ppm(proc.stdout, path)
                if frame is None:
                    break
                yield frame
        finally:
            if proc.poll() is None:
                proc.kill()  # the caller stopped early
        if proc.wait() != 0:
            err.seek(0)
            message = err.read().decode(errors="replace").strip().splitlines()
            raise OSError(f"{path}: ffmpeg could not decode it: "
                          f"{message[-1] if message else f'exit status {proc.returncode}'}")


def _read_ppm(stream: Any, path: Path) -> np.ndarray | None:
    """Read one binary PPM image (P6, maxval 255) from ``stream``; None at the end."""
    fields: list[bytes] = []
    token = b""
    while len(fields) < 4:  # magic, width, height, maxval, separated by whitespace
        c = stream.read(1)
        if not c:
            if not fields and not token:
                return None
            raise OSError(f"{path}: ffmpeg's output ended inside a frame header")
        if c.isspace():
            if token:
                fields.append(token)
                token = b""
        else:
            token += c
    if fields[0] != b"P6" or fields[3] != b"255":
        raise OSError(f"{path}: unexpected frame header from ffmpeg: {b' '.join(fields)!r}")
    w, h = int(fields[1]), int(fields[2])
    data = stream.read(w * h * 3)
    if len(data) != w * h * 3:
        raise OSError(f"{path}: ffmpeg's output ended inside a frame")
    return np.frombuffer(data, dtype=np.uint8).reshape(h, w, 3).copy()


# --------------------------------------------------------------------------------------------
# Sinks
# --------------------------------------------------------------------------------------------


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
        Clock when the frame was out: for a :class:`Window`, after the buffer swap returned
        (and, with ``finish=True``, after the GL pipeline drained, which with vsync on a real
        display is the vertical blank that shows it); for file sinks, after the write
        returned; for :class:`HeadlessSink`, after the copy.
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
            raise ValueError(f"keep must be None or a non-negative integer, got {keep!r}")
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


class _WriterSink:
    """A frame writer (PNG sequence or video) presented through the :class:`Sink` interface:
    ``t_submit_ns`` is when the frame was handed over, ``t_flip_done_ns`` when the writer
    had taken it (written the file, or passed it to ffmpeg)."""

    writer: Any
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

    def __init__(self, path: str | os.PathLike[str], *, fps: float, codec: str = "libx264",
                 quality: float | None = None, pix_fmt_out: str = "yuv420p",
                 output_params: Sequence[str] = (), overwrite: bool = False,
                 clock: Clock = time.monotonic_ns):
        self.writer = VideoWriter(path, fps=fps, codec=codec, quality=quality,
                                  pix_fmt_out=pix_fmt_out, output_params=output_params,
                                  overwrite=overwrite)
        self._clock = clock



# --------------------------------------------------------------------------------------------
# Window
# --------------------------------------------------------------------------------------------


class DisplayUnavailable(RuntimeError):
    """No display to open a window on (no X server, DISPLAY unset or wrong)."""


def _import_pyglet() -> Any:
    """Import pyglet (and pyglet.window) without its shadow window.

    pyglet makes a hidden "shadow" window with its own GL context when ``pyglet.window`` is
    first imported, so that later contexts can share objects with it. This module needs no
    sharing (moderngl draws in each window's own context), and the shadow window would make
    the import itself fail without a display -- as a bare NoSuchDisplayException instead of
    :class:`DisplayUnavailable` -- and cost one more X window. So the option is turned off
    before the first import; where pyglet.window is already imported, it stays as it is.
    """
    pyglet = _require("pyglet", "pyglet", _WINDOW_HINT, "Window")
    if "pyglet.window" not in sys.modules:
        pyglet.options["shadow_window"] = False
    import pyglet.window
    import pyglet.window.key

    return pyglet


def key_name(symbol: int) -> str:
    """A stable name for a pyglet key symbol.

    Parameters
    ----------
    symbol : int
        A ``pyglet.window.key`` constant, as ``on_key_press`` receives it.

    Returns
    -------
    str
        pyglet's name for the key in lower case, with the underscore of the digit keys
        dropped: ``key._1`` -> ``"1"``, ``key.LEFT`` -> ``"left"``, ``key.RIGHT`` ->
        ``"right"``, ``key.ESCAPE`` -> ``"escape"``, ``key.SPACE`` -> ``"space"``,
        ``key.A`` -> ``"a"``, ``key.NUM_1`` -> ``"num_1"``, ``key.ENTER`` (Return) ->
        ``"enter"``. A symbol pyglet has no name for becomes its hex code, e.g.
        ``"0x1008ff13"``.
    """
    pyglet = _import_pyglet()
    name = pyglet.window.key.symbol_string(int(symbol))
    if name.startswith("_") and name[1:].isdigit():
        return name[1:]
    if name.isdigit():  # pyglet's fallback for unknown symbols: the decimal number
        return f"0x{int(symbol):x}"
    return name.lower()


_VERTEX_SHADER = """
#version 330 core
in vec2 in_pos;
out vec2 uv;
void main() {
    // Frame row 0 (the top) is texture row 0: v runs from 0 at the top to 1 at the bottom.
    uv = vec2((in_pos.x + 1.0) * 0.5, (1.0 - in_pos.y) * 0.5);
    gl_Position = vec4(in_pos, 0.0, 1.0);
}
"""

_FRAGMENT_SHADER = """
#version 330 core
uniform sampler2D tex;
in vec2 uv;
out vec4 colour;
void main() {
    colour = vec4(texture(tex, uv).rgb, 1.0);
}
"""


class Window:
    """A real window that presents frames, via pyglet (window, events) and moderngl (GL).

    Parameters
    ----------
    width, height : int, optional
        Window size, pixels. Required for a windowed window. With ``fullscreen=True`` they
        may be omitted (the screen keeps its mode and the window covers it); given, pyglet
        switches the screen to the closest mode.
    title : str, optional
        Window title (what ``xdotool search --name`` finds); default ``"latency-lab"``.
    vsync : bool, optional
        Synchronise buffer swaps to the vertical blank; default True.
    fullscreen : bool, optional
        Cover the whole screen; default False.
    screen : int, optional
        Index of the screen among pyglet's screens; default the default screen.
    finish : bool, optional
        After the swap, wait for the GL pipeline to drain (``glFinish``), so that
        ``t_flip_done_ns`` is when the swap actually happened rather than when the driver
        queued it; default True. Most drivers return from the swap at once and block only
        a frame or two later, so without this the timestamps say little.
    clock : callable, optional
        Monotonic clock in ns for every timestamp; default :func:`time.monotonic_ns`.

    Raises
    ------
    DisplayUnavailable
        If no display can be opened (no X server, DISPLAY unset or wrong).
    ImportError
        If pyglet or moderngl is missing.

    Notes
    -----
    :meth:`present` uploads the frame as a texture (grey frames as one channel shown as
    R = G = B, RGB as RGB; unpack alignment 1, so any width works) and draws it on a
    full-window quad with nearest-neighbour sampling, scaled to fit with its aspect ratio
    kept and black bars around (:func:`fit_rect`). Then it swaps buffers, and with vsync the
    swap waits for the monitor's refresh. Window events are dispatched after each present
    (and by :meth:`dispatch_events`), so key callbacks run inside ``present`` and their
    timestamps are when the event was dispatched -- up to one present after the key went
    down, not the moment it did.

    Pressing Escape or closing the window sets :attr:`has_exit` (pyglet's default
    handlers); the window stays open until :meth:`close`.

    GPU timing uses two GL timestamp queries (``glQueryCounter``, ARB_timer_query, core in
    GL 3.3) around the upload and draw, read as 64-bit results after the swap;
    :attr:`timer_queries` says whether they are available. moderngl's own
    ``ctx.query(time=True)`` is not used: its ``elapsed`` is read as a 32-bit value, and on
    llvmpipe the first query reads 0xFFFFFFFF.

    Use one thread: pyglet and GL contexts belong to the thread that made them.
    """

    def __init__(self, width: int | None = None, height: int | None = None, *,
                 title: str = "latency-lab", vsync: bool = True, fullscreen: bool = False,
                 screen: int | None = None, finish: bool = True,
                 clock: Clock = time.monotonic_ns):
        for name, v in (("width", width), ("height", height)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, int | np.integer)
                                  or v < 1):
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if not fullscreen and (width is None or height is None):
            raise ValueError("width and height are required unless fullscreen=True")
        if (width is None) != (height is None):
            raise ValueError("width and height must be given together")
        if not isinstance(title, str):
            raise ValueError(f"title must be a str, got {title!r}")
        self._clock = clock
        self._finish = bool(finish)
        self._key_callbacks: list[Callable[[str, int], object]] = []
        self._closed = False
        self._count = 0
        self._win: Any = None
        self._queries: Any = None
        self._texture: Any = None
        self._texture_key: tuple[int, int, int] | None = None

        pyglet = _import_pyglet()
        moderngl = _require("moderngl", "moderngl", _WINDOW_HINT, "Window")
        self._gl = pyglet.gl
        self._mgl = moderngl
        self._key_name = key_name

        where = os.environ.get("DISPLAY")
        try:
            display = pyglet.display.get_display()
            screens = display.get_screens()
            if screen is not None and not 0 <= screen < len(screens):
                raise ValueError(f"screen must be in 0..{len(screens) - 1}, got {screen!r}")
            scr = screens[screen] if screen is not None else display.get_default_screen()
            self._win = pyglet.window.Window(
                width=None if width is None else int(width),
                height=None if height is None else int(height),
                caption=title, vsync=bool(vsync), fullscreen=bool(fullscreen),
                display=display, screen=scr, visible=True)
        except Exception as exc:
            # pyglet has one NoSuchDisplayException per backend (pyglet.display.xlib's is not
            # pyglet.window's), so match it by name.
            if type(exc).__name__ != "NoSuchDisplayException":
                raise
            if sys.platform.startswith("linux") and not where:
                msg = ("no X display: DISPLAY is not set; set it or run under Xvfb "
                       "(apt-get install xvfb)")
            else:
                msg = (f"cannot open display {where!r} ({exc}): set DISPLAY to a running X "
                       "server or run under Xvfb (apt-get install xvfb)")
            raise DisplayUnavailable(msg) from exc

        try:
            self._win.switch_to()
            self._init_gl()
        except BaseException:
            self._release_gl()
            self._win.close()
            raise
        self._handlers = {"on_key_press": self._on_key_press}
        self._win.push_handlers(**self._handlers)

    # ---- GL setup and teardown

    def _init_gl(self) -> None:
        mgl = self._mgl
        ctx = mgl.create_context()
        self._ctx = ctx
        self._prog = ctx.program(vertex_shader=_VERTEX_SHADER,
                                 fragment_shader=_FRAGMENT_SHADER)
        quad = np.array([-1.0, -1.0, 1.0, -1.0, -1.0, 1.0, 1.0, 1.0], dtype="f4")
        self._vbo = ctx.buffer(quad.tobytes())
        self._vao = ctx.vertex_array(self._prog, [(self._vbo, "2f", "in_pos")])
        self._max_texture = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
        self._renderer = str(ctx.info.get("GL_RENDERER", ""))
        # Timer queries: GL 3.3 core or ARB_timer_query, with a counter of some bits.
        gl = self._gl
        self._timer = False
        if ctx.version_code >= 330 or "GL_ARB_timer_query" in ctx.extensions:
            bits = gl.GLint(0)
            gl.glGetQueryiv(gl.GL_TIMESTAMP, gl.GL_QUERY_COUNTER_BITS, ctypes.byref(bits))
            if bits.value > 0:
                ids = (gl.GLuint * 2)()
                gl.glGenQueries(2, ids)
                self._queries = ids
                self._timer = True

    def _release_gl(self) -> None:
        if self._texture is not None:
            self._texture.release()
            self._texture = None
        for name in ("_vao", "_vbo", "_prog"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.release()
                setattr(self, name, None)
        if self._queries is not None:
            self._gl.glDeleteQueries(2, self._queries)
            self._queries = None

    # ---- properties

    @property
    def has_exit(self) -> bool:
        """True once the user asked to close (Escape, the close button) or after close()."""
        return self._closed or bool(self._win.has_exit)

    @property
    def size(self) -> tuple[int, int]:
        """Framebuffer ``(width, height)``, pixels (what frames are fitted into)."""
        w, h = self._win.get_framebuffer_size()
        return int(w), int(h)

    @property
    def count(self) -> int:
        """Number of frames presented so far."""
        return self._count

    @property
    def refresh_hz(self) -> float | None:
        """The screen's refresh rate as pyglet reports it (its mode's rate), Hz, or None.

        None where pyglet reports no rate, as under Xvfb (rate 0).
        """
        try:
            rate = self._win.screen.get_mode().rate
        except Exception:  # pyglet backends raise various things where modes are unknown
            return None
        return float(rate) if rate else None

    @property
    def timer_queries(self) -> bool:
        """Whether GL timestamp queries (ARB_timer_query / GL_TIMESTAMP) are available."""
        return self._timer

    @property
    def gl_renderer(self) -> str:
        """GL_RENDERER of the window's context, e.g. ``"llvmpipe (LLVM 15.0.6, 256 bits)"``."""
        return self._renderer

    # ---- events

    def on_key(self, callback: Callable[[str, int], object]) -> Callable[[str, int], object]:
        """Register ``callback(name, t_ns)`` for key presses; returns it (a decorator too).

        ``name`` is :func:`key_name` of the key (``"1"``, ``"left"``, ``"escape"``, ...) and
        ``t_ns`` the clock when the event was dispatched. Callbacks run in registration
        order, inside :meth:`present` or :meth:`dispatch_events`.
        """
        if not callable(callback):
            raise ValueError(f"callback must be callable, got {callback!r}")
        self._key_callbacks.append(callback)
        return callback

    def _on_key_press(self, symbol: int, modifiers: int) -> None:
        t_ns = self._clock()
        name = self._key_name(symbol)
        for cb in list(self._key_callbacks):
            cb(name, t_ns)
        # Returning None lets pyglet's default handler run too (Escape sets has_exit).

    def dispatch_events(self) -> None:
        """Process pending window events (keys, close requests) now."""
        if not self._closed:
            self._win.dispatch_events()

    # ---- presenting

    def _upload(self, frame: np.ndarray) -> Any:
        h, w = frame.shape[:2]
        comps = 1 if frame.ndim == 2 else 3
        if max(w, h) > self._max_texture:
            raise ValueError(f"frame is larger than the GL texture limit "
                             f"{self._max_texture}, got {frame.shape}")
        key = (w, h, comps)
        if self._texture_key != key:
            if self._texture is not None:
                self._texture.release()
            tex = self._ctx.texture((w, h), comps, alignment=1)
            tex.filter = (self._mgl.NEAREST, self._mgl.NEAREST)
            tex.repeat_x = False
            tex.repeat_y = False
            if comps == 1:
                tex.swizzle = "RRR1"
            self._texture = tex
            self._texture_key = key
        self._texture.write(frame, alignment=1)
        return self._texture

    def present(self, frame: np.ndarray) -> PresentInfo:
        """Draw a frame, swap buffers, dispatch events.

        Parameters
        ----------
        frame : (H, W) or (H, W, 3) uint8 ndarray
            The frame, rows top to bottom.

        Returns
        -------
        PresentInfo
            Host timestamps of the submit and of the swap (and the pipeline drain, with
            ``finish``), and the GPU's draw time and completion time where timer queries
            are available.

        Raises
        ------
        ValueError
            If ``frame`` is not a valid frame or exceeds the GL texture size limit.
        RuntimeError
            If the window is closed.
        """
        t_submit = self._clock()
        if self._closed:
            raise RuntimeError("Window is closed")
        frame = check_frame(frame)
        gl, ctx = self._gl, self._ctx
        self._win.switch_to()
        if self._timer:
            gl.glQueryCounter(self._queries[0], gl.GL_TIMESTAMP)
        tex = self._upload(frame)
        fb_w, fb_h = self.size
        h, w = frame.shape[:2]
        x, y, dw, dh = fit_rect(w, h, fb_w, fb_h)
        screen = ctx.screen
        screen.use()
        ctx.disable(self._mgl.BLEND | self._mgl.DEPTH_TEST | self._mgl.CULL_FACE)
        screen.viewport = (0, 0, fb_w, fb_h)
        screen.clear(0.0, 0.0, 0.0, 1.0)
        screen.viewport = (x, fb_h - y - dh, dw, dh)  # GL's origin is the bottom left
        tex.use(0)
        self._vao.render(self._mgl.TRIANGLE_STRIP)
        if self._timer:
            gl.glQueryCounter(self._queries[1], gl.GL_TIMESTAMP)
        self._win.flip()
        if self._finish:
            ctx.finish()
        t_done = self._clock()
        gpu_elapsed = t_gpu_done = None
        if self._timer:
            gpu_elapsed, t_gpu_done = self._read_timer()
        info = PresentInfo(self._count, t_submit, t_done, gpu_elapsed, t_gpu_done)
        self._count += 1
        self._win.dispatch_events()
        return info

    def _read_timer(self) -> tuple[int | None, int | None]:
        gl = self._gl
        result = gl.GLuint64(0)
        gl.glGetQueryObjectui64v(self._queries[0], gl.GL_QUERY_RESULT, ctypes.byref(result))
        begin = result.value
        gl.glGetQueryObjectui64v(self._queries[1], gl.GL_QUERY_RESULT, ctypes.byref(result))
        end = result.value
        now = gl.GLint64(0)
        gl.glGetInteger64v(gl.GL_TIMESTAMP, ctypes.byref(now))
        t_now = self._clock()
        if end < begin or begin == 0:
            return None, None
        return int(end - begin), int(end - now.value + t_now)

    def read_pixels(self) -> np.ndarray:
        """Read back what the window shows.

        Returns
        -------
        (H, W, 3) uint8 ndarray
            The window's pixels, rows top to bottom, of size :attr:`size`.

        Notes
        -----
        Meant for tests and diagnostics. Under X11 the pixels come from the X server
        (``XGetImage`` of the GL drawable, after ``glFinish`` and ``XSync``): what the swap
        actually put in the window, on screen. The window must be unobscured and inside the
        screen. Elsewhere they come from GL's front buffer. GL's front buffer is not used
        under X11 because Mesa's software rasteriser (llvmpipe under Xvfb) reads it as black.
        """
        if self._closed:
            raise RuntimeError("Window is closed")
        self._win.switch_to()
        self._ctx.finish()
        canvas = getattr(self._win, "canvas", None)
        if canvas is not None and hasattr(canvas, "x_window"):
            return self._read_x11(canvas)
        return self._read_gl_front()

    def _read_x11(self, canvas: Any) -> np.ndarray:
        from pyglet.libs.x11 import xlib

        w, h = self.size
        xdisplay = canvas.display._display  # the X connection, a Display*
        xlib.XSync(xdisplay, False)
        all_planes = ctypes.c_ulong(-1).value
        image = xlib.XGetImage(xdisplay, canvas.x_window, 0, 0, w, h, all_planes,
                               xlib.ZPixmap)
        if not image:
            raise RuntimeError("XGetImage failed: the window must be mapped, unobscured and "
                               "inside the screen to be read back")
        try:
            im = image.contents
            # XImage.data is declared c_char_p (bytes up to the first NUL): take the pointer.
            data_ptr = ctypes.c_void_p.from_address(
                ctypes.addressof(im) + type(im).data.offset).value
            bpp, stride = im.bits_per_pixel, im.bytes_per_line
            masks = (im.red_mask, im.green_mask, im.blue_mask)
            if bpp not in (24, 32) or sorted(masks) != [0xFF, 0xFF00, 0xFF0000]:
                raise RuntimeError(f"cannot read back an X visual of {bpp} bits per pixel "
                                   f"with masks {[hex(m) for m in masks]}")
            raw = np.frombuffer(ctypes.string_at(data_ptr, stride * h), dtype=np.uint8)
            nbytes = bpp // 8
            pixels = raw.reshape(h, stride)[:, :w * nbytes].reshape(h, w, nbytes)
            # Byte k of a pixel holds bits 8k..8k+7 (LSBFirst) or the reverse (MSBFirst).
            lsb_first = im.byte_order == xlib.LSBFirst
            out = np.empty((h, w, 3), dtype=np.uint8)
            for c, mask in enumerate(masks):
                k = (mask.bit_length() - 1) // 8
                out[:, :, c] = pixels[:, :, k if lsb_first else nbytes - 1 - k]
            return out
        finally:
            xlib.XFree(data_ptr)
            xlib.XFree(image)

    def _read_gl_front(self) -> np.ndarray:
        gl = self._gl
        fb_w, fb_h = self.size
        out = np.empty((fb_h, fb_w, 3), dtype=np.uint8)
        old_align = gl.GLint(4)
        gl.glGetIntegerv(gl.GL_PACK_ALIGNMENT, ctypes.byref(old_align))
        gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, 0)
        gl.glReadBuffer(gl.GL_FRONT)
        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
        try:
            gl.glReadPixels(0, 0, fb_w, fb_h, gl.GL_RGB, gl.GL_UNSIGNED_BYTE,
                            out.ctypes.data_as(ctypes.POINTER(gl.GLubyte)))
        finally:
            gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, old_align.value)
            gl.glReadBuffer(gl.GL_BACK)
        return np.ascontiguousarray(out[::-1])

    def close(self) -> None:
        """Release the GL objects and close the window; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._win.remove_handlers(**getattr(self, "_handlers", {}))
            self._win.switch_to()
            self._release_gl()
        finally:
            self._win.close()

    def __enter__(self) -> Window:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# Factory
# --------------------------------------------------------------------------------------------

_SINKS: dict[str, Callable[..., Any]] = {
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
    """
    try:
        cls = _SINKS[kind]
    except (KeyError, TypeError):
        raise ValueError(f"kind must be one of {', '.join(map(repr, _SINKS))}, got "
                         f"{kind!r}") from None
    return cls(**kwargs)
