"""tracker: arm encoder streams from synthetic, recorded and serial sources, with latency.

The data flow is ``source -> Samples (t_ns, counts) -> Rig.eyes_from_counts -> DelayLine``:

* :func:`open_source` opens a stream by URL: ``synthetic://sway?...``, ``replay://PATH``,
  ``serial://DEVICE?baud=...&protocol=hci|stream`` or any pyserial URL;
* :class:`Rig` is the arm model (Denavit-Hartenberg chain, encoder resolutions), the head
  mount and the arm's place in display coordinates; it maps counts to eye positions and, by
  inverse kinematics, eye paths back to counts;
* :class:`DelayLine` injects latency, exactly, in integer nanoseconds;
* :mod:`tracker.hci` and :mod:`tracker.stream` are the two serial framings (pure: bytes in,
  frames out); :mod:`tracker.emulator` plays a device speaking either;
* :mod:`tracker.trace` reads and writes the versioned trace-file format;
* :mod:`tracker.poses` is the pose sources' side: :class:`PoseSamples` carry eye poses (an
  ``lsl://`` stream, an XDF recording, :mod:`tracker.xdf`), :class:`PoseRig` is their rig,
  :func:`eye_positions` gives any samples' eyes (counts through the rig's kinematics);
* :mod:`tracker.photodiode` is the light-sensor board's framing, read by
  :class:`PhotodiodeSource`; :mod:`tracker.photodiode_pairing` pairs flashes with its
  crossings (pure), :mod:`tracker.photodiode_emulator` plays a board watching the X screen.

Every error the package raises on purpose is a :class:`TrackerError`; one about the caller's
input is also the builtin a caller expects (``ValueError``, ``FileNotFoundError``, ...).
"""

from tracker._errors import (
    DisconnectedError,
    IKError,
    PortError,
    SourceURLError,
    TraceFormatError,
    TrackerError,
    TrackerFileExistsError,
    TrackerFileNotFoundError,
    TrackerInputError,
)
from tracker.arm import MICROSCRIBE_3DX, ArmModel, HeadMount, Rig
from tracker.delay import Delayed, DelayLine
from tracker.framing import Frames, ParseStats
from tracker.motion import MOTION_MODELS, MinJerk, Motion, RandomSway, Still, Sway
from tracker.photodiode import PhotodiodeParser, SensorFrames, encode_sensor_frame
from tracker.photodiode_pairing import (
    BoardClock,
    Pairing,
    fit_board_clock,
    load_photodiode_result,
    pair_flashes,
    photodiode_result,
)
from tracker.photodiode_source import PhotodiodeSource, SensorEvents
from tracker.poses import PoseRig, PoseSamples, eye_positions
from tracker.samples import Samples
from tracker.sources import (
    ReplaySource,
    SerialSource,
    Source,
    SyntheticSource,
    open_source,
    parse_source_url,
)
from tracker.trace import Trace, TraceWriter, read_trace, summarize_trace

__all__ = [
    "MICROSCRIBE_3DX",
    "MOTION_MODELS",
    "ArmModel",
    "BoardClock",
    "DelayLine",
    "Delayed",
    "DisconnectedError",
    "Frames",
    "HeadMount",
    "IKError",
    "MinJerk",
    "Motion",
    "Pairing",
    "ParseStats",
    "PhotodiodeParser",
    "PhotodiodeSource",
    "PortError",
    "PoseRig",
    "PoseSamples",
    "RandomSway",
    "ReplaySource",
    "Rig",
    "Samples",
    "SensorEvents",
    "SensorFrames",
    "SerialSource",
    "Source",
    "SourceURLError",
    "Still",
    "Sway",
    "SyntheticSource",
    "Trace",
    "TraceFormatError",
    "TraceWriter",
    "TrackerError",
    "TrackerFileExistsError",
    "TrackerFileNotFoundError",
    "TrackerInputError",
    "encode_sensor_frame",
    "eye_positions",
    "fit_board_clock",
    "load_photodiode_result",
    "open_source",
    "pair_flashes",
    "parse_source_url",
    "photodiode_result",
    "read_trace",
    "summarize_trace",
]
