"""``latency-lab render`` and the mixed-reality benchmarks, through the real CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import one_line_error

from latency_lab.cli import main
from latency_lab.commands.render import parse_modules
from latency_lab.errors import CLIError
from renderer_sim.display import read_png


def test_list_scenes_prints_one_name_per_line(capsys):
    assert main(["render", "--list-scenes"]) == 0
    assert capsys.readouterr().out.splitlines() == ["museum-case", "still-life", "plain"]
    assert main(["render", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--display" in out and "--out" in out and "--list-scenes" in out


def test_render_writes_module_images_views_and_a_manifest(tmp_path, capsys):
    out = tmp_path / "plain"
    assert main(["render", "plain", "--display", "small", "--out", str(out),
                 "--views=-0.05,0,0.05"]) == 0
    assert "16 module images, 3 observer views" in capsys.readouterr().out
    imgs = [read_png(out / f"module_{k:03d}.png") for k in range(16)]
    assert all(i.shape == (240, 320, 3) for i in imgs)
    assert len({i.tobytes() for i in imgs}) == 16  # every module sees the scene its own way
    man = json.loads((out / "manifest.json").read_text())
    assert man["files"][3] == "module_003.png" and man["display"]["name"] == "small"
    assert man["extra"]["scene"] == "plain" and man["extra"]["stats"]["modules_rendered"] == 16
    view = read_png(out / "view_+0.0000.png")
    assert view.shape == (240, 320, 3) and view.std() > 5


def test_render_with_the_reference(tmp_path, capsys):
    out = tmp_path / "ref"
    assert main(["render", "museum-case", "--out", str(out), "--modules", "3,12",
                 "--reference"]) == 0
    printed = capsys.readouterr().out
    assert "references (PSNR" in printed and "edge error" in printed
    man = json.loads((out / "manifest.json").read_text())
    psnrs = man["extra"]["psnr_db_vs_reference"]
    assert len(psnrs) == 2 and min(psnrs) >= 35
    edges = man["extra"]["edge_error_px_vs_reference"]
    assert len(edges) == 2 and all(0 <= e < 20 for e in edges)
    from renderer_sim.mixed_reality.colour import psnr

    got = psnr(read_png(out / "module_012.png"), read_png(out / "reference_012.png"))
    assert got == pytest.approx(psnrs[1])
    from renderer_sim.mixed_reality.imagemetrics import edge_error_px

    got = edge_error_px(read_png(out / "module_003.png"), read_png(out / "reference_003.png"))
    assert got == pytest.approx(edges[0])
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "x"), "--reference",
                                "--calibration", "synthetic"], "leave out --calibration")


def test_example_scene_file_renders(tmp_path, capsys):
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "scenes" / "gallery.toml"
    assert main(["render", str(example), "--out", str(tmp_path / "g"), "--modules", "8",
                 "--reference"]) == 0
    man = json.loads((tmp_path / "g" / "manifest.json").read_text())
    assert man["extra"]["scene"] == "gallery" and man["extra"]["psnr_db_vs_reference"][0] >= 35
    assert man["extra"]["features"] == {"shadows": True, "reflections": True, "camera": True,
                                        "normal_maps": True, "skybox": True}


def test_render_some_modules_on_the_large_display(tmp_path, capsys):
    out = tmp_path / "large"
    assert main(["render", "museum-case", "--display", "large", "--out", str(out),
                 "--modules", "0,99-100", "--camera", "synthetic:64x48", "--time", "1.5"]) == 0
    capsys.readouterr()
    names = sorted(p.name for p in out.glob("module_*.png"))
    assert names == ["module_000.png", "module_099.png", "module_100.png"]
    assert read_png(out / "module_099.png").shape == (400, 640, 3)
    man = json.loads((out / "manifest.json").read_text())
    assert man["modules"] == [0, 99, 100]
    assert man["extra"]["scene_scale"] < 9.0  # fitted to the depth, not just the width


def test_light_field_export_loads_into_the_jit_simulator(tmp_path, capsys):
    from renderer_sim import JITRenderer, PoseTimeline, RenderConfig
    from renderer_sim.mixed_reality.outputs import load_lightfield

    out = tmp_path / "lf"
    assert main(["render", "still-life", "--out", str(out), "--modules", "0",
                 "--lightfield", "12", "--lightfield-size", "64x48", "--quilt", "4x3"]) == 0
    assert "a 12-view light field, a quilt" in capsys.readouterr().out
    lf = load_lightfield(out)
    assert lf.data.shape == (12, 48, 64, 3)
    g = lf.geometry
    assert g.capture_z_m == 1.0 and g.pixel_pitch_m == pytest.approx(0.2 / 64)
    assert not np.array_equal(lf.data[0], lf.data[-1])  # parallax between the ends
    quilt = read_png(out / "quilt_qs4x3a1.333.png")
    assert quilt.shape == (3 * 48, 4 * 64, 3)
    np.testing.assert_array_equal(quilt[-48:, :64], lf.data[0])  # view 0 bottom-left
    # An eye at camera 5 sees view 5 through the JIT simulator.
    cam = np.array([g.camera_x_m(5), 0.0, g.capture_z_m])
    t = np.arange(0, 10**8, 200_000, dtype=np.int64)
    c = np.tile(cam, (t.size, 1))
    r = JITRenderer(lf, RenderConfig())
    img = r.render_frame(PoseTimeline(t, c, c), 2).image
    view = img[r.lines[:, None], np.arange(r.xa, r.xb)[None, :] + r.x_off]
    np.testing.assert_array_equal(view, lf.data[5][r.rows][:, r.xa:r.xb])


def test_render_errors_are_one_line(tmp_path, capsys):
    one_line_error(capsys, 2, ["render", "nope", "--out", str(tmp_path / "x")],
                    "nope: no such scene file", "museum-case")
    one_line_error(capsys, 2, ["render", "plain"], "--out")
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "x"),
                                "--display", "huge"], "unknown display preset 'huge'")
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "x"),
                                "--modules", "3-99"], "module 16 is outside 0-15")
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "x"),
                                "--modules", "0", "--views", "0"], "--views needs every module")
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "x"),
                                "--quilt", "2x2"], "--quilt goes with --lightfield")
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "x"),
                               "--views", "0,left"], "--views: not a list of numbers")
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "x"),
                               "--lightfield", "1"], "--lightfield needs at least 2 views")
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "x"),
                               "--lightfield", "4", "--lightfield-size", "64by48"],
                   "--lightfield-size: expected AxB")
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "x"),
                               "--lightfield", "9", "--quilt", "2x2"], "holds fewer than 9")
    bad = tmp_path / "bad.toml"
    bad.write_text('[[objects]]\nmesh = "sphere"\ncolor = [1, 0, 0]\n')
    one_line_error(capsys, 2, ["render", str(bad), "--out", str(tmp_path / "x")],
                    str(bad), "objects[0]: unknown key 'color'")
    missing = tmp_path / "missing.toml"
    missing.write_text('[[objects]]\nmesh = "vase.obj"\n')
    one_line_error(capsys, 2, ["render", str(missing), "--out", str(tmp_path / "x")],
                    "vase.obj: no such mesh file")
    one_line_error(capsys, 2, ["render", "museum-case", "--out", str(tmp_path / "x"),
                                "--camera", "video:" + str(tmp_path / "room.mp4")], "room.mp4")
    one_line_error(capsys, 2, ["render", "museum-case", "--out", str(tmp_path / "x"),
                                "--camera", "polaroid"], "polaroid", "synthetic")
    cal = tmp_path / "cal.npz"
    cal.write_bytes(b"not a zip file")
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "x"),
                                "--calibration", str(cal)], str(cal))
    assert not (tmp_path / "x").exists()  # nothing written for bad input


def test_missing_opengl_is_a_one_line_hint(tmp_path, capsys, monkeypatch):
    import moderngl

    def no_egl(**kw):
        raise RuntimeError("eglGetDisplay failed")

    monkeypatch.setattr(moderngl, "create_standalone_context", no_egl)
    one_line_error(capsys, 1, ["render", "plain", "--out", str(tmp_path / "x")],
                    "no headless OpenGL 3.3 context", "libegl1, libegl-mesa0 and libgl1-mesa-dri")


def test_parse_modules():
    assert parse_modules("0-2,7,1", 8) == [0, 1, 2, 7]
    assert parse_modules(None, 3) == [0, 1, 2]
    for bad in ("a", "3-1", "1-", ""):
        with pytest.raises(CLIError, match="--modules"):
            parse_modules(bad, 8)


@pytest.mark.slow
def test_bench_tessellation_rows(capsys):
    assert main(["bench", "--quick", "--repeat", "1", "--only", "mixed_reality.tessellation",
                 "--json"]) == 0
    rows = [json.loads(ln) for ln in capsys.readouterr().out.strip().splitlines()]
    assert {r["scene"] for r in rows} == {"museum-case", "still-life", "plain"}
    for r in rows:
        assert {"tessellation", "psnr_db", "seconds", "geometric_error_px", "edge_error_px",
                "probe_psnr_db", "probe_edge_error_px"} <= set(r)
    defaults = [r for r in rows if r.get("default")]
    assert len(defaults) == 3 and all(r["psnr_db"] >= 35 for r in defaults)
    for scene in ("museum-case", "still-life", "plain"):
        mine = [r for r in rows if r["scene"] == scene]
        none = next(r for r in mine if r["tessellation"] is None)
        best = min((r for r in mine if r["tessellation"] is not None),
                   key=lambda r: r["tessellation"])
        assert best["geometric_error_px"] < none["geometric_error_px"] / 10
        assert best["psnr_db"] > none["psnr_db"]
        if scene != "museum-case":  # there, shadow-map edges on the walls dominate (~10 px)
            assert best["probe_edge_error_px"] < none["probe_edge_error_px"]
    plain = next(r for r in rows if r["scene"] == "plain" and r["tessellation"] is None)
    assert plain["psnr_db"] > 40 and plain["probe_edge_error_px"] >= 5  # PSNR misses it
    plain = next(r for r in rows if r["scene"] == "plain" and r["default"])
    assert plain["probe_edge_error_px"] <= 1.5


@pytest.mark.slow
def test_bench_large_rows(capsys):
    assert main(["bench", "--quick", "--repeat", "1", "--only", "mixed_reality.large",
                 "--json"]) == 0
    (row,) = [json.loads(ln) for ln in capsys.readouterr().out.strip().splitlines()]
    assert row["modules"] == 20 and row["psnr_db"] >= 35 and row["display_fps"] > 0
    # museum-case's velvet floor: its mipmapped bumps against the reference's point samples
    # of the exact normals give 7 px (1 px without mipmaps); the geometry probe, sampled at
    # full resolution, is what checks the geometry (mixed_reality.tessellation)
    assert 0 <= row["edge_error_px"] <= 8
    assert row["module_pixels_per_s"] == pytest.approx(20 * 640 * 400 / row["seconds"])
    assert row["renderer"]
