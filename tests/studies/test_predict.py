"""Table 1's naive predictors (``studies/predict.py``), on encoder traces whose predictions are
known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from smaweb.studies import predict

N = 1000  # 5 s at 5 ms: past the 1 s horizon's start and end
WARM = 400
TS = 0.005  # the loop's period, s


def no_model(ks: np.ndarray, H: int) -> np.ndarray:
    """The active model's column, unused here: the baselines know only the encoder."""
    return np.zeros(ks.size)


def test_hold_and_linear_extrapolation_on_a_ramp_and_a_parabola():
    t = np.arange(N) * TS
    d_model = np.zeros(N)
    # a ramp y = c t: linear extrapolation y_k + (y_k - y_{k-H}) is exact; holding y_k misses by
    # c H (by hand)
    c = 2e-3  # m/s
    out = predict.errors(c * t, d_model, WARM, TS, no_model)
    for h_s, hold, linear in zip(
        out["horizon_s"], out["err_pred_hold_mm"], out["err_pred_linear_mm"], strict=True
    ):
        assert hold == pytest.approx(1e3 * c * h_s, rel=1e-9)
        assert linear == pytest.approx(0.0, abs=1e-9)
    # a parabola y = a t^2: y(t + H) - 2 y(t) + y(t - H) = 2 a H^2, whatever t (by hand)
    a = 1e-3  # m/s^2
    out = predict.errors(a * t * t, d_model, WARM, TS, no_model)
    for h_s, linear in zip(out["horizon_s"], out["err_pred_linear_mm"], strict=True):
        assert linear == pytest.approx(1e3 * 2 * a * h_s * h_s, rel=1e-6)
