"""Image files: frames to and from PNG, one file or a numbered sequence, through Pillow.

:func:`encode_png` turns a frame (see :mod:`renderer_sim.frames`) into the bytes of an 8-bit
PNG file, :func:`read_png` reads such a file back, and :class:`PngSequenceWriter` writes one
file per frame (``frame_000000.png``, ...). The codec is Pillow's; this module fixes what goes
in and out: ``uint8`` grey or RGB frames, and errors that name the file.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from pathlib import Path

import numpy as np
from PIL import Image, PngImagePlugin

from renderer_sim._errors import (
    RendererFileExistsError,
    RendererFileNotFoundError,
    RendererInputError,
)
from renderer_sim.frames import check_frame

__all__ = ["PngSequenceWriter", "encode_png", "read_png"]

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# The first chunk of every PNG file, right after the signature: length, type, then IHDR's
# width, height, bit depth, colour type, compression, filter method and interlace method.
_IHDR = struct.Struct(">I4sIIBBBBB")
_GREY, _RGB = 0, 2  # PNG colour types


def _check_compress_level(compress_level: object) -> int:
    if not isinstance(compress_level, int | np.integer) or not 0 <= compress_level <= 9:
        raise RendererInputError(f"compress_level must be an integer in 0..9, got "
                                 f"{compress_level!r}")
    return int(compress_level)


def encode_png(frame: np.ndarray, *, compress_level: int = 6) -> bytes:
    """Encode a frame as an 8-bit PNG image.

    Grey frames become colour type 0 (greyscale), RGB frames colour type 2 (truecolour),
    non-interlaced. Pillow's encoder picks each row's PNG filter by the usual heuristic (the
    smallest sum of absolute values as signed bytes), which makes smooth images (gradients,
    ramps) compress well.

    Parameters
    ----------
    frame : (H, W) or (H, W, 3) uint8 ndarray
        The image, rows top to bottom.
    compress_level : int, optional
        zlib level, 0 (store) to 9 (smallest); default 6.

    Returns
    -------
    bytes
        The whole PNG file.

    Raises
    ------
    RendererInputError
        If ``frame`` is not a valid frame (see :func:`~renderer_sim.frames.check_frame`) or
        ``compress_level`` is not an integer in 0..9.
    """
    frame = check_frame(frame)
    level = _check_compress_level(compress_level)
    out = io.BytesIO()
    Image.fromarray(frame).save(out, format="PNG", compress_level=level)
    return out.getvalue()


def _check_header(path: Path, data: bytes) -> None:
    """Refuse, naming ``path``, a file that is not a PNG or not one :func:`read_png` reads."""
    if not data.startswith(_PNG_SIGNATURE):
        raise RendererInputError(f"{path}: not a PNG file (bad signature)")
    if len(data) < len(_PNG_SIGNATURE) + _IHDR.size:
        raise RendererInputError(f"{path}: truncated PNG ({len(data)} bytes, no whole IHDR)")
    (length, kind, w, h, depth, colour, compression, filtering,
     interlace) = _IHDR.unpack_from(data, len(_PNG_SIGNATURE))
    if kind != b"IHDR" or length != 13:
        raise RendererInputError(f"{path}: corrupt PNG (first chunk is {kind!r} of {length} "
                                 "bytes, not a 13-byte IHDR)")
    if w == 0 or h == 0:
        raise RendererInputError(f"{path}: corrupt PNG (size {w}x{h})")
    if depth != 8:
        raise RendererInputError(f"{path}: unsupported PNG (bit depth {depth}; only 8 is read)")
    if colour not in (_GREY, _RGB):
        raise RendererInputError(f"{path}: unsupported PNG (colour type {colour}; only grey "
                                 "(0) and RGB (2) are read)")
    if compression != 0 or filtering != 0:
        raise RendererInputError(f"{path}: corrupt PNG (compression {compression}, filter "
                                 f"method {filtering})")
    if interlace != 0:
        raise RendererInputError(f"{path}: unsupported PNG (interlaced)")


def _check_image_data(path: Path, data: bytes) -> None:
    """Refuse a PNG whose IDAT stream holds fewer (or more) bytes than its IHDR size needs.

    Pillow fills the rows of a short but well-formed zlib stream with zeros; a cut-short file
    must be an error instead, never an image with a black bottom.
    """
    _, _, w, h, _, colour, _, _, _ = _IHDR.unpack_from(data, len(_PNG_SIGNATURE))
    need = h * (1 + w * (3 if colour == _RGB else 1))
    idat = bytearray()
    pos = len(_PNG_SIGNATURE)
    while pos + 8 <= len(data):
        length = int.from_bytes(data[pos:pos + 4], "big")
        if data[pos + 4:pos + 8] == b"IDAT":
            idat += data[pos + 8:pos + 8 + length]
        pos += 12 + length
    try:
        got = len(zlib.decompress(bytes(idat)))
    except zlib.error as exc:
        raise RendererInputError(f"{path}: corrupt or truncated PNG ({exc})") from None
    if got != need:
        raise RendererInputError(f"{path}: corrupt or truncated PNG (image data holds {got} "
                                 f"bytes, its {w}x{h} size needs {need})")


def read_png(path: str | os.PathLike[str]) -> np.ndarray:
    """Read an 8-bit greyscale or RGB PNG file, such as :class:`PngSequenceWriter` writes.

    Parameters
    ----------
    path : str or path-like
        The PNG file.

    Returns
    -------
    (H, W) or (H, W, 3) uint8 ndarray
        Grey for colour type 0, RGB for colour type 2; rows top to bottom; a new, writable
        array.

    Raises
    ------
    RendererFileNotFoundError
        If the file does not exist.
    RendererInputError
        Naming the file, if it is not a PNG, is truncated or corrupt (a bad CRC in any
        chunk, bad zlib data, no IEND), or uses what this reader does not support: bit
        depths other than 8, palette, alpha, interlacing.
    OSError
        If the file cannot be read.

    Notes
    -----
    Every chunk's CRC is checked (Pillow's ``verify``) before the image is decoded. Ancillary
    chunks (text, gamma, a transparent colour) are ignored.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise RendererFileNotFoundError(f"{path}: no such PNG file") from None
    _check_header(path, data)
    try:
        with PngImagePlugin.PngImageFile(io.BytesIO(data)) as image:
            image.verify()
        with PngImagePlugin.PngImageFile(io.BytesIO(data)) as image:
            pixels = np.array(image)
    except IndexError:  # Pillow finds no image tile: there is no IDAT chunk
        raise RendererInputError(f"{path}: corrupt PNG (no image data)") from None
    # Pillow reports the other faults of a file as SyntaxError (bad CRC, bad chunk), OSError
    # (truncated, bad zlib data), ValueError, EOFError or struct.error (short reads).
    except (SyntaxError, OSError, ValueError, EOFError, struct.error) as exc:
        raise RendererInputError(f"{path}: corrupt or truncated PNG ({exc})") from None
    _check_image_data(path, data)
    return pixels


class PngSequenceWriter:
    """Write frames as numbered PNG files: ``frame_000000.png``, ``frame_000001.png``, ...

    Parameters
    ----------
    folder : str or path-like
        Where the files go; created, with its parents, if missing.
    prefix : str, optional
        File name before the number; default ``"frame_"``. No path separators.
    start : int, optional
        Number of the first file; default 0. Numbers have six digits at least.
    overwrite : bool, optional
        Replace files that exist. Default False: writing a frame whose file exists raises
        :class:`~renderer_sim.RendererFileExistsError` (a ``FileExistsError``) naming it (the
        check and the creation are one atomic step).
    compress_level : int, optional
        zlib level, 0 to 9; default 6.

    Raises
    ------
    RendererInputError
        If ``prefix``, ``start`` or ``compress_level`` is invalid.

    Notes
    -----
    Use as a context manager, or call :meth:`close`; each :meth:`write` writes one whole
    file. Frames may change size or kind (grey or RGB) from one file to the next.
    """

    def __init__(self, folder: str | os.PathLike[str], *, prefix: str = "frame_",
                 start: int = 0, overwrite: bool = False, compress_level: int = 6):
        if not isinstance(prefix, str) or "/" in prefix or os.sep in prefix:
            raise RendererInputError(f"prefix must be a file name prefix without '/', got "
                                     f"{prefix!r}")
        if not isinstance(start, int | np.integer) or isinstance(start, bool) or start < 0:
            raise RendererInputError(f"start must be a non-negative integer, got {start!r}")
        self.compress_level = _check_compress_level(compress_level)
        self.folder = Path(folder)
        self.prefix = prefix
        self.start = int(start)
        self.overwrite = bool(overwrite)
        self._count = 0
        self._closed = False
        self.folder.mkdir(parents=True, exist_ok=True)

    @property
    def count(self) -> int:
        """Number of frames written so far."""
        return self._count

    def path_for(self, index: int) -> Path:
        """The file of frame number ``index`` (counting from ``start``)."""
        return self.folder / f"{self.prefix}{index:06d}.png"

    def write(self, frame: np.ndarray) -> Path:
        """Write the next frame; returns its file.

        Raises
        ------
        RendererInputError
            If ``frame`` is not a valid frame (see :func:`~renderer_sim.frames.check_frame`).
        RendererFileExistsError
            If the file exists and ``overwrite`` is False.
        RuntimeError
            If the writer is closed.
        """
        if self._closed:
            raise RuntimeError("PngSequenceWriter is closed")
        data = encode_png(frame, compress_level=self.compress_level)
        path = self.path_for(self.start + self._count)
        try:
            with open(path, "wb" if self.overwrite else "xb") as f:
                f.write(data)
        except FileExistsError:
            raise RendererFileExistsError(
                f"{path} exists; pass overwrite=True to replace existing frames") from None
        self._count += 1
        return path

    def close(self) -> None:
        """Stop writing (files are complete after each write; this only marks the end)."""
        self._closed = True

    def __enter__(self) -> PngSequenceWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
