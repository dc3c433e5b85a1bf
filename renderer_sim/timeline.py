"""The pose timeline the simulator renders from, the host loop, and the update policies.

``renderer_sim`` imports no ``tracker``: its input is plain arrays. A :class:`PoseTimeline`
holds, for each entry, the host time ``t_ns`` at which a pose became available, the left and
right eye positions, and the time ``sample_t_ns`` at which that pose was physically true. Any
injected latency has already been applied upstream (the delay line), so
``t_ns - sample_t_ns`` is that latency; the per-line log still records it.

Host loop
---------
The host reads the newest pose every ``period_ns`` (200 µs: 5 kHz), computes both eyes'
coefficients and downloads them; they reach the renderer ``delay_ns`` later (200 µs end to
end by default). Update ``k`` happens at ``u_k = phase_ns + k · period_ns`` and is usable from
``u_k + delay_ns``. At each latch (a horizontal sync), the renderer takes the newest usable
update: ``k = floor((t_latch - delay_ns - phase_ns) / period_ns)``.

Update policies
---------------
``pixel``
    Ideal just-in-time pixels: every pixel uses the pose at its own photon time (linear
    interpolation of the timeline in host time), with no host loop in between.
``scanline``
    The hardware: coefficients are latched at every line's horizontal sync.
``lines:N``
    Latched at the sync of every N-th line (lines 0, N, 2N, ...) and held for the others.
``frame:K``
    The conventional, frame-based pipeline: one latch per frame, at the sync of line 0 of the
    frame K frames earlier. With K = 2, frame f's pose is taken when f is built, while f-1
    rasterises and f-2 scans out.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from renderer_sim._errors import RendererInputError

__all__ = ["HostLoop", "Policy", "PoseTimeline", "parse_policy"]


@dataclass(frozen=True)
class PoseTimeline:
    """Eye poses over host time.

    Attributes
    ----------
    t_ns : (M,) int64
        Host times at which the poses became available, strictly increasing.
    left_m, right_m : (M, 3) float64
        Eye positions in display coordinates, metres.
    sample_t_ns : (M,) int64
        When each pose was true (default: ``t_ns``, no injected latency).
    """

    t_ns: np.ndarray
    left_m: np.ndarray
    right_m: np.ndarray
    sample_t_ns: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t_ns)
        if t.ndim != 1 or t.size == 0:
            raise RendererInputError(
                f"PoseTimeline.t_ns must be a non-empty 1-D array, got shape {t.shape}")
        if t.dtype.kind not in "iu":
            raise RendererInputError("PoseTimeline.t_ns must be integer nanoseconds, got "
                                     f"{t.dtype}")
        t = t.astype(np.int64)
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise RendererInputError(f"PoseTimeline.t_ns must strictly increase: entry {i} is "
                                     f"{t[i]} after {t[i - 1]}")
        object.__setattr__(self, "t_ns", t)
        for name in ("left_m", "right_m"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != (t.size, 3):
                raise RendererInputError(f"PoseTimeline.{name} must be ({t.size}, 3), got "
                                         f"{a.shape}")
            nf = np.flatnonzero(~np.isfinite(a).all(axis=1))
            if nf.size:
                raise RendererInputError(f"PoseTimeline.{name} holds a non-finite value at entry "
                                         f"{int(nf[0])}")
            object.__setattr__(self, name, a)
        st = self.sample_t_ns
        if st is None:
            st = t
        else:
            st = np.asarray(st)
            if st.shape != t.shape or st.dtype.kind not in "iu":
                raise RendererInputError(f"PoseTimeline.sample_t_ns must be ({t.size},) integer ns")
            st = st.astype(np.int64)
            late = np.flatnonzero(st > t)
            if late.size:
                raise RendererInputError(f"PoseTimeline.sample_t_ns is after t_ns at entry "
                                         f"{int(late[0])}: a pose cannot be used before it "
                                         "was true")
        object.__setattr__(self, "sample_t_ns", st)

    def __len__(self) -> int:
        return self.t_ns.size

    @property
    def injected_latency_ns(self) -> np.ndarray:
        return self.t_ns - self.sample_t_ns

    @property
    def centre_m(self) -> np.ndarray:
        return 0.5 * (self.left_m + self.right_m)

    def index_at(self, t_ns: np.ndarray) -> np.ndarray:
        """Index of the newest entry available at host times ``t_ns`` (clipped to 0)."""
        i = np.searchsorted(self.t_ns, np.asarray(t_ns, dtype=np.int64), side="right") - 1
        return np.maximum(i, 0)

    def interpolate(self, t_ns: np.ndarray, *, by_sample_time: bool = False
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Eye positions linearly interpolated at ``t_ns`` (held beyond the ends).

        With ``by_sample_time`` the poses are indexed by when they were true, which gives the
        *true* (zero-latency) head path from a delayed timeline.

        Returns
        -------
        left, right : (..., 3) ndarray
        sample_t_ns : (...) ndarray of int64
            The interpolated sample time (``t_ns`` itself inside the timeline's span).
        """
        q = np.asarray(t_ns, dtype=np.int64)
        sample = self.sample_t_ns
        assert sample is not None  # __post_init__ put t_ns where none was given
        key = sample if by_sample_time else self.t_ns
        if by_sample_time and np.any(np.diff(key) <= 0):
            key, first = np.unique(key, return_index=True)
            left, right, samp = self.left_m[first], self.right_m[first], key
        else:
            left, right, samp = self.left_m, self.right_m, sample
        i = np.clip(np.searchsorted(key, q, side="right") - 1, 0, key.size - 1)
        j = np.minimum(i + 1, key.size - 1)
        span = key[j] - key[i]
        w = np.where(span > 0, (q - key[i]) / np.where(span > 0, span, 1), 0.0)
        w = np.clip(w, 0.0, 1.0)[..., None]
        lo = left[i] * (1 - w) + left[j] * w
        ro = right[i] * (1 - w) + right[j] * w
        st = np.rint(samp[i] * (1 - w[..., 0]) + samp[j] * w[..., 0]).astype(np.int64)
        return lo, ro, st


@dataclass(frozen=True)
class HostLoop:
    """The host's tracking loop (see the module notes).

    Attributes
    ----------
    period_ns : int
        Time between updates (default 200 µs: 5 kHz).
    delay_ns : int
        Compute-and-download delay from reading the pose to the coefficients being usable.
    phase_ns : int
        Host time of update 0.
    """

    period_ns: int = 200_000
    delay_ns: int = 200_000
    phase_ns: int = 0

    def __post_init__(self) -> None:
        for name in ("period_ns", "delay_ns", "phase_ns"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or isinstance(v, bool):
                raise RendererInputError(f"HostLoop.{name} must be an integer number of ns, got "
                                         f"{v!r}")
        if self.period_ns < 1:
            raise RendererInputError(f"HostLoop.period_ns must be >= 1, got {self.period_ns}")
        if self.delay_ns < 0:
            raise RendererInputError(f"HostLoop.delay_ns must be >= 0, got {self.delay_ns}")

    def update_time(self, latch_ns: np.ndarray) -> np.ndarray:
        """Host time of the newest update usable at ``latch_ns``."""
        t = np.asarray(latch_ns, dtype=np.int64)
        k = (t - self.delay_ns - self.phase_ns) // self.period_ns
        return self.phase_ns + k * self.period_ns


@dataclass(frozen=True)
class Policy:
    """An update policy: ``kind`` is "pixel", "scanline", "lines" (every ``n`` lines) or
    "frame" (pipeline depth ``n``)."""

    kind: str = "scanline"
    n: int = 1

    def __post_init__(self) -> None:
        if self.kind not in ("pixel", "scanline", "lines", "frame"):
            raise RendererInputError(f"policy kind must be pixel, scanline, lines or frame, got "
                                     f"{self.kind!r}")
        if self.kind == "lines" and self.n < 1:
            raise RendererInputError(f"lines:N needs N >= 1, got {self.n}")
        if self.kind == "frame" and self.n < 0:
            raise RendererInputError(f"frame:K needs K >= 0, got {self.n}")

    def __str__(self) -> str:
        if self.kind in ("lines", "frame"):
            return f"{self.kind}:{self.n}"
        return self.kind


def parse_policy(text: str | Policy) -> Policy:
    """Parse ``pixel``, ``scanline``, ``lines:N`` or ``frame:K``."""
    if isinstance(text, Policy):
        return text
    m = re.fullmatch(r"(pixel|scanline)|(lines|frame):(\d+)", str(text).strip())
    if not m:
        raise RendererInputError(f"unknown update policy {text!r}; use pixel, scanline, lines:N or "
                                 "frame:K")
    if m.group(1):
        return Policy(m.group(1))
    return Policy(m.group(2), int(m.group(3)))
