"""What the HPO renderer writes: observer views, quilts, module PNGs and light-field files."""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

from renderer_sim.images import read_png
from renderer_sim.lightfield import LightField, LightFieldGeometry
from renderer_sim.mixed_reality import HPODisplay, get_display, outputs
from renderer_sim.mixed_reality.outputs import (
    LIGHTFIELD_FORMAT,
    load_lightfield,
    observer_view,
    quilt,
    quilt_name,
    save_lightfield,
    write_module_images,
)

TINY = HPODisplay("tiny", 4, 10, 6, screen_w_m=0.2, screen_h_m=0.15, module_z_m=0.3,
                  module_span_m=0.2, observer_d_m=1.0, diffusion_deg=3.0)


def _labelled_modules(d: HPODisplay) -> np.ndarray:
    """Module k filled with value k in red; green = column, blue = row (mod 256)."""
    imgs = np.empty((d.n_modules, d.module_h, d.module_w, 3), dtype=np.uint8)
    imgs[..., 0] = np.arange(d.n_modules, dtype=np.uint8)[:, None, None]
    imgs[..., 1] = (np.arange(d.module_w) % 256).astype(np.uint8)[None, None, :]
    imgs[..., 2] = (np.arange(d.module_h) % 256).astype(np.uint8)[None, :, None]
    return imgs


# ---------------------------------------------------------------------------- observer view
@pytest.mark.parametrize("eye_x", [0.0, 0.13, -0.37, 0.8, -1.1])
def test_observer_view_shows_the_module_seen_in_each_column(eye_x):
    d = get_display("small")
    imgs = _labelled_modules(d)
    view = observer_view(d, imgs, eye_x, background=(200, 201, 202))
    assert view.shape == (240, 320, 3) and view.dtype == np.uint8
    k, seen = d.eye_view(eye_x)
    assert seen.any()
    cols = np.arange(d.module_w)
    assert np.array_equal(view[0, seen, 0], k[seen])  # the right module ...
    assert np.array_equal(view[5, seen, 1], cols[seen] % 256)  # ... its own column ...
    assert np.array_equal(view[:, seen, 2], np.broadcast_to(  # ... rows straight through
        np.arange(d.module_h)[:, None], (d.module_h, int(seen.sum()))))
    assert (view[:, ~seen] == (200, 201, 202)).all()
    # a sequence of images gives the same view
    assert np.array_equal(observer_view(d, list(imgs), eye_x, background=(200, 201, 202)),
                          view)


def test_observer_view_background_where_nothing_is_seen():
    d = get_display("small")
    imgs = _labelled_modules(d)
    _k, seen = d.eye_view(-1.1)
    assert seen.any() and not seen.all()  # the edge of the viewing zone: partly seen
    assert (observer_view(d, imgs, 5.0, background=9) == 9).all()  # outside every ray
    assert (observer_view(d, imgs, 5.0) == 0).all()


@pytest.mark.parametrize(("images", "match"), [
    (np.zeros((3, 6, 10, 3), dtype=np.uint8), r"must be \(4, 6, 10, 3\)"),
    (np.zeros((4, 6, 10, 3), dtype=np.float32), r"must be uint8"),
    ([np.zeros((6, 10, 3), dtype=np.uint8)] * 3, r"4 modules, got 3"),
    ([np.zeros((6, 10, 3), dtype=np.uint8)] * 3 + [np.zeros((6, 9, 3), dtype=np.uint8)],
     r"module image 3 must be uint8 \(6, 10, 3\), got uint8 \(6, 9, 3\)"),
])
def test_observer_view_validates_the_images(images, match):
    with pytest.raises(ValueError, match=match):
        observer_view(TINY, images, 0.0)


@pytest.mark.parametrize("bg", [-1, 256, 1.5, (1, 2), "red"])
def test_observer_view_validates_the_background(bg):
    with pytest.raises(ValueError, match="background"):
        observer_view(TINY, _labelled_modules(TINY), 0.0, background=bg)


# ---------------------------------------------------------------------------- quilt
def test_quilt_places_view_0_bottom_left_then_right_then_up():
    h, w, cols, rows = 3, 4, 5, 9
    views = np.empty((cols * rows, h, w, 3), dtype=np.uint8)
    views[:] = np.arange(1, cols * rows + 1, dtype=np.uint8)[:, None, None, None]
    q = quilt(views, cols, rows)
    assert q.shape == (rows * h, cols * w, 3)

    def tile(tc, tr):  # tile column, tile row counted from the bottom
        top = (rows - 1 - tr) * h
        return q[top:top + h, tc * w:(tc + 1) * w]

    assert (tile(0, 0) == 1).all()  # view 0: bottom-left
    assert (q[-h:, :w] == 1).all()
    assert (tile(1, 0) == 2).all()  # view 1 to its right
    assert (tile(0, 1) == cols + 1).all()  # view cols on the row above
    assert (tile(cols - 1, rows - 1) == cols * rows).all()  # the last view: top-right
    assert (q[:h, -w:] == cols * rows).all()
    for i in range(cols * rows):
        assert (tile(i % cols, i // cols) == i + 1).all()


def test_quilt_fewer_views_leave_black_tiles_and_errors():
    views = [np.full((2, 3, 3), 7, dtype=np.uint8) for _ in range(4)]
    q = quilt(views, 3, 2)
    assert q.shape == (4, 9, 3)
    assert (q[2:] == 7).all()  # bottom row: views 0..2
    assert (q[:2, :3] == 7).all() and not q[:2, 3:].any()  # view 3, then two black tiles
    with pytest.raises(ValueError, match=r"7 views do not fit a 3x2 quilt \(6 tiles\)"):
        quilt(views + views[:3], 3, 2)
    with pytest.raises(ValueError, match="at least one view"):
        quilt([], 3, 2)
    with pytest.raises(ValueError, match="cols must be an integer >= 1"):
        quilt(views, 0, 2)
    with pytest.raises(ValueError, match=r"view 2 must be uint8 \(2, 3, 3\) like view 0"):
        quilt([views[0], views[1], np.zeros((2, 4, 3), dtype=np.uint8)], 3, 2)
    with pytest.raises(ValueError, match=r"view 1 must be uint8"):
        quilt([views[0], views[1].astype(np.float32)], 3, 2)


def test_quilt_name():
    assert quilt_name("scene", 5, 9, 0.75) == "scene_qs5x9a0.75.png"
    assert quilt_name("hpo", 8, 6, 16 / 9) == "hpo_qs8x6a1.778.png"
    assert quilt_name("x", 1, 1, 1) == "x_qs1x1a1.png"
    with pytest.raises(ValueError, match="aspect"):
        quilt_name("x", 5, 9, 0)
    with pytest.raises(ValueError, match="stem"):
        quilt_name("a/b", 5, 9, 1.0)
    with pytest.raises(ValueError, match="rows"):
        quilt_name("x", 5, 0, 1.0)


# ---------------------------------------------------------------------------- module images
def _files(folder):
    return sorted(p.name for p in folder.iterdir())


def test_write_module_images_round_trip_and_manifest(tmp_path):
    imgs = _labelled_modules(TINY)
    imgs[..., 1] += np.arange(TINY.n_modules, dtype=np.uint8)[:, None, None] * 40
    out = tmp_path / "deep" / "out"
    paths = write_module_images(out, imgs, display=TINY,
                                extra={"scene": "spheres", "ms": np.float64(1.5),
                                       "counts": np.arange(3)})
    names = [f"module_{k:03d}.png" for k in range(4)]
    assert [p.name for p in paths] == names and all(p.parent == out for p in paths)
    assert _files(out) == sorted([*names, "manifest.json"])  # no temp files left
    for k, p in enumerate(paths):
        assert np.array_equal(read_png(p), imgs[k])
    man = json.loads((out / "manifest.json").read_text())
    assert man["format"] == "latency-lab.module-images" and man["version"] == 1
    assert man["n_modules"] == 4 and man["files"] == names
    assert man["display"] == dataclasses.asdict(TINY)
    assert man["extra"] == {"scene": "spheres", "ms": 1.5, "counts": [0, 1, 2]}
    assert HPODisplay(**man["display"]) == TINY
    # files are created with the usual mode, not mkstemp's private 0600
    umask = os.umask(0o022)
    os.umask(umask)
    assert (paths[0].stat().st_mode & 0o777) == 0o666 & ~umask
    # grey frames from a sequence, without a display
    grey = [np.full((2, 3), k, dtype=np.uint8) for k in range(2)]
    p2 = write_module_images(tmp_path / "grey", grey)
    assert np.array_equal(read_png(p2[1]), grey[1])
    assert json.loads((tmp_path / "grey" / "manifest.json").read_text())["display"] is None


@pytest.mark.parametrize(("images", "kwargs", "match"), [
    (np.zeros((3, 6, 10, 3), dtype=np.uint8), {"display": TINY}, "4 modules, got 3 images"),
    (np.zeros((4, 6, 9, 3), dtype=np.uint8), {"display": TINY}, r"module image 0 is \(6, 9\)"),
    (np.zeros((4, 6, 10, 3), dtype=np.uint8), {"extra": {"f": object()}}, "cannot be written"),
    (np.zeros((4, 6, 10, 3), dtype=np.uint8), {"extra": [1]}, "extra must be a dict"),
    (np.zeros((4, 6, 10, 3), dtype=np.float32), {}, "frame must be uint8"),
    (np.zeros((0, 6, 10, 3), dtype=np.uint8), {}, "no module images"),
])
def test_write_module_images_validates_before_writing(tmp_path, images, kwargs, match):
    with pytest.raises(ValueError, match=match):
        write_module_images(tmp_path / "out", images, **kwargs)
    assert not (tmp_path / "out").exists()


def test_a_failed_write_leaves_the_old_file_and_no_temp_file(tmp_path, monkeypatch):
    imgs = _labelled_modules(TINY)
    paths = write_module_images(tmp_path, imgs, display=TINY)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def crash(src, dst):
        raise OSError("disk on fire")

    monkeypatch.setattr(outputs.os, "replace", crash)
    with pytest.raises(OSError, match="disk on fire"):
        write_module_images(tmp_path, 255 - imgs, display=TINY)
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    assert np.array_equal(read_png(paths[0]), imgs[0])

    def half(f):  # the writer dies half way through a file
        f.write(b"\x89PNG")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        outputs.write_atomic(tmp_path / "module_000.png", half)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


# ---------------------------------------------------------------------------- light fields
def _lf_data(n=5, h=4, w=6, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (n, h, w, 3)).astype(np.uint8)


@pytest.mark.parametrize("x0", [None, -0.01])
def test_lightfield_round_trip(tmp_path, x0):
    data = _lf_data()
    geo = LightFieldGeometry(n_views=5, width_px=6, height_px=4, pixel_pitch_m=0.001,
                             capture_z_m=0.7, camera_spacing_m=0.004, capture_x0_m=x0,
                             screen_x_m=0.01, screen_y_m=-0.02)
    npy = save_lightfield(tmp_path / "lf", data, geo)
    assert npy == tmp_path / "lf" / "lightfield.npy"
    assert _files(tmp_path / "lf") == ["lightfield.json", "lightfield.npy"]
    side = json.loads((tmp_path / "lf" / "lightfield.json").read_text())
    assert side["format"] == LIGHTFIELD_FORMAT and side["version"] == 1
    assert {k: v for k, v in side.items() if k not in ("format", "version")} == \
        dataclasses.asdict(geo)
    assert np.array_equal(np.load(npy, allow_pickle=False), data)
    for where in (tmp_path / "lf", npy, tmp_path / "lf" / "lightfield.json"):
        lf = load_lightfield(where)
        assert isinstance(lf, LightField) and lf.geometry == geo
        assert np.array_equal(lf.data, data) and lf.is_color
    assert load_lightfield(npy, mmap=False).data.flags.writeable
    # a LightField's own data and geometry round-trip too (numpy ints in the geometry)
    lf0 = LightField(data[:, :, :, 0].copy(),
                     LightFieldGeometry(n_views=np.int64(5), width_px=6, height_px=4))
    back = load_lightfield(save_lightfield(tmp_path / "grey", lf0.data, lf0.geometry))
    assert back.geometry == lf0.geometry and np.array_equal(back.data, lf0.data)


def test_save_lightfield_validates(tmp_path):
    geo = LightFieldGeometry(n_views=5, width_px=6, height_px=4)
    with pytest.raises(ValueError, match="does not match its geometry"):
        save_lightfield(tmp_path, _lf_data(n=6), geo)
    with pytest.raises(ValueError, match="uint8"):
        save_lightfield(tmp_path, _lf_data().astype(np.float32), geo)
    with pytest.raises(ValueError, match="LightFieldGeometry"):
        save_lightfield(tmp_path, _lf_data(), dataclasses.asdict(geo))
    assert not list(tmp_path.iterdir())


def _edit(doc, **changes):
    doc = dict(doc)
    for k, v in changes.items():
        if v is ...:
            del doc[k]
        else:
            doc[k] = v
    return json.dumps(doc)


_SIDE_CASES = {
    "not json": (lambda d: "{nope", r"not valid JSON"),
    "not object": (lambda d: "[1, 2]", r"must be a JSON object, got list"),
    "format": (lambda d: _edit(d, format="other"), r"field 'format' is 'other'"),
    "no format": (lambda d: _edit(d, format=...), r"field 'format' is None"),
    "version": (lambda d: _edit(d, version=2), r"field 'version' is 2"),
    "missing": (lambda d: _edit(d, camera_spacing_m=...), r"missing field 'camera_spacing_m'"),
    "missing x0": (lambda d: _edit(d, capture_x0_m=...), r"missing field 'capture_x0_m'"),
    "str int": (lambda d: _edit(d, n_views="5"), r"field 'n_views' must be an integer"),
    "float int": (lambda d: _edit(d, width_px=6.0), r"field 'width_px' must be an integer"),
    "bool": (lambda d: _edit(d, pixel_pitch_m=True), r"field 'pixel_pitch_m' must be a number"),
    "null": (lambda d: _edit(d, capture_z_m=None), r"field 'capture_z_m' must be a number"),
    "invalid": (lambda d: _edit(d, pixel_pitch_m=-1.0), r"pixel_pitch_m must be finite and > 0"),
    "mismatch": (lambda d: _edit(d, n_views=6), r"n_views, height_px, width_px = 6, 4, 6 do "
                                                r"not match"),
}


@pytest.mark.parametrize("case", sorted(_SIDE_CASES))
def test_bad_sidecars_are_value_errors_naming_file_and_field(tmp_path, case):
    geo = LightFieldGeometry(n_views=5, width_px=6, height_px=4)
    npy = save_lightfield(tmp_path, _lf_data(), geo)
    side = tmp_path / "lightfield.json"
    make, match = _SIDE_CASES[case]
    side.write_text(make(json.loads(side.read_text())))
    with pytest.raises(ValueError, match=match) as e:
        load_lightfield(npy)
    assert str(e.value).startswith(f"{side}:")


def test_missing_files(tmp_path):
    geo = LightFieldGeometry(n_views=5, width_px=6, height_px=4)
    npy = save_lightfield(tmp_path, _lf_data(), geo)
    (tmp_path / "lightfield.json").unlink()
    with pytest.raises(ValueError, match=r"lightfield.json: missing light-field sidecar"):
        load_lightfield(tmp_path)
    npy.unlink()
    with pytest.raises(FileNotFoundError, match=r"lightfield\.npy: no such light-field file"):
        load_lightfield(tmp_path)
