r"""The camera feed that a mixed-reality renderer reflects: synthetic, a video file, a webcam.

Frames
------
A :class:`CameraFeed` gives ``frame(t_s)``: an ``(H, W, 3)`` uint8 sRGB-encoded image, row 0
at the top of the picture as the camera sees it. :class:`SyntheticCamera` draws a fixed room
with a bright "person" that walks left and right (deterministic in ``t_s``),
:class:`VideoCamera` plays a video file at its own frame rate, :class:`WebcamCamera` reads an
OpenCV capture device. :func:`open_camera` makes one from a short spec string.

The reflection map
------------------
The camera sits at the display (the plane :math:`z = 0`) and looks out towards the viewers,
along +z, y up; facing +z, its right is the world's −x, so world +x is on the image's left.
A unit direction :math:`r` towards the room lands in the image at

.. math::

    u = \tfrac12 - \frac{r_x / r_z}{2\tan(\phi_x/2)}, \qquad
    v = \tfrac12 + \frac{r_y / r_z}{2\tan(\phi_y/2)}, \qquad
    \tan(\phi_y/2) = \frac{\tan(\phi_x/2)}{a},

for a horizontal field of view :math:`\phi_x` and aspect :math:`a = W/H`. :math:`(u, v)` are
texture coordinates in the renderer's one convention
(:mod:`~renderer_sim.mixed_reality.textures`): :math:`u = 0` is the frame's left edge and
:math:`v = 0` its **bottom** row (:math:`v = 1` is row 0, the top), so the GL texture is
uploaded bottom row first (:func:`~renderer_sim.mixed_reality.textures.gl_rows`) and sampled
at :math:`(u, v)` directly. The weight

.. math::

    w = \operatorname{smoothstep}(0, 0.05, \min(u, 1-u, v, 1-v))\;
        \operatorname{smoothstep}(0, 0.1, r_z)

fades the reflection out at the image border and for directions that leave the camera's
half-space (:math:`w = 0` for :math:`r_z \le 0` and outside the image). :func:`camera_uv`
computes (u, v, w) in numpy and :data:`CAMERA_GLSL` defines the same ``camera_uvw`` for a
shader. For :math:`r_z \le 0`, :math:`(u, v) = (\tfrac12, \tfrac12)`, and u and v are clamped
to [−1, 2] (where :math:`w = 0` anyway), so that both stay finite.
:func:`sample_image_bilinear` filters the image like GL's ``LINEAR`` with clamp-to-edge.
"""

from __future__ import annotations

import importlib
import math
import os
import re
import subprocess
from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from renderer_sim._errors import (
    MissingDependencyError,
    RendererFileNotFoundError,
    RendererInputError,
    SetupError,
)
from renderer_sim._optional import VIDEO_HINT
from renderer_sim.mixed_reality._sampling import bilinear
from renderer_sim.mixed_reality.limits import DEFAULT_MAX_BYTES, check_bytes
from renderer_sim.video import read_video_frames

__all__ = ["CAMERA_GLSL", "CameraFeed", "SyntheticCamera", "VideoCamera", "WebcamCamera",
           "camera_uv", "open_camera", "sample_image_bilinear"]

_CV2_HINT = "pip install 'latency-lab[webcam]' (opencv-python-headless)"
_SPECS = "'synthetic', 'synthetic:WxH', 'video:PATH', 'webcam', 'webcam:N'"


def _to_rgb8(frame: Any) -> np.ndarray:
    """A frame as C-contiguous (H, W, 3) uint8: grey is repeated, alpha dropped, other
    dtypes scaled (unsigned ints by their range, floats taken as 0..1) and clipped."""
    a = np.asarray(frame)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 2, 3, 4) or a.shape[0] == 0 or a.shape[1] == 0:
        raise RendererInputError(
            f"a camera frame must be (H, W), (H, W, 1|2|3|4), got {np.shape(frame)}")
    # grey (or grey + alpha) is repeated; alpha is dropped
    a = np.repeat(a[..., :1], 3, axis=2) if a.shape[2] <= 2 else a[..., :3]
    if a.dtype != np.uint8:
        if np.issubdtype(a.dtype, np.unsignedinteger):
            a = (a.astype(np.float64) * (255.0 / np.iinfo(a.dtype).max))
        elif np.issubdtype(a.dtype, np.floating):
            a = np.nan_to_num(a.astype(np.float64)) * 255.0
        else:
            a = a.astype(np.float64)
        a = np.clip(np.rint(a), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a)


class CameraFeed(ABC):
    """A source of camera frames (see the module notes).

    Attributes
    ----------
    width, height : int
        Frame size, pixels.
    name : str
        What the feed is, e.g. ``"synthetic:320x240"``, ``"video:clip.mp4"``, ``"webcam:0"``.
    """

    width: int
    height: int
    name: str

    @abstractmethod
    def frame(self, t_s: float) -> np.ndarray:
        """The frame at time ``t_s`` seconds: (H, W, 3) uint8 sRGB, row 0 at the top."""

    def close(self) -> None:  # noqa: B027 - most feeds hold nothing to release
        """Release what the feed holds; safe to call twice."""

    def __enter__(self) -> CameraFeed:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name} {self.width}x{self.height}>"


class SyntheticCamera(CameraFeed):
    """A deterministic view of a room from the display, with a person walking across.

    Parameters
    ----------
    width, height : int, optional
        Frame size, pixels; default 320 × 240.

    Notes
    -----
    The picture, in fractions of the frame so that it scales: a warm wall over a darker
    floor (from 70 % of the height down), six colour bars (red, green, blue, cyan, magenta,
    yellow) at the top left, a blue "window" at the top right, a green block at the bottom
    left, a black-and-white checkerboard of ``max(8, width // 32)`` px squares at the right,
    and a bright disc (radius 12 % of the height, anti-aliased) whose centre moves as
    :math:`x = W (0.5 + 0.3 \\sin(2\\pi t / 4\\,\\mathrm{s}))` at 55 % of the height.
    """

    PERIOD_S = 4.0
    #: Peak bytes per pixel while the feed is made and a frame drawn: the float64 background
    #: (24) and pixel centres (16) that are kept, and the temporaries (128 in all, measured
    #: with tracemalloc in the tests), with a margin.
    BYTES_PER_PIXEL = 160

    def __init__(self, width: int = 320, height: int = 240):
        for n, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 8:
                raise RendererInputError(f"{n} must be an integer >= 8, got {v!r}")
        self.width = int(width)
        self.height = int(height)
        self.name = f"synthetic:{self.width}x{self.height}"
        self._background = self._draw_background()
        yy, xx = np.mgrid[0:self.height, 0:self.width]
        self._x = xx + 0.5
        self._y = yy + 0.5

    def _draw_background(self) -> np.ndarray:
        w, h = self.width, self.height
        y = (np.arange(h) + 0.5) / h
        x = (np.arange(w) + 0.5) / w
        img = np.empty((h, w, 3))
        wall = np.array([176.0, 160.0, 138.0]) * (0.85 + 0.15 * y)[:, None, None]
        floor = np.array([92.0, 78.0, 66.0]) * (0.8 + 0.4 * (y - 0.7))[:, None, None]
        img[:] = np.where((y >= 0.7)[:, None, None], floor, wall)

        def block(x0: float, x1: float, y0: float, y1: float,
                  colour: tuple[int, int, int]) -> None:
            cols = (x >= x0) & (x < x1)
            rows = (y >= y0) & (y < y1)
            img[np.ix_(rows, cols)] = colour

        bars = ((220, 40, 40), (40, 200, 60), (40, 60, 220), (40, 200, 210), (210, 50, 200),
                (230, 220, 50))
        for k, colour in enumerate(bars):
            block(0.05 + 0.06 * k, 0.11 + 0.06 * k, 0.08, 0.32, colour)
        block(0.62, 0.92, 0.06, 0.3, (120, 170, 235))  # the window
        block(0.06, 0.22, 0.74, 0.94, (50, 140, 60))  # a low green block
        sq = max(8, w // 32)
        cx0, cy0 = round(0.62 * w), round(0.42 * h)
        cx1, cy1 = cx0 + 6 * sq, cy0 + 4 * sq
        cols = np.arange(w)
        rows = np.arange(h)
        inside = ((rows >= cy0) & (rows < cy1))[:, None] & ((cols >= cx0) & (cols < cx1))[None]
        check = (((rows - cy0) // sq)[:, None] + ((cols - cx0) // sq)[None]) % 2 == 0
        img[inside & check] = 235.0
        img[inside & ~check] = 25.0
        return img

    def person_x(self, t_s: float) -> float:
        """The disc centre's x at ``t_s``, pixels from the left edge."""
        return self.width * (0.5 + 0.3 * math.sin(2.0 * math.pi * float(t_s) / self.PERIOD_S))

    def frame(self, t_s: float) -> np.ndarray:
        if not math.isfinite(float(t_s)):
            raise RendererInputError(f"t_s must be finite, got {t_s!r}")
        cx, cy, r = self.person_x(t_s), 0.55 * self.height, 0.12 * self.height
        dist = np.hypot(self._x - cx, self._y - cy)
        cover = np.clip(r - dist + 0.5, 0.0, 1.0)[..., None]
        person = np.array([250.0, 236.0, 218.0])
        img = self._background * (1.0 - cover) + person * cover
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _require_ffmpeg(what: str) -> ModuleType:
    try:
        return importlib.import_module("imageio_ffmpeg")
    except ImportError:
        raise MissingDependencyError(f"{what} needs imageio-ffmpeg, which is not installed: "
                                 f"{VIDEO_HINT}") from None


_FPS_RE = re.compile(r"Stream #.*?Video:.*?(\d+(?:\.\d+)?)\s*(?:fps|tbr)")


class VideoCamera(CameraFeed):
    """Frames of a video file, the frame at ``t_s`` being number ``floor(t_s · fps)``.

    Parameters
    ----------
    path : str or path-like
        Any video that ffmpeg decodes (imageio-ffmpeg's own binary).
    loop : bool, optional
        Past the last frame, start again (default) or keep showing the last frame.

    Raises
    ------
    FileNotFoundError
        If ``path`` is not a file.
    ValueError
        If imageio-ffmpeg is missing, or ffmpeg finds no video in the file (the message names
        the file).

    Notes
    -----
    Frames are decoded lazily by one ffmpeg process, in order; the current frame is cached,
    and going back in time starts ffmpeg again from the beginning. The number of frames is
    learnt when the end is first reached. Grey, RGBA and other pixel formats come out as RGB
    (ffmpeg converts them). Times before 0 give the first frame.
    """

    def __init__(self, path: str | os.PathLike[str], loop: bool = True):
        self._ffmpeg = _require_ffmpeg("VideoCamera")
        self.path = Path(path)
        if not self.path.is_file():
            raise RendererFileNotFoundError(f"{self.path}: no such video file")
        self.loop = bool(loop)
        self.name = f"video:{self.path}"
        self.fps = self._probe_fps()
        self._gen: Iterator[np.ndarray] | None = None
        self._index = -1  # of the frame in _frame
        self._frame: np.ndarray | None = None
        self._n_frames: int | None = None
        self._closed = False
        self._restart()
        first = self._advance()
        if first is None:
            raise RendererInputError(f"{self.path}: the video holds no frames")
        self.height, self.width = first.shape[:2]

    @property
    def n_frames(self) -> int | None:
        """Number of frames in the file; None until the end has been reached once."""
        return self._n_frames

    def _probe_fps(self) -> float:
        cmd = [self._ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostdin", "-i", str(self.path)]
        try:
            res = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True,
                                 timeout=60, check=False)
        except (OSError, subprocess.TimeoutExpired) as e:
            raise RendererInputError(f"{self.path}: could not run ffmpeg on it ({e})") from None
        text = res.stderr.decode(errors="replace")
        m = _FPS_RE.search(text)
        if m is None or not float(m.group(1)) > 0:
            lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
            why = lines[-1] if lines else "no video stream"
            raise RendererInputError(f"{self.path}: not a readable video ({why})")
        return float(m.group(1))

    def _restart(self) -> None:
        self._stop()
        self._gen = read_video_frames(self.path)
        self._index = -1
        self._frame = None

    def _stop(self) -> None:
        if self._gen is not None:
            gen, self._gen = self._gen, None
            gen.close()  # type: ignore[attr-defined] # kills ffmpeg if it is still running

    def _advance(self) -> np.ndarray | None:
        """Decode the next frame into the cache; None (and the generator dropped) at the end."""
        assert self._gen is not None
        try:
            frame = next(self._gen)
        except StopIteration:
            self._gen = None
            self._n_frames = self._index + 1
            return None
        except OSError as e:
            self._gen = None
            raise RendererInputError(f"{self.path}: could not decode the video ({e})") from None
        self._index += 1
        self._frame = _to_rgb8(frame)
        return self._frame

    def _wrap(self, k: int) -> int:
        if self._n_frames is None:
            return k
        return k % self._n_frames if self.loop else min(k, self._n_frames - 1)

    def frame_index(self, t_s: float) -> int:
        """The frame number shown at ``t_s`` (wrapped or clamped once the length is known)."""
        return self._wrap(max(0, math.floor(float(t_s) * self.fps)))

    def frame(self, t_s: float) -> np.ndarray:
        if self._closed:
            raise RuntimeError(f"{self.name} is closed")
        if not math.isfinite(float(t_s)):
            raise RendererInputError(f"t_s must be finite, got {t_s!r}")
        k = self.frame_index(t_s)
        if k < self._index or (self._gen is None and k != self._index):
            self._restart()
        while self._index < k:
            if self._advance() is None:  # the end: now the length is known
                k = self._wrap(k)
                if k != self._index:
                    self._restart()
                    while self._index < k and self._advance() is not None:
                        pass
                break
        assert self._frame is not None
        return self._frame.copy()

    def close(self) -> None:
        self._closed = True
        self._stop()


class WebcamCamera(CameraFeed):
    """Live frames from an OpenCV capture device (``cv2.VideoCapture(device)``).

    ``frame(t_s)`` ignores ``t_s`` and returns the device's next frame, converted from
    OpenCV's BGR to RGB.

    Raises
    ------
    ValueError
        If OpenCV is not installed (``pip install opencv-python-headless``).
    SetupError
        A RuntimeError: if the device cannot be opened or gives no frame (the message names
        it).
    """

    def __init__(self, device: int = 0):
        try:
            # OpenCV (the optional webcam extra) is heavy: imported only for a webcam.
            import cv2
        except ImportError:
            raise MissingDependencyError(f"WebcamCamera needs OpenCV, which is not installed: "
                                     f"{_CV2_HINT}") from None
        self.device = device
        self.name = f"webcam:{device}"
        self._first: np.ndarray | None = None
        # (typed: cv2's own stubs, where the wheel has them, know no None)
        self._cap: Any = cv2.VideoCapture(device)
        if not self._cap.isOpened():
            self._cap.release()
            self._cap = None
            raise SetupError(f"cannot open webcam device {device!r}")
        try:
            first = self._read()
        except RuntimeError:
            self.close()
            raise
        self.height, self.width = first.shape[:2]
        self._first = first

    def _read(self) -> np.ndarray:
        if self._cap is None:
            raise RuntimeError(f"webcam device {self.device!r} is closed")
        ok, img = self._cap.read()
        if not ok or img is None:
            raise SetupError(f"cannot read a frame from webcam device {self.device!r}")
        img = np.asarray(img)
        if img.ndim == 3 and img.shape[2] >= 3:
            img = img[..., [2, 1, 0]]  # BGR(A) -> RGB
        return _to_rgb8(img)

    def frame(self, t_s: float) -> np.ndarray:
        if self._first is not None:
            img, self._first = self._first, None
            return img
        return self._read()

    def close(self) -> None:
        self._first = None
        if self._cap is not None:
            cap, self._cap = self._cap, None
            cap.release()


def open_camera(spec: str, *, max_bytes: float | None = DEFAULT_MAX_BYTES) -> CameraFeed:
    """A camera feed from a spec: ``"synthetic"``, ``"synthetic:WxH"``, ``"video:PATH"``,
    ``"webcam"`` or ``"webcam:N"``.

    A synthetic feed's memory (:attr:`SyntheticCamera.BYTES_PER_PIXEL` per pixel) is checked
    against ``max_bytes`` (None: no limit) before any array is made.

    Raises
    ------
    ValueError
        If ``spec`` is none of those (the message lists them), or the feed's own errors.
    ResourceLimitError
        If a synthetic feed of that size would need more than ``max_bytes``.
    """
    if not isinstance(spec, str):
        raise RendererInputError(f"bad camera spec {spec!r}: expected one of {_SPECS}")
    kind, sep, arg = spec.partition(":")
    if kind == "synthetic" and not sep:
        return SyntheticCamera()
    if kind == "synthetic":
        m = re.fullmatch(r"(\d+)x(\d+)", arg)
        if m is None or int(m.group(1)) < 8 or int(m.group(2)) < 8:
            raise RendererInputError(f"bad camera spec {spec!r}: the size must be WxH, both >= 8; "
                                     f"expected one of {_SPECS}")
        w, h = int(m.group(1)), int(m.group(2))
        check_bytes(f"the camera feed {spec!r}",
                    {"camera frames": w * h * SyntheticCamera.BYTES_PER_PIXEL}, max_bytes)
        return SyntheticCamera(w, h)
    if kind == "video" and arg:
        return VideoCamera(arg)
    if kind == "webcam" and not sep:
        return WebcamCamera(0)
    if kind == "webcam" and re.fullmatch(r"\d+", arg):
        return WebcamCamera(int(arg))
    raise RendererInputError(f"bad camera spec {spec!r}: expected one of {_SPECS}")


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def camera_uv(dirs: np.ndarray, fov_deg: float,
              aspect: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each direction lands in the camera image, and how much the camera sees it.

    Parameters
    ----------
    dirs : (..., 3) array_like
        Unit directions (world coordinates: x right, y up, z out of the display towards the
        viewers, the camera's optical axis).
    fov_deg : float
        Horizontal field of view, degrees, in (0, 180).
    aspect : float
        Image width over height, > 0.

    Returns
    -------
    u, v, w : (...) float64 ndarray
        Texture coordinates (u = 0 left, v = 0 bottom; clamped to [−1, 2], ½ where r_z ≤ 0) and
        the weight in [0, 1] (see the module notes). No floating-point errors are raised for
        r_z = 0 or tiny r_z.
    """
    fov = float(fov_deg)
    a = float(aspect)
    if not 0.0 < fov < 180.0:
        raise RendererInputError(f"fov_deg must be in (0, 180), got {fov_deg!r}")
    if not (math.isfinite(a) and a > 0.0):
        raise RendererInputError(f"aspect must be a positive finite number, got {aspect!r}")
    r = np.asarray(dirs, dtype=np.float64)
    if r.shape[-1:] != (3,):
        raise RendererInputError(f"dirs must have shape (..., 3), got {r.shape}")
    tx = math.tan(math.radians(fov) / 2.0)
    ty = tx / a
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    front = z > 0.0
    zs = np.where(front, z, 1.0)
    with np.errstate(over="ignore", under="ignore", invalid="ignore", divide="ignore"):
        u = np.where(front, 0.5 - (x / zs) / (2.0 * tx), 0.5)
        v = np.where(front, 0.5 + (y / zs) / (2.0 * ty), 0.5)
        u = np.clip(u, -1.0, 2.0)
        v = np.clip(v, -1.0, 2.0)
        m = np.minimum(np.minimum(u, 1.0 - u), np.minimum(v, 1.0 - v))
        w = _smoothstep(0.0, 0.05, m) * _smoothstep(0.0, 0.1, z)
    return u, v, w


#: GLSL 330 source defining ``vec3 camera_uvw(vec3 r, float tan_half_fov_x, float aspect)``:
#: :func:`camera_uv` for a shader, returning ``(u, v, w)``; sample a texture uploaded bottom
#: row first (:func:`~renderer_sim.mixed_reality.textures.gl_rows`) at ``uvw.xy``.
CAMERA_GLSL = """
vec3 camera_uvw(vec3 r, float tan_half_fov_x, float aspect) {
    float tan_half_fov_y = tan_half_fov_x / aspect;
    bool front = r.z > 0.0;
    float zs = front ? r.z : 1.0;
    vec2 uv = front ? vec2(0.5 - (r.x / zs) / (2.0 * tan_half_fov_x),
                           0.5 + (r.y / zs) / (2.0 * tan_half_fov_y))
                    : vec2(0.5);
    uv = clamp(uv, -1.0, 2.0);
    float m = min(min(uv.x, 1.0 - uv.x), min(uv.y, 1.0 - uv.y));
    float w = smoothstep(0.0, 0.05, m) * smoothstep(0.0, 0.1, r.z);
    return vec3(uv, w);
}
"""


def sample_image_bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """GL ``LINEAR`` filtering of an 8-bit image with clamp-to-edge, as encoded values.

    Parameters
    ----------
    img : (H, W, 3) uint8 array_like
        The image, row 0 at the top (v = 1 there, v = 0 at the bottom row).
    u, v : array_like
        Texture coordinates, broadcast together; the texel coordinates are
        :math:`x = uW - \\tfrac12` from the left, :math:`y = vH - \\tfrac12` from the bottom
        row (±inf clamp to the edge).

    Returns
    -------
    (..., 3) float64 ndarray
        The filtered values / 255, in [0, 1] (still sRGB-encoded).

    Raises
    ------
    ValueError
        If ``img`` is not (H, W, 3) uint8, or u or v holds NaN.
    """
    im = np.asarray(img)
    if im.dtype != np.uint8 or im.ndim != 3 or im.shape[2] != 3 or 0 in im.shape:
        raise RendererInputError(f"img must be (H, W, 3) uint8, got {im.shape} {im.dtype}")
    uu, vv = np.broadcast_arrays(np.asarray(u, dtype=np.float64),
                                 np.asarray(v, dtype=np.float64))
    if np.isnan(uu).any() or np.isnan(vv).any():
        raise RendererInputError("u and v must not hold NaN")
    h, w = im.shape[:2]
    # clamp-to-edge: anything left of x = -0.5 (right of W - 0.5) is the edge texel, so
    # clipping to [-1, W] first changes nothing and keeps infinities out of the arithmetic
    with np.errstate(over="ignore", invalid="ignore"):
        x = np.clip(uu * w - 0.5, -1.0, float(w))
        y = np.clip(vv * h - 0.5, -1.0, float(h))
    f = im[::-1].astype(np.float64) / 255.0  # row 0 of f: the bottom, v = 0
    return bilinear(lambda r, c: f[r, c], x, y, w, h)
