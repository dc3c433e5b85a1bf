"""Video files: frames to a video through ffmpeg, and a video back to frames.

:class:`VideoWriter` encodes frames (see :mod:`renderer_sim.frames`) with imageio-ffmpeg's own
ffmpeg binary, padding odd sizes for chroma-subsampled formats rather than rescaling;
:func:`read_video_frames` decodes a file frame by frame, as RGB. imageio-ffmpeg is optional
(``pip install 'latency-lab[video]'``) and imported only when one of them is used.

ffmpeg's own messages never reach the terminal: both keep them in a temporary file, and a
failure is one :class:`VideoError` line that names the file and ends with ffmpeg's last
message.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import tempfile
from collections.abc import Iterator, Sequence
from fractions import Fraction
from pathlib import Path
from typing import IO

import numpy as np

from renderer_sim._errors import (
    RendererError,
    RendererFileExistsError,
    RendererFileNotFoundError,
    RendererInputError,
)
from renderer_sim._optional import VIDEO_HINT, require
from renderer_sim.frames import check_frame

__all__ = ["VideoError", "VideoWriter", "read_video_frames"]


class VideoError(RendererError, OSError):
    """ffmpeg could not write or read a video: one line naming the file, ending with
    ffmpeg's last message (its other messages are not shown)."""


def _last_message(err: IO[bytes]) -> str:
    """The last line ffmpeg wrote to ``err`` (a temporary file), or ''."""
    err.flush()
    err.seek(0)
    lines = [ln.strip() for ln in err.read().decode(errors="replace").splitlines()]
    lines = [ln for ln in lines if ln]
    return lines[-1][:300] if lines else ""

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
        Replace an existing file. Default False: :class:`~renderer_sim.RendererFileExistsError`
        (a ``FileExistsError``) if ``path`` exists.

    Raises
    ------
    RendererInputError
        If an argument is invalid.
    RendererFileNotFoundError
        If the folder of ``path`` does not exist.
    RendererInputError
        If no file can be made in that folder (checked here, before any frame).
    MissingDependencyError
        If imageio-ffmpeg is not installed.

    Notes
    -----
    The first frame fixes the size and kind: grey frames go to ffmpeg as ``gray`` input,
    RGB frames as ``rgb24``; a later frame of another size or kind raises
    :class:`~renderer_sim.RendererInputError` (a ``ValueError``).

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
    writes no file. ffmpeg's messages are kept off the process's stderr: where ffmpeg fails,
    :meth:`write` or :meth:`close` raises a :class:`VideoError` ending with its last message.
    """

    def __init__(self, path: str | os.PathLike[str], *, fps: float, codec: str = "libx264",
                 quality: float | None = None, pix_fmt_out: str = "yuv420p",
                 output_params: Sequence[str] = (), overwrite: bool = False):
        if isinstance(fps, bool) or not isinstance(fps, int | float) or not (
                np.isfinite(fps) and fps > 0):
            raise RendererInputError(f"fps must be a positive finite number, got {fps!r}")
        if quality is not None and (isinstance(quality, bool)
                                    or not isinstance(quality, int | float)
                                    or not 1 <= quality <= 10):
            raise RendererInputError(f"quality must be None or a number in 1..10, got "
                                     f"{quality!r}")
        if not isinstance(codec, str) or not codec:
            raise RendererInputError(f"codec must be an ffmpeg encoder name, got {codec!r}")
        if not isinstance(pix_fmt_out, str) or not pix_fmt_out:
            raise RendererInputError(f"pix_fmt_out must be an ffmpeg pixel format, got "
                                     f"{pix_fmt_out!r}")
        if isinstance(output_params, str) or not all(
                isinstance(p, str) for p in output_params):
            raise RendererInputError(f"output_params must be a sequence of str, got "
                                     f"{output_params!r}")
        self._ffmpeg = require("imageio_ffmpeg", "imageio-ffmpeg", VIDEO_HINT, "VideoWriter")
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise RendererFileExistsError(
                f"{self.path} exists; pass overwrite=True to replace it")
        if not self.path.parent.is_dir():
            raise RendererFileNotFoundError(
                f"{self.path.parent} is not a folder (for {self.path})")
        _check_writable(self.path)
        self.fps = float(fps)
        self.codec = codec
        self.quality = quality
        self.pix_fmt_out = pix_fmt_out
        self.output_params = list(output_params)
        self._proc: subprocess.Popen[bytes] | None = None
        self._err: IO[bytes] | None = None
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

    def _start(self, frame: np.ndarray) -> subprocess.Popen[bytes]:
        """Start ffmpeg for frames like ``frame``, raw frames on its stdin and its messages
        in a temporary file (the command line imageio-ffmpeg's ``write_frames`` makes)."""
        h, w = frame.shape[:2]
        bw, bh = _CHROMA_BLOCK.get(self.pix_fmt_out, (1, 1))
        self._padded = (-(-w // bw) * bw, -(-h // bh) * bh)
        self._shape = frame.shape
        quality: list[str] = []
        if self.quality is not None:
            q = 1 - self.quality / 10.0
            quality = (["-crf", str(int(q * 51))] if self.codec == "libx264"
                       else ["-qscale:v", str(int(q * 30) + 1)])
        cmd = [self._ffmpeg.get_ffmpeg_exe(), "-y", "-v", "error", "-f", "rawvideo",
               "-vcodec", "rawvideo", "-s", f"{self._padded[0]}x{self._padded[1]}",
               "-pix_fmt", "gray" if frame.ndim == 2 else "rgb24",
               "-r", str(Fraction(self.fps).limit_denominator()), "-i", "-", "-an",
               "-vcodec", self.codec, "-pix_fmt", self.pix_fmt_out, *quality,
               *self.output_params, str(self.path)]
        self._err = tempfile.TemporaryFile()  # noqa: SIM115 - open until close()
        # Its own process group, as imageio-ffmpeg does: a Ctrl-C reaches this process, which
        # then closes the file properly, rather than ffmpeg in the middle of a frame.
        return subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                stderr=self._err, start_new_session=True)

    def _failed(self, what: str) -> VideoError:
        """The error for an ffmpeg that stopped: waits for it, ends with its last message."""
        code = None
        if self._proc is not None:
            try:
                code = self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                code = self._proc.wait()
        msg = _last_message(self._err) if self._err is not None else ""
        return VideoError(f"{self.path}: ffmpeg {what}: "
                          f"{msg or f'exit status {code}'}")

    def write(self, frame: np.ndarray) -> None:
        """Encode the next frame.

        Raises
        ------
        RendererInputError
            If ``frame`` is not a valid frame, or its size or kind differs from the first.
        OSError
            If ffmpeg stopped (its messages are on stderr).
        RuntimeError
            If the writer is closed.
        """
        if self._closed:
            raise RuntimeError("VideoWriter is closed")
        frame = check_frame(frame)
        if self._proc is None:
            self._proc = self._start(frame)
        elif frame.shape != self._shape:
            raise RendererInputError(f"frame must keep the video's shape {self._shape}, got "
                                     f"{frame.shape}")
        assert self._padded is not None
        pw, ph = self._padded
        h, w = frame.shape[:2]
        if (pw, ph) != (w, h):
            padded = np.zeros((ph, pw, *frame.shape[2:]), dtype=np.uint8)
            padded[:h, :w] = frame
            frame = padded
        assert self._proc.stdin is not None
        try:
            self._proc.stdin.write(np.ascontiguousarray(frame).tobytes())
        except OSError:  # a broken pipe: ffmpeg has exited
            self._closed = True
            raise self._failed("stopped") from None
        self._count += 1

    def close(self) -> None:
        """Finish the file: ffmpeg flushes the encoder and exits. Safe to call twice.

        Raises
        ------
        VideoError
            An ``OSError``, if frames were written but ffmpeg failed or left no file.
        """
        if self._closed:
            self._release()
            return
        self._closed = True
        if self._proc is None:
            return
        try:
            assert self._proc.stdin is not None
            with contextlib.suppress(OSError):  # ffmpeg has gone already: its status says why
                self._proc.stdin.close()
            if self._proc.wait() != 0:
                raise self._failed("could not write it")
            if not self.path.exists() or self.path.stat().st_size == 0:
                raise self._failed("wrote no video")
        finally:
            self._release()

    def _release(self) -> None:
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.kill()
            if self._proc.stdin is not None and not self._proc.stdin.closed:
                with contextlib.suppress(OSError):
                    self._proc.stdin.close()
            self._proc.wait()
            self._proc = None
        if self._err is not None:
            self._err.close()
            self._err = None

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
    RendererFileNotFoundError
        If ``path`` does not exist.
    VideoError
        An ``OSError``: if ffmpeg cannot decode the file (ending with ffmpeg's message).

    Notes
    -----
    This runs imageio-ffmpeg's ffmpeg binary directly, decoding to a stream of PPM images
    (each carries its own size), rather than through ``imageio_ffmpeg.read_frames``: that
    generator leaves ffmpeg's pipes open when ffmpeg has already exited at the end of the
    file, a ``ResourceWarning`` for every video read.
    """
    ffmpeg = require("imageio_ffmpeg", "imageio-ffmpeg", VIDEO_HINT, "read_video_frames")
    path = Path(path)
    if not path.is_file():
        raise RendererFileNotFoundError(f"{path}: no such video file")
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
            message = _last_message(err)
            raise VideoError(f"{path}: ffmpeg could not decode it: "
                             f"{message or f'exit status {proc.returncode}'}")


def _check_writable(path: Path) -> None:
    """Make (and remove) an empty file next to ``path``, so that a folder where no file can
    be made is refused at once, not by ffmpeg after the frames (``/proc``, read-only)."""
    try:
        fd, probe = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".probe")
    except (FileNotFoundError, PermissionError, NotADirectoryError, IsADirectoryError) as e:
        raise RendererInputError(f"{path}: cannot write a video there ({e.strerror}); choose "
                                 f"a writable folder") from None
    os.close(fd)
    os.unlink(probe)


def _read_ppm(stream: IO[bytes], path: Path) -> np.ndarray | None:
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
