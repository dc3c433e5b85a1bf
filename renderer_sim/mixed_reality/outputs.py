"""What the HPO renderer writes: module images, observer views, quilts and light fields.

* :func:`observer_view` -- what an eye on the observer line sees of the module images;
  :func:`check_eye` -- whether it sees the whole screen, part of it, or nothing.
* :func:`quilt` and :func:`quilt_name` -- views tiled as a Looking Glass quilt.
* :func:`write_module_images` -- ``module_000.png``, ... and a ``manifest.json``.
* :func:`save_lightfield` and :func:`load_lightfield` -- a
  :class:`~renderer_sim.lightfield.LightField` as ``lightfield.npy`` with a
  ``lightfield.json`` geometry sidecar.

Images are numpy ``uint8`` arrays with row 0 at the top, as everywhere in ``renderer_sim``.
Every file is written atomically by :func:`labio.write_atomic`: to a temporary file in the
same directory, flushed to disk, then renamed over the target with :func:`os.replace`, so that
a crash leaves the old file or the new one, never half of one (and at most a stray ``.*.tmp``
file, which the next write of the same file does not reuse). ``write_atomic`` is importable
from here as before.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from labio import write_atomic
from renderer_sim._errors import RendererFileNotFoundError, RendererInputError
from renderer_sim.frames import check_frame
from renderer_sim.images import encode_png
from renderer_sim.lightfield import LightField, LightFieldGeometry
from renderer_sim.mixed_reality.hpo import HPODisplay

__all__ = [
    "LIGHTFIELD_FORMAT",
    "LIGHTFIELD_VERSION",
    "MANIFEST_FORMAT",
    "check_eye",
    "diffusion_weights",
    "eye_rays",
    "load_lightfield",
    "modules_seen",
    "observer_view",
    "quilt",
    "quilt_name",
    "save_lightfield",
    "write_atomic",
    "write_module_images",
]

#: ``format`` marker of ``lightfield.json`` sidecars.
LIGHTFIELD_FORMAT = "latency-lab.lightfield"
#: Newest sidecar version written and read.
LIGHTFIELD_VERSION = 1
#: ``format`` marker of the module images' ``manifest.json``.
MANIFEST_FORMAT = "latency-lab.module-images"


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def _json_bytes(obj: Any, what: str) -> bytes:
    try:
        return (json.dumps(obj, indent=2, default=_json_default) + "\n").encode("utf-8")
    except (TypeError, ValueError) as e:
        raise RendererInputError(f"{what} cannot be written as JSON ({e})") from None


# ----------------------------------------------------------------------------- images in
def _module_stack(display: HPODisplay,
                  module_images: Any) -> np.ndarray | list[np.ndarray]:
    """Validate N RGB module images of the display's size; returns them indexable."""
    want = (display.module_h, display.module_w, 3)
    if isinstance(module_images, np.ndarray):
        if module_images.shape != (display.n_modules, *want):
            raise RendererInputError(
                f"module images must be {(display.n_modules, *want)} for display "
                f"{display.name!r}, got shape {module_images.shape}")
        if module_images.dtype != np.uint8:
            raise RendererInputError(f"module images must be uint8, got {module_images.dtype}")
        return module_images
    imgs = list(module_images)
    if len(imgs) != display.n_modules:
        raise RendererInputError(f"display {display.name!r} has {display.n_modules} modules, got "
                                 f"{len(imgs)} module images")
    for k, im in enumerate(imgs):
        if not isinstance(im, np.ndarray) or im.dtype != np.uint8 or im.shape != want:
            got = (f"{im.dtype} {im.shape}" if isinstance(im, np.ndarray)
                   else type(im).__name__)
            raise RendererInputError(f"module image {k} must be uint8 {want}, got {got}")
    return imgs


def _background(background: Any) -> np.ndarray:
    bg = np.asarray(background)
    if bg.shape not in ((), (3,)) or bg.dtype.kind not in "iuf" or bg.dtype == np.bool_ \
            or not np.isfinite(bg).all() or (bg < 0).any() or (bg > 255).any() \
            or (np.rint(bg) != bg).any():
        raise RendererInputError(
            f"background must be an integer 0..255 or an RGB triple of them, got "
            f"{background!r}")
    return np.broadcast_to(bg.astype(np.uint8), (3,))


def observer_view(display: HPODisplay, module_images: Any, eye_x: float, *,
                  background: Any = 0, blend: bool = False) -> np.ndarray:
    """What an eye at ``x = eye_x`` on the observer line sees of the module images.

    Screen column ``c`` shows column ``c`` of the image of module
    ``display.eye_view(eye_x)[0][c]`` where that module is visible, else ``background``. Rows
    map straight through: on an HPO display the vertical parallax of every module image is
    already that of the observer line.

    Parameters
    ----------
    display : HPODisplay
    module_images : (N, H, W, 3) uint8 ndarray or sequence of N (H, W, 3) uint8 ndarrays
        One image per module, ``H, W = display.module_h, display.module_w``, row 0 at the top.
    eye_x : float
        The eye's x on the observer line, metres.
    background : int or (3,) ints, optional
        Colour of the columns that no module lights for this eye; default 0 (black).

    blend : bool, optional
        False (default): each column from the nearest module, as above. True: as a display
        shows it, every module whose ray passes near the eye adds its column weighted by the
        screen's diffusion profile at the eye (:func:`diffusion_weights`), in linear light;
        the bands between modules blend away.

    Returns
    -------
    (H, W, 3) uint8 ndarray
    """
    imgs = _module_stack(display, module_images)
    bg = _background(background)
    if blend:
        return _blended_view(display, imgs, float(eye_x), bg)
    k, seen = display.eye_view(float(eye_x))
    out = np.empty((display.module_h, display.module_w, 3), dtype=np.uint8)
    out[:, ~seen] = bg
    ks = k[seen]
    cols = np.flatnonzero(seen)
    for m in np.unique(ks):
        c = cols[ks == m]
        out[:, c] = imgs[int(m)][:, c]
    return out


def diffusion_weights(display: HPODisplay, eye_x: float) -> np.ndarray:
    """(N, W) weights of each module's column for an eye at ``eye_x`` on the observer line:
    the screen's diffusion profile, a Gaussian in the distance between the module's ray and
    the eye with its half maximum at the footprint's edge (``D tan(δ/2)``), cut off at twice
    that; each column's weights sum to 1 where any module reaches it, else 0."""
    if not math.isfinite(eye_x):
        raise RendererInputError(f"eye_x must be finite, got {eye_x!r}")
    f = display.footprint_m()
    miss = np.abs(display.origin_x() - float(eye_x))
    sigma = f / math.sqrt(2 * math.log(2))
    z = np.minimum(miss, 2 * f) / sigma  # beyond the cut-off: no exp() to underflow
    w = np.where(miss <= 2 * f, np.exp(-0.5 * z * z), 0.0)
    total = w.sum(axis=0, keepdims=True)
    return np.where(total > 0, w / np.where(total > 0, total, 1.0), 0.0)


def modules_seen(display: HPODisplay, eye_x: float, *, blend: bool = False) -> list[int]:
    """The modules whose images :func:`observer_view` uses for an eye at ``eye_x`` (the rest
    may be left black): rendering only these gives the same view."""
    if blend:
        return np.flatnonzero(diffusion_weights(display, eye_x).any(axis=1)).tolist()
    k, seen = display.eye_view(float(eye_x))
    return np.unique(k[seen]).tolist()


def eye_rays(display: HPODisplay, eye_x: float) -> tuple[np.ndarray, np.ndarray]:
    """A pinhole eye at ``(eye_x, observer_h_m, observer_d_m)`` on the observer line looking
    through the centre of every screen pixel: ``(origins, directions)``, each
    ``(H * W, 3)`` float64 in row-major screen order (row 0 at the top), directions of unit
    length. What it sees is what :func:`observer_view` approximates (the reference traces
    them: ``ReferenceTracer.shade``)."""
    if not math.isfinite(eye_x):
        raise RendererInputError(f"eye_x must be finite, got {eye_x!r}")
    sx, sy = np.meshgrid(display.screen_x(), display.screen_y())
    target = np.stack([sx, sy, np.zeros_like(sx)], axis=-1).reshape(-1, 3)
    eye = np.array([float(eye_x), display.observer_h_m, display.observer_d_m])
    dirs = target - eye
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return np.broadcast_to(eye, dirs.shape).copy(), dirs


def _blended_view(display: HPODisplay, imgs: Any, eye_x: float, bg: np.ndarray) -> np.ndarray:
    from renderer_sim.mixed_reality.colour import srgb_decode, to_srgb8

    w = diffusion_weights(display, eye_x)
    acc = np.zeros((display.module_h, display.module_w, 3))
    for m in np.flatnonzero(w.any(axis=1)):
        cols = np.flatnonzero(w[m])
        acc[:, cols] += w[m, cols][None, :, None] * srgb_decode(imgs[int(m)][:, cols])
    out = to_srgb8(acc)
    out[:, w.sum(axis=0) == 0] = bg
    return out


def _zone_text(zone: tuple[float, float] | None) -> str:
    return "none" if zone is None else f"x = {zone[0]:.3g} to {zone[1]:.3g} m"


def check_eye(display: HPODisplay, eye_x: float) -> str | None:
    """Whether an eye at ``x = eye_x`` on the observer line sees the display's screen.

    Returns None where it sees every column (within
    :meth:`~renderer_sim.mixed_reality.hpo.HPODisplay.full_view_zone_m`), a one-line warning
    naming the zone where it sees only part of the screen (the rest of its view is
    background); raises :class:`~renderer_sim.RendererInputError`, naming the zone, where it
    sees nothing at all (its view would be all background).
    """
    x = float(eye_x)
    _k, seen = display.eye_view(x)
    full = display.full_view_zone_m()
    lo, hi = display.viewing_zone_m()
    f = display.footprint_m()
    if not seen.any():
        raise RendererInputError(
            f"an eye at x = {x:g} m sees nothing of the {display.name!r} display (an all-black "
            f"view): it sees the whole screen from {_zone_text(full)}, part of it from "
            f"{_zone_text((lo - f, hi + f))}")
    if not seen.all():
        return (f"an eye at x = {x:g} m sees {100 * seen.mean():.0f} % of the "
                f"{display.name!r} display's screen (the rest is black): the whole screen is "
                f"seen from {_zone_text(full)}")
    return None


# ----------------------------------------------------------------------------------- quilt
def _positive_int(name: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
        raise RendererInputError(f"{name} must be an integer >= 1, got {v!r}")
    return int(v)


def quilt(views: Any, cols: int, rows: int) -> np.ndarray:
    """Tile views as a Looking Glass quilt.

    View 0 is the bottom-left tile; views run left to right, then upwards: view ``i`` is in
    tile column ``i % cols`` and tile row ``i // cols`` counted from the bottom. Row 0 of the
    returned image is the top, i.e. the last row of tiles.

    Parameters
    ----------
    views : (V, H, W, 3) uint8 ndarray or sequence of V (H, W, 3) uint8 ndarrays
        At least one view, at most ``cols * rows``, all the same shape; leftmost view first.
    cols, rows : int
        Tiles across and up.

    Returns
    -------
    (rows * H, cols * W, 3) uint8 ndarray
        Tiles without a view are black.
    """
    cols = _positive_int("cols", cols)
    rows = _positive_int("rows", rows)
    vs = views if isinstance(views, np.ndarray) and views.ndim == 4 else list(views)
    n = len(vs)
    if n == 0:
        raise RendererInputError("quilt needs at least one view")
    if n > cols * rows:
        raise RendererInputError(
            f"{n} views do not fit a {cols}x{rows} quilt ({cols * rows} tiles)")
    first = vs[0]
    if not (isinstance(first, np.ndarray) and first.ndim == 3 and first.shape[2] == 3):
        raise RendererInputError(f"views must be (H, W, 3) uint8, got "
                                 f"{getattr(first, 'shape', type(first).__name__)}")
    h, w = first.shape[:2]
    out = np.zeros((rows * h, cols * w, 3), dtype=np.uint8)
    for i in range(n):
        v = vs[i]
        if not isinstance(v, np.ndarray) or v.dtype != np.uint8 or v.shape != (h, w, 3):
            got = f"{v.dtype} {v.shape}" if isinstance(v, np.ndarray) else type(v).__name__
            raise RendererInputError(f"view {i} must be uint8 {(h, w, 3)} like view 0, got {got}")
        tc, tr = i % cols, i // cols
        top = (rows - 1 - tr) * h
        out[top:top + h, tc * w:(tc + 1) * w] = v
    return out


def quilt_name(stem: str, cols: int, rows: int, aspect: float) -> str:
    """The Looking Glass file name of a quilt: ``f"{stem}_qs{cols}x{rows}a{aspect:.4g}.png"``.

    ``aspect`` is one view's width over its height, e.g. ``quilt_name("scene", 5, 9, 0.75)``
    is ``"scene_qs5x9a0.75.png"``.
    """
    cols = _positive_int("cols", cols)
    rows = _positive_int("rows", rows)
    if not (isinstance(aspect, int | float | np.floating) and math.isfinite(aspect)
            and aspect > 0):
        raise RendererInputError(f"aspect must be finite and > 0, got {aspect!r}")
    if not isinstance(stem, str) or not stem or "/" in stem or os.sep in stem:
        raise RendererInputError(f"stem must be a non-empty file name without '/', got {stem!r}")
    return f"{stem}_qs{cols}x{rows}a{float(aspect):.4g}.png"


# ------------------------------------------------------------------------- module images
def write_module_images(out_dir: str | os.PathLike[str], images: Any, *,
                        display: HPODisplay | None = None,
                        extra: dict[str, Any] | None = None,
                        modules: Any = None) -> list[Path]:
    """Write one PNG per module and a ``manifest.json``.

    Files are ``module_000.png``, ``module_001.png``, ... (zero-padded to at least three
    digits, more when there are over 1000 modules), encoded by
    :func:`renderer_sim.images.encode_png`, each written atomically; ``manifest.json`` is
    written last, so that its presence means every PNG it lists is complete. Files of an
    earlier run that this one does not list (e.g. more modules) are left alone.

    Parameters
    ----------
    out_dir : str or path-like
        Created, with its parents, if missing.
    images : (N, H, W, 3) or (N, H, W) uint8 ndarray, or sequence of frames
        One frame per module (any valid :func:`~renderer_sim.frames.check_frame`), row 0 at
        the top.
    display : HPODisplay, optional
        When given, there must be ``n_modules`` images of ``module_h x module_w``, and the
        manifest records ``dataclasses.asdict(display)``.
    extra : dict, optional
        Anything else for the manifest (scene name, render statistics); must be JSON
        serialisable (numpy scalars and arrays are converted).
    modules : sequence of int, optional
        The module number of each image, when only some modules were rendered (distinct,
        and within the display's modules when ``display`` is given); default ``0 .. N-1``.

    Returns
    -------
    list of Path
        The PNG files, in module order (the manifest is ``out_dir / "manifest.json"``).

    Notes
    -----
    The manifest holds ``format`` (``"latency-lab.module-images"``), ``version`` (1),
    ``n_modules``, ``files`` (the PNG names), ``display`` (the preset's fields, or null) and
    ``extra`` (or null).
    """
    frames = [check_frame(f) for f in images]
    if not frames:
        raise RendererInputError("no module images to write")
    ks = list(range(len(frames))) if modules is None else [int(k) for k in modules]
    if len(ks) != len(frames) or len(set(ks)) != len(ks) or min(ks) < 0:
        raise RendererInputError(
            f"modules must be {len(frames)} distinct numbers >= 0, one per image")
    if display is not None:
        if modules is not None and max(ks) >= display.n_modules:
            raise RendererInputError(
                f"display {display.name!r} has modules 0-{display.n_modules - 1}, "
                f"got module {max(ks)}")
        if modules is None and len(frames) != display.n_modules:
            raise RendererInputError(
                f"display {display.name!r} has {display.n_modules} modules, got "
                f"{len(frames)} images")
        for k, f in enumerate(frames):
            if f.shape[:2] != (display.module_h, display.module_w):
                raise RendererInputError(f"module image {k} is {f.shape[:2]} (H, W); display "
                                         f"{display.name!r} modules are "
                                         f"{(display.module_h, display.module_w)}")
    if extra is not None and not isinstance(extra, dict):
        raise RendererInputError(f"extra must be a dict, got {type(extra).__name__}")
    out = Path(out_dir)
    n_all = display.n_modules if display is not None else max(ks) + 1
    digits = max(3, len(str(n_all - 1)))
    names = [f"module_{k:0{digits}d}.png" for k in ks]
    manifest = {
        "format": MANIFEST_FORMAT,
        "version": 1,
        "n_modules": len(frames),
        "modules": ks,
        "files": names,
        "display": dataclasses.asdict(display) if display is not None else None,
        "extra": extra,
    }
    manifest_bytes = _json_bytes(manifest, "the manifest (display or extra)")  # before any file
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_atomic(out / name, encode_png(f)) for name, f in zip(names, frames,
                                                                          strict=True)]
    write_atomic(out / "manifest.json", manifest_bytes)
    return paths


# ---------------------------------------------------------------------------- light field
_INT_FIELDS = ("n_views", "width_px", "height_px")


def save_lightfield(out_dir: str | os.PathLike[str], data: np.ndarray,
                    geometry: LightFieldGeometry) -> Path:
    """Write ``lightfield.npy`` and its ``lightfield.json`` geometry sidecar into ``out_dir``.

    Parameters
    ----------
    out_dir : str or path-like
        Created if missing.
    data : (N, H, W, 3) uint8 ndarray (or (N, H, W) grey)
        The views, as :class:`~renderer_sim.lightfield.LightField` holds them.
    geometry : LightFieldGeometry
        Must match ``data``'s shape.

    Returns
    -------
    Path
        The ``.npy`` file. It is written with ``np.save(..., allow_pickle=False)``; the
        sidecar holds every :class:`LightFieldGeometry` field plus ``"format":
        "latency-lab.lightfield"`` and ``"version": 1``. Both files are written atomically,
        the ``.npy`` first.
    """
    if not isinstance(geometry, LightFieldGeometry):
        raise RendererInputError(f"geometry must be a LightFieldGeometry, got "
                                 f"{type(geometry).__name__}")
    lf = LightField(np.asarray(data), geometry)  # validates dtype, shape and the geometry
    fields: dict[str, Any] = {"format": LIGHTFIELD_FORMAT, "version": LIGHTFIELD_VERSION}
    for f in dataclasses.fields(LightFieldGeometry):
        v = getattr(geometry, f.name)
        fields[f.name] = None if v is None else (int(v) if f.name in _INT_FIELDS else float(v))
    sidecar = _json_bytes(fields, "the light-field geometry")
    out = Path(out_dir)
    npy = write_atomic(out / "lightfield.npy",
                        lambda f: np.save(f, lf.data, allow_pickle=False))
    write_atomic(out / "lightfield.json", sidecar)
    return npy


def _sidecar_geometry(path: Path) -> LightFieldGeometry:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RendererInputError(f"{path}: missing light-field sidecar (the geometry of the .npy "
                                 "next to it)") from None
    except (OSError, UnicodeDecodeError) as e:
        raise RendererInputError(f"{path}: cannot read the light-field sidecar ({e})") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise RendererInputError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(doc, dict):
        raise RendererInputError(f"{path}: the sidecar must be a JSON object, got "
                                 f"{type(doc).__name__}")
    if doc.get("format") != LIGHTFIELD_FORMAT:
        raise RendererInputError(f"{path}: field 'format' is {doc.get('format')!r}, expected "
                                 f"{LIGHTFIELD_FORMAT!r}")
    ver = doc.get("version")
    if isinstance(ver, bool) or not isinstance(ver, int) or not 1 <= ver <= LIGHTFIELD_VERSION:
        raise RendererInputError(f"{path}: field 'version' is {ver!r}; this reader reads "
                                 f"1..{LIGHTFIELD_VERSION}")
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(LightFieldGeometry):
        if f.name not in doc:
            raise RendererInputError(f"{path}: missing field {f.name!r}")
        v = doc[f.name]
        if f.name in _INT_FIELDS:
            ok = isinstance(v, int) and not isinstance(v, bool)
            kind = "an integer"
        else:
            ok = (isinstance(v, int | float) and not isinstance(v, bool)) or (
                v is None and f.name == "capture_x0_m")
            kind = "a number" if f.name != "capture_x0_m" else "a number or null"
        if not ok:
            raise RendererInputError(f"{path}: field {f.name!r} must be {kind}, got {v!r}")
        kwargs[f.name] = v
    try:
        return LightFieldGeometry(**kwargs)
    except ValueError as e:
        raise RendererInputError(f"{path}: {e}") from None


def load_lightfield(path_or_dir: str | os.PathLike[str], *, mmap: bool = True) -> LightField:
    """Read a light field written by :func:`save_lightfield`.

    Parameters
    ----------
    path_or_dir : str or path-like
        The directory holding ``lightfield.npy`` and ``lightfield.json``, or the ``.npy``
        file (its sidecar is the ``.json`` of the same stem next to it), or the sidecar.
    mmap : bool, optional
        Memory-map the views read-only (default) or read them into memory.

    Raises
    ------
    FileNotFoundError
        If the ``.npy`` file is missing.
    ValueError
        Naming the file: a missing or malformed sidecar (naming the field: ``format``,
        ``version``, a missing or mistyped geometry field, a geometry the views' shape does
        not match), or an ``.npy`` that is not a light field.
    """
    p = Path(path_or_dir)
    if p.is_dir():
        npy = p / "lightfield.npy"
    elif p.suffix == ".json":
        npy = p.with_suffix(".npy")
    else:
        npy = p
    sidecar = npy.with_suffix(".json")
    if not npy.exists():
        raise RendererFileNotFoundError(f"{npy}: no such light-field file")
    geometry = _sidecar_geometry(sidecar)
    lf = LightField.from_npy(npy, None, mmap=mmap)
    n, h, w = lf.data.shape[:3]
    if (geometry.n_views, geometry.height_px, geometry.width_px) != (n, h, w):
        raise RendererInputError(
            f"{sidecar}: fields n_views, height_px, width_px = "
            f"{geometry.n_views}, {geometry.height_px}, {geometry.width_px} do "
            f"not match the views of {npy.name}, shape {lf.data.shape}")
    return LightField(lf.data, geometry, name=npy.parent.name or npy.name)
