"""Tracker source URLs: the schemes, splitting a URL, and typed access to its parameters.

The URL forms are in the :mod:`tracker.sources` docstring.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar, overload
from urllib.parse import parse_qsl, urlsplit

from tracker._errors import SourceURLError

__all__ = ["PYSERIAL_SCHEMES", "SCHEMES", "SERIAL_PARAMS", "UrlParams", "parse_source_url"]

SCHEMES = ("synthetic", "replay", "serial", "lsl")
#: pyserial's own URL handlers, accepted as transports for the serial source.
PYSERIAL_SCHEMES = ("loop", "socket", "rfc2217", "spy", "hwgrep", "alt", "cp2110")
SERIAL_PARAMS = ("protocol", "baud", "n_joints", "timeout_s", "reconnect_s", "rate_hz",
                 "motion_delay_ms")
"""The parameters of a serial source URL that are ours; the rest go to pyserial."""

_N = TypeVar("_N", int, float)


def parse_source_url(url: str) -> tuple[str, str, dict[str, str]]:
    """Split a source URL into ``(scheme, target, params)``.

    Raises
    ------
    SourceURLError
        For an unknown scheme (the message lists the valid ones), a missing target or a
        repeated parameter.
    """
    if not isinstance(url, str) or not url:
        raise SourceURLError("empty tracker source URL")
    if "://" not in url:
        raise SourceURLError(
            f"{url!r} is not a source URL; use one of: {_scheme_list()} "
            "(a trace file is replay://PATH)"
        )
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme not in SCHEMES and scheme not in PYSERIAL_SCHEMES:
        raise SourceURLError(f"unknown source scheme {parts.scheme!r} in {url!r}; valid "
                             f"schemes: {_scheme_list()}")
    target = parts.netloc + parts.path
    pairs = parse_qsl(parts.query, keep_blank_values=True)
    params: dict[str, str] = {}
    for k, v in pairs:
        if k in params:
            raise SourceURLError(f"parameter {k!r} is given twice in {url!r}")
        params[k] = v
    if scheme in ("synthetic", "replay", "serial", "lsl") and not target:
        what = {"synthetic": "model", "lsl": "stream"}.get(scheme, "path")
        raise SourceURLError(f"{url!r} names no {what}")
    return scheme, target, params


def _scheme_list() -> str:
    return ", ".join(f"{s}://" for s in (*SCHEMES, *PYSERIAL_SCHEMES))


class UrlParams:
    """Typed access to URL query parameters, with errors that name the parameter."""

    def __init__(self, url: str, params: dict[str, str]):
        self.url = url
        self.params = dict(params)
        self.used: set[str] = set()

    def _raw(self, name: str) -> str | None:
        self.used.add(name)
        return self.params.get(name)

    def _parsed(self, name: str, convert: Callable[[str], _N], what: str) -> _N | None:
        raw = self._raw(name)
        if raw is None:
            return None
        try:
            return convert(raw)
        except ValueError:
            raise SourceURLError(
                f"parameter {name}={raw!r} in {self.url!r} is not {what}") from None

    @overload
    def number(self, name: str, default: float) -> float: ...
    @overload
    def number(self, name: str, default: None) -> float | None: ...

    def number(self, name: str, default: float | None) -> float | None:
        """The parameter as a finite float, or ``default`` where it is absent."""
        v = self._parsed(name, float, "a number")
        if v is None:
            return default
        if not math.isfinite(v):
            raise SourceURLError(
                f"parameter {name}={self.params[name]!r} in {self.url!r} must be finite")
        return v

    @overload
    def integer(self, name: str, default: int) -> int: ...
    @overload
    def integer(self, name: str, default: None) -> int | None: ...

    def integer(self, name: str, default: int | None) -> int | None:
        """The parameter as an int, or ``default`` where it is absent."""
        v = self._parsed(name, int, "an integer")
        return default if v is None else v

    def flag(self, name: str, default: bool) -> bool:
        """The parameter as a boolean (1/0, true/false, yes/no, on/off)."""
        raw = self._raw(name)
        if raw is None:
            return default
        if raw.lower() in ("1", "true", "yes", "on"):
            return True
        if raw.lower() in ("0", "false", "no", "off"):
            return False
        raise SourceURLError(f"parameter {name}={raw!r} in {self.url!r} must be 0 or 1")

    def choice(
        self, name: str, default: str | None, choices: tuple[str, ...] | None = None
    ) -> str | None:
        """The parameter as a string, one of ``choices`` where given."""
        raw = self._raw(name)
        if raw is None:
            return default
        if choices is not None and raw not in choices:
            raise SourceURLError(f"parameter {name}={raw!r} in {self.url!r} must be one of "
                                 f"{', '.join(choices)}")
        return raw

    def check_unused(self, allowed_extra: tuple[str, ...] = ()) -> None:
        """Raise for the first parameter that no accessor asked for."""
        unknown = sorted(set(self.params) - self.used - set(allowed_extra))
        if unknown:
            valid = ", ".join(sorted(self.used | set(allowed_extra)))
            raise SourceURLError(f"unknown parameter {unknown[0]!r} in {self.url!r}; valid "
                                 f"parameters here: {valid}")

