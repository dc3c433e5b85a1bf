r"""The HPO projector-array display model and its observer-to-screen ray lookup table.

Geometry
--------
World coordinates are those of ``renderer_sim``: the screen is the plane :math:`z = 0`, x to
the right, y up, the viewer in front at :math:`z > 0`. :math:`N` optical modules stand on a
line behind the screen, at :math:`z = -z_m`, spread evenly over ``module_span_m`` in x at the
screen's mid height. Each module projects its :math:`W \times H` image over the whole screen
(``screen_w_m`` by ``screen_h_m``): pixel column :math:`c`, row :math:`r` lands on the screen
point

.. math::

    S = \Big(-\tfrac{w}{2} + (c + \tfrac12)\tfrac{w}{W},\;
              \tfrac{h}{2} - (r + \tfrac12)\tfrac{h}{H},\; 0\Big).

The screen diffuses light widely in y but only about ``diffusion_deg`` (1° on HoloVizio) in x,
so horizontally a module pixel is seen only near the continuation of its ray: this is
horizontal parallax only (HPO). The observers' eyes are assumed on the **observer line**
:math:`y = h_o`, :math:`z = D`.

The ray lookup table
--------------------
For each module pixel, the ray that the pixel shows runs from the observer line through
:math:`S`. The module at :math:`P` (with :math:`P_z < 0`) and :math:`S` fix its horizontal
position: following the line from :math:`P` through :math:`S` on to :math:`z = D`,

.. math::

    o_x = S_x - (S_x - P_x)\,\frac{D}{P_z},

and the ray's origin is :math:`O = (o_x, h_o, D)` (vertically the centre of projection is the
observer line, not the module: that is what HPO means), its direction
:math:`\hat d = (S - O)/\lVert S - O\rVert`. :meth:`HPODisplay.ray_lut` returns ``o_x`` and
``d`` as float32 arrays, ready to upload as textures; a renderer shades each module pixel as
seen along that ray.

Which module an eye sees
------------------------
An eye at :math:`x_e` on the observer line sees screen column :math:`X` lit by the module
whose ray through :math:`X` arrives nearest to it; it sees it at all when that ray lands
within the diffusion footprint :math:`D \tan(\delta/2)`, where :math:`\delta` is the
diffusion angle (:meth:`HPODisplay.eye_view`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from renderer_sim._errors import RendererInputError

__all__ = ["PRESETS", "HPODisplay", "get_display"]


@dataclass(frozen=True)
class HPODisplay:
    """An HPO projector-array light-field display (see the module notes).

    Attributes
    ----------
    name : str
    n_modules : int
    module_w, module_h : int
        Pixels per module image.
    screen_w_m, screen_h_m : float
        Screen size.
    module_z_m : float
        Distance of the module line behind the screen (> 0; the modules are at ``-module_z_m``).
    module_span_m : float
        Width of the module line (the first and last module are at ``-span/2`` and ``+span/2``).
    observer_d_m : float
        Distance of the observer line in front of the screen (> 0).
    observer_h_m : float
        Height (y) of the observer line.
    diffusion_deg : float
        Horizontal diffusion angle of the screen.
    """

    name: str
    n_modules: int
    module_w: int
    module_h: int
    screen_w_m: float
    screen_h_m: float
    module_z_m: float
    module_span_m: float
    observer_d_m: float
    observer_h_m: float = 0.0
    diffusion_deg: float = 1.0

    def __post_init__(self) -> None:
        for f in ("n_modules", "module_w", "module_h"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise RendererInputError(f"HPODisplay.{f} must be an integer >= 1, got {v!r}")
        for f in ("screen_w_m", "screen_h_m", "module_z_m", "observer_d_m"):
            v = getattr(self, f)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise RendererInputError(f"HPODisplay.{f} must be finite and > 0, got {v!r}")
        if not (math.isfinite(self.module_span_m) and self.module_span_m >= 0):
            raise RendererInputError(f"HPODisplay.module_span_m must be finite and >= 0, got "
                                     f"{self.module_span_m!r}")
        if self.n_modules > 1 and self.module_span_m == 0:
            raise RendererInputError(
                "HPODisplay.module_span_m must be > 0 with more than one module")
        if not math.isfinite(self.observer_h_m):
            raise RendererInputError("HPODisplay.observer_h_m must be finite")
        if not 0 < self.diffusion_deg < 90:
            raise RendererInputError(f"HPODisplay.diffusion_deg must be in (0, 90), got "
                                     f"{self.diffusion_deg!r}")

    # -- geometry ---------------------------------------------------------------------------
    @property
    def pixels(self) -> int:
        """Total module pixels (the display's resolution in rays)."""
        return self.n_modules * self.module_w * self.module_h

    def module_positions(self) -> np.ndarray:
        """(N, 3) float64 module centres of projection."""
        if self.n_modules == 1:
            x = np.zeros(1)
        else:
            x = np.linspace(-self.module_span_m / 2, self.module_span_m / 2, self.n_modules)
        return np.column_stack([x, np.zeros(self.n_modules),
                                np.full(self.n_modules, -float(self.module_z_m))])

    def screen_x(self) -> np.ndarray:
        """(W,) screen x of each module pixel column."""
        c = np.arange(self.module_w, dtype=np.float64)
        return -self.screen_w_m / 2 + (c + 0.5) * self.screen_w_m / self.module_w

    def screen_y(self) -> np.ndarray:
        """(H,) screen y of each module pixel row (row 0 at the top)."""
        r = np.arange(self.module_h, dtype=np.float64)
        return self.screen_h_m / 2 - (r + 0.5) * self.screen_h_m / self.module_h

    def origin_x(self, modules: np.ndarray | int | None = None) -> np.ndarray:
        """(M, W) float64 ``o_x`` of each module column (rows share it: HPO)."""
        p = self.module_positions()
        if modules is not None:
            p = p[np.atleast_1d(np.asarray(modules))]
        sx = self.screen_x()[None, :]
        px = p[:, 0:1]
        pz = p[:, 2:3]
        return sx - (sx - px) * (self.observer_d_m / pz)

    def ray_lut(self, module: int) -> tuple[np.ndarray, np.ndarray]:
        """The ray lookup table of one module: ``(o_x (H, W), direction (H, W, 3))`` float32.

        Ray ``(r, c)`` starts at ``(o_x[r, c], observer_h_m, observer_d_m)`` and runs along
        ``direction[r, c]`` (unit length) through the pixel's screen point. One module at a
        time: the large preset's whole table would take about 0.9 GB.
        """
        if not 0 <= int(module) < self.n_modules:
            raise RendererInputError(f"module must be in [0, {self.n_modules}), got {module!r}")
        ox = self.origin_x(int(module))[0]  # (W,)
        sy = self.screen_y()
        d = np.empty((self.module_h, self.module_w, 3))
        d[..., 0] = (self.screen_x() - ox)[None, :]
        d[..., 1] = (sy - self.observer_h_m)[:, None]
        d[..., 2] = -float(self.observer_d_m)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        o = np.broadcast_to(ox[None, :], (self.module_h, self.module_w))
        return o.astype(np.float32), d.astype(np.float32)

    def footprint_m(self) -> float:
        """Half-width on the observer line of one ray's diffusion: ``D tan(δ/2)``."""
        return self.observer_d_m * math.tan(math.radians(self.diffusion_deg) / 2)

    def eye_view(self, eye_x: float) -> tuple[np.ndarray, np.ndarray]:
        """For an eye at ``eye_x`` on the observer line: the module seen in each screen
        column, and whether that module's ray lands within the diffusion footprint.

        Returns ``(module (W,) int64, visible (W,) bool)``.
        """
        if not math.isfinite(eye_x):
            raise RendererInputError(f"eye_x must be finite, got {eye_x!r}")
        miss = np.abs(self.origin_x() - float(eye_x))  # (N, W)
        k = np.argmin(miss, axis=0)
        seen = miss[k, np.arange(self.module_w)] <= self.footprint_m()
        return k.astype(np.int64), seen

    def viewing_zone_m(self) -> tuple[float, float]:
        """The x range on the observer line that some ray reaches (every column's rays)."""
        ox = self.origin_x()
        return float(ox.min()), float(ox.max())

    def full_view_zone_m(self) -> tuple[float, float] | None:
        """The x range on the observer line from which every screen column is seen (within
        the diffusion footprint of some module's ray), or None where there is none."""
        ox = self.origin_x()
        f = self.footprint_m()
        lo = float((ox.min(axis=0) - f).max())
        hi = float((ox.max(axis=0) + f).min())
        return (lo, hi) if lo < hi else None


#: Named display presets. ``small``: a test display, 16 modules of 320 x 240. ``large``: sized
#: after the published HoloVizio figures, 200 modules of 640 x 400 (51.2 Mpixel) with about
#: 1° between neighbouring modules' rays and a screen diffusing slightly more than that, so
#: that the viewing zone has no gaps. Both are laid out so that a zone around x = 0 on the
#: observer line sees the whole screen (:meth:`HPODisplay.full_view_zone_m`).
PRESETS: dict[str, HPODisplay] = {
    "small": HPODisplay("small", 16, 320, 240, screen_w_m=0.2, screen_h_m=0.15,
                        module_z_m=0.3, module_span_m=0.48, observer_d_m=1.0,
                        diffusion_deg=7.0),
    "large": HPODisplay("large", 200, 640, 400, screen_w_m=1.8, screen_h_m=1.0,
                        module_z_m=0.8, module_span_m=2.8, observer_d_m=2.5,
                        diffusion_deg=1.2),
}


def get_display(name: str) -> HPODisplay:
    """A preset by name (``small`` or ``large``)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise RendererInputError(f"unknown display preset {name!r}; presets: "
                                 f"{', '.join(PRESETS)}") from None
