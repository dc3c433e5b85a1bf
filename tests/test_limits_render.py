"""Resources and ranges of ``render``: estimates before the work, limits that an option raises,
views outside the viewing zone and negative times (issue 14)."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from helpers import one_line_error

from latency_lab.cli import main
from renderer_sim.mixed_reality import Renderer, get_display, load_scene
from renderer_sim.mixed_reality.limits import (
    ResourceLimitError,
    check_bytes,
    check_gl_size,
    format_bytes,
    gl_max_size,
)
from renderer_sim.mixed_reality.mesh import cylinder, make_primitive, sphere, torus
from renderer_sim.mixed_reality.outputs import check_eye, observer_view


# ------------------------------------------------------------------------------ library
def test_format_bytes_and_check_bytes_name_the_estimate_and_its_largest_part():
    assert format_bytes(512) == "512 bytes" and format_bytes(1536) == "1.5 KiB"
    assert format_bytes(14.6 * 2**30) == "14.6 GiB"
    assert check_bytes("x", {"a": 10, "b": 20}, 100) == 30
    assert check_bytes("x", {"a": 10**15}, None) == 10**15  # no limit
    with pytest.raises(ResourceLimitError) as e:
        check_bytes("a light field", {"views": 3 * 2**30, "framebuffer": 2**30, "tiny": 1},
                    2**30)
    msg = str(e.value)
    assert msg == ("a light field needs about 4 GiB of memory (views 3 GiB, framebuffer "
                   "1 GiB), over the limit of 1 GiB")
    assert e.value.unit == "bytes" and e.value.estimate == 4 * 2**30 + 1
    assert isinstance(e.value, ValueError)  # a RendererInputError


def test_gl_size_limits():
    info = {"GL_MAX_TEXTURE_SIZE": 16384, "GL_MAX_RENDERBUFFER_SIZE": 8192,
            "GL_MAX_VIEWPORT_DIMS": (16384, 16384)}
    assert gl_max_size(info) == 8192
    check_gl_size("a view", 8192, 10, info)
    with pytest.raises(ResourceLimitError, match=r"a view of 8193x10 exceeds this OpenGL's "
                                                 r"largest framebuffer, 8192x8192"):
        check_gl_size("a view", 8193, 10, info)


@pytest.mark.parametrize(("build", "needle"), [
    (lambda: sphere(0.5, 100_000, 100_000), "a sphere of 100000 segments x 100000 rings "
                                            "would have 2e+10 triangles"),
    (lambda: torus(0.3, 0.1, 100_000, 50_000), "a torus of 100000 segments x 50000 tubes"),
    (lambda: cylinder(0.5, 1.0, 10**8), "a cylinder of 100000000 segments"),
])
def test_primitives_refuse_a_triangle_count_over_the_limit_before_building(build, needle):
    t0 = time.perf_counter()
    with pytest.raises(ResourceLimitError, match="over the limit of 8000000") as e:
        build()
    assert needle in str(e.value) and "use fewer" in str(e.value)
    assert time.perf_counter() - t0 < 1.0  # before any array: this took a MemoryError
    with pytest.raises(ValueError, match="triangles"):
        make_primitive("sphere", segments=10**6, rings=10**6)


def test_check_eye_names_the_zone():
    d = get_display("small")
    assert check_eye(d, 0.0) is None
    warning = check_eye(d, 0.6)
    assert warning is not None and "sees 80 % of the 'small' display's screen" in warning
    assert "x = -0.429 to 0.429 m" in warning
    with pytest.raises(ValueError, match=r"an eye at x = 100 m sees nothing of the 'small' "
                                         r"display \(an all-black view\): it sees the whole "
                                         r"screen from x = -0.429 to 0.429 m, part of it from "
                                         r"x = -1.29 to 1.29 m"):
        check_eye(d, 100.0)
    # The zones agree with what observer_view draws.
    imgs = np.full((16, 240, 320, 3), 200, dtype=np.uint8)
    assert (observer_view(d, imgs, 100.0) == 0).all()
    assert (observer_view(d, imgs, 0.6) == 0).any() and (observer_view(d, imgs, 0.6) > 0).any()


def test_the_renderer_checks_views_and_times_before_rendering():
    d = get_display("small")
    with Renderer(load_scene("plain"), d) as r:
        limit = gl_max_size(r.ctx.info)
        with pytest.raises(ResourceLimitError, match=rf"a light-field view of {limit + 1}x8 "
                                                     r"exceeds this OpenGL's largest"):
            r.check_views(2, limit + 1, 8)
        with pytest.raises(ResourceLimitError, match=r"100000 views of 256x192 needs about "
                                                     r"13.7 GiB of memory"):
            r.render_views([0.0] * 100_000, capture_z_m=d.observer_d_m, width=256, height=192,
                           pixel_pitch_m=d.screen_w_m / 256)
        with pytest.raises(ResourceLimitError, match="over the limit of 1 KiB"):
            r.render_views([0.0, 0.1], capture_z_m=d.observer_d_m, width=16, height=12,
                           pixel_pitch_m=d.screen_w_m / 16, max_bytes=1024)
        views = r.render_views([0.0, 0.1], capture_z_m=d.observer_d_m, width=16, height=12,
                               pixel_pitch_m=d.screen_w_m / 16, max_bytes=None)
        assert views.shape == (2, 12, 16, 3) and views.dtype == np.uint8
        for bad in (-1.0, float("nan"), float("inf")):
            with pytest.raises(ValueError, match=r"frame time must be finite and >= 0"):
                r.render_module(0, bad)
        assert r.stats.modules_rendered + r.stats.modules_skipped == 0  # refused before any


# ---------------------------------------------------------------------------------- CLI
def test_a_huge_light_field_is_refused_at_once_naming_the_estimate_and_the_option(
        tmp_path, capsys):
    t0 = time.perf_counter()
    line = one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "o"),
                                      "--lightfield", "100000"],
                          "100000-view light field of 256x192", "about 13.7 GiB",
                          "over the limit of 4 GiB", "--max-memory-gb")
    assert time.perf_counter() - t0 < 5  # it ran for more than 5 minutes
    assert line.startswith("latency-lab: error: render: ")
    assert not (tmp_path / "o").exists()
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "o"),
                               "--lightfield", "2", "--lightfield-size", "100000x100000"],
                   "about 158 GiB", "light-field framebuffer 102 GiB", "--max-memory-gb")
    # The limit is the option's: a small one refuses a small light field too.
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "o"),
                               "--lightfield", "4", "--max-memory-gb", "0.005"],
                   "over the limit of 5.12 MiB")
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "o"),
                               "--max-memory-gb", "0"], "--max-memory-gb must be")
    assert not (tmp_path / "o").exists()


def test_a_view_larger_than_the_gl_allows_is_refused_before_any_module(tmp_path, capsys):
    # Little memory, but wider than any OpenGL's framebuffer: it was "internal error:
    # framebuffer not complete".
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "o"),
                               "--lightfield", "2", "--lightfield-size", "100000x8"],
                   "render: a light-field view of 100000x8 exceeds this OpenGL's largest "
                   "framebuffer")
    assert not (tmp_path / "o").exists()


def test_raising_the_limit_lets_a_render_run(tmp_path, capsys):
    out = tmp_path / "o"
    one_line_error(capsys, 2, ["render", "plain", "--out", str(out), "--modules", "0",
                               "--lightfield", "3", "--lightfield-size", "64x48",
                               "--max-memory-gb", "0.001"], "--max-memory-gb")
    assert main(["render", "plain", "--out", str(out), "--modules", "0", "--lightfield", "3",
                 "--lightfield-size", "64x48", "--max-memory-gb", "0.01"]) == 0
    assert "a 3-view light field" in capsys.readouterr().out
    assert np.load(out / "lightfield.npy").shape == (3, 48, 64, 3)


def test_a_sphere_with_too_many_segments_is_refused_naming_the_field(tmp_path, capsys):
    scene = tmp_path / "big.toml"
    scene.write_text('name = "big"\n[[objects]]\nmesh = "sphere"\n'
                     'params = { radius = 0.03, segments = 100000, rings = 100000 }\n')
    t0 = time.perf_counter()
    one_line_error(capsys, 2, ["render", str(scene), "--out", str(tmp_path / "o")],
                   "big.toml: objects[0].params: a sphere of 100000 segments x 100000 rings",
                   "2e+10 triangles", "over the limit of 8000000", "use fewer segments")
    assert time.perf_counter() - t0 < 5
    assert not (tmp_path / "o").exists()


def test_views_outside_the_viewing_zone(tmp_path, capsys):
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "o"),
                               "--views=100"],
                   "render: --views: an eye at x = 100 m sees nothing", "x = -0.429 to 0.429 m")
    assert not (tmp_path / "o").exists()
    # Part of the screen: legal, with a warning of one line; the view is written.
    out = tmp_path / "p"
    assert main(["render", "plain", "--out", str(out), "--views=0.6,0"]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("latency-lab render: warning: --views: ")
    assert "sees 80 %" in err[0] and "x = -0.429 to 0.429 m" in err[0]
    assert (out / "view_+0.6000.png").exists() and (out / "view_+0.0000.png").exists()


@pytest.mark.parametrize("t", ["-1", "nan", "inf"])
def test_a_negative_or_non_finite_time_is_refused(tmp_path, capsys, t):
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "o"), "--time", t],
                   "render: --time must be a time >= 0")
    assert not (tmp_path / "o").exists()


@pytest.mark.subprocess
def test_the_lightfield_refusal_in_a_real_process(tmp_path):
    r = subprocess.run([sys.executable, "-m", "latency_lab", "render", "plain", "--out",
                        str(tmp_path / "o"), "--lightfield", "100000"], capture_output=True,
                       text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and "13.7 GiB" in lines[0] and "--max-memory-gb" in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_the_triangle_limit_is_an_option_that_reaches_scenes_and_tessellation(tmp_path, capsys):
    scene = tmp_path / "ball.toml"
    scene.write_text('name = "ball"\n[[objects]]\nmesh = "sphere"\n'
                     'params = { radius = 0.03, segments = 32, rings = 16 }\n')  # 1024
    out = tmp_path / "o"
    line = one_line_error(capsys, 2, ["render", str(scene), "--out", str(out), "--modules", "0",
                                      "--max-triangles", "1000"],
                          "ball.toml: objects[0].params: a sphere of 32 segments x 16 rings",
                          "over the limit of 1000", "raise the limit with --max-triangles "
                          "(the default is 8000000)")
    assert line.startswith("latency-lab: error: render: ")
    assert not out.exists()
    # Tessellation is refused from the estimate, before any splitting, and names the option.
    t0 = time.perf_counter()
    one_line_error(capsys, 2, ["render", "plain", "--out", str(out), "--modules", "0",
                               "--tessellation", "1e-5"],
                   "tessellating to 1e-05 m would make more than 8000000 triangles (at least",
                   "--max-triangles")
    assert time.perf_counter() - t0 < 10  # it split for 39 s before it was refused
    for bad in ("0", "-5"):
        one_line_error(capsys, 2, ["render", "plain", "--out", str(out), "--max-triangles",
                                   bad], "--max-triangles must be an integer >= 1")
    assert not out.exists()
    # Raised, the same scene renders.
    assert main(["render", str(scene), "--out", str(out), "--modules", "0",
                 "--max-triangles", "2000"]) == 0
    assert (out / "module_000.png").exists()


def test_a_huge_synthetic_camera_is_refused_before_any_array(tmp_path, capsys):
    out = tmp_path / "o"
    t0 = time.perf_counter()
    one_line_error(capsys, 2, ["render", "plain", "--out", str(out), "--camera",
                               "synthetic:100000x100000"],
                   "render: the camera feed 'synthetic:100000x100000' needs about 1.46 TiB",
                   "over the limit of 4 GiB", "--max-memory-gb")
    assert time.perf_counter() - t0 < 5
    # Little memory, but wider than this OpenGL's largest texture: refused before a module.
    one_line_error(capsys, 2, ["render", "museum-case", "--out", str(out), "--camera",
                               "synthetic:20000x8"],
                   "render: the camera feed 'synthetic:20000x8': a frame of 20000x8 exceeds "
                   "this OpenGL's largest framebuffer")
    assert not out.exists()


def test_open_camera_checks_a_synthetic_feeds_memory():
    from renderer_sim.mixed_reality.camera import SyntheticCamera, open_camera

    with pytest.raises(ResourceLimitError, match=r"needs about 4.69 MiB of memory"):
        open_camera("synthetic:256x120", max_bytes=2**20)
    cam = open_camera("synthetic:256x120", max_bytes=8 * 2**20)
    assert (cam.width, cam.height) == (256, 120)
    assert open_camera("synthetic:64x64", max_bytes=None).width == 64
    # The estimate covers what a frame really allocates (tracemalloc sees numpy's buffers).
    import tracemalloc

    tracemalloc.start()
    try:
        c = SyntheticCamera(400, 300)
        c.frame(1.0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak <= 400 * 300 * SyntheticCamera.BYTES_PER_PIXEL
