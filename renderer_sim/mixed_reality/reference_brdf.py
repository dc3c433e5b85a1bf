r"""The reference's Cook-Torrance, written from the equations and not from the shader.

The shader evaluates GGX times the height-correlated Smith visibility in Lagarde's
rearranged form (``ggx_dv``); here the same model is written the way Walter et al. (2007)
and Heitz (2014) state it: the GGX distribution in terms of :math:`\tan\theta_h`, the
Smith :math:`\Lambda` of each direction and :math:`G_2 = 1 / (1 + \Lambda_v + \Lambda_l)`,
then :math:`f_s = D G_2 F / (4 \cos\theta_l \cos\theta_v)` with Schlick's Fresnel. The
two forms are equal in exact arithmetic; the tests compare them numerically.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cook_torrance_fs", "ggx_d", "schlick", "smith_g2"]


def ggx_d(cos_h: np.ndarray, alpha: np.ndarray | float) -> np.ndarray:
    """Trowbridge-Reitz (GGX) normal distribution, :math:`\\chi^+(\\cos\\theta_h)\\,
    \\alpha^2 / (\\pi \\cos^4\\theta_h (\\alpha^2 + \\tan^2\\theta_h)^2)`."""
    c = np.clip(cos_h, 1e-12, 1.0)
    c2 = c * c
    tan2 = (1.0 - c2) / c2
    a2 = np.asarray(alpha, dtype=np.float64) ** 2
    d = a2 / (np.pi * c2 * c2 * (a2 + tan2) ** 2)
    return np.where(np.asarray(cos_h) > 0, d, 0.0)


def _smith_lambda(cos_t: np.ndarray, alpha: np.ndarray | float) -> np.ndarray:
    c = np.clip(cos_t, 1e-12, 1.0)
    tan2 = (1.0 - c * c) / (c * c)
    return (np.sqrt(1.0 + np.asarray(alpha, dtype=np.float64) ** 2 * tan2) - 1.0) / 2.0


def smith_g2(cos_l: np.ndarray, cos_v: np.ndarray, alpha: np.ndarray | float) -> np.ndarray:
    """Height-correlated Smith masking-shadowing for GGX, :math:`1 / (1 + \\Lambda(l) +
    \\Lambda(v))`."""
    return 1.0 / (1.0 + _smith_lambda(cos_l, alpha) + _smith_lambda(cos_v, alpha))


def schlick(f0: np.ndarray, cos_d: np.ndarray) -> np.ndarray:
    """Schlick's Fresnel, ``f0`` (..., 3) and the cosine between v and h (...,)."""
    x = np.clip(1.0 - np.asarray(cos_d), 0.0, 1.0)
    with np.errstate(under="ignore"):
        return f0 + (1.0 - f0) * (x ** 5)[..., None]


def cook_torrance_fs(n: np.ndarray, v: np.ndarray, ld: np.ndarray, alpha: np.ndarray | float,
                     f0: np.ndarray) -> np.ndarray:
    """The specular BRDF :math:`f_s` (R, 3) of unit normals, view and light directions (R, 3)
    (0 where the light is below the surface). The view cosine is clamped at 1e-4, as a
    grazing eye sees the surface edge-on."""
    cl = np.einsum("ij,ij->i", n, ld)
    cv = np.maximum(np.einsum("ij,ij->i", n, v), 1e-4)
    h = ld + v
    h /= np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-300)
    ch = np.einsum("ij,ij->i", n, h)
    cd = np.maximum(np.einsum("ij,ij->i", v, h), 0.0)
    pos = cl > 0
    cl_safe = np.where(pos, cl, 1.0)
    with np.errstate(under="ignore"):
        f = (ggx_d(ch, alpha) * smith_g2(cl_safe, cv, alpha) / (4.0 * cl_safe * cv))
    return np.where(pos, f, 0.0)[:, None] * schlick(f0, cd)
