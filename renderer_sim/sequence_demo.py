"""The demo stimulus of issue 17: a rotating object rendered as a light-field sequence by the
mixed-reality renderer.

:func:`spinning_scene` is a built-in scene with an ``[animation]`` that spins one object about
the vertical axis; :func:`render_sequence` renders the 1-axis views of any scene at content
frame ``i``'s time ``t0_s + i / fps`` (the scene's animation applied, as ``latency-lab render
--frames N --fps F`` applies it), with the geometry ``render --lightfield K`` uses (the cameras
across the display's viewing zone at the observer's distance and height);
:func:`spinning_sequence` does both and optionally writes the ``frame_NNNN/`` folder that
:meth:`LightFieldSequence.from_folder` reads. Needs moderngl and an OpenGL context (EGL).
"""

from __future__ import annotations

import copy
import os
from fractions import Fraction
from typing import Any

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.lightfield import LightFieldGeometry
from renderer_sim.sequence import ContentClock, LightFieldSequence

__all__ = ["lightfield_geometry", "render_sequence", "spinning_scene", "spinning_sequence"]


def spinning_scene(spin_deg_s: float = 90.0, *, base: str = "museum-case",
                   obj: str = "vase") -> Any:
    """Built-in scene ``base`` with object ``obj`` spinning at ``spin_deg_s`` about y."""
    from renderer_sim.mixed_reality.scene import BUILTIN_SCENES, parse_scene

    if base not in BUILTIN_SCENES:
        raise RendererInputError(f"unknown built-in scene {base!r}; built in: "
                                 f"{', '.join(BUILTIN_SCENES)}")
    d = copy.deepcopy(BUILTIN_SCENES[base])
    d["name"] = f"{base}-spinning"
    d["animation"] = {"objects": [{"name": obj, "spin_deg_s": [0.0, float(spin_deg_s), 0.0]}]}
    return parse_scene(d, source=f"spinning_scene({base!r}, {obj!r})")


def lightfield_geometry(display: Any, n_views: int, width: int, height: int
                        ) -> LightFieldGeometry:
    """``render --lightfield``'s geometry: ``n_views`` cameras across the display's full
    viewing zone at the observer's distance, the views spanning the screen's width."""
    pitch = display.screen_w_m / width
    zone = display.full_view_zone_m() or display.viewing_zone_m()
    return LightFieldGeometry(n_views=n_views, width_px=width, height_px=height,
                              pixel_pitch_m=pitch, capture_z_m=display.observer_d_m,
                              camera_spacing_m=(zone[1] - zone[0]) / (n_views - 1),
                              capture_x0_m=zone[0])


def render_sequence(renderer: Any, n_frames: int, fps: Fraction | int | str, n_views: int,
                    width: int, height: int, *, t0_s: float = 0.0,
                    max_bytes: float | None = None) -> LightFieldSequence:
    """The views of ``renderer``'s scene at ``n_frames`` content times (module notes)."""
    from renderer_sim.mixed_reality.animation import Animator

    if isinstance(n_frames, bool) or not isinstance(n_frames, int) or n_frames < 1:
        raise RendererInputError(f"n_frames must be an integer >= 1, got {n_frames!r}")
    clock = ContentClock.from_fps(fps)
    display = renderer.display
    g = lightfield_geometry(display, n_views, width, height)
    xs = [float(g.camera_x_m(k)) for k in range(n_views)]
    kw: dict[str, Any] = {} if max_bytes is None else {"max_bytes": max_bytes}
    renderer.check_views(n_views * n_frames, width, height, **kw)
    anim = Animator(renderer)
    data = np.empty((n_frames, n_views, height, width, 3), dtype=np.uint8)
    for i in range(n_frames):
        t = t0_s + float(i * clock.period) / 1e9
        anim.apply(t)
        data[i] = renderer.render_views(xs, capture_z_m=display.observer_d_m, width=width,
                                        height=height, pixel_pitch_m=g.pixel_pitch_m,
                                        capture_y_m=display.observer_h_m, t_s=t, **kw)
    fr = clock.fps
    return LightFieldSequence(data, g, fps=fr, name=f"{renderer.scene.name}@{fr}fps")


def spinning_sequence(n_frames: int = 24, fps: Fraction | int | str = 24, *,
                      n_views: int = 16, width: int = 128, height: int = 96,
                      spin_deg_s: float = 90.0, display: str = "small", ctx: Any = None,
                      out: str | os.PathLike[str] | None = None) -> LightFieldSequence:
    """A spinning object as a light-field sequence (written to ``out`` if given)."""
    from renderer_sim.mixed_reality.hpo import get_display
    from renderer_sim.mixed_reality.raster import Renderer

    scene = spinning_scene(spin_deg_s)
    with Renderer(scene, get_display(display), ctx=ctx) as r:
        seq = render_sequence(r, n_frames, fps, n_views, width, height)
    if out is not None:
        seq.save_folder(out)
    return seq
