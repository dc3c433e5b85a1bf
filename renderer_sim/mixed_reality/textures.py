r"""The one image convention of the mixed-reality renderer, and its texture-file reader.

The convention
--------------
* **Images in memory** (decoded from a file, a camera frame, a built-in map) are
  ``(H, W, C)`` arrays with row 0 at the **top** of the picture, as image files store them
  (PNG, JPEG, EXR, Radiance HDR all write the top scanline first) and as the renderer's own
  output images are.
* **Texture coordinates** are GL's and the meshes': :math:`(u, v) = (0, 0)` is the picture's
  **bottom-left** corner, :math:`u` runs right and :math:`v` up, :math:`v = 1` is the top
  row. This is OBJ's ``vt`` as written and glTF's ``TEXCOORD_0`` as trimesh loads it (it
  flips glTF's top-left origin to this one).
* **Upload**: GL puts the first row it is given at :math:`t = 0` (OpenGL 4.6, §8.5, the image
  is defined from its bottom row up), so a picture is uploaded bottom row first,
  :func:`gl_rows`; then ``texture(tex, vec2(u, v))`` reads the picture at :math:`(u, v)`.
  Every upload of a picture goes through :func:`gl_rows` (normal maps, camera frames; the
  calibration maps flip the same way).
* **Tangent-space normal maps**: :math:`x` along :math:`+u`, :math:`y` along :math:`+v` (up
  in the picture: green up, the "OpenGL" normal-map convention), :math:`z` out of the
  surface; an 8-bit texel :math:`c` holds :math:`n = 2c/255 - 1`, a float (EXR) texel
  :math:`n = 2c - 1`.
* **Camera frames**: the reflection map (:func:`~renderer_sim.mixed_reality.camera.camera_uv`)
  gives :math:`(u, v)` in the same convention, :math:`v = 0` at the frame's bottom row.
* **Light probes** are not pictures: a cube map is an array in GL's own face layout
  (:mod:`~renderer_sim.mixed_reality.environment`: ``faces[f, j, i]`` at
  :math:`t = (j + \tfrac12)/N`, table 8.19), and an equirectangular panorama is a picture,
  row 0 straight up.

File formats
------------
:func:`read_texture` reads ``.png`` (8-bit grey or RGB,
:func:`~renderer_sim.images.read_png`), ``.jpg``/``.jpeg`` (Pillow, baseline or progressive,
grey or RGB) and ``.exr`` (float, through imageio and a plugin that reads it, as light probes
are). Anything else is refused with a message that names the file and the formats.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from renderer_sim._errors import RendererFileNotFoundError, RendererInputError

__all__ = ["TEXTURE_FORMATS", "check_texture_path", "gl_rows", "read_texture"]

#: The file extensions :func:`read_texture` reads.
TEXTURE_FORMATS = (".png", ".jpg", ".jpeg", ".exr")


def gl_rows(img: np.ndarray) -> np.ndarray:
    """A picture (row 0 at the top) in the row order GL uploads (first row at t = 0, the
    bottom): C-contiguous, rows reversed."""
    return np.ascontiguousarray(np.asarray(img)[::-1])


def check_texture_path(path: str) -> None:
    """Refuse a texture file of a format :func:`read_texture` does not read (before any
    long step), naming the file and the formats."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in TEXTURE_FORMATS:
        raise RendererInputError(f"{path}: unknown texture format {ext or '(no extension)'!r}; "
                                 f"use a {', '.join(TEXTURE_FORMATS)} file")


def read_texture(path: str | os.PathLike[str], what: str = "texture") -> np.ndarray:
    """An image file as ``(H, W, 3)``, row 0 at the top: uint8 for PNG and JPEG, float32 for
    EXR. Grey images are repeated into RGB, alpha is dropped.

    Raises
    ------
    RendererFileNotFoundError
        If there is no such file.
    RendererInputError
        Naming the file: an unknown format, a file that does not decode, or an image that
        is not grey or RGB.
    MissingDependencyError
        For ``.exr`` without imageio.
    """
    p = Path(path)
    if not p.is_file():
        raise RendererFileNotFoundError(f"{p}: no such {what} file")
    check_texture_path(str(p))
    ext = p.suffix.lower()
    if ext == ".png":
        from renderer_sim.images import read_png
        try:
            img = read_png(p)
        except RendererInputError as e:
            raise RendererInputError(f"{e} (reading the {what})") from None
    elif ext in (".jpg", ".jpeg"):
        from PIL import Image, UnidentifiedImageError
        try:
            with Image.open(p) as im:
                if im.format != "JPEG":
                    raise RendererInputError(f"{p}: not a JPEG file ({im.format}); rename it "
                                             f"or convert it")
                if im.mode not in ("L", "RGB"):
                    raise RendererInputError(f"{p}: a JPEG {what} must be grey or RGB, got "
                                             f"{im.mode}")
                img = np.asarray(im)
        except (UnidentifiedImageError, OSError) as e:
            raise RendererInputError(f"{p}: not a readable JPEG {what} ({e})") from None
    else:  # .exr
        from renderer_sim.mixed_reality.environment import _read_image_imageio
        img = np.asarray(_read_image_imageio(p))
        if not np.issubdtype(img.dtype, np.floating):
            raise RendererInputError(f"{p}: an EXR {what} must hold floats, got {img.dtype}")
        if not np.all(np.isfinite(img)):
            raise RendererInputError(f"{p}: the {what} holds non-finite values (NaN or inf)")
        img = img.astype(np.float32)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or img.shape[2] not in (1, 3, 4) or 0 in img.shape:
        raise RendererInputError(f"{p}: a {what} must be a grey or RGB image, got shape "
                                 f"{img.shape}")
    img = np.repeat(img[..., :1], 3, axis=2) if img.shape[2] == 1 else img[..., :3]
    return np.ascontiguousarray(img)
