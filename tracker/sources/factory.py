"""Opening a tracker source by URL (the forms are in the :mod:`tracker.sources` docstring)."""

from __future__ import annotations

import dataclasses
from typing import Any
from urllib.parse import unquote, urlencode, urlsplit

from tracker._errors import SourceURLError
from tracker.arm import Rig
from tracker.motion import MOTION_MODELS
from tracker.sources.base import Clock, Source
from tracker.sources.replay import ReplaySource
from tracker.sources.serial_source import SerialSource
from tracker.sources.synthetic import SyntheticSource
from tracker.sources.url import SERIAL_PARAMS, UrlParams, parse_source_url

__all__ = ["open_source"]


def open_source(
    url: str,
    *,
    rig: Rig | None = None,
    clock: Clock | None = None,
    realtime: bool | None = None,
) -> Source:
    """Open a tracker source by URL (see the :mod:`tracker.sources` docstring for the forms).

    Parameters
    ----------
    url : str
    rig : tracker.arm.Rig, optional
        Arm rig for synthetic and serial sources (default :meth:`tracker.arm.Rig.default`);
        a replayed trace carries its own.
    clock : callable, optional
        Host monotonic clock in ns (default ``time.monotonic_ns``).
    realtime : bool, optional
        Override the URL's ``realtime`` parameter (synthetic and replay).

    Raises
    ------
    SourceURLError
        Malformed URL, unknown scheme, unknown or bad parameter.
    TraceFormatError
        A replayed trace is malformed.
    PortError
        A serial port is missing or busy; an LSL stream did not appear
        (``tracker.sources.lsl.StreamNotFoundError``).
    """
    scheme, target, params = parse_source_url(url)
    q = UrlParams(url, params)
    if scheme == "synthetic":
        return _open_synthetic(url, target, q, rig, clock, realtime)
    if scheme == "replay":
        return _open_replay(url, target, q, clock, realtime)
    if scheme == "lsl":
        from tracker.sources.lsl import open_lsl  # pylsl only where LSL is used

        return open_lsl(url, unquote(target), q, clock)
    return _open_serial(url, scheme, target, q, rig, clock)


def _open_synthetic(
    url: str,
    target: str,
    q: UrlParams,
    rig: Rig | None,
    clock: Clock | None,
    realtime: bool | None,
) -> SyntheticSource:
    model = MOTION_MODELS.get(target)
    if model is None:
        raise SourceURLError(f"unknown motion model {target!r} in {url!r}; valid models: "
                             f"{', '.join(MOTION_MODELS)}")
    rate = q.integer("rate_hz", 5000)
    duration = q.number("duration_s", None)
    rt = q.flag("realtime", False) if realtime is None else realtime
    q.used.add("realtime")
    ipd = q.number("ipd_m", None)
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(model):
        if f.name in q.params:
            if f.type in ("bool", bool):
                kwargs[f.name] = q.flag(f.name, True)
            elif f.type in ("int", int):
                kwargs[f.name] = q.integer(f.name, None)
            else:
                kwargs[f.name] = q.number(f.name, None)
    seed = q.integer("seed", None)
    if seed is not None and "seed" in {f.name for f in dataclasses.fields(model)}:
        kwargs["seed"] = seed
    q.check_unused(allowed_extra=tuple(f.name for f in dataclasses.fields(model)))
    try:
        motion = model(**kwargs)
    except ValueError as e:
        raise SourceURLError(f"{url!r}: {e}") from None
    base = rig if rig is not None else Rig.default()
    if ipd is not None:
        try:
            base = dataclasses.replace(base, mount=dataclasses.replace(base.mount, ipd_m=ipd))
        except ValueError as e:
            raise SourceURLError(f"{url!r}: {e}") from None
    try:
        return SyntheticSource(motion, base, rate_hz=rate, duration_s=duration,
                               realtime=rt, clock=clock, url=url)
    except ValueError as e:
        raise SourceURLError(f"{url!r}: {e}") from None


def _open_replay(
    url: str, target: str, q: UrlParams, clock: Clock | None, realtime: bool | None
) -> ReplaySource:
    rt = q.flag("realtime", False) if realtime is None else realtime
    q.used.add("realtime")
    speed = q.number("speed", 1.0)
    allow_trunc = q.flag("allow_truncated", False)
    stream = q.choice("stream", None)
    if stream is not None and not target.lower().endswith(".xdf"):
        raise SourceURLError(f"parameter stream= in {url!r} is for an XDF recording "
                             "(replay://FILE.xdf?stream=NAME)")
    q.check_unused()
    if not speed > 0:
        raise SourceURLError(f"parameter speed={speed} in {url!r} must be > 0")
    return ReplaySource(target, realtime=rt, speed=speed, clock=clock,
                        allow_truncated=allow_trunc, url=url, stream=stream)


def _open_serial(
    url: str, scheme: str, target: str, q: UrlParams, rig: Rig | None, clock: Clock | None
) -> SerialSource:
    """``serial://`` and the pyserial URLs."""
    protocol = q.choice("protocol", None, ("hci", "stream"))
    if protocol is None:
        raise SourceURLError(f"{url!r} needs protocol=hci or protocol=stream")
    baud = q.integer("baud", None)
    if baud is not None and baud <= 0:
        raise SourceURLError(f"parameter baud={baud} in {url!r} must be positive")
    n_joints = q.integer("n_joints", None)
    timeout_s = q.number("timeout_s", 2.0)
    reconnect_s = q.number("reconnect_s", 0.0)
    rate_hz = q.number("rate_hz", None)
    delay_ms = q.integer("motion_delay_ms", 0)
    if scheme == "serial":
        q.check_unused()
        port_url = target
    else:
        rest = {k: v for k, v in q.params.items() if k not in SERIAL_PARAMS}
        parts = urlsplit(url)
        port_url = f"{parts.scheme}://{parts.netloc}{parts.path}"
        if rest:
            port_url += "?" + urlencode(rest)
    return SerialSource(port_url, protocol=protocol, baud=baud, rig=rig, n_joints=n_joints,
                        timeout_s=timeout_s, reconnect_s=reconnect_s,
                        motion_delay_ms=delay_ms, rate_hz=rate_hz, clock=clock, url=url)
