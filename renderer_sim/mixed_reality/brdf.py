r"""A material's BRDF: Blinn-Phong (the default) or Cook-Torrance, and its scene keys.

``materials.X.brdf = "blinn-phong"`` (``specular``, ``shininess``) or ``"cook-torrance"``
(``roughness``, ``metallic``)::

    [materials.gold]
    brdf = "cook-torrance"
    albedo = [1.0, 0.78, 0.34]
    roughness = 0.35        # perceptual roughness in [0.05, 1]; GGX alpha = roughness^2
    metallic = 1.0          # in [0, 1]: F0 = mix(0.04, albedo, metallic), diffuse
                            # albedo * (1 - metallic)

Cook-Torrance here is the GGX (Trowbridge-Reitz) normal distribution
:math:`D = \alpha^2 / (\pi ((n\cdot h)^2 (\alpha^2 - 1) + 1)^2)`, the *height-correlated*
Smith-GGX masking-shadowing :math:`G_2 = 1 / (1 + \Lambda(v) + \Lambda(l))`,
:math:`\Lambda = (\sqrt{1 + \alpha^2 \tan^2\theta} - 1) / 2` (Heitz 2014), and Schlick's
Fresnel :math:`F = F_0 + (1 - F_0)(1 - v\cdot h)^5`:
:math:`f_s = D G_2 F / (4 (n\cdot l)(n\cdot v))`.

A light's ``colour * intensity`` is, in this renderer, what a white Lambertian surface
facing it reflects (Blinn-Phong's diffuse term is ``albedo * n.l`` without the
:math:`1/\pi`): it is :math:`\pi` times the irradiance, so a light adds
:math:`\pi f_s (n\cdot l)` of specular radiance per unit of ``colour * intensity``.
The shader and the reference each implement these equations in their own code
(:mod:`~renderer_sim.mixed_reality.shaders`,
:mod:`~renderer_sim.mixed_reality.reference_brdf`); this module only names and checks the
keys.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from renderer_sim.mixed_reality.scene import Material, _Ctx

__all__ = ["BRDFS", "BRDF_KEYS", "MIN_ROUGHNESS", "parse_brdf"]

BRDFS = ("blinn-phong", "cook-torrance")
#: The material keys of each BRDF (besides albedo, reflectivity and the maps).
BRDF_KEYS = {"blinn-phong": ("specular", "shininess"), "cook-torrance": ("roughness", "metallic")}
#: Below this GGX's peak outgrows float32 precision in the shader.
MIN_ROUGHNESS = 0.05


def parse_brdf(c: _Ctx, m: dict[str, Any], where: str, mat: Material) -> Material:
    """``mat`` with the material table ``m``'s ``brdf``, ``roughness`` and ``metallic``;
    a key of the other BRDF is refused in one line naming it."""
    brdf = c.string(m.get("brdf", "blinn-phong"), f"{where}.brdf")
    if brdf not in BRDFS:
        raise c.err(f"{where}.brdf", f"must be 'blinn-phong' or 'cook-torrance', got {brdf!r}")
    other = BRDFS[1 - BRDFS.index(brdf)]
    for k in BRDF_KEYS[other]:
        if k in m:
            raise c.err(f"{where}.{k}", f"a {brdf} material has no {k} (it belongs to "
                                        f"brdf = {other!r}; use {' and '.join(BRDF_KEYS[brdf])})")
    mat = replace(mat, brdf=brdf)
    if "roughness" in m:
        mat = replace(mat, roughness=c.number(m["roughness"], f"{where}.roughness",
                                              lo=MIN_ROUGHNESS, hi=1.0))
    if "metallic" in m:
        mat = replace(mat, metallic=c.number(m["metallic"], f"{where}.metallic", lo=0.0,
                                             hi=1.0))
    return mat
