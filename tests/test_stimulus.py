"""Issue 13, section 5: the stimulus and the geometry, chosen in the study config.

``[stimulus]`` (an .npy, an image folder, or render's lightfield.npy/.json pair) and
``[geometry]`` (video mode, viewing distance, capture-line depth, display size, host-loop
phase) are parsed by protocols.config, resolved and checked by latency_lab.stimulus before any
long step, recorded in session.json and replay's summary; the default geometry exercises the
per-pixel step δ.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from latency_lab.commands.replay import replay
from latency_lab.commands.session import DEFAULT_TRACKER
from latency_lab.errors import CLIError
from latency_lab.pipeline import EyeTrack, default_renderer, interval_timelines
from latency_lab.stimulus import resolve_stage, tracker_url, video_mode
from protocols import ConfigError, StudyConfig, load_study, read_header
from protocols.schema import header_stage
from renderer_sim import JITRenderer, LightFieldGeometry, RenderConfig
from renderer_sim.images import encode_png
from renderer_sim.mixed_reality.outputs import save_lightfield

ROOT = Path(__file__).resolve().parents[1]


def _study(tmp_path: Path, text: str) -> StudyConfig:
    p = tmp_path / "study.toml"
    p.write_text(text)
    return load_study(p)


def _npy(path: Path, shape: tuple[int, ...]) -> Path:
    rng = np.random.default_rng(1)
    np.save(path, rng.integers(0, 256, shape, dtype=np.uint8))
    return path


# --------------------------------------------------------------------------- the config
def test_the_tables_parse_and_paths_are_relative_to_the_config(tmp_path):
    (tmp_path / "sub").mkdir()
    s = _study(tmp_path, '[stimulus]\nlightfield = "sub/lf.npy"\ncamera_spacing_m = 0.004\n'
                         '[geometry]\nmode = "vga60-25.000"\nviewing_distance_m = 0.7\n'
                         'capture_z_m = 0.5\nhost_phase_ns = 1234\n')
    assert s.stimulus.path() == str(tmp_path / "sub" / "lf.npy")
    assert s.geometry.mode == "vga60-25.000" and s.geometry.host_phase_ns == 1234
    d = json.loads(json.dumps(s.to_dict()))
    assert d["stimulus"]["lightfield"] == "sub/lf.npy"  # as written: the hash is portable
    assert StudyConfig.from_dict(d) == s
    # The default design's dict (and hash) are those of the logs from before the tables.
    assert "stimulus" not in StudyConfig().to_dict() and "geometry" not in StudyConfig().to_dict()
    assert s.sha256() != StudyConfig().sha256()


@pytest.mark.parametrize(("text", "needle"), [
    ("[geometry]\nviewing_distance_m = -1\n", "geometry.viewing_distance_m"),
    ("[geometry]\nmode = 3\n", "geometry.mode"),
    ("[geometry]\nhost_phase_ns = 0.5\n", "geometry.host_phase_ns"),
    ("[geometry]\ncapture_z_m = 0\n", "geometry.capture_z_m"),
    ("[geometry]\ndistance = 1\n", "'distance' in [geometry]"),
    ("[stimulus]\nlightfield = 7\n", "stimulus.lightfield"),
    ("[stimulus]\ncamera_spacing_m = -1\n", "stimulus.camera_spacing_m"),
    ("[stimulus]\nfile = 'x'\n", "'file' in [stimulus]"),
    ("stimulus = 3\n", "[stimulus] must be a table"),
])
def test_config_errors_name_the_file_and_the_field(tmp_path, text, needle):
    with pytest.raises(ConfigError) as e:
        _study(tmp_path, text)
    assert needle in str(e.value) and "study.toml" in str(e.value)


# --------------------------------------------------------------------------- the stage
def test_the_default_stage_is_the_built_in_light_field_with_delta_geometry():
    st = resolve_stage(StudyConfig())
    g = st.lightfield.geometry
    assert st.stimulus["kind"] == "builtin" and st.stimulus["shape"] == [128, 512, 512]
    assert g.capture_z_m == 0.45 and st.viewing_distance_m == 0.6
    assert st.mode.name == "vga60" and st.geometry["display_width_m"] == pytest.approx(0.375)
    assert st.stimulus["sha256"] == hashlib.sha256(st.lightfield.data.tobytes()).hexdigest()


def test_video_modes_by_name_and_by_clock():
    assert video_mode("vga60-25.000", what="x").pixel_clock_hz == 25_000_000
    assert video_mode("vga60-25.175", what="x").pixel_clock_hz == 25_175_000
    assert video_mode("vga60-paper", what="x").pixel_clock_hz == 25_000_000
    with pytest.raises(CLIError, match=r"--video-mode: unknown video mode 'vga61'.*"
                                       r"vga60-25\.000"):
        video_mode("vga61", what="--video-mode")
    st = resolve_stage(StudyConfig(), video_mode_name="vga60-25.000")
    assert st.geometry["pixel_clock_hz"] == 25_000_000 and st.renderer_config()["mode"] is st.mode


def test_host_phase_reaches_the_renderer(tmp_path):
    st = resolve_stage(_study(tmp_path, "[geometry]\nhost_phase_ns = 50000\n"))
    assert st.host.phase_ns == 50_000 and st.geometry["host_phase_ns"] == 50_000
    assert RenderConfig(**st.renderer_config()).host.phase_ns == 50_000


def test_an_npy_light_field_takes_the_config_geometry(tmp_path):
    _npy(tmp_path / "lf.npy", (32, 300, 400))
    st = resolve_stage(_study(tmp_path, '[stimulus]\nlightfield = "lf.npy"\n'
                                        'camera_spacing_m = 0.01\n[geometry]\n'
                                        'capture_z_m = 0.5\ndisplay_width_m = 0.32\n'))
    g = st.lightfield.geometry
    assert (g.n_views, g.height_px, g.width_px) == (32, 300, 400)
    assert g.capture_z_m == 0.5 and g.camera_spacing_m == 0.01
    assert g.pixel_pitch_m == pytest.approx(0.32 / 640)
    assert st.stimulus["kind"] == "npy"
    assert st.stimulus["sha256"] == hashlib.sha256((tmp_path / "lf.npy").read_bytes()).hexdigest()


def test_an_image_folder_is_a_light_field(tmp_path):
    views = tmp_path / "views"
    views.mkdir()
    for k in range(24):
        (views / f"v{k:03d}.png").write_bytes(encode_png(np.full((200, 300), 10 * k,
                                                                  np.uint8)))
    st = resolve_stage(_study(tmp_path, '[stimulus]\nlightfield = "views"\n'))
    assert st.lightfield.data.shape == (24, 200, 300) and st.stimulus["kind"] == "folder"
    assert st.stimulus["files"] == 24 and len(st.stimulus["sha256"]) == 64
    assert int(st.lightfield.data[5, 0, 0]) == 50


def test_the_pair_that_render_writes_keeps_its_geometry(tmp_path):
    g = LightFieldGeometry(n_views=40, width_px=256, height_px=192, pixel_pitch_m=0.001,
                           capture_z_m=0.55, camera_spacing_m=0.008)
    save_lightfield(tmp_path / "lf", np.zeros((40, 192, 256), np.uint8), g)
    for name in ("lf", "lf/lightfield.npy", "lf/lightfield.json"):
        st = resolve_stage(_study(tmp_path, f'[stimulus]\nlightfield = "{name}"\n'))
        assert st.lightfield.geometry == g and st.stimulus["kind"] == "pair"
        assert st.geometry["capture_z_m"] == 0.55 and len(st.stimulus["sidecar_sha256"]) == 64
    # A [geometry] value that contradicts the sidecar is refused, naming both.
    with pytest.raises(CLIError, match=r"lightfield\.json.*0\.55 m.*geometry\.capture_z_m = 0\.4"):
        resolve_stage(_study(tmp_path, '[stimulus]\nlightfield = "lf"\n'
                                       '[geometry]\ncapture_z_m = 0.4\n'))


def test_a_light_field_too_small_for_the_mode_names_the_file_and_both_shapes(tmp_path):
    _npy(tmp_path / "tiny.npy", (16, 64, 64))
    with pytest.raises(CLIError) as e:
        resolve_stage(_study(tmp_path, '[stimulus]\nlightfield = "tiny.npy"\n'))
    msg = str(e.value)
    assert "tiny.npy" in msg and "16 views of 64x64 px" in msg and "640x480" in msg
    assert "\n" not in msg


def test_too_few_views_for_the_viewing_distance_are_refused(tmp_path):
    # 512 px at the default pitch, viewer at 0.6 m, capture line at 0.45 m: a centred viewer
    # sees 15 views across a line; 8 views cannot show it.
    _npy(tmp_path / "few.npy", (8, 480, 512))
    with pytest.raises(CLIError, match=r"few\.npy: the light field's 8 views of 512x480 px are "
                                       r"too few.*at 0\.6 m.*views 0 to 7"):
        resolve_stage(_study(tmp_path, '[stimulus]\nlightfield = "few.npy"\n'))
    # On the capture line a viewer sees one view: then 8 are enough.
    st = resolve_stage(_study(tmp_path, '[stimulus]\nlightfield = "few.npy"\n'
                                        '[geometry]\nviewing_distance_m = 0.45\n'))
    assert st.lightfield.n_views == 8


def test_a_missing_light_field_and_non_square_pixels_are_refused(tmp_path):
    with pytest.raises(CLIError, match=r"nope\.npy: no such light field \(stimulus\.lightfield"):
        resolve_stage(_study(tmp_path, '[stimulus]\nlightfield = "nope.npy"\n'))
    with pytest.raises(CLIError, match="non-square pixels"):
        resolve_stage(_study(tmp_path, "[geometry]\ndisplay_width_m = 0.4\n"
                                       "display_height_m = 0.4\n"))


def test_a_synthetic_tracker_sits_at_the_viewing_distance():
    assert tracker_url(DEFAULT_TRACKER, 0.7).endswith("&centre_z_m=0.7")
    assert tracker_url("synthetic://still", 0.7) == "synthetic://still?centre_z_m=0.7"
    mine = "synthetic://sway?centre_z_m=0.5"
    assert tracker_url(mine, 0.7) == mine
    assert tracker_url("serial:///dev/ttyUSB0?protocol=stream", 0.7).endswith("stream")


def test_old_headers_still_read_their_stage():
    old = header_stage({"display": {"mode": "headless"}})
    assert old["recorded"] is False and old["geometry"]["capture_z_m"] == 0.6
    st = resolve_stage(StudyConfig())
    new = header_stage({"display": {"mode": "headless", **st.info()}})
    assert new["recorded"] is True and new["geometry"]["capture_z_m"] == 0.45


# --------------------------------------------------------------------------- δ is exercised
def _ds_lsb(renderer: JITRenderer, url: str) -> np.ndarray:
    """|δ| in fixed-point LSB of every latched line of frames 0..4 of 0.3 s of ``url``."""
    track = EyeTrack.from_source(url + "&duration_s=0.5")
    delayed, truth, _ = interval_timelines(track, 10, 1200, 0, pre=10)
    return np.concatenate([np.abs(renderer.render_frame(delayed, f, truth=truth,
                                                        metrics_only=True).log.ds_fx)
                           for f in range(5)])


def test_the_default_demo_and_session_paths_exercise_delta():
    # The demo's renderer and motion (default_renderer, sway at the tracker's 0.6 m).
    demo = _ds_lsb(default_renderer(), "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz"
                                       "=5000")
    # The session's: the default stage, the default tracker at its viewing distance.
    st = resolve_stage(StudyConfig())
    sess = _ds_lsb(JITRenderer(st.lightfield, RenderConfig(**st.renderer_config())),
                   tracker_url(DEFAULT_TRACKER, st.viewing_distance_m))
    for ds in (demo, sess):
        # δ = (p/Δ)(1 - 0.45/0.6) = 0.0293 views/px = 1920 LSB; on the capture line it was 0
        # (within ±3 LSB).
        assert ds.size > 2000 and np.median(ds) > 1500 and np.mean(ds > 100) > 0.95


def test_the_default_replay_exercises_delta_and_records_the_stage(tmp_path):
    trace = tmp_path / "sw.trace.csv"
    subprocess.run([sys.executable, "-m", "latency_lab", "tracker", "record", "--source",
                    "synthetic://sway?rate_hz=1000", "--duration", "0.4", "--out", str(trace)],
                   check=True, capture_output=True, timeout=120)
    res = replay(trace, 5.0, out_dir=tmp_path / "rp", plots=False)
    geo, stim = res["geometry"], res["stimulus"]
    assert geo["ds_median_lsb"] > 1500 and geo["ds_p10_lsb"] > 100
    assert geo["capture_z_m"] == 0.45 and geo["viewing_distance_m"] == pytest.approx(0.6, abs=0.01)
    assert stim["kind"] == "builtin" and len(stim["sha256"]) == 64
    # --video-mode and --lightfield reach the renderer; a bad light field writes nothing.
    res = replay(trace, 5.0, out_dir=tmp_path / "rp2", plots=False, video_mode="vga60-25.000")
    assert res["geometry"]["pixel_clock_hz"] == 25_000_000
    _npy(tmp_path / "tiny.npy", (4, 32, 32))
    with pytest.raises(CLIError, match=r"tiny\.npy.*4 views of 32x32 px.*640x480"):
        replay(trace, 5.0, out_dir=tmp_path / "rp3", lightfield=tmp_path / "tiny.npy")
    assert not (tmp_path / "rp3").exists()


# --------------------------------------------------------------------------- the CLI
def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "latency_lab", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.subprocess
def test_a_bad_light_field_fails_the_session_before_the_tracker_opens(tmp_path):
    _npy(tmp_path / "tiny.npy", (4, 32, 32))
    (tmp_path / "s.toml").write_text('[stimulus]\nlightfield = "tiny.npy"\n')
    base = ("session", "--participant", "P", "--display", "headless", "--data",
            str(tmp_path / "data"), "--tracker", "serial:///dev/no-such-tty?protocol=stream")
    for extra, needle in ((["--config", str(tmp_path / "s.toml")], "tiny.npy"),
                          (["--lightfield", str(tmp_path / "tiny.npy")], "tiny.npy"),
                          (["--video-mode", "vga61"], "--video-mode")):
        r = _cli(*base, *extra)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr
        assert "no-such-tty" not in r.stderr and "baseline" not in r.stdout
    assert not (tmp_path / "data").exists()


@pytest.mark.subprocess
@pytest.mark.slow
def test_a_session_records_its_stimulus_and_geometry(tmp_path):
    _npy(tmp_path / "lf.npy", (64, 480, 512))
    (tmp_path / "s.toml").write_text(
        '[staircase]\nstep_sizes_ms = [8]\nn_reversals = 1\nn_trials = 1\n'
        '[[staircases]]\nstart_ms = 20\n[trial]\ninterval_s = 0.2\nisi_s = 0\ncue = false\n'
        '[session]\npractice_trials = 0\n[stimulus]\nlightfield = "lf.npy"\n'
        '[geometry]\nviewing_distance_m = 0.7\n')
    r = _cli("session", "--participant", "P01", "--display", "headless", "--observer",
             "simulated:seed=1", "--config", str(tmp_path / "s.toml"), "--data",
             str(tmp_path / "data"), "--video-mode", "vga60-25.000", timeout=240)
    assert r.returncode == 0, r.stderr
    folder = tmp_path / "data" / "sub-P01" / "ses-1"
    hdr = read_header(folder)
    stage = header_stage(hdr)
    assert stage["recorded"] and stage["stimulus"]["kind"] == "npy"
    assert stage["stimulus"]["sha256"] == hashlib.sha256(
        (tmp_path / "lf.npy").read_bytes()).hexdigest()
    assert stage["geometry"]["pixel_clock_hz"] == 25_000_000
    assert stage["geometry"]["viewing_distance_m"] == 0.7
    assert hdr["display"]["tracker"].endswith("centre_z_m=0.7")
    # The override is part of the logged design (so --resume checks it).
    assert hdr["config"]["geometry"]["mode"] == "vga60-25.000"
    assert dataclasses.asdict(StudyConfig.from_dict(hdr["config"]).geometry)["mode"] == \
        "vga60-25.000"


def test_resuming_a_session_recorded_before_the_stage_was_goes_on_with_its_old_light_field(
        monkeypatch, tmp_path):
    # Sessions before the [stimulus]/[geometry] tables showed the built-in light field
    # captured at 0.6 m; today's default is 0.45 m. A resumed old session must not change
    # its stimulus half-way.
    import argparse

    import latency_lab.commands.session as cmd
    from latency_lab.stimulus import resolve_stage
    from protocols import StudyConfig

    study = StudyConfig()
    today = resolve_stage(study)
    args = argparse.Namespace(config=None, video_mode=None, lightfield=None)
    monkeypatch.setattr(cmd, "read_header", lambda folder: {"display": {"mode": "headless"}})
    old = cmd._stage_of_old_session(tmp_path, study, today, args)
    assert today.geometry["capture_z_m"] == pytest.approx(0.45)
    assert old.geometry["capture_z_m"] == pytest.approx(0.6)
    assert old.lightfield.geometry.capture_z_m == pytest.approx(0.6)
    # A header that records its stage, or a study that sets its own, keeps what it says.
    monkeypatch.setattr(cmd, "read_header", lambda folder: {"display": today.info()})
    assert cmd._stage_of_old_session(tmp_path, study, today, args) is today
