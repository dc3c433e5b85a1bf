"""The light-field-sequence keys of a study's ``[stimulus]`` (issue 17): their names,
defaults and checks (one line naming the key), kept out of :mod:`protocols.config`."""

from __future__ import annotations

import math
import re
from typing import Any

from protocols._errors import ConfigError

__all__ = ["STIMULUS_KEYS"]


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


#: The keys of ``[stimulus]`` (and a condition's ``stimulus``).
STIMULUS_KEYS = frozenset({"lightfield", "pattern", "camera_spacing_m", "sequence", "fps",
                           "content_policy", "latency_applies"})
_SEQUENCE_DEFAULTS: dict[str, Any] = {"sequence": None, "fps": None, "content_policy": "line",
                                      "latency_applies": "viewpoint"}


def _check_sequence_keys(st: Any) -> None:
    """The sequence keys of ``[stimulus]``, one line naming the key on a bad value."""
    if st.sequence is not None and (not isinstance(st.sequence, str) or not st.sequence):
        raise ConfigError(f"stimulus.sequence must be a path (text) to a folder of "
                          f"frame_NNNN/ light fields, got {st.sequence!r}")
    if st.sequence is not None and st.lightfield is not None:
        raise ConfigError("stimulus: give lightfield or sequence, not both")
    v = st.fps
    if v is not None:
        if isinstance(v, str):
            m = re.fullmatch(r"\s*(\d+)\s*(?:/\s*(\d+)\s*)?", v)
            ok = m is not None and int(m.group(1)) > 0 and int(m.group(2) or 1) > 0
        else:
            ok = _number(v) and v > 0
        if not ok:
            raise ConfigError(f"stimulus.fps must be a rate > 0 (a number or 'num/den' such "
                              f"as '30000/1001'), got {v!r}")
    if st.content_policy not in ("frame", "line", "blend"):
        raise ConfigError(f"stimulus.content_policy must be 'frame', 'line' or 'blend', got "
                          f"{st.content_policy!r}")
    if st.latency_applies not in ("viewpoint", "content", "both"):
        raise ConfigError(f"stimulus.latency_applies must be 'viewpoint', 'content' or "
                          f"'both', got {st.latency_applies!r}")
    if st.sequence is None and (st.fps is not None or st.content_policy != "line"
                                or st.latency_applies != "viewpoint"):
        raise ConfigError("stimulus.fps, content_policy and latency_applies go with "
                          "stimulus.sequence (a light-field sequence); add it or leave "
                          "them out")
