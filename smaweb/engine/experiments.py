"""The paper's experiments (Tables 1-3), faster than real time, on the simulated plant.

Each run discards its first reference (or current) period as warm-up and measures the
``experiment.periods`` periods after it. A run is a small frozen object (:class:`OpenLoopRun`,
:class:`TrackingRun`) whose ``run()`` is a pure function of its parameters; the runs of a table
are independent, so ``smaweb.jobs`` hands them to a process pool. Every run uses ``loop.seed``
for the sensor noise, so the same seed gives the same JSON.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import metrics
from .closedloop import ClosedLoop
from .params import Params, with_values
from .plant import SimulatedPlant

TABLE1_HZ = (1 / 50, 1 / 20, 1 / 15)  # Table 1 / Fig. 6
TABLE2_HZ = (1 / 10, 1 / 20, 1 / 30)  # Table 2 / Fig. 7, load 0.5 kg
TABLE3_KG = (0.1, 0.3, 0.5, 0.8, 1.0)  # Table 3 / Fig. 9, f = 1/20 Hz
TRACE_EVERY = 10  # keep every 10th sample (50 ms) for the figures
NAMES = ("table1", "table2", "table3", "track")


def _steps(p: Params, f: float) -> tuple[int, int]:
    """(total steps, warm-up steps): one warm-up period then ``experiment.periods``."""
    per = round(1.0 / f / p.loop.ts_s)
    return per * (1 + p.experiment.periods), per


def sine_current(t: float, f: float, p: Params) -> float:
    """Table 1's open-loop input: i from current_min_a up to current_max_a and back, as u = i^2."""
    lo, hi = p.openloop.current_min_a, p.openloop.current_max_a
    i = lo + (hi - lo) * 0.5 * (1.0 - math.cos(2 * math.pi * f * t))
    return i * i


@dataclass(frozen=True)
class OpenLoopRun:
    """Table 1: the nominal model and the active model against the encoder, open loop."""

    p: Params
    frequency_hz: float

    @property
    def cost_s(self) -> float:
        """Simulated seconds."""
        return (1 + self.p.experiment.periods) / self.frequency_hz

    def run(self) -> dict:
        p, f = self.p, self.frequency_hz
        loop = ClosedLoop(p, SimulatedPlant(p), steady=True)
        n, warm = _steps(p, f)
        cols = np.empty((n, 4))
        for k in range(n):
            rec, _ = loop.step(u_open=sine_current(k * p.loop.ts_s, f, p))
            cols[k] = rec.t, rec.y, rec.d_model, rec.z1_prior
        m = cols[warm:]
        return {
            "frequency_hz": f,
            "err_model_mm": 1e3 * metrics.mean_abs_error(m[:, 2], m[:, 1]),  # (20)
            "err_estm_mm": 1e3 * metrics.mean_abs_error(m[:, 3], m[:, 1]),  # (20)
            "trace": cols[::TRACE_EVERY].tolist(),
        }


@dataclass(frozen=True)
class TrackingRun:
    """One tracking run of (22) under SFC or AM-SFC: Err_track (21) and the saturation share."""

    p: Params
    compensated: bool

    @property
    def cost_s(self) -> float:
        return (1 + self.p.experiment.periods) / self.p.reference.frequency_hz

    def run(self) -> dict:
        p = with_values(self.p, {"controller.compensation": self.compensated})
        loop = ClosedLoop(p, SimulatedPlant(p), steady=True)
        n, warm = _steps(p, p.reference.frequency_hz)
        cols = np.empty((n, 6))
        for k in range(n):
            rec, _ = loop.step()
            cols[k] = rec.t, rec.r, rec.y, rec.u, rec.ok, rec.saturated
        t, r, y, _, ok, sat = cols.T
        t_from = (warm - 0.5) * p.loop.ts_s  # the first period is warm-up
        return {
            "err_mm": metrics.err_track_mm(t, y, r, ok, t_from=t_from),  # (21)
            "saturation_pct": metrics.saturation_pct(sat[metrics.track_mask(t, ok, t_from=t_from)]),
            "trace": cols[::TRACE_EVERY, :4].tolist(),
        }


def conditions(name: str, p: Params) -> list[OpenLoopRun | TrackingRun]:
    """The runs of one experiment, SFC then AM-SFC for each tracking condition."""
    if name == "table1":
        return [OpenLoopRun(p, f) for f in TABLE1_HZ]
    if name == "table2":
        conds = [
            with_values(p, {"reference.frequency_hz": f, "plant.load_kg": 0.5}) for f in TABLE2_HZ
        ]
    elif name == "table3":
        conds = [
            with_values(p, {"reference.frequency_hz": 1 / 20, "plant.load_kg": m})
            for m in TABLE3_KG
        ]
    else:
        conds = [p]
    return [TrackingRun(c, comp) for c in conds for comp in (False, True)]


def rows_of(name: str, runs, out) -> list[dict]:
    """Table rows from the results of ``conditions(name, p)``."""
    if name == "table1":
        return [
            {
                "frequency_hz": r["frequency_hz"],
                "err_model_mm": r["err_model_mm"],
                "err_estm_mm": r["err_estm_mm"],
                "reduction_pct": metrics.reduction_pct(r["err_model_mm"], r["err_estm_mm"]),
                "_traces": r["trace"],
            }
            for r in out
        ]
    rows = []
    for i in range(0, len(runs), 2):
        p, sfc, am = runs[i].p, out[i], out[i + 1]
        rows.append(
            {
                "frequency_hz": p.reference.frequency_hz,
                "load_kg": p.plant.load_kg,
                "err_sfc_mm": sfc["err_mm"],
                "err_amsfc_mm": am["err_mm"],
                "reduction_pct": metrics.reduction_pct(sfc["err_mm"], am["err_mm"]),
                "saturation_sfc_pct": sfc["saturation_pct"],
                "saturation_amsfc_pct": am["saturation_pct"],
                "_traces": (sfc["trace"], am["trace"]),
            }
        )
    return rows


def assemble(names, runs: dict, out: list, wall_s: float) -> tuple[dict, dict]:
    """(result for the JSON, traces) from the results ``out`` of the runs of every experiment
    in ``names`` (in that order). ``wall_s`` is the pool's wall time, shared among the
    experiments in proportion to their simulated seconds."""
    total = sum(r.cost_s for name in names for r in runs[name])
    result, traces, i = {}, {}, 0
    for name in names:
        n = len(runs[name])
        rows = rows_of(name, runs[name], out[i : i + n])
        i += n
        traces[name] = [r.pop("_traces") for r in rows]
        sim = sum(r.cost_s for r in runs[name])
        result[name] = {"simulated_s": sim, "wall_s": wall_s * sim / total, "rows": rows}
    return result, traces


def format_table(name: str, rows: list[dict], p: Params) -> str:
    """The rows shaped like the paper's tables."""
    warm = f"(first period discarded as warm-up; {p.experiment.periods} periods measured)"
    if name == "table1":
        lines = [
            f"Table 1  Err_model / Err_estm (20), open-loop sine current, mm  {warm}",
            f"{'f (Hz)':>9} {'Err_model':>10} {'Err_estm':>10} {'Reduced':>9}",
        ]
        for r in rows:
            lines.append(
                f"{_hz(r['frequency_hz']):>9} {r['err_model_mm']:>10.4f} "
                f"{r['err_estm_mm']:>10.4f} {r['reduction_pct']:>8.2f}%"
            )
        return "\n".join(lines)
    title = {
        "table2": "Table 2  Err_track (21), load 0.5 kg",
        "table3": "Table 3  Err_track (21), f = 1/20 Hz",
        "track": "Track  Err_track (21)",
    }[name]
    lines = [
        f"{title}, mm  {warm}",
        f"{'f (Hz)':>9} {'load kg':>8} {'SFC':>9} {'AM-SFC':>9} {'Reduced':>9} "
        f"{'sat SFC':>8} {'sat AM':>8}",
    ]
    for r in rows:
        lines.append(
            f"{_hz(r['frequency_hz']):>9} {r['load_kg']:>8.2f} {r['err_sfc_mm']:>9.4f} "
            f"{r['err_amsfc_mm']:>9.4f} {r['reduction_pct']:>8.2f}% "
            f"{r['saturation_sfc_pct']:>7.1f}% {r['saturation_amsfc_pct']:>7.1f}%"
        )
    return "\n".join(lines)


def _hz(f: float) -> str:
    inv = 1.0 / f
    return f"1/{inv:.0f}" if abs(inv - round(inv)) < 1e-9 else f"{f:.4g}"
