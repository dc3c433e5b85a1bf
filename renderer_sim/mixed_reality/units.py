"""The texture-unit budget of the rasteriser's fragment shaders.

A surface program samples, each from a texture unit of its own: the ray table (``ox_tex``),
the light probe, the camera frame, the normal map, the albedo map and every shadow map (one
per directional or spot light, six per point light; without the skips every light gets
them). The units are allocated here from :func:`max_texture_units`, the GL's
``GL_MAX_TEXTURE_IMAGE_UNITS`` (the fragment shader's limit: 16 on many GPUs, 32 on
llvmpipe), instead of at fixed numbers; a scene that needs more is refused before anything
is drawn with a :class:`TextureUnitError` naming its lights and the limit.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from renderer_sim.mixed_reality.limits import ResourceLimitError

__all__ = ["TextureUnitError", "allocate_units", "max_texture_units"]

#: The fragment-shader unit count that OpenGL 3.3 guarantees, where a context does not say.
GL33_MIN_UNITS = 16


class TextureUnitError(ResourceLimitError):
    """A scene's fragment shaders would need more texture units than the GL has."""


def max_texture_units(info: Mapping[str, Any]) -> int:
    """The fragment shader's texture units, from a moderngl context's ``info``."""
    n = info.get("GL_MAX_TEXTURE_IMAGE_UNITS")
    return int(n) if isinstance(n, int) and n > 0 else GL33_MIN_UNITS


def allocate_units(needs: Sequence[tuple[str, int]], limit: int, *, scene: str,
                   lights: Sequence[Any], skip: bool) -> dict[str, int]:
    """Consecutive units from 0 for ``needs`` (``(name, count)`` in order; a count of 0 gets
    no unit): ``{name: first unit}``. Raises :class:`TextureUnitError` when they need more
    than ``limit``, naming the scene's light count, the maps, the limit and the remedy."""
    units: dict[str, int] = {}
    n = 0
    for name, count in needs:
        if count > 0:
            units[name] = n
            n += count
    if n > limit:
        maps = dict(needs).get("shadow_maps", 0)
        points = sum(1 for lt in lights if getattr(lt, "type", "") == "point")
        remedy = ("give fewer lights shadows (a point light takes 6 maps)" if skip else
                  "render with the skips (without --no-skip every light gets shadow maps) "
                  "or use fewer lights")
        raise TextureUnitError(
            f"scene {scene!r}: its {len(lights)} lights ({points} point) need {maps} shadow "
            f"maps, {n} texture units in all{'' if skip else ' with --no-skip'}; this "
            f"OpenGL's fragment shader has {limit} (GL_MAX_TEXTURE_IMAGE_UNITS); {remedy}",
            estimate=n, limit=limit, unit="texture units")
    return units
