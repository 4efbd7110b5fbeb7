"""Performance indices: Err (20), Err_track (21) and the share of steps in saturation."""

from __future__ import annotations

import numpy as np


def mean_abs_error(x, x_ref) -> float:
    """(20) and (21): (1/N) sum |x_i - x_ref_i|, in the unit of the inputs."""
    x, x_ref = np.asarray(x, dtype=float), np.asarray(x_ref, dtype=float)
    if x.shape != x_ref.shape or x.size == 0:
        raise ValueError(f"need two equal, non-empty series, got {x.shape} and {x_ref.shape}")
    return float(np.mean(np.abs(x - x_ref)))


def reduction_pct(err_before: float, err_after: float) -> float:
    """Table 1-3's 'reduced': 100 (1 - after / before)."""
    return 100.0 * (1.0 - err_after / err_before) if err_before > 0 else float("nan")


def saturation_pct(saturated) -> float:
    """Share of steps in which u was clipped to 0 or u_max, in percent."""
    s = np.asarray(saturated, dtype=bool)
    return 100.0 * float(s.mean()) if s.size else float("nan")
