"""Per-module calibration warp: the maps, their files, the numpy warp and the same in GL."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from renderer_sim.mixed_reality import HPODisplay, get_display
from renderer_sim.mixed_reality.calibration import (
    CALIBRATION_FORMAT,
    Calibration,
    GLWarp,
    warp_numpy,
)
from renderer_sim.mixed_reality.gl import GLUnavailable, create_context

TINY = HPODisplay("tiny", 3, 12, 8, screen_w_m=0.2, screen_h_m=0.15, module_z_m=0.3,
                  module_span_m=0.2, observer_d_m=1.0)


def _maps(shape=(2, 4, 5), seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=shape).astype(np.float32),
            rng.normal(size=shape).astype(np.float32))


# ---------------------------------------------------------------------------- the maps
def test_the_constructor_copies_to_read_only_float32():
    dx = np.zeros((2, 4, 5))
    cal = Calibration(dx, np.ones((2, 4, 5), dtype=np.int32))
    assert cal.dx.dtype == cal.dy.dtype == np.float32
    assert (cal.n_modules, cal.height, cal.width) == (2, 4, 5) == cal.shape
    assert not cal.dx.flags.writeable and not np.shares_memory(cal.dx, dx)
    dx[0, 0, 0] = 5.0  # the caller's array stays theirs
    assert cal.dx[0, 0, 0] == 0
    with pytest.raises(ValueError, match="read-only"):
        cal.dy[0, 0, 0] = 1.0


@pytest.mark.parametrize(("dx", "dy", "match"), [
    (np.zeros((2, 4, 5)), np.zeros((2, 4, 6)), r"same shape, got \(2, 4, 5\) and \(2, 4, 6\)"),
    (np.zeros((4, 5)), np.zeros((4, 5)), r"dx must be 3-D"),
    (np.zeros((2, 4, 5)), np.zeros((2, 0, 5)), r"dy must not be empty"),
    (np.zeros((2, 4, 5)), np.full((2, 4, 5), "a"), r"dy must hold real numbers"),
    (np.zeros((2, 4, 5), dtype=bool), np.zeros((2, 4, 5)), r"dx must hold real numbers"),
    (np.zeros((2, 4, 5)), np.where(np.arange(40).reshape(2, 4, 5) == 27, np.nan, 0.0),
     r"dy is not finite at index \(1, 1, 2\): nan"),
    (np.full((2, 4, 5), np.inf), np.zeros((2, 4, 5)), r"dx is not finite at index \(0, 0, 0\)"),
    (np.full((2, 4, 5), 1e300), np.zeros((2, 4, 5)), r"dx does not fit float32 at index"),
])
def test_the_constructor_rejects_bad_maps(dx, dy, match):
    with pytest.raises(ValueError, match=match):
        Calibration(dx, dy)


def test_identity_and_check():
    d = get_display("small")
    cal = Calibration.identity(d)
    assert cal.shape == (16, 240, 320) and not cal.dx.any() and not cal.dy.any()
    cal.check(d)
    with pytest.raises(ValueError, match=r"\(3, 8, 12\).*'small' \(16, 240, 320\)"):
        Calibration.identity(TINY).check(d)


def test_synthetic_maps_are_deterministic_smooth_and_within_the_amplitude():
    d = get_display("small")
    a = Calibration.synthetic(d, seed=7, amplitude_px=2.5)
    b = Calibration.synthetic(d, seed=7, amplitude_px=2.5)
    c = Calibration.synthetic(d, seed=8, amplitude_px=2.5)
    a.check(d)
    assert np.array_equal(a.dx, b.dx) and np.array_equal(a.dy, b.dy)
    assert not np.array_equal(a.dx, c.dx)
    mag = np.hypot(a.dx.astype(np.float64), a.dy.astype(np.float64)).max(axis=(1, 2))
    assert (mag <= 2.5 + 1e-5).all() and (mag >= 0.75 * 2.5 - 1e-5).all()
    # Smooth, as a camera measures: neighbouring pixels differ by a small fraction of a pixel.
    for m in (a.dx, a.dy):
        assert np.abs(np.diff(m, axis=1)).max() < 0.05
        assert np.abs(np.diff(m, axis=2)).max() < 0.05
    # Not a mere translation: the maps vary over the image (rotation, keystone, radial).
    assert (np.ptp(a.dx, axis=(1, 2)) > 0.1).all()
    # Modules are misaligned each their own way.
    assert not np.allclose(a.dx[0], a.dx[1])
    assert not Calibration.synthetic(d, amplitude_px=0.0).dx.any()
    with pytest.raises(ValueError, match="amplitude_px"):
        Calibration.synthetic(d, amplitude_px=-1.0)
    with pytest.raises(ValueError, match="amplitude_px"):
        Calibration.synthetic(d, amplitude_px=float("nan"))


# ---------------------------------------------------------------------------- files
def test_save_load_round_trip(tmp_path):
    cal = Calibration.synthetic(TINY, seed=2)
    p = cal.save(tmp_path / "cal.npz")
    assert p == tmp_path / "cal.npz" and p.exists()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["cal.npz"]  # no temp file left
    back = Calibration.load(p)
    assert back.dx.dtype == np.float32
    assert np.array_equal(back.dx, cal.dx) and np.array_equal(back.dy, cal.dy)
    with np.load(p) as z:
        assert str(z["format"]) == CALIBRATION_FORMAT and int(z["version"]) == 1
    # a suffix-less name is written as given (no ".npz" appended)
    q = cal.save(tmp_path / "plain")
    assert q.exists() and Calibration.load(q).shape == cal.shape
    # a file with only dx and dy (e.g. from a camera pipeline), float64, is read too
    np.savez(tmp_path / "bare.npz", dx=np.zeros((1, 2, 3)), dy=np.ones((1, 2, 3)))
    assert Calibration.load(tmp_path / "bare.npz").dy.dtype == np.float32


def _write_npz(path, **arrays):
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _write_npy(path, a):
    with open(path, "wb") as f:
        np.save(f, a)


_GOOD = dict(zip(("dx", "dy"), _maps(), strict=True))
_BAD_FILES = {
    "text": (lambda p: p.write_text("dx,dy\n1,2\n"), r"not an \.npz archive"),
    "npy": (lambda p: _write_npy(p, np.zeros((1, 2, 3))), r"not an \.npz archive"),
    "truncated": (lambda p: (_write_npz(p, **_GOOD), p.write_bytes(p.read_bytes()[:60])),
                  r"corrupt calibration file"),
    "no dy": (lambda p: _write_npz(p, dx=_GOOD["dx"]), r"no 'dy' array.*it has: dx"),
    "int dtype": (lambda p: _write_npz(p, dx=np.zeros((1, 2, 3), dtype=np.int16),
                                       dy=np.zeros((1, 2, 3))),
                  r"'dx' must be floating point, got dtype int16"),
    "nan": (lambda p: _write_npz(p, dx=_GOOD["dx"],
                                 dy=np.where(np.arange(40).reshape(2, 4, 5) == 3, np.nan, 0)),
            r"dy is not finite at index \(0, 0, 3\)"),
    "shapes": (lambda p: _write_npz(p, dx=np.zeros((2, 4, 5)), dy=np.zeros((2, 5, 4))),
               r"same shape"),
    "2-D": (lambda p: _write_npz(p, dx=np.zeros((4, 5)), dy=np.zeros((4, 5))), r"3-D"),
    "pickled": (lambda p: _write_npz(p, dx=np.array([None, 1], dtype=object), dy=_GOOD["dy"]),
                r"not a valid calibration file"),
    "format": (lambda p: _write_npz(p, **_GOOD, format=np.array("something.else")),
               r"format marker"),
    "version": (lambda p: _write_npz(p, **_GOOD, format=np.array(CALIBRATION_FORMAT),
                                     version=np.array(2)), r"unsupported calibration file "
                                                           r"version"),
}


@pytest.mark.parametrize("case", sorted(_BAD_FILES))
def test_every_bad_file_is_a_value_error_naming_it(tmp_path, case):
    make, match = _BAD_FILES[case]
    p = tmp_path / f"bad_{case.replace(' ', '_')}.npz"
    make(p)
    with pytest.raises(ValueError, match=match) as e:
        Calibration.load(p)
    assert str(e.value).startswith(f"{p}:")


def test_a_missing_file_is_file_not_found_naming_it(tmp_path):
    p = tmp_path / "nope.npz"
    with pytest.raises(FileNotFoundError, match=r"nope\.npz: no such calibration file"):
        Calibration.load(p)
    with pytest.raises(ValueError, match="is a directory"):
        Calibration.load(tmp_path)


def test_a_zip_that_is_no_npz(tmp_path):
    p = tmp_path / "other.zip"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("readme.txt", "hello")
    with pytest.raises(ValueError, match=r"other.zip: no 'dx' array"):
        Calibration.load(p)


# ---------------------------------------------------------------------------- numpy warp
@pytest.mark.parametrize("shape", [(6, 7), (6, 7, 3), (6, 7, 4)])
@pytest.mark.parametrize("dtype", [np.uint8, np.float32, np.float64])
def test_the_identity_warp_is_exact(shape, dtype):
    rng = np.random.default_rng(0)
    img = (rng.integers(0, 256, shape) if dtype == np.uint8 else rng.random(shape)).astype(dtype)
    z = np.zeros(shape[:2], dtype=np.float32)
    out = warp_numpy(img, z, z)
    assert out.dtype == img.dtype and out.shape == img.shape
    assert np.array_equal(out, img)


@pytest.mark.parametrize(("a", "b"), [(3, -2), (-1, 4), (0, 1), (7, 0), (-9, 0)])
def test_an_integer_translation_shifts_exactly_with_black_entering(a, b):
    rng = np.random.default_rng(1)
    h, w = 6, 7
    img = rng.integers(1, 256, (h, w, 3)).astype(np.uint8)  # no zeros: black means outside
    out = warp_numpy(img, np.full((h, w), a), np.full((h, w), b))
    want = np.zeros_like(img)
    for r in range(h):
        for c in range(w):
            if 0 <= r + b < h and 0 <= c + a < w:
                want[r, c] = img[r + b, c + a]
    assert np.array_equal(out, want)


def test_the_border_half_texel_and_bilinear_weights():
    img = np.arange(1.0, 13.0).reshape(3, 4)
    z = np.zeros((3, 4))
    # within half a texel of the edge the edge texel shows (clamp-to-edge) ...
    assert np.array_equal(warp_numpy(img, np.full((3, 4), -0.5), z)[:, 0], img[:, 0])
    assert np.array_equal(warp_numpy(img, z, np.full((3, 4), 0.5))[2], img[2])
    # ... beyond it, black
    assert not warp_numpy(img, np.full((3, 4), -0.5001), z)[:, 0].any()
    assert not warp_numpy(img, z, np.full((3, 4), 0.5001))[2].any()
    # bilinear between texel centres
    out = warp_numpy(img, np.full((3, 4), 0.25), np.full((3, 4), 0.5))
    r, c = 0, 1
    fy = 0.5
    want = ((1 - fy) * (0.75 * img[r, c] + 0.25 * img[r, c + 1])
            + fy * (0.75 * img[r + 1, c] + 0.25 * img[r + 1, c + 1]))
    assert out[r, c] == pytest.approx(want)
    # uint8 rounds to nearest
    u8 = np.array([[0, 255]], dtype=np.uint8)
    assert warp_numpy(u8, np.array([[0.2, 0.0]]), np.zeros((1, 2)))[0, 0] == 51


@pytest.mark.parametrize(("args", "match"), [
    ((np.zeros((3, 4), dtype=np.int16), np.zeros((3, 4)), np.zeros((3, 4))), "uint8 or float"),
    ((np.zeros((3, 4)), np.zeros((3, 5)), np.zeros((3, 4))), r"dx must have the image's shape"),
    ((np.zeros((3, 4)), np.zeros((3, 4)), np.full((3, 4), np.nan)), r"dy is not finite"),
    ((np.zeros(4), np.zeros(4), np.zeros(4)), r"\(H, W\) or \(H, W, C\)"),
])
def test_warp_numpy_rejects_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        warp_numpy(*args)


# ---------------------------------------------------------------------------- GL warp
@pytest.fixture(scope="module")
def _module_ctx():
    try:
        c = create_context()
    except GLUnavailable as e:
        pytest.skip(str(e))
    yield c
    c.release()


@pytest.fixture
def ctx(_module_ctx):
    yield _module_ctx
    assert _module_ctx.error == "GL_NO_ERROR"  # checked after each test


def _gl_warp(ctx, warp, img, module):
    """Upload ``img`` (row 0 at the top) in GL row order, warp it, read it back top first."""
    h, w, _ = img.shape
    dt = "f1" if img.dtype == np.uint8 else "f4"
    src = ctx.texture((w, h), 4, np.ascontiguousarray(img[::-1]).tobytes(), dtype=dt)
    out = ctx.texture((w, h), 4, dtype=dt)
    fbo = ctx.framebuffer(color_attachments=[out])
    # The source's own sampling state is overridden by the warp's sampler (LINEAR, clamp).
    src.filter = (ctx.NEAREST, ctx.NEAREST)
    src.repeat_x = src.repeat_y = True
    try:
        warp.apply(src, module, fbo)
        raw = fbo.read(components=4, dtype=dt)
    finally:
        for o in (fbo, out, src):
            o.release()
    return np.frombuffer(raw, dtype=img.dtype).reshape(h, w, 4)[::-1]


@pytest.mark.parametrize("exact", [False, True])
def test_gl_matches_numpy_on_synthetic_maps(ctx, exact):
    d = get_display("small")
    cal = Calibration.synthetic(d, seed=5, amplitude_px=3.0)
    rng = np.random.default_rng(3)
    img8 = rng.integers(0, 256, (d.module_h, d.module_w, 4)).astype(np.uint8)
    imgf = rng.random((d.module_h, d.module_w, 4), dtype=np.float32)
    llvmpipe = "llvmpipe" in ctx.info["GL_RENDERER"].lower()
    # Hardware bilinear filters on GPUs weight with 8 fractional bits (NVIDIA): up to about
    # 2/512 of the range off for float images; llvmpipe and the exact path are fp32.
    ftol = 1e-4 if exact or llvmpipe else 4e-3
    with GLWarp(ctx, cal, exact=exact) as warp:
        for k in (0, 11):
            ref8 = warp_numpy(img8, cal.dx[k], cal.dy[k])
            gl8 = _gl_warp(ctx, warp, img8, k)
            diff = np.abs(gl8.astype(np.int16) - ref8)
            assert (diff <= 1).mean() >= 0.999, (k, diff.max())
            reff = warp_numpy(imgf, cal.dx[k], cal.dy[k])
            glf = _gl_warp(ctx, warp, imgf, k)
            assert np.abs(glf - reff).max() <= ftol
            # the black border agrees exactly: both decide "inside" on the same float32 sums
            assert np.array_equal(glf == 0, reff == 0)


@pytest.mark.parametrize("exact", [False, True])
def test_gl_identity_and_translation_are_exact(ctx, exact):
    rng = np.random.default_rng(4)
    img = rng.integers(1, 256, (TINY.module_h, TINY.module_w, 4)).astype(np.uint8)
    shape = (TINY.n_modules, TINY.module_h, TINY.module_w)
    dx = np.zeros(shape, dtype=np.float32)
    dy = np.zeros(shape, dtype=np.float32)
    dx[1], dy[1] = 3, -2
    dx[2], dy[2] = -1, 5
    cal = Calibration(dx, dy)
    with GLWarp(ctx, cal, exact=exact) as warp:
        assert np.array_equal(_gl_warp(ctx, warp, img, 0), img)
        for k in (1, 2):
            assert np.array_equal(_gl_warp(ctx, warp, img, k),
                                  warp_numpy(img, cal.dx[k], cal.dy[k]))


def test_gl_warp_checks_and_state(ctx):
    cal = Calibration.synthetic(TINY)
    warp = GLWarp(ctx, cal)
    w, h = warp.size
    assert (w, h) == (12, 8)
    src = ctx.texture((w, h), 4)
    wrong = ctx.texture((w + 1, h), 4)
    out = ctx.texture((w, h), 4)
    fbo = ctx.framebuffer(color_attachments=[out])
    wrong_fbo = ctx.framebuffer(color_attachments=[wrong])
    other = ctx.framebuffer(color_attachments=[ctx.texture((4, 4), 4)])
    try:
        assert warp.map_texture(1) is warp.map_texture(1)  # uploaded once, cached
        with pytest.raises(ValueError, match=r"source texture is \(13, 8\).*needs \(12, 8\)"):
            warp.apply(wrong, 0, fbo)
        with pytest.raises(ValueError, match=r"destination framebuffer is \(13, 8\)"):
            warp.apply(src, 0, wrong_fbo)
        with pytest.raises(ValueError, match=r"module must be an integer in \[0, 3\)"):
            warp.apply(src, 3, fbo)
        other.use()
        src.filter = (ctx.NEAREST, ctx.NEAREST)
        warp.apply(src, 0, fbo)
        assert ctx.fbo == other  # the caller's framebuffer is bound again
        assert src.filter == (ctx.NEAREST, ctx.NEAREST)  # the source's settings untouched
        warp.release()
        warp.release()  # idempotent
        with pytest.raises(RuntimeError, match="released"):
            warp.apply(src, 0, fbo)
    finally:
        for o in (fbo, wrong_fbo, other, src, wrong, out):
            o.release()
