"""Video timing: modes defined by a pixel clock and horizontal and vertical counts.

Time is integer pixel-clock *ticks*. Frame ``f`` starts at tick ``f · h_total · v_total``. Each
line period begins with its ``h_active`` visible pixels, followed by the front porch, the
horizontal sync pulse and the back porch; the ``v_active`` visible lines of a frame come first,
followed by the vertical blanking lines. So pixel ``x`` of active line ``y`` of frame ``f`` is
scanned out (its *photon time*) at tick::

    tick(f, y, x) = (f · v_total + y) · h_total + x

The hardware loads new light-field coefficients at the horizontal sync pulse that precedes a
line: the latch for line ``y`` happens at the start of the sync pulse of the line period before
it, ``tick(f, y, 0) - h_total + h_active + h_front``. (For line 0 that is in the last line of
the previous frame's vertical blanking.)

Ticks convert to nanoseconds exactly, by integer arithmetic (``ticks · 10**9 // clock``, with
the product split so that it cannot overflow int64 even for days of video).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from renderer_sim._errors import RendererInputError

__all__ = ["MODES", "VGA_60", "VGA_60_PAPER", "VideoMode", "get_mode"]

_NS = 1_000_000_000


@dataclass(frozen=True)
class VideoMode:
    """A video timing mode.

    Attributes
    ----------
    name : str
    pixel_clock_hz : int
        Pixels (ticks) per second.
    h_active, h_front, h_sync, h_back : int
        Visible pixels per line, then front porch, sync pulse and back porch, in ticks.
    v_active, v_front, v_sync, v_back : int
        Visible lines per frame, then vertical front porch, sync and back porch, in lines.
    """

    name: str
    pixel_clock_hz: int
    h_active: int
    h_front: int
    h_sync: int
    h_back: int
    v_active: int
    v_front: int
    v_sync: int
    v_back: int

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "name":
                continue
            v = getattr(self, f.name)
            if not isinstance(v, int | np.integer) or isinstance(v, bool):
                raise RendererInputError(f"VideoMode.{f.name} must be an integer, got {v!r}")
        for name in ("pixel_clock_hz", "h_active", "v_active", "h_sync", "v_sync"):
            if getattr(self, name) < 1:
                raise RendererInputError(f"VideoMode.{name} must be >= 1, got "
                                         f"{getattr(self, name)}")
        for name in ("h_front", "h_back", "v_front", "v_back"):
            if getattr(self, name) < 0:
                raise RendererInputError(f"VideoMode.{name} must be >= 0, got "
                                         f"{getattr(self, name)}")
        if self.h_total > 1 << 16 or self.v_total > 1 << 16:
            raise RendererInputError(f"VideoMode totals {self.h_total}x{self.v_total} exceed 65536")
        if not 1.0 <= self.refresh_hz <= 2000.0:
            raise RendererInputError(
                f"VideoMode {self.name!r}: pixel_clock_hz {self.pixel_clock_hz} with "
                f"{self.h_total}x{self.v_total} total gives {self.refresh_hz:.3f} Hz; "
                "the refresh must be in [1, 2000] Hz")

    @property
    def h_total(self) -> int:
        return self.h_active + self.h_front + self.h_sync + self.h_back

    @property
    def v_total(self) -> int:
        return self.v_active + self.v_front + self.v_sync + self.v_back

    @property
    def frame_ticks(self) -> int:
        return self.h_total * self.v_total

    @property
    def refresh_hz(self) -> float:
        return self.pixel_clock_hz / self.frame_ticks

    @property
    def frame_ns(self) -> float:
        """Frame period in ns (not an integer in general; use ticks for exact time)."""
        return self.frame_ticks * 1e9 / self.pixel_clock_hz

    @property
    def line_ns(self) -> float:
        return self.h_total * 1e9 / self.pixel_clock_hz

    # -- exact time --------------------------------------------------------------------
    def ticks_to_ns(self, ticks: np.ndarray | int) -> np.ndarray:
        """Ticks to nanoseconds, ``floor(ticks · 10**9 / clock)``, exact for any int64 tick."""
        t = np.asarray(ticks, dtype=np.int64)
        q, r = np.divmod(t, self.pixel_clock_hz)
        return q * _NS + (r * _NS) // self.pixel_clock_hz

    def ns_to_ticks(self, t_ns: np.ndarray | int) -> np.ndarray:
        """Nanoseconds to the last tick at or before them (inverse of :meth:`ticks_to_ns`)."""
        t = np.asarray(t_ns, dtype=np.int64)
        q, r = np.divmod(t, _NS)
        return q * self.pixel_clock_hz + (r * self.pixel_clock_hz) // _NS

    def line_start_tick(self, frame: np.ndarray | int, line: np.ndarray | int) -> np.ndarray:
        """Tick of pixel 0 of ``line`` (0 = first active line) of ``frame``."""
        f = np.asarray(frame, dtype=np.int64)
        y = np.asarray(line, dtype=np.int64)
        return (f * self.v_total + y) * self.h_total

    def pixel_tick(self, frame: np.ndarray | int, line: np.ndarray | int,
                   x: np.ndarray | int) -> np.ndarray:
        """Photon (scan-out) tick of pixel ``x`` of ``line`` of ``frame``."""
        return self.line_start_tick(frame, line) + np.asarray(x, dtype=np.int64)

    def hsync_tick(self, frame: np.ndarray | int, line: np.ndarray | int) -> np.ndarray:
        """Tick of the horizontal sync at which the coefficients for ``line`` are latched."""
        return self.line_start_tick(frame, line) - self.h_total + self.h_active + self.h_front

    def hsync_ticks_of_frame(self, frame: int) -> np.ndarray:
        """Latch ticks of every active line of ``frame``, shape (v_active,)."""
        return self.hsync_tick(frame, np.arange(self.v_active, dtype=np.int64))

    def photon_ns(self, frame: np.ndarray | int, line: np.ndarray | int,
                  x: np.ndarray | int, *, t0_ns: int = 0) -> np.ndarray:
        """Photon times in ns of pixels, relative to ``t0_ns`` at tick 0."""
        return t0_ns + self.ticks_to_ns(self.pixel_tick(frame, line, x))


def _mode(name: str, clock: int, h: tuple[int, int, int, int],
          v: tuple[int, int, int, int]) -> VideoMode:
    return VideoMode(name, clock, *h, *v)


#: 640x480 at 59.94 Hz, the standard VGA timing (25.175 MHz, 800x525 total).
VGA_60 = _mode("vga60", 25_175_000, (640, 16, 96, 48), (480, 10, 2, 33))
#: The same counts at the paper's 25 MHz pixel clock (59.52 Hz).
VGA_60_PAPER = _mode("vga60-paper", 25_000_000, (640, 16, 96, 48), (480, 10, 2, 33))

#: Presets by name. The 1080p modes at 144 and 240 Hz are reduced-blanking timings (CVT-RB
#: style: 160 ticks of horizontal blanking, at least 460 us of vertical blanking) with the
#: pixel clock chosen so that the refresh rate is exactly nominal.
MODES: dict[str, VideoMode] = {
    m.name: m
    for m in (
        VGA_60,
        VGA_60_PAPER,
        _mode("1080p60", 148_500_000, (1920, 88, 44, 148), (1080, 4, 5, 36)),
        _mode("1080p144", 2080 * 1157 * 144, (1920, 48, 32, 80), (1080, 3, 5, 69)),
        _mode("1080p240", 2080 * 1214 * 240, (1920, 48, 32, 80), (1080, 3, 5, 126)),
    )
}


def get_mode(name: str) -> VideoMode:
    """A preset by name; the error lists the presets."""
    try:
        return MODES[name]
    except KeyError:
        raise RendererInputError(f"unknown video mode {name!r}; presets: "
                                 f"{', '.join(MODES)}") from None
