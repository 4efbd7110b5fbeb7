"""Open-loop prediction over a horizon: does the active model predict the wire better than the
nominal model does? (Table 1's measure of modeling, next to (20); docs/design.md defines it.)

At a start sample k of an open-loop run (the input u known ahead, as on Table 1's sine current):

- **active model**: its prior state ``Z^a_{k+1|k}`` (12), after the update with ``y_k`` and the
  predict with ``v_k``, is propagated by (12) with the estimated error f held (the random walk's
  expectation) and the input the model expects along the *predicted* state,
  ``v_j = L_a^3 c + gamma u_j`` at ``(x1_j, z_j)`` (``linearize.model_input``; x1 from the
  nominal model, driven by the known u), to ``z1_{k+H|k}``;
- **nominal model**: ``y_k + d_model(k + H) - d_model(k)``, its own displacement over the same
  horizon from the same measured start;
- two naive predictors, which know nothing of the wire but the encoder: **hold**, ``y_k``, and
  **linear** extrapolation, ``y_k + (y_k - y_{k-H})``. A model earns its name where it predicts
  better than these.

``err_pred_*_mm`` is the mean of ``|prediction - y_{k+H}|`` over the start samples after the
warm-up period, every ``STRIDE_S`` s. H = 1 sample is (20)'s Err_estm.
"""

from __future__ import annotations

import numpy as np

from ..engine import linearize

HORIZONS_S = (0.1, 1.0)
STRIDE_S = {0.1: 0.05, 1.0: 0.25}  # start samples every 50 ms (0.1 s) and 0.25 s (1 s)
PREDICTORS = ("model", "active", "hold", "linear")  # Table 1's columns, in its order


class Log:
    """What a prediction from each sample needs: u, the nominal model's state, the prior."""

    def __init__(self, n: int):
        self.u = np.empty(n)
        self.model: list = [None] * n
        self.prior: list = [None] * n

    def add(self, k: int, u: float, loop) -> None:
        """After step k of ``loop`` (a ``ClosedLoop``): the model state it used, its prior."""
        self.u[k] = u
        self.model[k] = loop.model.state
        self.prior[k] = list(loop.am.x)


def _propagate(x: list, steps: range, log: Log, chain, w, from_position: bool) -> float:
    """z1 after the steps j of ``steps`` by (12), each with v_j along the predicted state and f
    held. ``chain`` is (A^a, B^a, Ts) with A, B as nested lists: for a 6-state step plain Python
    beats numpy. The errors (f2, f3) are x[4], x[5] (full measurement) or (0, x[3])."""
    A, B, ts = chain
    n = len(x)
    imp = linearize.Implicit(ts, x[4], x[5]) if n == 6 else linearize.Implicit(ts, 0.0, x[3])
    for j in steps:
        s = log.model[j]
        z = (s.x1, x[0], x[1], x[2])
        v = linearize.model_input(log.u[j], z, s.branch, w, from_position, imp)
        x = [sum(A[i][m] * x[m] for m in range(n)) + B[i] * v for i in range(n)]
    return x[0]


def python_predictor(log: Log, loop):
    """``active(ks, H)`` for :func:`errors` by :func:`_propagate`: the checked path."""
    chain = (loop.am.A.tolist(), loop.am.B.tolist(), loop.ts)
    from_position = loop.params.controller.phase_from == "position"

    def active(ks: np.ndarray, H: int) -> np.ndarray:
        return np.array(
            [
                _propagate(log.prior[k], range(k + 1, k + H), log, chain, loop.wire, from_position)
                for k in ks
            ]
        )

    return active


def errors(y: np.ndarray, d_model: np.ndarray, warm: int, ts: float, active) -> dict:
    """``horizon_s`` and ``err_pred_{model,active,hold,linear}_mm`` (lists, one per horizon).
    ``active(ks, H)`` is the active model's z1_{k+H|k} from each start k of ``ks``."""
    out: dict = {"horizon_s": []} | {f"err_pred_{m}_mm": [] for m in PREDICTORS}
    for h_s in HORIZONS_S:
        H, stride = round(h_s / ts), max(1, round(STRIDE_S[h_s] / ts))
        ks = np.arange(max(warm, H), y.size - H, stride)
        predicted = {
            "model": y[ks] + d_model[ks + H] - d_model[ks],
            "active": active(ks, H),
            "hold": y[ks],
            "linear": 2.0 * y[ks] - y[ks - H],
        }
        out["horizon_s"].append(h_s)
        for m in PREDICTORS:
            out[f"err_pred_{m}_mm"].append(1e3 * float(np.mean(np.abs(predicted[m] - y[ks + H]))))
    return out
