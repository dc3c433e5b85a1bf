"""ffmpeg's messages never reach the terminal raw: the video writer and reader fail with one
line naming the file (issue 14)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from renderer_sim import RendererError
from renderer_sim.video import VideoError, VideoWriter, read_video_frames

pytest.importorskip("imageio_ffmpeg")

SYNTH = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000&duration_s=1"


def test_a_folder_where_no_file_can_be_made_is_refused_before_any_frame(capfd):
    with pytest.raises(ValueError, match=r"/proc/nope\.mp4: cannot write a video there "
                                         r"\(No such file or directory\); choose a writable"):
        VideoWriter("/proc/nope.mp4", fps=30)
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize(("kwargs", "tail"), [
    ({"codec": "nope264"}, "Encoder not found"),
    ({"output_params": ("-no-such-option", "1")}, "Option not found"),
])
def test_an_ffmpeg_failure_is_one_line_ending_with_its_last_message(tmp_path, capfd, kwargs,
                                                                   tail):
    path = tmp_path / "v.mp4"
    with pytest.raises(VideoError) as e, VideoWriter(path, fps=30, **kwargs) as vw:
        for _ in range(40):
            vw.write(np.zeros((16, 16, 3), np.uint8))
    msg = str(e.value)
    assert msg.startswith(f"{path}: ffmpeg ") and msg.endswith(tail) and "\n" not in msg
    assert isinstance(e.value, RendererError) and isinstance(e.value, OSError)
    assert capfd.readouterr().err == ""  # ffmpeg wrote to a file of its own, not to fd 2


def test_a_broken_pipe_is_the_same_one_line(tmp_path, capfd):
    vw = VideoWriter(tmp_path / "v.mp4", fps=30, codec="nope264")
    with pytest.raises(VideoError, match=r"v\.mp4: ffmpeg stopped: .*Encoder not found"):
        for _ in range(2000):  # more than a pipe holds: ffmpeg exits while we write
            vw.write(np.zeros((64, 64, 3), np.uint8))
    vw.close()  # closing after the failure is quiet
    assert capfd.readouterr().err == ""


def test_reading_a_bad_video_is_one_line(tmp_path, capfd):
    (tmp_path / "junk.mp4").write_bytes(b"not a video at all" * 10)
    with pytest.raises(VideoError, match=r"junk\.mp4: ffmpeg could not decode it: "):
        list(read_video_frames(tmp_path / "junk.mp4"))
    assert capfd.readouterr().err == ""


@pytest.mark.subprocess
def test_replay_video_into_proc_is_one_line_naming_the_file(tmp_path):
    def cli(*args):
        return subprocess.run([sys.executable, "-m", "latency_lab", *args], cwd=tmp_path,
                              capture_output=True, text=True, timeout=120)

    r = cli("tracker", "record", "--source", SYNTH, "--duration", "1", "--out", "t.csv")
    assert r.returncode == 0, r.stderr
    r = cli("replay", "t.csv", "--latency-ms", "15", "--out", "r", "--video", "/proc/nope.mp4")
    lines = r.stderr.splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr  # it was four lines of ffmpeg's
    assert lines[0].startswith("latency-lab: error: /proc/nope.mp4: cannot write a video")
    assert not (tmp_path / "r").exists()  # refused before the replay
    r = cli("replay", "t.csv", "--latency-ms", "15", "--out", "r", "--video", "v.mp4")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert len(list(read_video_frames(tmp_path / "v.mp4"))) > 10
