"""Benchmarks of the staircases (``bench --only protocols.*``).

``protocols.staircase_bias``
    The default staircase design against simulated observers of known threshold (15 ms,
    Weibull slope 3.5): bias and SD of the threshold estimate against the number of
    reversals (goal: |bias| <= 1 ms at the default design), and the run time.
"""

from __future__ import annotations

from typing import Any

from protocols.validate import staircase_bias

__all__ = ["bench_staircase_bias"]


def bench_staircase_bias(*, quick: bool = False, repeat: int = 1) -> list[dict[str, Any]]:
    """Bias and SD of the default design's estimate against the number of reversals."""
    runs = 200 if quick else 2000
    rows = []
    for n_rev, used in ((8, 4), (12, 8), (16, 10), (20, 14), (24, 18)):
        r = staircase_bias(runs=runs, seed=3, n_reversals=n_rev, reversals_used=used)
        rows.append({"n_reversals": n_rev, "reversals_used": used,
                     "default_design": n_rev == 16,
                     "bias_ms": round(r["bias_ms"], 3), "sd_ms": round(r["sd_ms"], 3),
                     "bias_high_start_ms": round(r["staircase_bias_ms"][0], 3),
                     "bias_low_start_ms": round(r["staircase_bias_ms"][1], 3),
                     "trials_per_session": round(r["trials_mean"], 1), "runs": runs,
                     "seconds": round(r["seconds"], 3),
                     "goal_abs_bias_le_1ms_met": abs(r["bias_ms"]) <= 1.0})
    return rows
