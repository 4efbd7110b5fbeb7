"""Performance indices: Err (20), Err_track (21) and the share of steps in saturation.

:func:`err_track_mm` is the one sample rule for (21), used by the dashboard, ``smaweb run``, the
Replay tab and the experiments alike: the samples from ``t_from`` on (the end of the warm-up
period, or the start of the window shown) that are valid (a sample arrived, ``ok``) and, when
``controller`` is given, that ran under the controller of the last such sample.
"""

from __future__ import annotations

import numpy as np

from .control import AMSFC
from .guard import LEAD_DEG


def mean_abs_error(x, x_ref) -> float:
    """(20) and (21): (1/N) sum |x_i - x_ref_i|, in the unit of the inputs."""
    x, x_ref = np.asarray(x, dtype=float), np.asarray(x_ref, dtype=float)
    if x.shape != x_ref.shape or x.size == 0:
        raise ValueError(f"need two equal, non-empty series, got {x.shape} and {x_ref.shape}")
    return float(np.mean(np.abs(x - x_ref)))


def track_mask(t, ok=None, controller=None, *, t_from: float = 0.0) -> np.ndarray:
    """The samples Err_track (21) is taken over: ``t >= t_from``, ``ok`` (if given) and, if
    ``controller`` is given, the controller of the newest such sample."""
    m = np.asarray(t, dtype=float) >= t_from
    if ok is not None:
        m &= np.asarray(ok, dtype=float) > 0.5
    if controller is not None and m.any():
        c = np.asarray(controller)
        m &= c == c[np.flatnonzero(m)[-1]]
    return m


def err_track_mm(t, y, r, ok=None, controller=None, *, t_from: float = 0.0) -> float:
    """Err_track (21) in mm over :func:`track_mask`'s samples; NaN when there are none.

    ``t`` in s, ``y`` (measured) and ``r`` (reference) in m, equal-length arrays.
    """
    m = track_mask(t, ok, controller, t_from=t_from)
    if not m.any():
        return float("nan")
    return 1e3 * mean_abs_error(np.asarray(y)[m], np.asarray(r)[m])


def reduction_pct(err_before: float, err_after: float) -> float:
    """Table 1-3's 'reduced': 100 (1 - after / before)."""
    return 100.0 * (1.0 - err_after / err_before) if err_before > 0 else float("nan")


def saturation_pct(saturated) -> float:
    """Share of steps in which u was clipped to 0 or u_max, in percent."""
    s = np.asarray(saturated, dtype=bool)
    return 100.0 * float(s.mean()) if s.size else float("nan")


def share_pct(flags, mask) -> float:
    """Share of the masked steps whose flag is set, in percent (NaN when none are masked)."""
    return saturation_pct(np.asarray(flags, dtype=float)[mask] > 0.5)


def lag_s(t, r, y, period_s: float, mask) -> float:
    """How far the fundamental of ``y`` trails that of ``r`` (s, in [-period/4, 3 period/4): a
    lead of more than a quarter period is read as a lag, as ``guard.lag_deg`` reads it), both
    fitted by least squares as a sine of the period ``period_s`` plus a constant over the
    masked samples; NaN where either has no swing at that period (under 1 um)."""
    t, r, y = (np.asarray(a, dtype=float)[mask] for a in (t, r, y))
    if t.size < 3:
        return float("nan")
    w = 2.0 * np.pi / period_s
    X = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    (rs, rc), (ys, yc) = np.linalg.lstsq(X, np.column_stack([r, y]), rcond=None)[0][:2].T
    if min(np.hypot(rs, rc), np.hypot(ys, yc)) < 1e-6:
        return float("nan")
    phase = np.angle(complex(rs, rc) / complex(ys, yc))  # r's phase less y's, (-pi, pi]
    lead = period_s * LEAD_DEG / 360.0
    return float((phase / w + lead) % period_s - lead)


def tracking_summary(c, t_from: float, controller=None) -> dict[str, float]:
    """Err_track (21) and the shares of steps saturated, on the gamma floor and in the
    temperature hold, over :func:`track_mask`'s samples of the columns ``c`` (``t``, ``y``,
    ``r``, ``ok``, ``saturated``, ``floored``, ``held``); and the same mean |y - r| over the
    steps where the law acted (none of the three: the model had authority over u)."""
    m = track_mask(c["t"], c["ok"], controller, t_from=t_from)
    acting = m & ~np.any([np.asarray(c[k]) > 0.5 for k in ("saturated", "floored", "held")], 0)
    e = np.abs(np.asarray(c["y"]) - np.asarray(c["r"]))
    guard = {}
    if "cancel" in c:  # the saturation guard: AM-SFC's samples with the cancellation down
        down = (np.asarray(c["cancel"]) < 0.5) & (np.asarray(c["controller"]) == AMSFC)
        guard["stood_down_pct"] = share_pct(down, m)
    return guard | {
        "err_mm": err_track_mm(c["t"], c["y"], c["r"], c["ok"], controller, t_from=t_from),
        "saturation_pct": share_pct(c["saturated"], m),
        "gamma_floor_pct": share_pct(c["floored"], m),
        "hold_pct": share_pct(c["held"], m),
        "acting_pct": 100.0 * float(acting.sum()) / max(int(m.sum()), 1),
        "err_acting_mm": 1e3 * float(e[acting].mean()) if acting.any() else float("nan"),
    }


def complete_periods(t_first: float, t_now: float, period_s: float, n: int):
    """``(t_from, t_to, m)``: the last ``m <= n`` whole reference periods within ``[t_first,
    t_now]`` (periods start at t = 0, where the reference's phase is 0); m = 0 if none fits."""
    if not period_s > 0:
        return 0.0, 0.0, 0
    k = int(np.floor(t_now / period_s + 1e-9))  # the periods that have ended
    first = int(np.ceil(t_first / period_s - 1e-9))  # the first that starts within the data
    m = max(0, min(n, k - first))
    return (k - m) * period_s, k * period_s, m


def err_track_by_controller(t, r, runs, t_from: float, t_to: float) -> dict[int, tuple]:
    """Err_track (21) of each controller over ``t_from <= t < t_to``, pooled over ``runs``.

    ``runs``: ``(y, ok, controller)`` of each loop on the same times ``t`` and reference ``r``
    (the live loop and its twin): a sample counts for the controller that ran it, in whichever
    loop, so a controller's figure goes on across a switch. Returns ``{code: (err_mm,
    seconds)}``, ``seconds`` the time its samples cover (the period's length when one loop ran
    it throughout).
    """
    t, r = np.asarray(t, dtype=float), np.asarray(r, dtype=float)
    span = (t >= t_from) & (t < t_to)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    errs: dict[int, list] = {}
    for y, ok, ctl in runs:
        ctl = np.asarray(ctl, dtype=float)
        m = span & (np.asarray(ok, dtype=float) > 0.5) & np.isfinite(ctl)
        e = np.abs(np.asarray(y, dtype=float) - r)
        for code in np.unique(ctl[m]):
            sel = m & (ctl == code)
            errs.setdefault(int(code), []).append(e[sel])
    out = {}
    for code, parts in errs.items():
        e = np.concatenate(parts)
        out[code] = (1e3 * float(e.mean()), e.size * dt)
    return out


def temperature_summary(T_true, T_est, cutoff_c: float) -> dict[str, float]:
    """The true wire's hottest temperature (degC), the share of steps it spent at or above the
    cut-off (percent) and by how much the cut-off's estimate was below it at most (K), over
    every step of a run: the wire's safety knows no warm-up."""
    T_true, T_est = np.asarray(T_true, dtype=float), np.asarray(T_est, dtype=float)
    return {
        "t_max_c": float(T_true.max()),
        "above_cutoff_pct": saturation_pct(T_true >= cutoff_c),
        "t_est_low_k": float(np.max(T_true - T_est)),
    }
