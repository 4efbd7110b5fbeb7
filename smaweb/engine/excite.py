"""The identification input of Fig. 4, played open loop on the plant and recorded (Sec. IV-A).

First a triangle current at 1/800 Hz (quasi-static: As, Af, Ms, Mf, hc), then sines at 1/100,
1/50, 1/20 and 1/10 Hz (dynamic: cp, c, I). Durations and currents are the ``excite.*`` keys.
The recording is a CSV with units in the header and a JSON sidecar with every parameter.
"""

from __future__ import annotations

import csv
import datetime as dt
import importlib.metadata
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import sma
from .params import Excite, ParamError, Params, to_dict
from .plant import SimulatedPlant

PHASE_STATIC, PHASE_DYNAMIC = 1, 2
COLUMNS = ("time_s", "current_a", "u_a2", "position_m", "measured_current_a", "band_hz", "phase",
           "ok")  # fmt: skip
TRUE_COLUMNS = ("true_position_m", "true_temperature_c", "true_xi")


class Segment(NamedTuple):
    band_hz: float  # frequency of the band, Hz
    phase: int  # identification phase: 1 static (triangle), 2 dynamic (sines)
    start_s: float
    duration_s: float


def segments(e: Excite) -> list[Segment]:
    """The bands of Fig. 4 in the order they are played; bands of duration 0 are left out."""
    out = [Segment(1.0 / e.triangle_period_s, PHASE_STATIC, 0.0,
                   e.triangle_periods * e.triangle_period_s)]  # fmt: skip
    t = out[0].duration_s
    for f, d in ((e.sine1_hz, e.sine1_s), (e.sine2_hz, e.sine2_s), (e.sine3_hz, e.sine3_s),
                 (e.sine4_hz, e.sine4_s)):  # fmt: skip
        if d > 0:
            out.append(Segment(f, PHASE_DYNAMIC, t, d))
            t += d
    return out


def check(p: Params) -> None:
    """Rules between excite keys and the current cap; raises ParamError naming the keys."""
    e, cap = p.excite, math.sqrt(p.controller.u_max)
    for lo, hi in (("triangle_min_a", "triangle_max_a"), ("sine_min_a", "sine_max_a")):
        a, b = getattr(e, lo), getattr(e, hi)
        if not a < b:
            raise ParamError(f"excite.{lo} = {a!r} must be below excite.{hi} = {b!r}")
        if b > cap:
            raise ParamError(
                f"excite.{hi} = {b!r}: above the current cap sqrt(controller.u_max) = {cap:.4g} A"
            )


def signal(e: Excite, ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sample times t_k = k ts (s), current i_k (A) held over [t_k, t_k + ts), band and phase."""
    segs = segments(e)
    n = int(round((segs[-1].start_s + segs[-1].duration_s) / ts))
    t = np.arange(n) * ts
    i = np.empty(n)
    band = np.empty(n)
    phase = np.empty(n, dtype=int)
    for s in segs:
        m = (t >= s.start_s - 0.5 * ts) & (t < s.start_s + s.duration_s - 0.5 * ts)
        tau = (t[m] - s.start_s) * s.band_hz  # periods into the band
        if s.phase == PHASE_STATIC:  # triangle from the minimum, up in half a period, down again
            lo, hi = e.triangle_min_a, e.triangle_max_a
            i[m] = lo + (hi - lo) * (1.0 - np.abs(1.0 - 2.0 * (tau % 1.0)))
        else:  # sine from its minimum, as (22) starts: mid - amp cos(2 pi f t)
            lo, hi = e.sine_min_a, e.sine_max_a
            i[m] = 0.5 * (hi + lo) - 0.5 * (hi - lo) * np.cos(2.0 * np.pi * tau)
        band[m], phase[m] = s.band_hz, s.phase
    return t, i, band, phase


def peak_model_temperature(p: Params) -> float:
    """Steady temperature of the nominal model (2) at the highest current: T_amb + B1/(-A1) i^2."""
    A1, B1 = sma.heat_coefficients(p.nominal)
    i = max(p.excite.triangle_max_a, p.excite.sine_max_a)
    return p.nominal.ambient_c + B1 / -A1 * i * i


def open_plant(rig: str, which: str, p: Params):
    """The simulation (default plant or the nominal model itself) or a serial rig."""
    from .runner import make_plant  # here: runner -> recorder imports this module

    wire = sma.nominal_wire(p.nominal) if rig == "sim" and which == "nominal" else None
    return make_plant(rig, p, wire)


def play(plant, p: Params, out, *, paced: bool) -> int:
    """Play the input open loop, writing one CSV row per sample to ``out``; returns the rows.

    Each row holds the sample read at t_k and the current commanded for [t_k, t_k + ts).
    ``paced`` sleeps to real time for a plant that does not pace itself; the simulation runs as
    fast as it can and ``SerialRig.command`` waits for the device's next sample.
    """
    ts = p.loop.ts_s
    t, i, band, phase = signal(p.excite, ts)
    simulated = isinstance(plant, SimulatedPlant)
    w = csv.writer(out, lineterminator="\n")
    w.writerow(COLUMNS + (TRUE_COLUMNS if simulated else ()))
    t0 = time.monotonic()
    for k in range(t.size):
        if paced:
            time.sleep(max(0.0, t0 + t[k] - time.monotonic()))
        s = plant.sample()
        u = float(i[k] * i[k])
        row = [f"{t[k]:.6f}", f"{i[k]:.9g}", f"{u:.9g}", f"{s.position_m:.10g}",
               f"{s.current_a:.9g}", f"{band[k]:.9g}", int(phase[k]), int(s.ok)]  # fmt: skip
        if simulated:
            row += [f"{plant.state.d:.10g}", f"{plant.temperature_c:.7g}", f"{plant.xi:.7g}"]
        w.writerow(row)
        plant.command(u)
    plant.command(0.0)  # leave the wire unpowered
    return t.size


def software_version() -> str:
    try:
        return importlib.metadata.version("smaweb")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def sidecar_path(out: str | Path) -> Path:
    return Path(out).with_suffix(".json")


def write_sidecar(path: Path, p: Params, *, source: str, start: str, rows: int, wall_s: float):
    meta = {
        "kind": "smaweb excite (Fig. 4 identification input)",
        "version": software_version(),
        "start_time": start,
        "source": source,
        "seed": p.loop.seed,
        "ts_s": p.loop.ts_s,
        "samples": rows,
        "duration_s": rows * p.loop.ts_s,
        "wall_s": wall_s,
        "columns": list(COLUMNS) + (list(TRUE_COLUMNS) if "sim" in source else []),
        "bands": [s._asdict() for s in segments(p.excite)],
        "params": to_dict(p),
    }
    path.write_text(json.dumps(meta, indent=2) + "\n")


def excite_main(args, p: Params) -> int:
    """``smaweb excite``: play Fig. 4's input on the simulation or a rig, record to --out."""
    check(p)
    T_peak = peak_model_temperature(p)
    if T_peak > p.controller.cutoff_c:
        cut = p.controller.cutoff_c
        print(f"smaweb excite: warning: the nominal model reaches {T_peak:.0f} degC at the "
              f"highest current (cut-off {cut:g} degC)", file=sys.stderr)  # fmt: skip
    try:
        plant = open_plant(args.rig, args.plant, p)
    except RuntimeError as e:
        print(f"smaweb excite: {e}", file=sys.stderr)
        return 2
    source = f"sim ({args.plant} plant)" if args.rig == "sim" else f"rig {args.rig}"
    start = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    wall = time.perf_counter()
    try:  # a rig paces itself: its command() waits for the next telemetry (engine/rig.py)
        with open(args.out, "w", newline="") as f:
            rows = play(plant, p, f, paced=False)
    finally:
        if args.rig != "sim":
            plant.command(0.0)
            getattr(plant, "close", lambda: None)()
    wall = time.perf_counter() - wall
    write_sidecar(sidecar_path(args.out), p, source=source, start=start, rows=rows, wall_s=wall)
    sim_s = rows * p.loop.ts_s
    print(f"smaweb excite: {rows} samples, {sim_s:.0f} s of input in {wall:.1f} s "
          f"({sim_s / wall:.0f}x real time) -> {args.out}, {sidecar_path(args.out)}")  # fmt: skip
    return 0


class RecordingError(ValueError):
    """A recording that cannot be read; the message names the file and the line."""


@dataclass(frozen=True)
class Recording:
    t: np.ndarray  # s
    u: np.ndarray  # A^2, held over [t_k, t_k + ts)
    position: np.ndarray  # measured, m (NaN where the sample was not ok)
    band_hz: np.ndarray | None  # None when the file has no band column
    phase: np.ndarray | None
    ts: float  # s

    @property
    def n(self) -> int:
        return self.t.size


def _number(text: str, path, line: int, col: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise RecordingError(f"{path}, line {line}: {col} = {text!r} is not a number") from None


def read_columns(f, name, need, optional=()) -> dict[str, np.ndarray]:
    """Columns ``need`` (all required) and those of ``optional`` present, as float arrays, from
    the CSV text stream ``f`` (``name`` for messages). RecordingError names the bad line."""
    reader = csv.reader(f)
    header = next(reader, None)
    if not header:
        raise RecordingError(f"{name}, line 1: empty file, expected a CSV header")
    cols = {c.strip(): j for j, c in enumerate(header)}
    missing = [c for c in need if c not in cols]
    if missing:
        raise RecordingError(f"{name}, line 1: header lacks {', '.join(missing)}")
    wanted = list(need) + [c for c in optional if c in cols]
    data = {c: [] for c in wanted}
    for row in reader:
        line = reader.line_num
        if len(row) != len(header):
            raise RecordingError(
                f"{name}, line {line}: {len(row)} fields, the header has {len(header)}"
                " (truncated or malformed)"
            )
        for c in wanted:
            data[c].append(_number(row[cols[c]], name, line, c))
    return {c: np.asarray(v, dtype=float) for c, v in data.items()}


def read_recording(path: str | Path) -> Recording:
    """Read an excite CSV (or any recording with time_s, u_a2 or current_a, and position_m).

    A malformed or truncated file raises RecordingError naming the line.
    """
    try:
        f = open(path, newline="")
    except OSError as e:
        raise RecordingError(f"{path}: cannot open ({e.strerror})") from None
    with f:
        a = read_columns(f, path, ["time_s", "position_m"],
                         ("u_a2", "current_a", "band_hz", "phase", "ok"))  # fmt: skip
    if "u_a2" not in a and "current_a" not in a:
        raise RecordingError(f"{path}, line 1: header lacks u_a2")
    return _as_recording(path, a)


def _as_recording(path, a: dict[str, np.ndarray]) -> Recording:
    t = a["time_s"]
    if t.size < 10:
        raise RecordingError(f"{path}: only {t.size} samples")
    dt_ = np.diff(t)
    ts = float(np.median(dt_))
    bad = np.flatnonzero(np.abs(dt_ - ts) > 0.5 * ts)
    if ts <= 0 or bad.size:
        k = int(bad[0]) + 3 if bad.size else 2  # file line of the sample after the gap
        raise RecordingError(f"{path}, line {k}: time_s is not evenly spaced (step {ts:g} s)")
    u = a["u_a2"] if "u_a2" in a else a["current_a"] ** 2
    pos = a["position_m"].copy()
    if "ok" in a:
        pos[a["ok"] == 0] = np.nan
    band = a.get("band_hz")
    phase = a["phase"].astype(int) if "phase" in a else None
    return Recording(t=t, u=u, position=pos, band_hz=band, phase=phase, ts=ts)
