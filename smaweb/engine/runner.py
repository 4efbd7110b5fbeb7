"""``smaweb run --rig URL|sim --duration S [--json PATH] [--record PATH]``: a headless closed loop.

The loop is ``ClosedLoop.step`` once per period. A rig paces it (``SerialRig.command`` waits for
the next telemetry); the embedded simulation is paced here by absolute deadlines
``t0 + k Ts / speed``, so a late period does not shift the ones after it. SIGINT and SIGTERM end
the loop at the next period; the finally clause commands u = 0 (the rig sends it and closes).

The result has the row fields of ``smaweb experiment track`` for the controller that ran (the
other's are null), the first reference period discarded as warm-up, plus the link statistics
and every fault episode with the time it took to reach the safe state u = 0.
"""

from __future__ import annotations

import csv
import json
import math
import signal
import sys
import time

from . import metrics
from .closedloop import ClosedLoop, StepRecord
from .params import Params
from .plant import SimulatedPlant
from .reference import period_s

CONNECT_S = 5.0  # how long to wait for the rig's first handshake before running in safe state
RECORD_FIELDS = ("wall", "t", "r", "y", "u", "z1", "f3", "ok", "saturated", "tel_seq", "cmd_seq",
                 "state")  # fmt: skip


def make_plant(url: str, p: Params):
    if url == "sim":
        return SimulatedPlant(p)
    from .rig import SerialRig

    return SerialRig(url, p)


class Stop:
    """Set by SIGINT/SIGTERM; the loop ends at the next period."""

    def __init__(self) -> None:
        self.signal: str | None = None

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on)

    def _on(self, signum, frame) -> None:
        self.signal = signal.Signals(signum).name


def run_loop(cl: ClosedLoop, plant, n_steps: int, stop: Stop, speed: float = 1.0) -> list:
    """n_steps periods; rows (wall, StepRecord, tel_seq, cmd_seq, state) for the record."""
    rows = []
    paced = getattr(plant, "paced", False)
    period = cl.ts / speed
    t0 = time.monotonic()
    for k in range(n_steps):
        if stop.signal:
            break
        rec, _ = cl.step()
        state = getattr(plant, "state", "sim")
        rows.append((time.time(), rec, getattr(plant, "tel_seq", k), getattr(plant, "cmd_seq", k),
                     state))  # fmt: skip
        if not paced:
            wait = t0 + (k + 1) * period - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            elif wait < -10 * period:  # far behind (the machine stalled): start afresh
                t0 = time.monotonic() - (k + 1) * period
    return rows


def safe_episodes(rows: list) -> list[dict]:
    """Each run of periods without a valid sample: how soon u = 0 was commanded after the last
    valid one (in periods and in ms of wall time), and whether the link came back."""
    out, i = [], 1
    while i < len(rows):
        if rows[i][1].ok or not rows[i - 1][1].ok:
            i += 1
            continue
        start, last_ok_wall = i, rows[i - 1][0]
        j = i
        while j < len(rows) and rows[j][1].u != 0.0:
            j += 1
        while i < len(rows) and not rows[i][1].ok:
            i += 1
        safe = j if j < len(rows) else None
        out.append({
            "first_bad_wall": rows[start][0],
            "last_ok_wall": last_ok_wall,
            "safe_wall": rows[safe][0] if safe is not None else None,
            "periods_to_safe": (safe - start + 1) if safe is not None else None,
            "bad_periods": i - start,
            "recovered": i < len(rows),
            "state": rows[start][4],
        })  # fmt: skip
    return out


def summarise(records: list[StepRecord], p: Params) -> dict:
    """The ``experiment track`` row for the controller that ran, after one warm-up period."""
    warm = period_s(p.reference)
    kept = [r for r in records if r.t >= warm and r.ok]
    am = p.controller.compensation
    err = sat = None
    if kept:
        err = 1e3 * metrics.mean_abs_error([r.y for r in kept], [r.r for r in kept])  # (21)
        sat = metrics.saturation_pct([r.saturated for r in kept])
    return {
        "frequency_hz": p.reference.frequency_hz,
        "load_kg": p.plant.load_kg,
        "err_sfc_mm": None if am else err,
        "err_amsfc_mm": err if am else None,
        "reduction_pct": None,  # needs both controllers: smaweb experiment track
        "saturation_sfc_pct": None if am else sat,
        "saturation_amsfc_pct": sat if am else None,
        "samples": len(kept),
    }


def write_record(path: str, rows: list) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(RECORD_FIELDS)
        for wall, r, tel, cmd, state in rows:
            w.writerow((f"{wall:.6f}", f"{r.t:.6f}", r.r, r.y, r.u, r.z1, r.f3, int(r.ok),
                        int(r.saturated), tel, cmd, state))  # fmt: skip


def _clean(x):
    """JSON without NaN: a NaN or inf becomes null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


def report(rows: list, p: Params, plant, wall_s: float, stop: Stop) -> dict:
    records = [r[1] for r in rows]
    run = {
        "rig": getattr(plant, "url", "sim"),
        "simulated_s": (records[-1].t - records[0].t + p.loop.ts_s) if records else 0.0,
        "wall_s": wall_s,
        "rows": [summarise(records, p)],
        "periods": len(records),
        "stopped_by": stop.signal,
        "safe_state": safe_episodes(rows),
    }
    if hasattr(plant, "stats"):
        run["link"] = plant.stats()
        run["events"] = list(plant.events)
    return {"run": _clean(run)}


def say(run: dict) -> None:
    """One line per fault episode on stderr: the link state and how soon u was 0."""
    for e in run["safe_state"]:
        if e["periods_to_safe"] is None:
            continue
        ms = 1e3 * (e["safe_wall"] - e["last_ok_wall"])
        back = "recovered" if e["recovered"] else "not recovered"
        print(f"smaweb run: link {e['state']}: safe state u = 0 after {e['periods_to_safe']} "
              f"period(s), {ms:.1f} ms after the last valid sample; {e['bad_periods']} "
              f"period(s) without a sample, {back}", file=sys.stderr)  # fmt: skip


def main(args, params: Params) -> int:
    stop = Stop()
    stop.install()
    plant = make_plant(args.rig, params)
    if hasattr(plant, "wait_state") and not plant.wait_state("connected", CONNECT_S):
        print(f"smaweb run: rig {args.rig} not connected ({plant.reason}); running in the safe "
              "state until it is", file=sys.stderr)  # fmt: skip
    n = max(1, round(args.duration / params.loop.ts_s))
    t0 = time.monotonic()
    try:
        cl = ClosedLoop(params, plant)
        rows = run_loop(cl, plant, n, stop, params.loop.speed if args.rig == "sim" else 1.0)
    finally:
        plant.command(0.0) if args.rig == "sim" else plant.close()
    out = report(rows, params, plant, time.monotonic() - t0, stop)
    say(out["run"])
    if getattr(args, "record", None):
        write_record(args.record, rows)
    text = json.dumps(out, indent=1)
    print(text, flush=True)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    return 0
