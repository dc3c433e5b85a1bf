"""The materials' textures on the GL: normal maps and albedo maps, made once per picture.

:class:`MaterialTextures` uploads every picture the same way (:func:`picture_texture`): row 0
of the picture at the top, uploaded bottom row first (:func:`~renderer_sim.mixed_reality.
textures.gl_rows`, v = 0 at the bottom as GL has it), mipmapped with trilinear filtering and
anisotropic filtering where the GL has it. Albedo maps (8-bit) are sRGB textures: the GL
decodes texels to linear light before it filters them, mipmaps included; normal maps are
linear data; float pictures (EXR) are linear. A material without a map gets a 1x1 texture
that changes nothing (a flat normal, white albedo), so every shader variant can sample.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from renderer_sim.mixed_reality.limits import check_gl_size
from renderer_sim.mixed_reality.scene import Material, normal_map_image
from renderer_sim.mixed_reality.textures import gl_rows, read_texture

if TYPE_CHECKING:
    import moderngl

__all__ = ["GL_SRGB8", "MaterialTextures", "anisotropy_of", "picture_texture"]

#: GL's 8-bit sRGB texture format (decoded to linear before filtering).
GL_SRGB8 = 0x8C41


def anisotropy_of(ctx: moderngl.Context) -> float:
    """The anisotropic filtering the GL allows (at most 16), 0 where it has none."""
    return (min(16.0, float(ctx.max_anisotropy)) if {
        "GL_EXT_texture_filter_anisotropic", "GL_ARB_texture_filter_anisotropic"}
        & set(ctx.extensions) else 0.0)


def picture_texture(ctx: moderngl.Context, img: np.ndarray, *, srgb: bool,
                    mipmaps: bool = True, anisotropy: float = 0.0) -> moderngl.Texture:
    """A picture (row 0 at the top) as a texture, uploaded bottom row first (v = 0); with
    ``mipmaps`` trilinear and (``anisotropy > 1``) anisotropic filtering, else level 0 with
    LINEAR filtering (as the reference samples). 8-bit pictures with ``srgb`` get an sRGB
    format; float pictures are linear."""
    h, w = img.shape[:2]
    if img.dtype == np.float32:
        t = ctx.texture((w, h), 3, gl_rows(img).tobytes(), dtype="f4")
    elif srgb:
        t = ctx.texture((w, h), 3, gl_rows(img).tobytes(), internal_format=GL_SRGB8)
    else:
        t = ctx.texture((w, h), 3, gl_rows(img).tobytes())
    if not mipmaps:
        t.filter = (ctx.LINEAR, ctx.LINEAR)
        return t
    t.build_mipmaps()
    t.filter = (ctx.LINEAR_MIPMAP_LINEAR, ctx.LINEAR)
    if anisotropy > 1:
        t.anisotropy = anisotropy
    return t


class MaterialTextures:
    """The normal and albedo textures of a scene's materials (module notes), cached per
    picture and mipmap setting; :meth:`release` frees them."""

    def __init__(self, ctx: moderngl.Context, base_dir: str):
        self.ctx = ctx
        self.base_dir = base_dir
        #: Anisotropic filtering for the mipmapped textures, where the GL has it (0: none).
        self.anisotropy = anisotropy_of(ctx)
        self.normal_tex: dict[str, moderngl.Texture] = {}
        self.albedo_tex: dict[str, moderngl.Texture] = {}
        self._flat_normal: moderngl.Texture | None = None
        self._white: moderngl.Texture | None = None

    def normal(self, mat: Material) -> moderngl.Texture:
        """The material's normal map (linear data), or a flat normal."""
        if mat.normal_map:
            key = f"{mat.normal_map}|{mat.mipmaps}"
            if key not in self.normal_tex:
                img = normal_map_image(mat.normal_map, self.base_dir)
                check_gl_size(f"the normal map {mat.normal_map!r}", img.shape[1],
                              img.shape[0], self.ctx.info)
                self.normal_tex[key] = picture_texture(self.ctx, img, srgb=False,
                                                       mipmaps=mat.mipmaps,
                                                       anisotropy=self.anisotropy)
            return self.normal_tex[key]
        if self._flat_normal is None:
            self._flat_normal = self.ctx.texture((1, 1), 3, bytes([128, 128, 255]))
        return self._flat_normal

    def albedo(self, mat: Material) -> moderngl.Texture:
        """The material's albedo map (sRGB, or linear float), or white."""
        if mat.albedo_map:
            key = f"{mat.albedo_map}|{mat.mipmaps}"
            if key not in self.albedo_tex:
                img = read_texture(mat.albedo_map, "albedo map")
                check_gl_size(f"the albedo map {mat.albedo_map!r}", img.shape[1],
                              img.shape[0], self.ctx.info)
                self.albedo_tex[key] = picture_texture(self.ctx, img, srgb=True,
                                                       mipmaps=mat.mipmaps,
                                                       anisotropy=self.anisotropy)
            return self.albedo_tex[key]
        if self._white is None:
            self._white = self.ctx.texture((1, 1), 3, bytes([255, 255, 255]))
        return self._white

    def release(self) -> None:
        for t in (*self.normal_tex.values(), *self.albedo_tex.values(), self._flat_normal,
                  self._white):
            if t is not None:
                t.release()
        self.normal_tex, self.albedo_tex = {}, {}
        self._flat_normal = self._white = None
