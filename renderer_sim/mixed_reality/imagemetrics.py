r"""An edge-based geometry metric for module images, beside PSNR.

PSNR weighs every pixel alike, so a geometry error over a flat, evenly shaded area scores
high: the ``plain`` scene without tessellation misplaces the diagonal of its ground plane by
7.7 px (the linear rasteriser against the exact HPO projection) and still scores 43.3 dB,
because the ground's colour hardly changes across it. Two things catch it:

* :func:`edge_error_px`, the **edge position error** between two images: the edge map of each
  (a Sobel gradient of the mean channel, in 8-bit steps, above ``threshold``), and for every
  edge pixel of one the distance to the nearest edge pixel of the other (both ways); the
  ``quantile`` (99 % by default) of those distances, in pixels, so that a few stray pixels
  (a highlight, PCF on a shadow edge) do not decide it.
* :func:`geometry_probe`, the scene with every material's normal map replaced by a checker of
  tilted normals (a PNG file written to a folder), which puts edges on every surface, flat
  ones too, where the texture coordinates say; its images' edge error is where a surface's
  interior lands wrong: against the reference, on modules 0, 5, 10, 15 of the ``small``
  display, 7 px for ``plain`` untessellated and 0 px at its default tessellation.

The shadow maps' edges count too: on ``museum-case`` the spot light's shadow on the back
wall, at a grazing angle to its 512² map, lands up to 10 px from the exact shadow ray's
edge, which dominates that scene's edge error at every tessellation.
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
from scipy import ndimage

from renderer_sim._errors import RendererInputError
from renderer_sim.images import encode_png
from renderer_sim.mixed_reality.scene import MRScene

__all__ = ["CHECKER_FILE", "edge_error_px", "edge_map", "geometry_probe"]

#: The file :func:`geometry_probe` writes its checker normal map to, in its folder.
CHECKER_FILE = "geometry-probe-checker.png"


def edge_map(img: np.ndarray, threshold: float = 8.0) -> np.ndarray:
    """Where an (H, W, C) or (H, W) 8-bit image has an edge: the Sobel gradient magnitude
    of its mean channel, in 8-bit steps per pixel, above ``threshold``. (H, W) bool."""
    a = np.asarray(img, dtype=np.float64)
    g = a.mean(axis=-1) if a.ndim == 3 else a
    if g.ndim != 2:
        raise RendererInputError(f"an image must be (H, W) or (H, W, C), got {a.shape}")
    mag = np.hypot(ndimage.sobel(g, axis=1), ndimage.sobel(g, axis=0)) / 8.0
    return mag > threshold


def _distances(ea: np.ndarray, eb: np.ndarray) -> np.ndarray:
    if not ea.any() and not eb.any():
        return np.zeros(0)
    if not ea.any() or not eb.any():  # edges on one side only: as far as they can be
        return np.full(int(ea.sum() + eb.sum()), float(np.hypot(*ea.shape)))
    da = ndimage.distance_transform_edt(~eb)[ea]
    db = ndimage.distance_transform_edt(~ea)[eb]
    return np.concatenate([da, db])


def edge_error_px(a: np.ndarray, b: np.ndarray, *, threshold: float = 8.0,
                  quantile: float = 0.99) -> float:
    """The edge position error in pixels between images ``a`` and ``b`` of the same shape,
    (H, W, C) or a stack (N, H, W, C): see the module notes. 0 where neither has an edge."""
    a = np.asarray(a)
    b = np.asarray(b)
    if a.shape != b.shape:
        raise RendererInputError(f"images differ in shape: {a.shape} and {b.shape}")
    if not 0.0 <= quantile <= 1.0:
        raise RendererInputError(f"quantile must be in [0, 1], got {quantile!r}")
    stack = a.ndim == 4 or (a.ndim == 3 and a.shape[-1] not in (1, 3, 4))
    pairs = zip(a, b, strict=True) if stack else [(a, b)]
    d = np.concatenate([_distances(edge_map(x, threshold), edge_map(y, threshold))
                        for x, y in pairs])
    return float(np.quantile(d, quantile)) if d.size else 0.0


def _checker(size: int = 64, cells: int = 2, tilt: float = 0.6) -> np.ndarray:
    """A normal-map picture: ``cells`` x ``cells`` squares whose normals tilt alternately
    along +u and -u, and along +v and -v."""
    i = (np.arange(size) * cells) // size
    sx = np.where((i[None, :] + i[:, None]) % 2 == 0, 1.0, -1.0)
    sy = np.where(i[:, None] % 2 == 0, 1.0, -1.0) * np.ones((1, size))
    n = np.stack([tilt * sx, 0.5 * tilt * sy, np.ones_like(sx)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return np.rint((n * 0.5 + 0.5) * 255).astype(np.uint8)


def geometry_probe(scene: MRScene, folder: str | os.PathLike[str], *,
                   uv_scale: float = 1.0) -> MRScene:
    """``scene`` with every object's material given a checker normal map (written to
    ``folder``/:data:`CHECKER_FILE`) at ``uv_scale``, sampled at its full resolution as
    the reference samples it (no mipmaps, which would blur the far edges); meshes, lights
    and the rest as they are. Render it and its reference, then :func:`edge_error_px`."""
    path = os.path.join(os.fspath(folder), CHECKER_FILE)
    with open(path, "wb") as fh:
        fh.write(encode_png(_checker()))
    objs = tuple(replace(o, material=replace(o.material, normal_map=path, uv_scale=uv_scale,
                                             reflectivity=0.0, mipmaps=False))
                 for o in scene.objects)
    return replace(scene, objects=objs)
