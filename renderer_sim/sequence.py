"""Motion sequences of 1-axis light fields: F light fields at a frame rate (issue 17).

A :class:`LightFieldSequence` holds ``data[f, s, y, x]`` (F, N, H, W) uint8 grey, or
(F, N, H, W, 3) RGB: content frame ``f`` is a whole 1-axis light field with the geometry of
:class:`~renderer_sim.lightfield.LightFieldGeometry`, shown over content time
``[f·P, (f + 1)·P)`` for a frame period ``P``.

Content time is integer ns and the period an exact rational number of ns
(:class:`ContentClock`: an integer ``period_ns``, or a rational ``fps`` such as
``Fraction(30000, 1001)``). The content frame of time ``t`` is ``floor(t · den / num)`` for
``P = num / den`` ns, computed as ``q·den + (r·den) // num`` with ``t = q·num + r``: exact in
int64 for any time a run can reach (hours are ~2**42 ns), so a study that runs for hours does
not drift by a frame. Past the last frame the sequence loops (``end="loop"``, the default) or
holds its last frame (``end="hold"``; before 0 it holds frame 0).

The blend between two content frames uses the same fixed point as the view blend: the
position of ``t`` inside its frame, ``w = ((r·den mod num) · 2**B) // num`` with ``B`` the
blend's ``weight_bits``, and ``p = (p_f · (2**B - w) + p_{f+1} · w + 2**(B-1)) >> B`` of the
two frames' view-blended pixels (:mod:`renderer_sim.kernels_seq`).

Files: :meth:`LightFieldSequence.from_folder` reads a folder of ``frame_NNNN/`` folders, each
with ``lightfield.npy`` + ``lightfield.json`` (:func:`~renderer_sim.mixed_reality.outputs.
save_lightfield`'s format, as :func:`renderer_sim.sequence_demo.spinning_sequence` writes it),
and the frame rate from a top-level ``manifest.json``'s ``fps`` where there is one.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from renderer_sim._errors import RendererFileNotFoundError, RendererInputError
from renderer_sim.lightfield import LightField, LightFieldGeometry

__all__ = ["CONTENT_POLICIES", "END_MODES", "ContentClock", "LightFieldSequence",
           "value_sequence"]

#: How a line chooses its content frame (see :mod:`renderer_sim.seq_render`).
CONTENT_POLICIES = ("frame", "line", "blend")
#: What the sequence shows past its last frame.
END_MODES = ("loop", "hold")
_NS = 10**9
#: num · den must stay below this: ``r · den`` (r < num) is exact in int64.
_MAX_PRODUCT = 2**62


@dataclass(frozen=True)
class ContentClock:
    """A frame period of exactly ``num / den`` ns (in lowest terms).

    Make one with :meth:`from_period_ns` (an integer period) or :meth:`from_fps` (a rational
    rate: ``Fraction(30000, 1001)``, ``"30000/1001"``, ``60``, or a float that is converted
    with :meth:`Fraction.limit_denominator` to ``1001`` at most).
    """

    num: int
    den: int = 1

    def __post_init__(self) -> None:
        for name in ("num", "den"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise RendererInputError(f"ContentClock.{name} must be an integer >= 1, got "
                                         f"{v!r}")
        g = math.gcd(int(self.num), int(self.den))
        object.__setattr__(self, "num", int(self.num) // g)
        object.__setattr__(self, "den", int(self.den) // g)
        if self.num * self.den >= _MAX_PRODUCT:
            raise RendererInputError(f"content frame period {self.num}/{self.den} ns is too "
                                     "fine a fraction for exact int64 timing; round the fps")

    @classmethod
    def from_period_ns(cls, period_ns: int) -> ContentClock:
        if isinstance(period_ns, bool) or not isinstance(period_ns, int | np.integer) \
                or period_ns < 1:
            raise RendererInputError(f"period_ns must be an integer number of ns >= 1, got "
                                     f"{period_ns!r}")
        return cls(int(period_ns), 1)

    @classmethod
    def from_fps(cls, fps: Fraction | int | float | str) -> ContentClock:
        try:
            if isinstance(fps, bool):
                raise TypeError
            if isinstance(fps, float):
                if not math.isfinite(fps):
                    raise ValueError
                f = Fraction(fps).limit_denominator(1001)
            else:
                f = Fraction(fps)
        except (TypeError, ValueError, ZeroDivisionError):
            raise RendererInputError(f"fps must be a rate > 0 (an integer, a fraction such as "
                                     f"30000/1001, or a float), got {fps!r}") from None
        if f <= 0:
            raise RendererInputError(f"fps must be > 0, got {fps!r}")
        p = Fraction(_NS) / f
        return cls(p.numerator, p.denominator)

    @property
    def period(self) -> Fraction:
        """The frame period in ns, exactly."""
        return Fraction(self.num, self.den)

    @property
    def fps(self) -> Fraction:
        return Fraction(_NS) / self.period

    def index(self, t_ns: np.ndarray | int, weight_bits: int = 0
              ) -> tuple[np.ndarray, np.ndarray]:
        """``(frame, w)`` of content times ``t_ns``: the unwrapped frame index
        ``floor(t / P)`` and the top ``weight_bits`` bits of the fraction of a frame past it
        (0 when ``weight_bits`` is 0), both int64, exact."""
        t = np.asarray(t_ns, dtype=np.int64)
        q, r = np.divmod(t, np.int64(self.num))
        rd = r * np.int64(self.den)
        f = q * np.int64(self.den) + rd // np.int64(self.num)
        if weight_bits <= 0:
            return f, np.zeros_like(f)
        rem = rd % np.int64(self.num)
        # rem < num: rem << B stays exact below 2**62 for num < 2**47; else split it.
        if self.num < 2**(62 - weight_bits):
            w = (rem << np.int64(weight_bits)) // np.int64(self.num)
        else:  # pragma: no cover - periods of more than a day
            w = np.asarray([(int(v) << weight_bits) // self.num for v in np.ravel(rem)],
                           dtype=np.int64).reshape(rem.shape)
        return f, w

    def start_ns(self, frame: np.ndarray | int) -> np.ndarray:
        """The content time at which unwrapped frame ``frame`` starts, ``ceil(f·P)`` ns."""
        f = np.asarray(frame, dtype=np.int64)
        q, r = np.divmod(f, np.int64(self.den))
        return q * np.int64(self.num) + -((-(r * np.int64(self.num))) // np.int64(self.den))


class LightFieldSequence:
    """F 1-axis light fields at a frame rate.

    Parameters
    ----------
    data : (F, N, H, W) or (F, N, H, W, 3) ndarray of uint8
        Content frame ``f`` is the light field ``data[f]``; may be a read-only memory map.
    geometry : LightFieldGeometry, optional
        The views' geometry (every frame's); default as :class:`LightField`'s.
    period_ns : int, optional
        The content frame period in integer ns. Give this or ``fps``.
    fps : Fraction, int, float or str, optional
        The content frame rate, exactly (``Fraction(30000, 1001)``, ``"30000/1001"``).
    scene : callable, optional
        ``scene(s, x, y, t_s) -> value``: the exact light field at camera coordinate ``s``,
        view pixel ``(x, y)`` and content time ``t_s`` seconds (used for exact error).
    end : {"loop", "hold"}
    name : str
    """

    def __init__(self, data: np.ndarray, geometry: LightFieldGeometry | None = None, *,
                 period_ns: int | None = None, fps: Fraction | int | float | str | None = None,
                 scene: Callable[..., np.ndarray] | None = None, end: str = "loop",
                 name: str = ""):
        if not isinstance(data, np.ndarray):
            raise RendererInputError("sequence data must be a numpy array, got "
                                     f"{type(data).__name__}")
        if data.dtype != np.uint8:
            raise RendererInputError(f"sequence data must be uint8, got {data.dtype}")
        if data.ndim not in (4, 5) or (data.ndim == 5 and data.shape[4] != 3):
            raise RendererInputError(f"sequence data must be (F, N, H, W) grey or (F, N, H, W, 3)"
                                     f" colour, got shape {data.shape}")
        if data.shape[0] < 1:
            raise RendererInputError("a sequence needs at least 1 content frame, got 0")
        if (period_ns is None) == (fps is None):
            raise RendererInputError("give the sequence's frame rate as period_ns (integer ns) "
                                     "or fps (a rational rate), exactly one of them")
        self.clock = (ContentClock.from_period_ns(period_ns) if period_ns is not None
                      else ContentClock.from_fps(fps))  # type: ignore[arg-type]
        if end not in END_MODES:
            raise RendererInputError(f"end must be 'loop' or 'hold', got {end!r}")
        if not data.flags.c_contiguous:
            data = np.ascontiguousarray(data)
        # The first frame's LightField checks the views' shape against the geometry.
        first = LightField(data[0], geometry)
        self.data = data
        self.geometry = first.geometry
        self.scene = scene
        self.end = end
        self.name = name

    # -- shape -----------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return int(self.data.shape[0])

    @property
    def n_views(self) -> int:
        return int(self.data.shape[1])

    @property
    def height(self) -> int:
        return int(self.data.shape[2])

    @property
    def width(self) -> int:
        return int(self.data.shape[3])

    @property
    def is_color(self) -> bool:
        return self.data.ndim == 5

    @property
    def nbytes(self) -> int:
        return int(self.data.nbytes)

    def frame(self, f: int) -> LightField:
        """Content frame ``f`` (wrapped or held as :attr:`end` says) as a LightField."""
        k = int(self.wrap(np.asarray([f]))[0])
        sc = self.scene
        t_s = float(self.clock.start_ns(f)) / _NS
        fn = None if sc is None else (lambda s, x, y: sc(s, x, y, t_s))
        return LightField(self.data[k], self.geometry, scene=fn, name=f"{self.name}[{k}]")

    def grey(self) -> LightFieldSequence:
        """A grey version (ITU-R BT.601 luma, as :meth:`LightField.grey`); self if grey."""
        if not self.is_color:
            return self
        d = self.data.astype(np.float32)
        y = np.rint(0.299 * d[..., 0] + 0.587 * d[..., 1] + 0.114 * d[..., 2]).astype(np.uint8)
        return LightFieldSequence(y, self.geometry, period_ns=None, fps=self.clock.fps,
                                  end=self.end, name=self.name)

    # -- content time ----------------------------------------------------------------------
    def wrap(self, f: np.ndarray) -> np.ndarray:
        """Stored frame of unwrapped indices ``f``: modulo F (loop) or clipped (hold)."""
        f = np.asarray(f, dtype=np.int64)
        if self.end == "loop":
            return np.mod(f, self.n_frames)
        return np.clip(f, 0, self.n_frames - 1)

    def choose(self, t_ns: np.ndarray, weight_bits: int, blend: bool
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The frames a line draws for content times ``t_ns``: ``(f0, f1, w, shown)``.

        ``f0``/``f1`` are stored frames (``f1`` is ``f0`` where ``w`` is 0), ``w`` the blend
        weight of ``f1`` (0 without ``blend``), and ``shown`` the unwrapped content position
        drawn in units of ``2**-weight_bits`` frames (``(f · 2**B + w)``; held at the ends).
        """
        f, w = self.clock.index(t_ns, weight_bits if blend else 0)
        if self.end == "hold":
            below, above = f < 0, f >= self.n_frames - 1
            w = np.where(below | above, 0, w)
            f = np.clip(f, 0, self.n_frames - 1)
        f0 = self.wrap(f)
        f1 = np.where(w != 0, self.wrap(f + 1), f0)
        shown = (f << np.int64(max(weight_bits, 0))) + w
        return f0, f1, w, shown

    def shown_ns(self, shown: np.ndarray, weight_bits: int) -> np.ndarray:
        """Content time (float64 ns) of ``shown`` positions from :meth:`choose`."""
        b = max(weight_bits, 0)
        s = np.asarray(shown, dtype=np.int64)
        f, w = s >> np.int64(b), s & np.int64((1 << b) - 1)
        base = self.clock.start_ns(f).astype(np.float64)
        # start_ns rounds up; add the exact remainder of f·P and the blend fraction.
        exact = (f.astype(np.float64) * self.clock.num - base * self.clock.den) / self.clock.den
        return base + exact + w.astype(np.float64) / (1 << b) * float(self.clock.period)

    # -- files -----------------------------------------------------------------------------
    @classmethod
    def from_folder(cls, folder: str | os.PathLike[str], *, period_ns: int | None = None,
                    fps: Fraction | int | float | str | None = None, end: str = "loop",
                    mmap: bool = True) -> LightFieldSequence:
        """Read ``frame_NNNN/lightfield.npy`` + ``lightfield.json`` (one light field per
        content frame, in frame order) from ``folder``. The rate is ``period_ns``/``fps``,
        else ``fps`` from ``folder/manifest.json``; every frame's geometry must be the first's.
        """
        from renderer_sim.mixed_reality.outputs import load_lightfield

        root = Path(folder)
        if not root.is_dir():
            raise RendererFileNotFoundError(f"{root}: no such sequence folder")
        frames = sorted((p for p in root.iterdir()
                         if p.is_dir() and re.fullmatch(r"frame_\d+", p.name)),
                        key=lambda p: int(p.name[6:]))
        if not frames:
            raise RendererFileNotFoundError(f"{root}: no frame_NNNN/ folders (one light field "
                                            "per content frame)")
        nums = [int(p.name[6:]) for p in frames]
        if nums != list(range(len(nums))):
            gap = next(i for i, n in enumerate(nums) if n != i)
            raise RendererInputError(f"{root}: frame_{gap:04d}/ is missing (frames must be "
                                     f"numbered 0..{len(nums) - 1} without gaps)")
        if period_ns is None and fps is None:
            fps = _manifest_fps(root)
        lfs: list[LightField] = []
        for p in frames:
            if not (p / "lightfield.npy").exists():
                raise RendererFileNotFoundError(f"{p / 'lightfield.npy'}: missing; each "
                                                "frame_NNNN/ needs lightfield.npy and "
                                                "lightfield.json")
            try:
                lf = load_lightfield(p, mmap=mmap)
            except ValueError as e:
                raise RendererInputError(f"{p}: {e}") from None
            if lfs and (lf.geometry != lfs[0].geometry or lf.data.shape != lfs[0].data.shape):
                raise RendererInputError(f"{p}: its light field's geometry or shape differs "
                                         f"from {frames[0].name}'s; every frame must match")
            lfs.append(lf)
        data = np.stack([np.asarray(lf.data) for lf in lfs])
        return cls(data, lfs[0].geometry, period_ns=period_ns, fps=fps, end=end,
                   name=root.name)

    def save_folder(self, folder: str | os.PathLike[str]) -> Path:
        """Write :meth:`from_folder`'s format: ``frame_NNNN/`` per content frame and a
        ``manifest.json`` with the exact ``fps`` (``"num/den"``)."""
        from labio import write_atomic
        from renderer_sim.mixed_reality.outputs import save_lightfield

        root = Path(folder)
        root.mkdir(parents=True, exist_ok=True)
        for f in range(self.n_frames):
            save_lightfield(root / f"frame_{f:04d}", np.asarray(self.data[f]), self.geometry)
        fps = self.clock.fps
        man = {"format": "latency-lab.lightfield-sequence", "version": 1,
               "frames": self.n_frames, "fps": f"{fps.numerator}/{fps.denominator}"}
        write_atomic(root / "manifest.json", (json.dumps(man, indent=2) + "\n").encode())
        return root


def _manifest_fps(root: Path) -> Any:
    man = root / "manifest.json"
    if not man.exists():
        raise RendererInputError(f"{root}: no manifest.json with the frame rate; pass "
                                 "period_ns or fps")
    try:
        fps = json.loads(man.read_text()).get("fps")
    except (OSError, ValueError, AttributeError) as e:
        raise RendererInputError(f"{man}: not a readable JSON manifest ({e})") from None
    if fps is None:
        raise RendererInputError(f"{man}: has no field fps; pass period_ns or fps")
    if isinstance(fps, str | int | float) and not isinstance(fps, bool):
        return fps
    raise RendererInputError(f"{man}: field fps must be a number or 'num/den', got {fps!r}")


def value_sequence(n_frames: int, geometry: LightFieldGeometry, *, period_ns: int | None = None,
                   fps: Fraction | int | float | str | None = None, end: str = "loop",
                   ) -> LightFieldSequence:
    """The test sequence whose content frame ``f`` is filled with the value ``f`` (mod 256):
    what a line draws tells which frames it chose and how it blended them."""
    g = geometry
    vals = (np.arange(n_frames) % 256).astype(np.uint8)
    data = np.ascontiguousarray(np.broadcast_to(
        vals[:, None, None, None], (n_frames, g.n_views, g.height_px, g.width_px)))

    return LightFieldSequence(data, g, period_ns=period_ns, fps=fps, end=end,
                              name=f"values:{n_frames}")
