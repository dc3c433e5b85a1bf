"""The sequence kernel: numba bit-exact with the numpy reference under hypothesis (clamped and
unclamped lines, nearest and linear, any weight bits, one or two content frames per line), and
a line with weight 0 is the 1-axis kernel's line of its frame."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim import RendererInputError, kernels
from renderer_sim.kernels_seq import render_seq_lines_fixed
from tests.hyp import examples


@settings(max_examples=examples(40), deadline=None)
@given(seed=st.integers(0, 2**32 - 1), frames=st.integers(1, 4), n=st.integers(2, 9),
       frac=st.integers(8, 16), wbits=st.integers(1, 8), nearest=st.booleans(),
       nch=st.sampled_from([1, 3]), lines=st.integers(1, 12))
def test_numba_equals_numpy(seed, frames, n, frac, wbits, nearest, nch, lines):
    wbits = min(wbits, frac)
    rng = np.random.default_rng(seed)
    h, w = 5, 17
    lfs = rng.integers(0, 256, (frames, n, h, w), dtype=np.uint8)
    one = 1 << frac
    ly = rng.permutation(12)[:lines].astype(np.int64)
    rows = rng.integers(0, h, lines).astype(np.int64)
    s0 = rng.integers(-2 * one, (n + 1) * one, lines).astype(np.int64)
    ds = rng.integers(-one // 3, one // 3 + 1, lines).astype(np.int64)
    ds[::3] = 0
    chan = rng.integers(0, nch, lines).astype(np.int64)
    f0 = rng.integers(0, frames, lines).astype(np.int64)
    f1 = rng.integers(0, frames, lines).astype(np.int64)
    wt = rng.integers(0, 1 << wbits, lines).astype(np.int64)
    wt[::2] = 0
    xa, xb = int(rng.integers(0, 4)), int(rng.integers(10, w + 1))
    outs = [np.zeros((12, 24, nch), np.uint8) for _ in range(2)]
    got = [render_seq_lines_fixed(lfs, o, ly, rows, s0, ds, chan, f0, f1, wt, 3, xa, xb, frac,
                                  wbits, nearest, k) for o, k in zip(outs, ("numpy", "numba"),
                                                                     strict=True)]
    assert np.array_equal(got[0], got[1])
    assert np.array_equal(outs[0], outs[1])
    # Weight 0: the 1-axis kernel's line of frame f0.
    z = wt == 0
    ref = np.zeros_like(outs[0])
    for k in np.flatnonzero(z):
        kernels.render_lines_fixed(lfs[f0[k]], ref, ly[k:k + 1], rows[k:k + 1], s0[k:k + 1],
                                   ds[k:k + 1], chan[k:k + 1], 3, xa, xb, frac, wbits, nearest,
                                   "numpy")
    assert np.array_equal(outs[0][ly[z]], ref[ly[z]])


def test_bad_frames_and_weights():
    lfs = np.zeros((2, 3, 2, 4), np.uint8)
    out = np.zeros((2, 4, 1), np.uint8)
    a = np.zeros(1, np.int64)
    for f0, wt, msg in [(np.array([2]), a, "f0"), (a, np.array([256]), "wt")]:
        with pytest.raises(RendererInputError, match=msg):
            render_seq_lines_fixed(lfs, out, a, a, a, a, a, f0, a, wt, 0, 0, 4, 16, 8)
