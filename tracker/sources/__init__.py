"""Tracker sources: one interface for synthetic, recorded and serial encoder streams, by URL.

URLs
----
``synthetic://MODEL?param=value&...``
    Generated motion (see :mod:`tracker.motion`): ``sway``, ``minjerk``, ``random`` or
    ``still``. The model's parameters go in the query with their units in their names, e.g.
    ``synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000&seed=1``. Common parameters:
    ``rate_hz`` (default 5000), ``duration_s`` (default: endless), ``seed``, ``ipd_m``,
    ``realtime`` (0/1: pace by the clock instead of as fast as possible). The head path is
    turned into joint angles by inverse kinematics and quantised to encoder counts, exactly as
    a real arm would report it.
``replay://PATH``
    A recorded trace (:mod:`tracker.trace`). ``realtime=1`` replays at the original timing
    (``speed`` scales it); the default is as fast as possible.
``replay://FILE.xdf?stream=NAME``
    A pose stream of an XDF recording (LabRecorder's), with its marker streams as the
    trace's events (:mod:`tracker.xdf`).
``lsl://NAME?type=Mocap&layout=head|matrix|eyes&ipd_mm=63``
    A Lab Streaming Layer pose stream (:mod:`tracker.sources.lsl`): a head pose (x, y, z,
    qw, qx, qy, qz), a 4x4 matrix or the two eye positions, laid out as the stream's metadata
    declares, else as ``layout=``; ``ipd_mm`` (default 63) places the eyes about a head
    pose; ``units`` (m, cm, mm) for undeclared position channels; ``timeout_s`` (default 2)
    to appear and of silence; ``reconnect_s``. Its samples carry eye poses
    (:mod:`tracker.poses`), on the host's monotonic clock.
``serial://DEVICE?baud=...&protocol=hci|stream``
    A serial port, e.g. ``serial:///dev/ttyUSB0?baud=2000000&protocol=stream``. Any other
    pyserial URL works too (``loop://``, ``socket://host:port``, ``rfc2217://``, ``spy://``):
    the parameters of ours (``protocol``, ``baud``, ``n_joints``, ``timeout_s``,
    ``reconnect_s``, ``rate_hz``, ``motion_delay_ms``) are taken out and the rest is passed to
    pyserial.

Every source yields :class:`~tracker.samples.Samples` from ``read()``, with counts unwrapped
and time in int64 nanoseconds. ``rig`` gives the arm model that turns the counts into eye
positions.

Modules
-------
:mod:`tracker.sources.base` (the :class:`Source` interface), :mod:`tracker.sources.url` (URL
parsing), :mod:`tracker.sources.synthetic`, :mod:`tracker.sources.replay`,
:mod:`tracker.sources.serial_source` (the live arm), :mod:`tracker.sources.clock` (device to
host time) and :mod:`tracker.sources.factory` (:func:`open_source`). Every public name of
these modules is importable from ``tracker.sources``.
"""

from tracker.sources.base import Clock, Source
from tracker.sources.clock import ClockMapper
from tracker.sources.factory import open_source
from tracker.sources.replay import ReplaySource
from tracker.sources.serial_source import SerialSource
from tracker.sources.synthetic import SyntheticSource
from tracker.sources.url import PYSERIAL_SCHEMES, SCHEMES, parse_source_url

__all__ = [
    "PYSERIAL_SCHEMES",
    "SCHEMES",
    "Clock",
    "ClockMapper",
    "ReplaySource",
    "SerialSource",
    "Source",
    "SyntheticSource",
    "open_source",
    "parse_source_url",
]
