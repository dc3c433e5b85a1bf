"""What an eye on the observer line sees of the display (outputs.observer_view of GL module
images) against what a pinhole eye at the same place sees of the scene (the reference ray
tracer through every screen pixel, outputs.eye_rays): the goal of issue 16 is at least 35 dB
on the large preset."""

from __future__ import annotations

import numpy as np
import pytest

from latency_lab.bench.mr_observer import GOAL_DB, eye_image
from renderer_sim.mixed_reality import ReferenceTracer, Renderer, get_display, load_scene
from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.outputs import eye_rays, modules_seen, observer_view


def test_eye_rays_start_at_the_eye_and_pass_through_the_pixel_centres():
    d = get_display("small")
    o, v = eye_rays(d, 0.07)
    assert o.shape == v.shape == (d.module_h * d.module_w, 3)
    assert np.allclose(o, [0.07, d.observer_h_m, d.observer_d_m])
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0)
    t = -o[:, 2] / v[:, 2]  # where each ray meets the screen plane z = 0
    hit = o + t[:, None] * v
    sx, sy = np.meshgrid(d.screen_x(), d.screen_y())
    assert np.allclose(hit[:, 0], sx.ravel()) and np.allclose(hit[:, 1], sy.ravel())
    with pytest.raises(ValueError, match="finite"):
        eye_rays(d, float("nan"))


@pytest.mark.parametrize("blend", [False, True])
def test_the_modules_seen_are_all_the_view_needs(blend):
    d = get_display("small")
    rng = np.random.default_rng(3)
    imgs = rng.integers(0, 256, (d.n_modules, d.module_h, d.module_w, 3), dtype=np.uint8)
    for x in (-0.2, 0.05, 0.31):
        need = modules_seen(d, x, blend=blend)
        assert 0 < len(need) < d.n_modules
        only = np.zeros_like(imgs)
        only[need] = imgs[need]
        assert np.array_equal(observer_view(d, only, x, blend=blend),
                              observer_view(d, imgs, x, blend=blend))
        # and every one of them is needed: a module left out changes the view
        gone = imgs.copy()
        gone[need[len(need) // 2]] ^= 0xFF
        assert not np.array_equal(observer_view(d, gone, x, blend=blend),
                                  observer_view(d, imgs, x, blend=blend))


def test_the_large_display_seen_from_the_observer_line_meets_35_db(gl):
    """About 0.044 m between neighbouring rays on the observer line: the parallax error of a
    column shown from a module's origin instead of the eye stays small. The small preset's
    16 modules are 0.18 m apart there and cannot (below 35 dB: the measure can fail)."""
    x = 0.05
    for name in ("large", "small"):
        d = get_display(name)
        scene = load_scene("plain")
        need = modules_seen(d, x, blend=True)
        imgs = np.zeros((d.n_modules, d.module_h, d.module_w, 3), np.uint8)
        with Renderer(scene, d, ctx=gl) as r:
            imgs[need] = r.render(modules=need)
        tracer = ReferenceTracer(scene, d)
        try:
            truth = eye_image(tracer, d, x)
        finally:
            tracer.close()
        nearest = psnr(observer_view(d, imgs, x), truth)
        blended = psnr(observer_view(d, imgs, x, blend=True), truth)
        if name == "large":
            assert nearest >= GOAL_DB and blended >= GOAL_DB, (nearest, blended)
        else:
            assert nearest < GOAL_DB and blended < GOAL_DB, (nearest, blended)


def test_render_writes_blended_views_by_default_and_nearest_on_request(tmp_path, capsys):
    import json

    from latency_lab.cli import main
    from renderer_sim.display import read_png

    got = {}
    for mode in ("blend", "nearest"):
        out = tmp_path / mode
        argv = ["render", "plain", "--display", "small", "--out", str(out), "--views", "0.05"]
        assert main(argv + ([] if mode == "blend" else ["--view-mode", "nearest"])) == 0
        got[mode] = read_png(out / "view_+0.0500.png")
        imgs = np.stack([read_png(out / f"module_{k:03d}.png") for k in range(16)])
        d = get_display("small")
        assert np.array_equal(got[mode], observer_view(d, imgs, 0.05, blend=mode == "blend"))
        assert json.loads((out / "manifest.json").read_text())["extra"]["view_mode"] == mode
    assert not np.array_equal(got["blend"], got["nearest"])
    capsys.readouterr()


def test_the_bench_row_scores_the_small_display(gl):
    from latency_lab.bench.mr_observer import bench_observer_view
    from latency_lab.commands.bench import BENCHMARKS

    assert "mixed_reality.observer_view" in BENCHMARKS
    rows = bench_observer_view(quick=True, displays=("small",))
    assert [(r["display"], r["view"]) for r in rows] == [("small", "nearest"), ("small", "blend")]
    assert all(20 < r["psnr_db"] < GOAL_DB and r["goal_met"] is None for r in rows)
    assert rows[1]["psnr_db"] > rows[0]["psnr_db"]  # the blend hides the module bands
