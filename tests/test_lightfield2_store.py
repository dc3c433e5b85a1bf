"""The 2-axis light-field store: shapes, geometry, one-line errors naming the shape or file,
``row_col`` image folders, .npy files, the 1-axis embedding."""

from __future__ import annotations

import numpy as np
import pytest

from renderer_sim import RendererFileNotFoundError, RendererInputError
from renderer_sim.images import encode_png
from renderer_sim.lightfield import synthetic_lightfield
from renderer_sim.lightfield2 import LightField2, LightFieldGeometry2, synthetic_lightfield2


def _write(path, img):
    path.write_bytes(encode_png(img))


@pytest.mark.parametrize(("make", "msg"), [
    (lambda: LightField2(np.zeros((2, 4, 8, 8), np.float32)), "uint8"),
    (lambda: LightField2(np.zeros((4, 8, 8), np.uint8)), r"\(rows, cols, H, W\).*\(4, 8, 8\)"),
    (lambda: LightField2(np.zeros((2, 1, 8, 8), np.uint8)), r">= 2 views.*\(2, 1, 8, 8\)"),
    (lambda: LightField2(np.zeros((2, 3, 8, 8, 2), np.uint8)), "colour"),
    (lambda: LightField2(np.zeros((2, 3, 8, 8), np.uint8), LightFieldGeometry2(n_rows=3)),
     r"shape \(2, 3, 8, 8\) does not match.*n_rows=3"),
    (lambda: LightFieldGeometry2(n_rows=0), "n_rows must be a positive integer"),
    (lambda: LightFieldGeometry2(n_cols=1), "n_cols must be >= 2"),
    (lambda: LightFieldGeometry2(row_spacing_m=-1.0), "row_spacing_m must be finite and > 0"),
    (lambda: LightFieldGeometry2(capture_y0_m=float("nan")), "capture_y0_m must be finite"),
    (lambda: synthetic_lightfield2("cube"), "unknown 2-axis synthetic scene 'cube'"),
])
def test_bad_input_names_the_shape_or_field(make, msg):
    with pytest.raises(RendererInputError, match=msg) as e:
        make()
    assert "\n" not in str(e.value)


def test_geometry_places_the_camera_grid():
    g = LightFieldGeometry2(n_rows=3, n_cols=5, camera_spacing_m=0.02, row_spacing_m=0.01,
                            screen_y_m=0.1)
    np.testing.assert_allclose(g.camera_x_m([0, 4]), [-0.04, 0.04])
    np.testing.assert_allclose(g.camera_y_m([0, 1, 2]), [0.11, 0.10, 0.09])  # row 0 on top
    assert g.s_geometry.n_views == 5 and g.s_geometry.x0_m == pytest.approx(-0.04)


def test_the_default_store_and_the_papers_memory():
    lf = synthetic_lightfield2("planes", n_rows=4, n_cols=4, height=8, width=8)
    assert lf.data.shape == (4, 4, 8, 8) and lf.nbytes == 4 * 4 * 64
    g = LightFieldGeometry2()
    assert (g.n_rows, g.n_cols, g.height_px, g.width_px) == (32, 32, 256, 256)
    # the paper's 128 x 512 x 512 (32 MiB) holds 32 x 16 views of 256 x 256
    assert 32 * 16 * 256 * 256 == 128 * 512 * 512


def test_from_lightfield_shares_the_data_and_the_scene():
    lf = synthetic_lightfield(n_views=6, height=8, width=10)
    two = LightField2.from_lightfield(lf)
    assert two.data.shape == (1, 6, 8, 10) and np.shares_memory(two.data, lf.data)
    sg, g1 = two.geometry.s_geometry, lf.geometry
    assert (sg.x0_m, sg.camera_spacing_m, sg.n_views) == (g1.x0_m, g1.camera_spacing_m, 6)
    assert two.scene is not None
    np.testing.assert_array_equal(two.scene(2.5, 0.0, np.arange(10), 3),
                                  lf.scene(2.5, np.arange(10), 3))
    np.testing.assert_array_equal(two.row(0).data, lf.data)
    with pytest.raises(RendererInputError, match="row 1 is outside"):
        two.row(1)


def test_row_col_folder_loads_the_grid(tmp_path):
    lf = synthetic_lightfield2("planes", n_rows=3, n_cols=4, height=6, width=7)
    for r in range(3):
        for c in range(4):
            _write(tmp_path / f"{r:02d}_{c}.png", lf.data[r, c])
    (tmp_path / "notes.txt").write_text("ignored")
    got = LightField2.from_folder(tmp_path)
    np.testing.assert_array_equal(got.data, lf.data)
    assert got.name == tmp_path.name


def test_row_col_folder_errors_name_the_file(tmp_path):
    with pytest.raises(RendererFileNotFoundError, match="no such light-field folder"):
        LightField2.from_folder(tmp_path / "nope")
    with pytest.raises(RendererFileNotFoundError, match=r"no files named <row>_<col>\.png"):
        LightField2.from_folder(tmp_path)
    img = np.zeros((4, 5), np.uint8)
    for r, c in [(0, 0), (0, 1), (1, 1)]:
        _write(tmp_path / f"{r}_{c}.png", img)
    with pytest.raises(RendererInputError, match=r"2x2 view grid lacks 1_0\.png"):
        LightField2.from_folder(tmp_path)
    _write(tmp_path / "1_0.png", np.zeros((4, 6), np.uint8))
    with pytest.raises(RendererInputError, match=r"1_0\.png: view shape \(4, 6\) differs"):
        LightField2.from_folder(tmp_path)
    _write(tmp_path / "1_0.png", img)
    _write(tmp_path / "01_00.png", img)
    with pytest.raises(RendererInputError, match=r"view 1_0 is also"):
        LightField2.from_folder(tmp_path)


def test_npy_round_trip_and_errors(tmp_path):
    lf = synthetic_lightfield2("planes", n_rows=2, n_cols=3, height=4, width=5)
    p = tmp_path / "lf2.npy"
    lf.save_npy(p)
    got = LightField2.from_npy(p)
    assert isinstance(got.data, np.memmap)
    np.testing.assert_array_equal(got.data, lf.data)
    with pytest.raises(RendererFileNotFoundError, match="no such light-field file"):
        LightField2.from_npy(tmp_path / "x.npy")
    np.save(tmp_path / "flat.npy", np.zeros((3, 4, 5), np.uint8))
    with pytest.raises(RendererInputError, match=r"flat\.npy: .*\(3, 4, 5\)"):
        LightField2.from_npy(tmp_path / "flat.npy")


@pytest.mark.parametrize("name", ["renderer_sim.lightfield2", "renderer_sim.geometry2",
                                  "renderer_sim.kernels2", "renderer_sim.simulator2",
                                  "latency_lab.bench.lightfield2"])
def test_submodule_all_names_exist(name):
    import importlib

    mod = importlib.import_module(name)
    assert mod.__all__ and all(hasattr(mod, n) for n in mod.__all__)


def test_the_package_exports_the_2axis_names():
    import renderer_sim

    for n in ("LightField2", "LightFieldGeometry2", "JITRenderer2", "LineLog2",
              "synthetic_lightfield2"):
        assert n in renderer_sim.__all__ and hasattr(renderer_sim, n)
