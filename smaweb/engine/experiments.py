"""The paper's experiments (Tables 1-3), faster than real time, on the simulated plant.

Each run discards its first reference (or current) period as warm-up and measures the
``experiment.periods`` periods after it. Runs are independent, so they go to a process pool;
every run uses ``loop.seed`` for the sensor noise, so the same seed gives the same JSON.
"""

from __future__ import annotations

import json
import math
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from . import metrics
from .closedloop import ClosedLoop
from .params import Params, with_values
from .plant import SimulatedPlant

TABLE1_HZ = (1 / 50, 1 / 20, 1 / 15)  # Table 1 / Fig. 6
TABLE2_HZ = (1 / 10, 1 / 20, 1 / 30)  # Table 2 / Fig. 7, load 0.5 kg
TABLE3_KG = (0.1, 0.3, 0.5, 0.8, 1.0)  # Table 3 / Fig. 9, f = 1/20 Hz
TRACE_EVERY = 10  # keep every 10th sample (50 ms) for the figures


def _steps(p: Params, f: float) -> tuple[int, int]:
    """(total steps, warm-up steps): one warm-up period then ``experiment.periods``."""
    per = round(1.0 / f / p.loop.ts_s)
    return per * (1 + p.experiment.periods), per


def sine_current(t: float, f: float, p: Params) -> float:
    """Table 1's open-loop input: i from current_min_a up to current_max_a and back, as u = i^2."""
    lo, hi = p.openloop.current_min_a, p.openloop.current_max_a
    i = lo + (hi - lo) * 0.5 * (1.0 - math.cos(2 * math.pi * f * t))
    return i * i


def run_openloop(p: Params, f: float) -> dict:
    """Table 1: the reference model and the active model against the encoder, open loop."""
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


def run_tracking(p: Params, compensated: bool) -> dict:
    """One tracking run of (22) under SFC or AM-SFC: Err_track (21) and the saturation share."""
    p = with_values(p, {"controller.compensation": compensated})
    loop = ClosedLoop(p, SimulatedPlant(p), steady=True)
    n, warm = _steps(p, p.reference.frequency_hz)
    cols = np.empty((n, 4))
    sat = np.empty(n, dtype=bool)
    for k in range(n):
        rec, _ = loop.step()
        cols[k] = rec.t, rec.r, rec.y, rec.u
        sat[k] = rec.saturated
    m = cols[warm:]
    return {
        "err_mm": 1e3 * metrics.mean_abs_error(m[:, 2], m[:, 1]),  # (21)
        "saturation_pct": metrics.saturation_pct(sat[warm:]),
        "trace": cols[::TRACE_EVERY].tolist(),
    }


def _job(args):
    kind, p, extra = args
    if kind == "openloop":
        return run_openloop(p, extra)
    return run_tracking(p, extra)


def _cost(job) -> float:
    """Simulated seconds of one job."""
    kind, p, extra = job
    f = extra if kind == "openloop" else p.reference.frequency_hz
    return (1 + p.experiment.periods) / f


def run_jobs(jobs, workers: int, progress=None) -> list[dict]:
    """Results in the order of ``jobs``; the longest runs start first so both cores stay busy.

    ``progress(done_s, total_s)``, if given, is called after each job with the simulated
    seconds done so far and in all.
    """
    total, done = sum(_cost(j) for j in jobs), 0.0
    if workers <= 1:
        out = []
        for j in jobs:
            out.append(_job(j))
            done += _cost(j)
            if progress is not None:
                progress(done, total)
        return out
    order = sorted(range(len(jobs)), key=lambda i: -_cost(jobs[i]))
    with ProcessPoolExecutor(max_workers=workers) as ex:
        futures = {ex.submit(_job, jobs[i]): i for i in order}
        for fut in as_completed(futures):
            done += _cost(jobs[futures[fut]])
            if progress is not None:
                progress(done, total)
        by_index = {i: fut.result() for fut, i in futures.items()}
        return [by_index[i] for i in range(len(jobs))]


def conditions(name: str, p: Params) -> list:
    """The jobs of one experiment: ("openloop", p, f) or ("track", p, compensated)."""
    if name == "table1":
        return [("openloop", p, f) for f in TABLE1_HZ]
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
    return [("track", c, comp) for c in conds for comp in (False, True)]


def rows_of(name: str, jobs, out) -> list[dict]:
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
    for i in range(0, len(jobs), 2):
        p, sfc, am = jobs[i][1], out[i], out[i + 1]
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


def run(names: list[str], p: Params, workers: int = 2, progress=None) -> tuple[dict, dict]:
    """Run the experiments ``names`` in one pool; returns (result for the JSON, traces).

    One pool runs every job, so each experiment's ``wall_s`` is the pool's wall time shared
    in proportion to its simulated seconds. ``progress``: see :func:`run_jobs`.
    """
    jobs = {name: conditions(name, p) for name in names}
    flat = [j for name in names for j in jobs[name]]
    t0 = time.perf_counter()
    out = run_jobs(flat, workers, progress)
    wall = time.perf_counter() - t0
    total = sum(_cost(j) for j in flat)
    result, traces, i = {}, {}, 0
    for name in names:
        n = len(jobs[name])
        rows = rows_of(name, jobs[name], out[i : i + n])
        i += n
        traces[name] = [r.pop("_traces") for r in rows]
        sim = sum(_cost(j) for j in jobs[name])
        result[name] = {"simulated_s": sim, "wall_s": wall * sim / total, "rows": rows}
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


def main(args, p: Params) -> int:
    names = ["table1", "table2", "table3"] if args.name == "all" else [args.name]
    t0 = time.perf_counter()
    result, traces = run(names, p, args.workers)
    wall = time.perf_counter() - t0
    for name in names:
        print(format_table(name, result[name]["rows"], p) + "\n")
    sim = sum(r["simulated_s"] for r in result.values())
    print(
        f"simulated {sim:.0f} s in {wall:.2f} s wall ({args.workers} workers): "
        f"{sim / wall:.0f}x real time"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    if args.plot:
        from . import figures

        for path in figures.write_all(Path(args.plot), result, traces):
            print(f"wrote {path}")
    return 0
