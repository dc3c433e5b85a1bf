"""HDR light-probe cube maps: GL's face layout, sampling, the procedural probes and files."""

from __future__ import annotations

import ctypes
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim._errors import MissingDependencyError
from renderer_sim.mixed_reality.environment import (
    PROBES,
    direction_to_face,
    equirect_to_cube,
    face_directions,
    face_to_direction,
    get_probe,
    load_probe,
    probe_radiance,
    procedural_probe,
    sample_cube,
    save_probe,
)
from renderer_sim.mixed_reality.gl import GLUnavailable, create_context

coord = st.floats(-1, 1, allow_nan=False, allow_infinity=False)
# exact axis ties (face edges and corners) and directions a hair away from them
ties = st.sampled_from([(1, 1, 0), (1, -1, 0), (-1, 1, 0), (0, 1, 1), (0, -1, -1), (1, 0, 1),
                        (-1, 0, -1), (1, 1, 1), (-1, -1, -1), (1, -1, 1), (0, 0, 1), (0, 0, -1),
                        (0, 1, 0), (0, -1, 0), (1, 0, 0), (-1, 0, 0),
                        (1, 1 - 1e-12, 0.3), (1 - 1e-12, 1, 0.3), (0.2, 1, 1 - 1e-15),
                        (-0.5, -1e-300, -0.5)])


@settings(max_examples=300)
@given(d=st.one_of(st.tuples(coord, coord, coord), ties),
       scale=st.sampled_from([1.0, 1e-3, 7.0]))
def test_direction_to_face_round_trips(d, scale):
    with np.errstate(under="ignore"):  # the test's own arithmetic on subnormal components
        d = np.array(d, dtype=np.float64) * scale
        n = np.linalg.norm(d)
        unit = d / n if n > 0 else d
    if n < 1e-6:
        return
    f, s, t = direction_to_face(d)
    assert f.shape == () and 0 <= f <= 5 and 0 <= s <= 1 and 0 <= t <= 1
    back = face_to_direction(f, s, t)
    with np.errstate(under="ignore"):  # allclose's own products underflow for tiny values
        assert np.allclose(back, unit, atol=1e-12)
    # the face is the major axis, with its sign
    axis = int(f) // 2
    assert abs(d[axis]) == np.abs(d).max()
    assert (d[axis] >= 0) == (int(f) % 2 == 0)


def test_tie_rule_prefers_x_then_y():
    dirs = np.array([[1, 1, 0], [1, 1, 1], [-1, 1, 1], [0, 1, 1], [0, -1, 1], [0, 0.5, -1],
                     [1, -1, -1]], dtype=np.float64)
    f, s, t = direction_to_face(dirs)
    assert f.tolist() == [0, 0, 1, 2, 3, 5, 0]
    # +X at (1, 1, 0): sc = -z = 0, tc = -y = -1 -> the top row edge t = 0, s in the middle
    assert (s[0], t[0]) == (0.5, 0.0)


def test_face_table_matches_the_gl_spec():
    # one direction per face, off the centre, so that each of sc and tc is exercised
    d = np.array([[2.0, 0.5, 1.0], [-2.0, 0.5, 1.0], [0.5, 2.0, 1.0], [0.5, -2.0, 1.0],
                  [0.5, 1.0, 2.0], [0.5, 1.0, -2.0]])
    f, s, t = direction_to_face(d)
    sc_tc = [(-1.0, -0.5), (1.0, -0.5), (0.5, 1.0), (0.5, -1.0), (0.5, -1.0), (-0.5, -1.0)]
    assert f.tolist() == [0, 1, 2, 3, 4, 5]
    for k, (sc, tc) in enumerate(sc_tc):
        assert s[k] == pytest.approx((sc / 2 + 1) / 2)
        assert t[k] == pytest.approx((tc / 2 + 1) / 2)


@pytest.mark.parametrize("n", [1, 3, 16])
def test_face_directions_are_the_texel_centres(n):
    d = face_directions(n)
    assert d.shape == (6, n, n, 3)
    assert np.allclose(np.linalg.norm(d, axis=-1), 1.0)
    f, s, t = direction_to_face(d)
    c = (np.arange(n) + 0.5) / n
    assert (f == np.arange(6)[:, None, None]).all()
    assert np.allclose(s, c[None, None, :]) and np.allclose(t, c[None, :, None])


def test_sample_cube_is_exact_at_texel_centres_and_bilinear_between():
    rng = np.random.default_rng(3)
    n = 5
    faces = rng.random((6, n, n, 3)).astype(np.float32)
    assert np.allclose(sample_cube(faces, face_directions(n)), faces, atol=1e-6)
    # halfway between texels (1, 2) and (2, 2) of face -Y, and at the centre of a 2x2 block
    mid = face_to_direction(3, 2.0 / n, 2.5 / n)
    assert np.allclose(sample_cube(faces, mid), 0.5 * (faces[3, 2, 1] + faces[3, 2, 2]))
    quad = face_to_direction(4, 3.0 / n, 1.0 / n)
    assert np.allclose(sample_cube(faces, quad), faces[4, 0:2, 2:4].mean(axis=(0, 1)))
    # within half a texel of the edge: clamped to the edge texel, never the next face
    edge = face_to_direction(0, 0.1 / n, 0.02 / n)
    assert np.allclose(sample_cube(faces, edge), faces[0, 0, 0])
    assert sample_cube(faces, np.zeros((2, 7, 3))).shape == (2, 7, 3)


@pytest.mark.parametrize("name", PROBES)
def test_probes_are_finite_positive_hdr_and_smooth(name):
    cube = procedural_probe(name, 64)
    assert cube.shape == (6, 64, 64, 3) and cube.dtype == np.float32
    assert np.isfinite(cube).all() and cube.min() > 0
    assert cube.max() > 5  # a light or a sun far brighter than 1
    assert np.median(cube) < 1  # the rest of the room or sky is dim
    # low-frequency: neighbouring texels differ by a small part of the peak, and a bilinear
    # lookup of the 64^2 cube is close to the analytic radiance almost everywhere
    step = max(np.abs(np.diff(cube, axis=1)).max(), np.abs(np.diff(cube, axis=2)).max())
    assert step < 0.25 * cube.max()
    dirs = np.random.default_rng(0).normal(size=(4000, 3))
    exact = probe_radiance(name, dirs)
    rel = np.abs(sample_cube(cube, dirs) - exact) / exact
    assert np.median(rel) < 1e-3 and np.quantile(rel, 0.95) < 0.02


def test_probe_features():
    up, down = probe_radiance("studio", np.array([[0, 1, 0], [0, -1, 0]], dtype=float))
    wall = probe_radiance("studio", np.array([1.0, 0.2, 0.0]))
    assert 6 < up.mean() < 10 and 0.05 < down.mean() < 0.15 and 0.2 < wall.mean() < 0.45
    assert wall[0] > wall[2]  # warm
    sun = np.array([0.4, 0.7, 0.6]) / np.linalg.norm([0.4, 0.7, 0.6])
    s = probe_radiance("sky", np.stack([sun, [0, 1, 0], [0, -1, 0.2]]))
    assert 25 < s[0].mean() < 35
    assert s[1, 2] > s[1, 0]  # the zenith is blue
    assert 0.08 < s[2].mean() < 0.25 and s[2, 0] > s[2, 2]  # brownish ground
    # the sun is a smooth lobe a few degrees wide, not a hard-edged disc
    perp = np.cross(sun, [0.0, 1.0, 0.0])
    perp /= np.linalg.norm(perp)
    a = np.radians(np.arange(0.0, 30.0, 0.5))[:, None]
    lum = probe_radiance("sky", np.cos(a) * sun + np.sin(a) * perp).mean(axis=-1)
    assert (np.diff(lum) < 0).all()
    assert np.abs(np.diff(lum)).max() < 0.1 * lum[0]  # at most 10 % of the peak per 0.5°
    half = np.degrees(a[np.argmax(lum < lum[0] / 2), 0])
    assert 2 <= half <= 8  # half width at half maximum
    with pytest.raises(ValueError, match="studio, sky"):
        probe_radiance("moon", np.array([0.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match="non-zero"):
        probe_radiance("sky", np.zeros(3))


def test_save_and_load_round_trip(tmp_path):
    cube = procedural_probe("sky", 8)
    p = tmp_path / "probe.npy"
    save_probe(p, cube)
    back = load_probe(p)
    assert back.dtype == np.float32 and np.array_equal(back, cube)
    np.save(tmp_path / "f64.npy", cube.astype(np.float64))
    assert np.array_equal(load_probe(tmp_path / "f64.npy"), cube)
    assert np.array_equal(get_probe(str(p)), cube)
    assert np.array_equal(get_probe("studio", 4), procedural_probe("studio", 4))


@pytest.mark.parametrize(("arr", "what"), [
    (np.zeros((6, 4, 5, 3), np.float32), "shape"),
    (np.zeros((5, 4, 4, 3), np.float32), "shape"),
    (np.zeros((6, 4, 4, 3), np.int32), "float32 or float64"),
    (np.full((6, 4, 4, 3), np.nan, np.float32), "non-finite"),
    (np.full((6, 4, 4, 3), -1.0, np.float32), "negative"),
])
def test_bad_npy_files_are_named(tmp_path, arr, what):
    p = tmp_path / "bad_probe.npy"
    np.save(p, arr)
    with pytest.raises(ValueError, match=what) as e:
        load_probe(p)
    assert str(p) in str(e.value)


def test_missing_and_unknown_files_are_named(tmp_path):
    p = tmp_path / "nowhere.npy"
    with pytest.raises(FileNotFoundError, match=r"nowhere\.npy"):
        load_probe(p)
    with pytest.raises(FileNotFoundError, match=r"'forest'.*studio, sky"):
        get_probe("forest")
    junk = tmp_path / "junk.npy"
    junk.write_bytes(b"not numpy")
    with pytest.raises(ValueError, match=r"junk\.npy"):
        load_probe(junk)
    odd = tmp_path / "probe.png"
    odd.write_bytes(b"")
    with pytest.raises(ValueError, match=r"probe\.png.*format"):
        load_probe(odd)


def _write_pfm(path, img):
    """A colour PFM, little-endian, rows bottom to top."""
    h, w = img.shape[:2]
    data = np.ascontiguousarray(img[::-1], dtype="<f4").tobytes()
    path.write_bytes(f"PF\n{w} {h}\n-1.0\n".encode() + data)


def test_equirect_pfm_is_resampled_with_the_documented_convention(tmp_path):
    h, w = 32, 64
    rows = (np.arange(h) + 0.5) / h
    cols = (np.arange(w) + 0.5) / w
    # colour channels encode (u, v) smoothly: red = v (0 up), green = cos of the azimuth
    img = np.zeros((h, w, 3), np.float32)
    img[..., 0] = rows[:, None]
    img[..., 1] = 1.5 + np.cos(2 * np.pi * cols)[None, :]
    img[..., 2] = 0.25
    p = tmp_path / "env.pfm"
    _write_pfm(p, img)
    cube = load_probe(p, size=16)
    assert cube.shape == (6, 16, 16, 3)
    d = face_directions(16)
    v = np.arccos(d[..., 1]) / np.pi
    u = 0.5 + np.arctan2(d[..., 0], -d[..., 2]) / (2 * np.pi)
    # v: linear in the image, so bilinear is exact away from the poles' half rows
    inner = (v > 1 / h) & (v < 1 - 1 / h)
    assert np.allclose(cube[..., 0][inner], v[inner], atol=1e-5)
    assert np.allclose(cube[..., 1], 1.5 + np.cos(2 * np.pi * u), atol=0.01)
    assert np.allclose(cube[..., 2], 0.25)
    # -z is the image centre (u = 1/2, cos = -1), +y the top row
    assert np.allclose(cube[5, 7:9, 7:9, 1], 0.5, atol=0.01)
    assert cube[2, 8, 8, 0] < 0.05


def test_hdr_through_imageio_and_its_errors(tmp_path, monkeypatch):
    p = tmp_path / "env.hdr"
    p.write_bytes(b"#?RADIANCE\n")
    flat = np.full((8, 16, 3), 2.0, np.float32)

    class FakeV3:
        @staticmethod
        def imread(path, **kw):  # plugin="opencv", flags=cv2.IMREAD_UNCHANGED
            assert str(path) == str(p)
            return flat

    class Fake:
        v3 = FakeV3

    monkeypatch.setitem(sys.modules, "imageio", Fake)
    monkeypatch.setitem(sys.modules, "imageio.v3", FakeV3)
    assert np.allclose(load_probe(p, size=4), 2.0)
    flat[0, 0, 0] = -3.0
    with pytest.raises(ValueError, match=r"env\.hdr.*negative"):
        load_probe(p, size=4)
    monkeypatch.setitem(sys.modules, "imageio", None)
    monkeypatch.setitem(sys.modules, "imageio.v3", None)
    with pytest.raises(MissingDependencyError,
                       match=r"env\.hdr.*pip install 'latency-lab\[probes\]'"):
        load_probe(p)


def test_equirect_to_cube_rejects_bad_images():
    with pytest.raises(ValueError, match="equirectangular"):
        equirect_to_cube(np.zeros((4, 4, 5)))


_VS = """
#version 330
in vec2 pos;
void main() { gl_Position = vec4(pos, 0.0, 1.0); }
"""

_FS = """
#version 330
uniform samplerCube cube;
uniform sampler2D dirs;
out vec4 colour;
void main() {
    vec3 d = texelFetch(dirs, ivec2(gl_FragCoord.xy), 0).rgb;
    colour = vec4(texture(cube, d).rgb, 1.0);
}
"""


def _gl_lookup(ctx, faces, dirs):
    import moderngl

    h, w = dirs.shape[:2]
    n = faces.shape[1]
    cube = ctx.texture_cube((n, n), 3, faces.tobytes(), dtype="f4")
    cube.filter = (moderngl.LINEAR, moderngl.LINEAR)
    dtex = ctx.texture((w, h), 3, dirs.astype("f4").tobytes(), dtype="f4")
    prog = ctx.program(vertex_shader=_VS, fragment_shader=_FS)
    prog["cube"] = 0
    prog["dirs"] = 1
    quad = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype="f4").tobytes())
    vao = ctx.vertex_array(prog, [(quad, "2f", "pos")])
    out = ctx.texture((w, h), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[out])
    fbo.use()
    fbo.viewport = (0, 0, w, h)
    cube.use(0)
    dtex.use(1)
    vao.render(moderngl.TRIANGLE_STRIP)
    img = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype="f4").reshape(h, w, 4)
    ctx.detect_framebuffer(0).use()  # moderngl re-binds the current one after making one
    for obj in (vao, quad, prog, fbo, out, dtex, cube):
        obj.release()
    return img[..., :3].astype(np.float64)  # row y is dirs' row y: both bottom-up alike


def _gl_lib():
    """libOpenGL (glvnd), to switch seamless cube maps off on the current context."""
    for name in ("libOpenGL.so.0", "libGL.so.1"):
        try:
            lib = ctypes.CDLL(name)
        except OSError:
            continue
        lib.glIsEnabled.restype = ctypes.c_ubyte
        return lib
    return None


def test_gl_cube_lookup_matches_sample_cube():
    try:
        ctx = create_context()
    except GLUnavailable as e:
        pytest.skip(str(e))
    try:
        rng = np.random.default_rng(11)
        n = 8  # big texels, so that the bilinear weights matter
        faces = rng.random((6, n, n, 3)).astype(np.float32)
        dirs = rng.normal(size=(64, 64, 3))
        dirs[0, :6] = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
        ref = sample_cube(faces, dirs)
        _, s, t = direction_to_face(dirs)
        margin = np.minimum(np.minimum(s, 1 - s), np.minimum(t, 1 - t)) * n
        inner = margin > 0.5 + 1e-3  # more than half a texel from the face's edge
        assert inner.sum() > 3000
        gl = _gl_lookup(ctx, faces, dirs)
        assert np.abs(gl - ref)[inner].max() < 1e-3
        # Within half a texel of an edge they differ: moderngl enables
        # GL_TEXTURE_CUBE_MAP_SEAMLESS on every context, so GL blends in the neighbouring
        # face's texels there, where sample_cube (like GL without seamless filtering)
        # clamps to the selected face's edge texels.
        assert np.abs(gl - ref)[~inner].max() > 0.05
        lib = _gl_lib()
        if lib is None or not lib.glIsEnabled(0x884F):  # GL_TEXTURE_CUBE_MAP_SEAMLESS
            pytest.skip("cannot switch seamless cube maps off through libOpenGL here")
        lib.glDisable(0x884F)
        assert not lib.glIsEnabled(0x884F)
        gl = _gl_lookup(ctx, faces, dirs)  # non-seamless: the same at the edges too
        assert np.abs(gl - ref).max() < 1e-3
    finally:
        err = ctx.error
        ctx.release()
    assert err == "GL_NO_ERROR"
