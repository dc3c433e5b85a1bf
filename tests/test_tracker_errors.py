"""Every error tracker raises about the caller's input is a TrackerError, and also the builtin
a caller expects, so that the CLI can tell bad input (exit 2) from a bug (internal error)."""

from __future__ import annotations

import numpy as np
import pytest

from tracker import (
    ArmModel,
    DelayLine,
    HeadMount,
    PortError,
    SourceURLError,
    Sway,
    SyntheticSource,
    TraceFormatError,
    TraceWriter,
    TrackerError,
    TrackerFileExistsError,
    TrackerFileNotFoundError,
    TrackerInputError,
    hci,
    open_source,
    read_trace,
    stream,
)
from tracker.emulator import Faults
from tracker.unwrap import CounterUnwrapper

BAD_INPUT = [
    ("url", lambda rig: open_source("bogus://x"), SourceURLError),
    ("url parameter", lambda rig: open_source("synthetic://sway?rate_hz=x"), SourceURLError),
    ("motion", lambda rig: Sway(freq_hz=-1), TrackerInputError),
    ("synthetic rate", lambda rig: SyntheticSource(Sway(), rig, rate_hz=0), TrackerInputError),
    ("hci command", lambda rig: hci.packet_length(0x40), TrackerInputError),
    ("hci field", lambda rig: hci.encode_packet(0x83, angles=[1 << 14] * 6, timestamp=None),
     TrackerInputError),
    ("hci reply", lambda rig: hci.decode_max_fields(b"\xc6"), TrackerInputError),
    ("stream field", lambda rig: stream.encode_frame(1 << 16, 0, [0]), TrackerInputError),
    ("stream array", lambda rig: stream.encode_frames(np.zeros(2, int), np.zeros(2, int),
                                                      np.zeros(2, int)), TrackerInputError),
    ("arm model", lambda rig: ArmModel("x", (0,) * 5, (0,) * 6, (0,) * 6, (1,) * 5, (0,) * 5),
     TrackerInputError),
    ("head mount", lambda rig: HeadMount((0, 0, 0), (0, 0, 0)), TrackerInputError),
    ("eye targets", lambda rig: rig.angles_from_eyes(np.zeros(2), np.zeros(3)),
     TrackerInputError),
    ("delay line", lambda rig: DelayLine(pose_dim=0), TrackerInputError),
    ("unwrapper", lambda rig: CounterUnwrapper(bits=1), TrackerInputError),
    ("emulator faults", lambda rig: Faults(drop_rate=-0.5), TrackerInputError),
]


@pytest.mark.parametrize(("what", "call", "error"), BAD_INPUT, ids=[b[0] for b in BAD_INPUT])
def test_bad_input_is_a_tracker_error_and_a_value_error(what, call, error, rig):
    with pytest.raises(error) as ei:
        call(rig)
    assert isinstance(ei.value, TrackerError) and isinstance(ei.value, ValueError)
    assert str(ei.value)


def test_bad_files_and_ports(tmp_path, rig):
    with pytest.raises(TraceFormatError) as ei:
        read_trace(tmp_path / "missing.csv")
    assert isinstance(ei.value, TrackerError | ValueError)
    with pytest.raises(PortError) as ei_port:
        open_source("serial:///dev/no-such-tty?protocol=stream")
    assert isinstance(ei_port.value, OSError)

    with pytest.raises(TrackerFileNotFoundError, match="does not exist") as ei_dir:
        TraceWriter(tmp_path / "no" / "t.csv", rig=rig, rate_hz=1, source="x")
    assert isinstance(ei_dir.value, FileNotFoundError)

    p = tmp_path / "t.csv"
    p.write_text("keep")
    with pytest.raises(TrackerFileExistsError) as ei_exists:
        TraceWriter(p, rig=rig, rate_hz=1, source="x")
    assert isinstance(ei_exists.value, FileExistsError)
    assert ei_exists.value.filename == str(p) and ei_exists.value.strerror
    assert p.read_text() == "keep"
