"""The simulator's figures, drawn as the report figures are (:mod:`analysis.figures`: a PNG
at 300 dpi and an SVG, journal widths, laid out once, nothing clipped).

* :func:`difference_strip_figure`: rendered frames above their difference from the ideal
  frame, on a diverging colour scale centred on 0 with a colour bar (the demo's frame strip);
* :func:`latency_across_frame_figure`: a frame's latency down the raster lines, first and
  last pixel (``latency-lab replay``);
* :func:`registration_figure`: the swim and the registration error over time, each in its
  own panel, the legend saying where the two coincide (``latency-lab replay``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from analysis.figures import DOUBLE_IN, SINGLE_IN, _figure, _limits, _save, _style

__all__ = ["difference_strip_figure", "latency_across_frame_figure", "registration_figure"]


# --------------------------------------------------------------------------- images
def difference_strip_figure(columns: Sequence[tuple[np.ndarray, np.ndarray, str, str]],
                            path: Path, *, title: str = "", limit: float | None = None,
                            units: str = "grey levels") -> Path:
    """Frames above their difference from the ideal frame, one column each
    (``(image, difference, title, difference title)``; images in 0..255): the differences
    in a diverging colour map centred on 0 (``limit``: the colour scale's +- end, default the
    largest |difference|), with a colour bar in ``units``."""
    from matplotlib.colors import TwoSlopeNorm

    n = max(len(columns), 1)
    lim = limit if limit is not None else max(
        (float(np.nanmax(np.abs(d))) for _, d, _, _ in columns if d.size), default=1.0)
    lim = lim if lim > 0 else 1.0
    h0 = columns[0][0].shape[0] / max(columns[0][0].shape[1], 1) if columns else 1.0
    width = DOUBLE_IN if n > 1 else SINGLE_IN
    panel = (width - 0.8) / n
    with _style():
        fig = _figure(width, 0.7 + 2 * panel * h0 + 0.5)
        axes = fig.subplots(2, n, squeeze=False)
        norm = TwoSlopeNorm(vcenter=0.0, vmin=-lim, vmax=lim)
        im = None
        for j, (img, diff, top, bottom) in enumerate(columns):
            axes[0, j].imshow(img, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
            axes[0, j].set_title(top)
            im = axes[1, j].imshow(diff, cmap="RdBu_r", norm=norm, interpolation="nearest")
            axes[1, j].set_title(bottom)
            for ax in axes[:, j]:
                ax.set_xticks([])
                ax.set_yticks([])
                for sp in ax.spines.values():
                    sp.set_visible(False)
        if im is not None:
            cb = fig.colorbar(im, ax=list(axes[1, :]), location="right", shrink=1.0,
                              fraction=0.05, pad=0.02)
            cb.set_label(f"difference ({units})")
        if title:
            fig.suptitle(title)
        return _save(fig, path)


# --------------------------------------------------------------------------- replay
def _coincide(a: np.ndarray, b: np.ndarray, rel: float = 0.01) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    if not ok.any():
        return False
    both = np.concatenate([a[ok], b[ok]])
    span = float(both.max() - both.min()) or float(np.abs(both).max()) or 1.0
    return float(np.max(np.abs(a[ok] - b[ok]))) <= rel * span


def latency_across_frame_figure(line: np.ndarray, first_ms: np.ndarray, last_ms: np.ndarray,
                                path: Path, *, title: str = "") -> Path:
    """Latency of the first and last pixel of each raster line; where the two curves
    coincide (within 1 % of the plotted range) both stay visible (a wide pale line under a
    dashed one with markers) and the legend says so."""
    same = _coincide(first_ms, last_ms)
    d = float(np.nanmax(np.abs(np.asarray(last_ms, float) - np.asarray(first_ms, float))))\
        if np.size(first_ms) else 0.0
    with _style():
        fig = _figure(DOUBLE_IN, 2.8)
        ax = fig.subplots()
        ax.plot(line, first_ms, "-", color="C0", lw=2.2, alpha=0.55, zorder=2,
                label="first pixel of the line")
        every = max(1, len(line) // 25)
        ax.plot(line, last_ms, "--", color="C1", lw=1.0, zorder=3, marker="x", ms=3,
                markevery=every,
                label="last pixel of the line" + (f" (equal to the first within {d:.3g} ms: "
                                                  "the curves coincide)" if same else ""))
        ax.set_xlabel("raster line")
        ax.set_ylabel("motion-to-photon latency (ms)")
        v = np.concatenate([np.asarray(first_ms, float), np.asarray(last_ms, float)])
        v = v[np.isfinite(v)]
        if v.size:
            ax.set_ylim(*_limits(float(v.min()), float(v.max()), 0.08))
        if np.size(line):
            ax.set_xlim(*_limits(float(np.min(line)), float(np.max(line)), 0.01))
        ax.set_title(title)
        fig.legend(loc="outside lower center", ncol=2)
        return _save(fig, path)


def registration_figure(t_s: np.ndarray, swim_px: np.ndarray, s_err: np.ndarray, path: Path,
                        *, title: str = "") -> Path:
    """The swim (px) and the registration error (views) over time, each in its own panel
    over a shared time axis (the two are often proportional, and on twin axes one curve hid
    the other); the legend says when they are proportional (one a fixed multiple of the
    other)."""
    sw, se = np.asarray(swim_px, float), np.asarray(s_err, float)
    ok = np.isfinite(sw) & np.isfinite(se) & (np.abs(se) > 0)
    k = float(np.median(sw[ok] / se[ok])) if ok.any() else math.nan
    prop = bool(ok.any()) and math.isfinite(k) and k != 0 and _coincide(sw, k * se)
    with _style():
        fig = _figure(DOUBLE_IN, 3.6)
        a1, a2 = fig.subplots(2, 1, sharex=True)
        a1.plot(t_s, sw, "-", color="C0", lw=1.0, label="swim RMS (px)")
        a2.plot(t_s, se, "--", color="C1", lw=1.0, label="registration error RMS (views)"
                + (f"; equal to the swim / {k:.4g} px per view (overlaid, the curves "
                   "coincide)" if prop else ""))
        for ax, v in ((a1, sw), (a2, se)):
            f = v[np.isfinite(v)]
            if f.size:
                ax.set_ylim(*_limits(min(0.0, float(f.min())), float(f.max()), 0.06))
        if np.size(t_s):
            a2.set_xlim(*_limits(float(np.min(t_s)), float(np.max(t_s)), 0.01))
        a1.set_ylabel("swim RMS (px)")
        a2.set_ylabel("error RMS (views)")
        a2.set_xlabel("time (s)")
        a1.set_title(title)
        fig.legend(loc="outside lower center", ncol=2)
        return _save(fig, path)
