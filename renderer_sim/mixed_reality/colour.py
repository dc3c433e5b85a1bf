r"""Colour handling: sRGB transfer functions, tone mapping and PSNR.

Shading is linear. LDR inputs (the camera feed, sRGB textures) are decoded from sRGB with the
IEC 61966-2-1 transfer function; HDR light probes are linear already; the output is encoded
back to sRGB and quantised to 8 bits, which is what a module takes as input:

.. math::

    \mathrm{decode}(c) = \begin{cases} c / 12.92 & c \le 0.04045 \\
                         \big((c + 0.055)/1.055\big)^{2.4} & \text{otherwise} \end{cases}
    \qquad
    \mathrm{encode}(l) = \begin{cases} 12.92\,l & l \le 0.0031308 \\
                         1.055\,l^{1/2.4} - 0.055 & \text{otherwise} \end{cases}

:data:`SRGB_GLSL` is the same pair in GLSL, so that the shaders and the numpy reference
agree to rounding.
"""

from __future__ import annotations

import numpy as np

from renderer_sim._errors import RendererInputError

__all__ = ["SRGB_GLSL", "psnr", "reinhard", "srgb_decode", "srgb_encode", "to_srgb8"]


def srgb_decode(c: np.ndarray) -> np.ndarray:
    """sRGB-encoded values (uint8, or floats in [0, 1]) to linear float64."""
    a = np.asarray(c)
    x = a / 255.0 if a.dtype == np.uint8 else np.asarray(a, dtype=np.float64)
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """Linear values to sRGB-encoded floats in [0, 1] (clamped)."""
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    with np.errstate(divide="ignore", under="ignore"):
        hi = 1.055 * np.power(np.maximum(x, 0.0031308), 1.0 / 2.4) - 0.055
    return np.where(x <= 0.0031308, 12.92 * x, hi)


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear values to 8-bit sRGB (round to nearest)."""
    return np.rint(srgb_encode(linear) * 255.0).astype(np.uint8)


def reinhard(linear: np.ndarray) -> np.ndarray:
    """Reinhard's global tone map ``c / (1 + c)`` per channel (HDR to [0, 1))."""
    x = np.maximum(np.asarray(linear, dtype=np.float64), 0.0)
    return x / (1.0 + x)


def psnr(a: np.ndarray, b: np.ndarray, peak: float = 255.0) -> float:
    """Peak signal-to-noise ratio in dB of two images of the same shape (inf if equal)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise RendererInputError(f"images differ in shape: {a.shape} and {b.shape}")
    mse = float(np.mean((a - b) ** 2))
    if mse == 0.0:
        return float("inf")
    return 10.0 * float(np.log10(peak * peak / mse))


SRGB_GLSL = """
vec3 srgb_decode(vec3 c) {
    c = clamp(c, 0.0, 1.0);
    return mix(pow((c + 0.055) / 1.055, vec3(2.4)), c / 12.92,
               vec3(lessThanEqual(c, vec3(0.04045))));
}
vec3 srgb_encode(vec3 l) {
    l = clamp(l, 0.0, 1.0);
    return mix(1.055 * pow(max(l, vec3(0.0031308)), vec3(1.0 / 2.4)) - 0.055, 12.92 * l,
               vec3(lessThanEqual(l, vec3(0.0031308))));
}
"""
