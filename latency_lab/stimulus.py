"""The stimulus and the geometry of a study: its ``[stimulus]`` and ``[geometry]`` resolved.

:func:`resolve_stage` turns a study's :class:`protocols.StimulusConfig` and
:class:`protocols.GeometryConfig` (and the command-line overrides ``--video-mode`` and
``--lightfield``) into a :class:`Stage`: the light field, the video mode, the host loop and
the viewing distance, and what ``session.json`` and replay's summary record of them (the light
field's file and its sha256, the geometry). It checks, before anything long starts (the
tracker, the window, the baseline run), that the light field fits the video mode and the
geometry (:func:`check_fits`); every refusal is a :class:`~latency_lab.errors.CLIError`
(exit 2) naming the file and both shapes.

The light field is one of

* the built-in analytic one (the default), made for the geometry's capture-line depth and
  display size (``latency_lab.pipeline.builtin_lightfield``);
* an ``.npy`` file of (N, H, W) or (N, H, W, 3) uint8 views, or a folder of images (one view
  each, sorted by name): their geometry comes from ``[geometry]`` (capture-line depth, pixel
  pitch from the display width) and ``stimulus.camera_spacing_m``;
* the ``lightfield.npy``/``lightfield.json`` pair that ``latency-lab render --lightfield``
  writes (named by its folder, its ``.npy`` or its ``.json``): the sidecar's geometry holds;
  a ``[geometry]`` value set explicitly that contradicts it is refused.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlsplit

import numpy as np

from latency_lab.errors import CLIError
from latency_lab.pipeline import BUILTIN_GEOMETRY, builtin_lightfield, geometry_info
from protocols import StudyConfig
from protocols.config import DEFAULT_CAPTURE_Z_M, GeometryConfig, StimulusConfig
from renderer_sim import HostLoop, LightField, LightFieldGeometry, RendererError
from renderer_sim.geometry import FixedPoint, eye_coefficients
from renderer_sim.lightfield import raster_offsets
from renderer_sim.lightfield2 import LightField2
from renderer_sim.sequence import LightFieldSequence
from renderer_sim.timing import MODES, VideoMode, get_mode

__all__ = ["MODE_ALIASES", "Stage", "add_stage_arguments", "check_fits", "file_sha256",
           "resolve_stage", "tracker_url", "video_mode"]

#: Names of the VGA modes by their pixel clock: the paper's 25.000 MHz and the standard
#: 25.175 MHz (the presets ``vga60-paper`` and ``vga60``).
MODE_ALIASES = {"vga60-25.000": "vga60-paper", "vga60-25.175": "vga60"}

#: A camera spacing for an .npy or image folder without one (the built-in light field's).
DEFAULT_CAMERA_SPACING_M = BUILTIN_GEOMETRY.camera_spacing_m


def video_mode(name: str, *, what: str) -> VideoMode:
    """The video mode ``name`` (a preset or an alias); ``what`` names the flag or field."""
    try:
        return get_mode(MODE_ALIASES.get(name, name))
    except RendererError:
        names = ", ".join([*MODES, *MODE_ALIASES])
        raise CLIError(f"{what}: unknown video mode {name!r}; choose one of {names}") from None


@dataclass(frozen=True)
class Stage:
    """A resolved stimulus and geometry (see the module notes)."""

    lightfield: LightField
    mode: VideoMode
    host: HostLoop
    viewing_distance_m: float
    stimulus: dict[str, Any]
    geometry: dict[str, Any]
    #: A 2-axis light field (:mod:`latency_lab.stimulus2`; ``lightfield`` is then its row 0).
    lightfield2: LightField2 | None = None
    #: A light-field sequence (:mod:`latency_lab.stimulus_seq`; ``lightfield`` is its frame 0).
    sequence: LightFieldSequence | None = None

    def renderer_config(self) -> dict[str, Any]:
        """The ``RenderConfig`` fields that the stage sets."""
        return {"mode": self.mode, "host": self.host}

    def info(self) -> dict[str, Any]:
        """What a session header's ``display`` and replay's summary record."""
        return {"stimulus": dict(self.stimulus), "geometry": dict(self.geometry)}


def file_sha256(path: str | os.PathLike[str]) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _folder_sha256(files: list[str]) -> str:
    """sha256 of the folder's views: of each file's name and sha256, in order."""
    h = hashlib.sha256()
    for f in files:
        h.update(f"{os.path.basename(f)}\0{file_sha256(f)}\n".encode())
    return h.hexdigest()


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-12)


def _pitch(geo: GeometryConfig, mode: VideoMode, where: str) -> float | None:
    """The display's pixel pitch from its size (None: not given)."""
    w, h = geo.display_width_m, geo.display_height_m
    pw = None if w is None else w / mode.h_active
    ph = None if h is None else h / mode.v_active
    if pw is not None and ph is not None and not math.isclose(pw, ph, rel_tol=0.01):
        raise CLIError(f"{where}: geometry.display_width_m {w:g} and display_height_m {h:g} "
                       f"give non-square pixels on {mode.name} ({mode.h_active}x"
                       f"{mode.v_active}): {pw * 1e3:.4f} by {ph * 1e3:.4f} mm; give one of "
                       "them, or sizes in the active area's proportions")
    return pw if pw is not None else ph


def _load(stim: StimulusConfig, geo: GeometryConfig, mode: VideoMode, path: str,
          where: str) -> tuple[LightField, dict[str, Any]]:
    """The light field at ``path`` and what to record of it."""
    p = Path(path)
    if not p.exists():
        raise CLIError(f"{path}: no such light field ({where}); name an .npy file, a folder of "
                       "images, or the folder that latency-lab render --lightfield wrote")
    if p.is_dir():
        pair = (p / "lightfield.npy").exists()
    elif p.suffix == ".json":
        pair = True
    else:
        pair = p.with_suffix(".json").exists() and p.suffix == ".npy"
    try:
        if pair:
            # The pair's reader lives with the renderer that writes it (render --lightfield).
            from renderer_sim.mixed_reality.outputs import load_lightfield

            lf = load_lightfield(p)
            npy = p / "lightfield.npy" if p.is_dir() else p.with_suffix(".npy")
            rec: dict[str, Any] = {"kind": "pair", "path": str(npy.resolve()),
                                   "sha256": file_sha256(npy),
                                   "sidecar": str(npy.with_suffix(".json").resolve()),
                                   "sidecar_sha256": file_sha256(npy.with_suffix(".json"))}
            g = lf.geometry
            pitch = _pitch(geo, mode, where)
            for name, mine, theirs in (
                    ("geometry.capture_z_m", geo.capture_z_m, g.capture_z_m),
                    ("stimulus.camera_spacing_m", stim.camera_spacing_m, g.camera_spacing_m),
                    ("the display size's pixel pitch", pitch, g.pixel_pitch_m)):
                if mine is not None and not _close(mine, theirs):
                    raise CLIError(f"{rec['sidecar']}: the light field's geometry has "
                                   f"{theirs:g} m where {where} gives {name} = {mine:g} m; "
                                   "remove it from the config (the sidecar's geometry holds) "
                                   "or use a light field captured so")
            return lf, rec
        if p.is_dir():
            lf = LightField.from_folder(p, stim.pattern)
            files = sorted(glob.glob(os.path.join(str(p), stim.pattern)))
            rec = {"kind": "folder", "path": str(p.resolve()), "pattern": stim.pattern,
                   "files": len(files), "sha256": _folder_sha256(files)}
        else:
            lf = LightField.from_npy(p)
            rec = {"kind": "npy", "path": str(p.resolve()), "sha256": file_sha256(p)}
    except RendererError as e:
        raise CLIError(f"{e} ({where})") from None
    except OSError as e:
        raise CLIError(f"{e.filename or path}: cannot read the light field ({e.strerror or e}; "
                       f"{where})") from None
    n, h, w = lf.data.shape[:3]
    pitch = _pitch(geo, mode, where) or BUILTIN_GEOMETRY.pixel_pitch_m
    try:
        g = LightFieldGeometry(
            n_views=n, width_px=w, height_px=h, pixel_pitch_m=pitch,
            capture_z_m=geo.capture_z_m if geo.capture_z_m is not None else DEFAULT_CAPTURE_Z_M,
            camera_spacing_m=(stim.camera_spacing_m if stim.camera_spacing_m is not None
                              else DEFAULT_CAMERA_SPACING_M))
    except RendererError as e:
        raise CLIError(f"{path}: {e} ({where})") from None
    return LightField(lf.data, g, name=lf.name), rec


def check_fits(lf: LightField, mode: VideoMode, viewing_distance_m: float, *,
               name: str) -> None:
    """Refuse a light field that the video mode and the geometry cannot show.

    * Each side of a view must be at least a quarter of the active area's (a smaller view
      leaves the raster black but for a stamp in its middle; a larger one is cropped, centred,
      as the built-in 512 x 512 view on 640 x 480 is).
    * The views must fit the fixed-point ``s`` register (at most ``2**s_int_bits`` views).
    * A viewer centred in front of the screen at the viewing distance must see, through every
      shown column, a camera coordinate inside the views (else too few views, or a capture
      line that is not in front of the screen): otherwise every line clamps to an edge view.
    """
    n, h, w = lf.data.shape[:3]
    shape = f"{n} views of {w}x{h} px"
    need_w, need_h = math.ceil(mode.h_active / 4), math.ceil(mode.v_active / 4)
    if w < need_w or h < need_h:
        raise CLIError(f"{name}: the light field's {shape} is too small for video mode "
                       f"{mode.name} ({mode.h_active}x{mode.v_active} active): each view needs "
                       f"at least {need_w}x{need_h} px (a quarter of each side); render it "
                       "larger or choose a smaller video mode")
    fx = FixedPoint()
    most = fx.s_limit // fx.one + 1
    if n > most:
        raise CLIError(f"{name}: the light field's {shape} are more than the renderer's "
                       f"{fx.s_int_bits}-bit view register reaches (at most {most} views) on "
                       f"video mode {mode.name} ({mode.h_active}x{mode.v_active}); use fewer "
                       "views")
    g = lf.geometry
    x_off, _ = raster_offsets(w, h, mode.h_active, mode.v_active)
    xa, xb = max(0, -x_off), min(w, mode.h_active - x_off)
    s0, ds, _ = eye_coefficients(np.array([g.screen_x_m, g.screen_y_m, viewing_distance_m]),
                                 g)
    ends = (float(s0 + ds * xa), float(s0 + ds * (xb - 1)))
    lo, hi = min(ends), max(ends)
    if lo < -0.5 or hi > n - 0.5:
        need = math.ceil(hi - lo) + 1
        raise CLIError(f"{name}: the light field's {shape} are too few for this geometry: a "
                       f"viewer centred at {viewing_distance_m:g} m sees views {lo:.1f} to "
                       f"{hi:.1f} across the {xb - xa} shown columns of {mode.name} "
                       f"({mode.h_active}x{mode.v_active}), at least {need} views from the "
                       f"capture line at {g.capture_z_m:g} m; the light field has views 0 to "
                       f"{n - 1} (check geometry.capture_z_m, viewing_distance_m and the "
                       "camera spacing)")


def resolve_stage(study: StudyConfig, *, source: str = "the study config",
                  video_mode_name: str | None = None, lightfield: str | None = None,
                  allow_2axis: bool = False, allow_sequence: bool = False) -> Stage:
    """The study's stimulus and geometry (with the command-line overrides), checked.

    ``source`` names where the config came from (its file), for the messages. A 2-axis
    light field (:mod:`latency_lab.stimulus2`) is refused unless ``allow_2axis``, a
    light-field sequence (``stimulus.sequence``, or a sequence folder as ``lightfield``:
    :mod:`latency_lab.stimulus_seq`) unless ``allow_sequence``.
    """
    stim, geo = study.stimulus, study.geometry
    if video_mode_name is not None:
        mode = video_mode(video_mode_name, what="--video-mode")
    else:
        mode = video_mode(geo.mode, what=f"{source}: geometry.mode")
    path = lightfield if lightfield is not None else stim.path()
    where = "--lightfield" if lightfield is not None else f"stimulus.lightfield in {source}"
    try:
        host = HostLoop(phase_ns=geo.host_phase_ns)
    except RendererError as e:
        raise CLIError(f"{source}: geometry.host_phase_ns: {e}") from None
    from latency_lab import stimulus_seq

    seq_path = (stim.sequence_path() if lightfield is None
                else lightfield if stimulus_seq.is_sequence(lightfield) else None)
    if seq_path is not None:
        swhere = "--lightfield" if lightfield is not None else f"stimulus.sequence in {source}"
        if not allow_sequence:
            raise CLIError(f"{seq_path}: a light-field sequence ({swhere}) is drawn by "
                           "latency-lab replay only (replay --config or --lightfield FOLDER); "
                           "give this command a light field (stimulus.lightfield or "
                           "--lightfield)")
        seq, lf0, srec = stimulus_seq.load_sequence(stim, geo, mode, seq_path, swhere)
        check_fits(lf0, mode, geo.viewing_distance_m, name=seq_path)
        srec["lightfield_geometry"] = dataclasses.asdict(lf0.geometry)
        return Stage(lf0, mode, host, geo.viewing_distance_m, srec,
                     geometry_info(lf0, mode, host, geo.viewing_distance_m), sequence=seq)
    if path is None:
        pitch = _pitch(geo, mode, source)
        g = dataclasses.replace(
            BUILTIN_GEOMETRY,
            capture_z_m=geo.capture_z_m if geo.capture_z_m is not None
            else BUILTIN_GEOMETRY.capture_z_m,
            pixel_pitch_m=pitch if pitch is not None else BUILTIN_GEOMETRY.pixel_pitch_m,
            camera_spacing_m=stim.camera_spacing_m if stim.camera_spacing_m is not None
            else BUILTIN_GEOMETRY.camera_spacing_m)
        try:
            lf = builtin_lightfield(g)
        except RendererError as e:
            raise CLIError(f"{source}: geometry: {e}") from None
        rec: dict[str, Any] = {"kind": "builtin", "path": None, "name": lf.name,
                               "sha256": hashlib.sha256(lf.data.tobytes()).hexdigest()}
        label = "the built-in light field"
    else:
        from latency_lab import stimulus2

        pitch2 = _pitch(geo, mode, where) or BUILTIN_GEOMETRY.pixel_pitch_m
        two = stimulus2.load_if_2axis(stim, geo, pitch2, path, where)
        if two is not None:
            if not allow_2axis:
                raise CLIError(f"{path}: a 2-axis light field (rows x cols views; {where}) is "
                               "drawn by latency-lab replay only; give this command a 1-axis "
                               "one (N views)")
            stimulus2.check_fits_2axis(two[0], mode, geo.viewing_distance_m, name=path)
            lf2, (lf, rec) = two[0], (two[0].row(0), two[1])
            rec.update(name=lf2.name, shape=list(lf2.data.shape),
                       lightfield_geometry=dataclasses.asdict(lf2.geometry))
            return Stage(lf, mode, host, geo.viewing_distance_m, rec,
                         geometry_info(lf, mode, host, geo.viewing_distance_m), lf2)
        lf, rec = _load(stim, geo, mode, path, where)
        rec["name"] = lf.name
        label = path
    check_fits(lf, mode, geo.viewing_distance_m, name=label)
    rec["shape"] = list(lf.data.shape)
    rec["lightfield_geometry"] = dataclasses.asdict(lf.geometry)
    geometry = geometry_info(lf, mode, host, geo.viewing_distance_m)
    return Stage(lf, mode, host, geo.viewing_distance_m, rec, geometry)


def tracker_url(url: str, viewing_distance_m: float) -> str:
    """A synthetic tracker URL with the viewer at the viewing distance (``centre_z_m``),
    unless it names its own; any other URL as it is (a real tracker measures the eyes)."""
    parts = urlsplit(url)
    if parts.scheme != "synthetic":
        return url
    if any(k == "centre_z_m" for k, _ in parse_qsl(parts.query, keep_blank_values=True)):
        return url
    sep = "&" if parts.query else "?"
    return f"{url}{sep}centre_z_m={viewing_distance_m:g}"


def add_stage_arguments(p: argparse.ArgumentParser, *, frames: str = "the frames") -> None:
    """``--kernel``, ``--video-mode`` and ``--lightfield``: what ``session`` and ``replay``
    draw with, and on; ``frames`` says what the kernel draws (for the help)."""
    p.add_argument("--kernel", choices=("numpy", "numba", "gl"), default=None,
                   help=f"the pixel kernel for {frames} (default numba where installed, else "
                        "numpy; gl: the GLSL kernel, bit-exact, the light field on the GPU, "
                        "needs moderngl)")
    p.add_argument("--video-mode", metavar="NAME",
                   help="the video mode (default: the config's [geometry] mode, else vga60 "
                        "at 25.175 MHz); vga60-25.000 is the paper's 25.000 MHz VGA clock")
    p.add_argument("--lightfield", metavar="PATH",
                   help="the light field (default: the config's [stimulus], else the "
                        "built-in one): an .npy, a folder of images, or what render "
                        "--lightfield wrote; replay also draws 2-axis fields: a (rows, "
                        "cols, H, W) .npy or a folder of <row>_<col>.png images")
