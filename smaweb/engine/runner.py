"""``smaweb run --rig URL|sim --duration S [--json PATH] [--record PATH]``: a headless closed loop.

The loop is the real-time ``loop.Engine`` (``ClosedLoop.step`` once per period). A rig paces it
(``SerialRig.command`` waits for the next telemetry); the embedded simulation runs to the
engine's absolute deadlines. SIGINT and SIGTERM end the loop at the next period; the engine's
stop and the rig's close command u = 0.

The result has the row fields of ``smaweb experiment track`` for the controller that ran (the
other's are null), the first reference period discarded as warm-up, plus the link statistics
and every fault episode with the time it took to reach the safe state u = 0.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from typing import NamedTuple

from . import metrics, recorder
from .loop import Engine
from .params import Params
from .plant import SimulatedPlant
from .reference import period_s
from .telemetry import INDEX

ENGINE_KEYS = ("steps", "overruns", "skipped", "late_p50_s", "late_p99_s", "compute_p99_s",
               "error")  # fmt: skip
CONNECT_S = 5.0  # how long to wait for the rig's first handshake before running in safe state
RECORD_EXTRA = ("wall_s", "tel_seq", "cmd_seq", "state")  # rig-link columns of --record


def make_plant(url: str, p: Params, wire=None):
    """The simulated plant (``wire``: its Wire, by default the mismatched plant's) for "sim",
    else the serial rig at ``url``; pyserial is imported only when a rig is asked for."""
    if url == "sim":
        return SimulatedPlant(p, wire=wire)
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


class Rec(NamedTuple):
    """The part of an engine telemetry row the summary and the record use."""

    t: float
    r: float
    y: float
    u: float
    z1: float
    f3: float
    ok: bool
    saturated: bool
    compute: float  # the step's duration, s (on a rig it includes the wait for telemetry)


def run_engine(p: Params, plant, n_steps: int, stop: Stop, rec=None) -> tuple[list, dict]:
    """n_steps periods through the real-time Engine; rows (wall, Rec, tel_seq, cmd_seq, state),
    ``wall`` being the wall-clock time (``time.time``) at which the step began: its sample.

    A paced plant (the rig) sets the rate itself, so the engine is given a sleep that returns
    at once; the simulation sleeps to the engine's absolute deadlines.
    """
    paced = getattr(plant, "paced", False)
    eng = Engine(p, plant, sleep_fn=(lambda s: None) if paced else time.sleep)
    rows: list = []
    done = threading.Event()
    ix = [INDEX[f] for f in Rec._fields]

    def listen(row: tuple) -> None:  # in the engine thread, right after each step
        r = Rec(*(row[i] for i in ix))
        kept = (
            time.time() - r.compute,  # the wall time at which the step began
            r,
            getattr(plant, "tel_seq", len(rows)),
            getattr(plant, "cmd_seq", len(rows)),
            getattr(plant, "state", "sim"),
        )
        if rec is not None:  # every step taken (the engine halts at n_steps)
            state = kept[4] if isinstance(kept[4], str) else "sim"  # sim: .state is physics
            rec.put(row, (f"{kept[0]:.6f}", kept[2], kept[3], state))  # queued (recorder.py)
        if len(rows) < n_steps:
            rows.append(kept)
        if len(rows) >= n_steps:
            eng.halt()  # no step n + 1: every command sent is in the rows and the record
            done.set()

    eng.add_listener(listen)
    eng.start()
    try:
        while not done.wait(0.05) and not stop.signal and eng.error is None:
            pass
    finally:
        eng.stop()  # ends the thread and commands u = 0
    status = eng.status()
    return rows, {k: status[k] for k in ENGINE_KEYS}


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


def summarise(records: list, p: Params) -> dict:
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


def _clean(x):
    """JSON without NaN: a NaN or inf becomes null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


def report(rows: list, p: Params, plant, wall_s: float, stop: Stop, engine: dict,
           link: dict | None) -> dict:  # fmt: skip
    records = [r[1] for r in rows]
    run = {
        "rig": getattr(plant, "url", "sim"),
        "simulated_s": (records[-1].t - records[0].t + p.loop.ts_s) if records else 0.0,
        "wall_s": wall_s,
        "rows": [summarise(records, p)],
        "periods": len(records),
        "stopped_by": stop.signal,
        "safe_state": safe_episodes(rows),
        "engine": engine,
    }
    if link is not None:
        run["link"] = link  # as the run ended, before the port was closed
        run["events"] = list(plant.events)
    return {"run": _clean(run)}


def say(run: dict) -> None:
    """On stderr: each long fault episode (a lost link, 10 periods or more), then a summary."""
    eps = run["safe_state"]
    for e in eps:
        if e["state"] in ("connected", "fault") and e["bad_periods"] < 10:
            continue
        when = "never" if e["safe_wall"] is None else (
            f"after {e['periods_to_safe']} period(s), "
            f"{1e3 * (e['safe_wall'] - e['last_ok_wall']):.1f} ms after the last valid sample"
        )  # fmt: skip
        back = "recovered" if e["recovered"] else "not recovered"
        print(f"smaweb run: link {e['state']}: safe state u = 0 {when}; {e['bad_periods']} "
              f"period(s) without a valid sample, {back}", file=sys.stderr)  # fmt: skip
    if eps:
        worst = max((e["periods_to_safe"] or 0) for e in eps)
        bad = sum(e["bad_periods"] for e in eps)
        print(f"smaweb run: {len(eps)} fault episode(s), {bad} period(s) without a valid sample, "
              f"u = 0 within {worst} period(s) each", file=sys.stderr)  # fmt: skip


def main(args, params: Params) -> int:
    stop = Stop()
    stop.install()
    plant = make_plant(args.rig, params)
    if hasattr(plant, "wait_state") and not plant.wait_state("connected", CONNECT_S):
        print(f"smaweb run: rig {args.rig} not connected ({plant.reason}); running in the safe "
              "state until it is", file=sys.stderr)  # fmt: skip
    n = max(1, round(args.duration / params.loop.ts_s))
    t0 = time.monotonic()
    link = None
    rec = None
    if getattr(args, "record", None):  # written as the run goes, flushed every 0.25 s
        rec = recorder.Recorder(args.record, params, source=args.rig, extra=RECORD_EXTRA)
    try:
        rows, engine = run_engine(params, plant, n, stop, rec)
    finally:
        if hasattr(plant, "close"):
            link = plant.stats()
            plant.close()  # u = 0 to the rig, then the port closed
        if rec is not None:
            rec.close()
    out = report(rows, params, plant, time.monotonic() - t0, stop, engine, link)
    say(out["run"])
    text = json.dumps(out, indent=1)
    print(text, flush=True)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    return 0
