"""The skybox as geometry (paper §3.1) beside the lookup at infinity: the scene key, the box,
the GL pass against the ray-traced reference, the checker-probe comparison and its bench row."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import one_line_error

import renderer_sim.mixed_reality.sky_pass as sky_pass
from renderer_sim._errors import RendererInputError
from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.hpo import PRESETS, get_display
from renderer_sim.mixed_reality.projection import edge_error_px, project_exact
from renderer_sim.mixed_reality.raster import Renderer
from renderer_sim.mixed_reality.raytrace import module_rays
from renderer_sim.mixed_reality.reference import ReferenceTracer, box_faces_hit
from renderer_sim.mixed_reality.scene import load_scene, parse_scene
from renderer_sim.mixed_reality.skybox import SKYBOX_DEPTH, skybox_for, skybox_mesh
from renderer_sim.mixed_reality.skybox_check import checker_probe, checker_scene


def _box(d):
    return skybox_for(d.module_z_m, d.screen_w_m, d.screen_h_m, d.observer_d_m, d.observer_h_m)


def _sky_scene(mode=None, skybox=True, probe="sky"):
    env = {"probe": probe, "skybox": skybox}
    if mode is not None:
        env["skybox_mode"] = mode
    return parse_scene({
        "name": "sky", "environment": env,
        "materials": {"m": {"albedo": [0.5, 0.5, 0.5]}},
        "objects": [{"mesh": "sphere", "params": {"radius": 0.01}, "material": "m",
                     "position": [0.07, -0.05, -0.02]}]}, source="sky.toml")


# -- the scene key ---------------------------------------------------------------------------
def test_skybox_mode_defaults_to_geometry_and_takes_lookup():
    assert _sky_scene().environment.skybox_mode == "geometry"
    assert _sky_scene("lookup").environment.skybox_mode == "lookup"
    assert _sky_scene("geometry").environment.skybox_mode == "geometry"


@pytest.mark.parametrize("value", ["sphere", "", 3, True])
def test_a_bad_skybox_mode_is_one_line_naming_the_key(value):
    with pytest.raises(RendererInputError) as e:
        _sky_scene(value)
    msg = str(e.value)
    assert "\n" not in msg and "sky.toml: environment.skybox_mode" in msg


def test_the_cli_refuses_a_bad_skybox_mode_with_exit_2(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('[environment]\nprobe = "sky"\nskybox_mode = "dome"\n'
                    '[materials.m]\nalbedo = [0.5, 0.5, 0.5]\n'
                    '[[objects]]\nmesh = "sphere"\nmaterial = "m"\nparams = { radius = 0.01 }\n')
    one_line_error(capsys, 2, ["render", str(path), "--out", str(tmp_path / "o")],
                   "environment.skybox_mode", "'geometry' or 'lookup'", "'dome'")
    assert not (tmp_path / "o").exists()


# -- the box ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(PRESETS))
def test_every_module_ray_meets_the_box_s_back_face_behind_a_fitted_scene(name):
    d = get_display(name)
    box = _box(d)
    assert box.lo[2] == pytest.approx(-SKYBOX_DEPTH * d.module_z_m)
    assert -0.85 * d.module_z_m > box.lo[2] > -d.module_z_m  # behind any fitted object
    for k in (0, d.n_modules // 2, d.n_modules - 1):
        o, dirs = module_rays(d, k)
        o, dirs = o.reshape(-1, 3)[::97], dirs.reshape(-1, 3)[::97]
        pts, hit = box_faces_hit(o, dirs, box.lo, box.hi)
        assert hit.all()
        np.testing.assert_allclose(pts[:, 2], box.lo[2], atol=1e-9)


@pytest.mark.parametrize("name", list(PRESETS))
def test_the_rasterised_box_is_within_a_quarter_pixel_where_it_is_seen(name):
    d = get_display(name)
    pos, faces = skybox_mesh(_box(d))
    assert faces.max() < len(pos) and len(faces) == 2 + 4 * 2 * 16 * 4
    e = np.unique(np.sort(np.stack([faces, np.roll(faces, -1, axis=1)], 2).reshape(-1, 2),
                          axis=1), axis=0)
    a, b = pos[e[:, 0]], pos[e[:, 1]]
    # The back face (the first two triangles) has one depth: the projection is exactly
    # linear over it, however much of it a module sees.
    assert np.ptp(pos[faces[:2]][..., 2]) == 0
    t = np.linspace(0, 1, 65)[:, None, None]
    for k in (0, d.n_modules // 2, d.n_modules - 1):
        px = project_exact(d, k, (1 - t) * a + t * b)  # (65, E, 2)
        seen = ((px[..., 0] > -1) & (px[..., 0] < d.module_w + 1) & (px[..., 1] > -1)
                & (px[..., 1] < d.module_h + 1)).any(axis=0)
        if seen.any():
            assert edge_error_px(d, k, a[seen], b[seen], samples=33).max() < 0.25


def test_box_faces_hit_takes_the_nearest_face_and_misses_outside():
    lo, hi = (-1.0, -1.0, -2.0), (1.0, 1.0, 0.0)
    o = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [5.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.6, 0.0, -0.8], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    pts, hit = box_faces_hit(o, d, lo, hi)
    assert hit.tolist() == [True, True, False, True]
    np.testing.assert_allclose(pts[0], [0, 0, -2])
    np.testing.assert_allclose(pts[1], [1.0, 0.0, 1 - 0.8 / 0.6])  # the right wall
    np.testing.assert_allclose(pts[3], [1, 0, -1])


# -- the GL pass against the reference -------------------------------------------------------
@pytest.mark.parametrize("mode", ["geometry", "lookup"])
def test_each_mode_matches_the_reference_drawn_its_own_way(gl, tmp_path, mode):
    probe = checker_probe(tmp_path / "c.npy")
    scene = checker_scene(probe, mode)
    d = get_display("small")
    ref = ReferenceTracer(scene, d)
    mods = [1, 14]
    refs = np.stack([ref.module_image(d, k) for k in mods])
    with Renderer(scene, d, ctx=gl) as r:
        assert r.sky is not None and r.sky.mode == mode
        imgs = r.render(modules=mods)
    assert psnr(imgs, refs) >= 40
    # and not the other mode's reference: the modes differ off the centre of the view line
    other = checker_scene(probe, "lookup" if mode == "geometry" else "geometry")
    oref = ReferenceTracer(other, d)
    assert psnr(imgs, np.stack([oref.module_image(d, k) for k in mods])) < 25


def test_from_the_centre_of_the_viewing_line_the_box_looks_like_the_lookup(gl, tmp_path):
    """The probe is projected onto the box from (0, h, D): a pinhole there sees what the
    lookup shows; one beside it sees the box's parallax."""
    probe = checker_probe(tmp_path / "c.npy")
    d = get_display("small")
    views = {}
    for mode in ("geometry", "lookup"):
        with Renderer(checker_scene(probe, mode), d, ctx=gl) as r:
            views[mode] = r.render_views([0.0, 0.3], capture_z_m=d.observer_d_m, width=96,
                                         height=72, pixel_pitch_m=d.screen_w_m / 96)
    g, lk = views["geometry"].astype(int), views["lookup"].astype(int)
    assert np.abs(g[0] - lk[0]).max() <= 2
    assert np.abs(g[1] - lk[1]).mean() > 20


def test_no_skybox_no_pass(gl, monkeypatch):
    draws = []
    monkeypatch.setattr(sky_pass.SkyPass, "draw", lambda self, pin: draws.append(pin))
    d = get_display("small")
    for scene in (load_scene("plain"), load_scene("museum-case"),  # no probe; skybox = false
                  _sky_scene(skybox=False)):
        with Renderer(scene, d, ctx=gl) as r:
            assert r.sky is None
            r.render(modules=[0])
    assert draws == []
    with Renderer(_sky_scene(), d, ctx=gl) as r:
        r.render(modules=[0, 1])
        assert r.sky is not None and r.sky.triangles > 2
    assert draws == [False, False]
    with pytest.raises(RendererInputError, match="skybox_mode must be one of"):
        sky_pass.SkyPass(gl, r.sources, d, "dome")


def test_no_skip_draws_the_same_skybox(gl, tmp_path):
    scene = checker_scene(checker_probe(tmp_path / "c.npy"), "geometry")
    d = get_display("small")
    with Renderer(scene, d, ctx=gl) as r:
        fast = r.render(modules=[3, 9])
    with Renderer(scene, d, ctx=gl, skip=False) as r:
        assert r.sky is not None and r.sky.mode == "geometry"
        np.testing.assert_array_equal(r.render(modules=[3, 9]), fast)


# -- the checker-probe comparison (its bench row) ------------------------------------------
def test_the_skybox_bench_row(gl):
    from latency_lab.bench.mixed_reality import bench_skybox
    from latency_lab.commands.bench import BENCHMARKS

    assert BENCHMARKS["mixed_reality.skybox"] is bench_skybox
    (row,) = bench_skybox(quick=True)  # the small display only
    assert row["scene"] == "checker-probe" and row["display"] == "small"
    assert len(row["eyes_m"]) == 5
    # the observer views against a pinhole eye: the geometry scores clearly better
    assert row["skybox_geometry_psnr_db"] > row["skybox_lookup_psnr_db"] + 5
    assert row["skybox_geometry_edge_error_px"] < 0.6 * row["skybox_lookup_edge_error_px"]
    # while each mode's module images match the reference's, drawn the same way
    assert 40 <= row["skybox_geometry_module_psnr_db"] <= 100
    assert 40 <= row["skybox_lookup_module_psnr_db"] <= 100
    json.dumps(row, allow_nan=False)
