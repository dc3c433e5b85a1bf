"""2-axis light fields as a study's stimulus: which files are one, loading, and the checks.

:func:`latency_lab.stimulus.resolve_stage` asks :func:`load_if_2axis` first: a light field is
2-axis when it is

* an ``.npy`` of (rows, cols, H, W) grey or (rows, cols, H, W, 3) colour uint8 views (a 4-D
  array whose last axis is 3 stays the 1-axis (N, H, W, 3) colour field it always was);
* a folder whose every file matching ``stimulus.pattern`` is named ``<row>_<col>.<ext>``
  (``0_0.png``, ``03_12.png``; row 0 at the top) with more than one row
  (:meth:`renderer_sim.lightfield2.LightField2.from_folder`).

Its geometry comes from the config as a 1-axis field's does (capture-plane depth, pixel
pitch, ``stimulus.camera_spacing_m``, used for the rows too). :func:`check_fits_2axis` adds
to :func:`~latency_lab.stimulus.check_fits` (applied to one row) the vertical check: a viewer
centred at the viewing distance sees, on every shown line, a camera row inside the grid.
Only ``replay`` draws 2-axis fields (:class:`renderer_sim.JITRenderer2`); a session refuses
one in one line.
"""

from __future__ import annotations

import glob
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from latency_lab.errors import CLIError
from protocols.config import DEFAULT_CAPTURE_Z_M, GeometryConfig, StimulusConfig
from renderer_sim import RendererError
from renderer_sim.geometry import FixedPoint
from renderer_sim.geometry2 import eye_t_coefficients
from renderer_sim.lightfield import raster_offsets
from renderer_sim.lightfield2 import LightField2, LightFieldGeometry2
from renderer_sim.timing import VideoMode

__all__ = ["check_fits_2axis", "is_2axis", "load_if_2axis"]

_ROW_COL = re.compile(r"^(\d+)_(\d+)\.[^.]+$")


def _ext(pattern: str) -> str:
    """The file extension of a ``*.ext`` pattern (png otherwise)."""
    return pattern[2:] if pattern.startswith("*.") and "*" not in pattern[2:] else "png"


def is_2axis(path: str | os.PathLike[str], pattern: str = "*.png") -> bool:
    """Whether ``path`` is a 2-axis light field (module notes); False for anything else,
    which the 1-axis reader then reads or refuses."""
    p = Path(path)
    if p.is_dir():
        names = [os.path.basename(f) for f in glob.glob(os.path.join(str(p), pattern))]
        m = [_ROW_COL.match(n) for n in names]
        return bool(names) and all(m) and len({x.group(1) for x in m if x}) > 1
    if p.suffix != ".npy" or not p.is_file():
        return False
    try:
        shape = np.load(str(p), mmap_mode="r", allow_pickle=False).shape
    except (OSError, ValueError):
        return False
    return len(shape) == 5 or (len(shape) == 4 and shape[3] != 3)


def load_if_2axis(stim: StimulusConfig, geo: GeometryConfig, pitch: float, path: str,
                  where: str) -> tuple[LightField2, dict[str, Any]] | None:
    """The 2-axis light field at ``path`` with the config's geometry and what to record of
    it, or None when it is not one."""
    from latency_lab.stimulus import DEFAULT_CAMERA_SPACING_M, _folder_sha256, file_sha256

    if not is_2axis(path, stim.pattern):
        return None
    p = Path(path)
    try:
        if p.is_dir():
            lf = LightField2.from_folder(p, _ext(stim.pattern))
            files = sorted(glob.glob(os.path.join(str(p), stim.pattern)))
            rec: dict[str, Any] = {"kind": "folder_2axis", "path": str(p.resolve()),
                                   "pattern": stim.pattern, "files": len(files),
                                   "sha256": _folder_sha256(files)}
        else:
            lf = LightField2.from_npy(p)
            rec = {"kind": "npy_2axis", "path": str(p.resolve()), "sha256": file_sha256(p)}
        r, c, h, w = lf.data.shape[:4]
        spacing = (stim.camera_spacing_m if stim.camera_spacing_m is not None
                   else DEFAULT_CAMERA_SPACING_M)
        g = LightFieldGeometry2(
            n_rows=r, n_cols=c, width_px=w, height_px=h, pixel_pitch_m=pitch,
            capture_z_m=geo.capture_z_m if geo.capture_z_m is not None else DEFAULT_CAPTURE_Z_M,
            camera_spacing_m=spacing)
        return LightField2(lf.data, g, name=lf.name), rec
    except RendererError as e:
        raise CLIError(f"{e} ({where})") from None
    except OSError as e:
        raise CLIError(f"{e.filename or path}: cannot read the light field ({e.strerror or e}; "
                       f"{where})") from None


def check_fits_2axis(lf: LightField2, mode: VideoMode, viewing_distance_m: float, *,
                     name: str) -> None:
    """The vertical checks of a 2-axis field (the horizontal ones are ``check_fits`` of one
    row): the rows fit the fixed-point register, and a centred viewer sees rows inside the
    grid on every shown line."""
    from latency_lab.stimulus import check_fits

    check_fits(lf.row(0), mode, viewing_distance_m, name=name)
    g = lf.geometry
    shape = f"{g.n_rows}x{g.n_cols} views of {g.width_px}x{g.height_px} px"
    fx = FixedPoint()
    most = fx.s_limit // fx.one + 1
    if g.n_rows > most:
        raise CLIError(f"{name}: the light field's {shape} have more rows than the renderer's "
                       f"{fx.s_int_bits}-bit view register reaches (at most {most}); use fewer")
    if g.n_rows == 1:
        return
    _, y_off = raster_offsets(g.width_px, g.height_px, mode.h_active, mode.v_active)
    ya, yb = max(0, -y_off), min(g.height_px, mode.v_active - y_off)
    t, _ = eye_t_coefficients(np.array([g.screen_x_m, g.screen_y_m, viewing_distance_m]), g,
                              np.array([ya, yb - 1]))
    lo, hi = float(t.min()), float(t.max())
    if lo < -0.5 or hi > g.n_rows - 0.5:
        raise CLIError(f"{name}: the light field's {shape} have too few rows for this "
                       f"geometry: a viewer centred at {viewing_distance_m:g} m sees rows "
                       f"{lo:.1f} to {hi:.1f} across the {yb - ya} shown lines of {mode.name},"
                       f" at least {math.ceil(hi - lo) + 1} rows from the capture plane at "
                       f"{g.capture_z_m:g} m; the light field has rows 0 to {g.n_rows - 1} "
                       "(check geometry.capture_z_m, viewing_distance_m and the camera "
                       "spacing)")
