"""``smaweb sweep``: every controller at every point of a parameter grid, on Dask.

A grid is one or more ``--grid KEY=lo:hi:n`` (n values from lo to hi, evenly spaced) or
``--grid KEY=a,b,c`` (the values listed; ``1/30`` is a number). Its points are the product of
the keys' values; each point runs SFC, FB and AM-SFC (``studies.experiments.TrackingRun``) for
each of ``seeds`` sensor-noise seeds (``loop.seed`` + 0, 1, ...). Every value of every point is
checked against its range (``params.with_values``) before anything is submitted: a refused one
is a :class:`GridError` naming it (the command line's exit status 2).

The runs are Dask tasks: on a ``LocalCluster`` of ``workers`` processes (one thread each: the
runs are pure Python and hold the GIL) or on the cluster whose scheduler is at ``scheduler``
(``tcp://HOST:PORT``; its workers need the same smaweb installed). A run that raises becomes a
row with its ``error`` and the sweep goes on. :func:`tidy` turns the results into one row per
point, controller and seed; ``figures.fig_heatmaps`` draws them.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import socket
import time
from urllib.parse import urlsplit

import numpy as np

from ..engine import control, metrics
from ..engine.params import SECTIONS, ParamError, Params, parse_value, with_values
from . import experiments

# set by each run itself (the controller column) or by --seeds
RESERVED = {"controller.feedback", "controller.compensation", "loop.seed"}
METRICS = (
    "err_mm",
    "saturation_pct",
    "stood_down_pct",
    "gamma_floor_pct",
    "hold_pct",
    "acting_pct",
    "err_acting_mm",
    "t_max_c",
    "above_cutoff_pct",
    "t_est_low_k",
)
CONNECT_S = 5.0
# a grid of more points runs only with --yes: 10,000 points at the tables' length take 12 min on
# 2 free cores (docs/tune-and-sweep.md, "A 10,000-point grid")
MAX_POINTS = 10_000
MAX_VALUES = 1_000_000  # values of one lo:hi:n range, --yes or not (n floats are made at once)
SIM_S_PER_WALL_S = 2000.0  # simulated s per wall s of one worker: bench/sweep.py (2027), compiled


class GridError(ValueError):
    """A grid, a value of it or a scheduler refused before anything is submitted."""


def number(item: str, what: str) -> float:
    """``"0.5"`` or ``"1/20"`` as a float; GridError naming ``what`` and the item."""
    num, slash, den = item.partition("/")
    try:
        x = float(num) / float(den) if slash else float(item)
    except (ValueError, ZeroDivisionError):
        raise GridError(f"{what}: {item!r} is not a number (e.g. 0.5 or 1/20)") from None
    if not math.isfinite(x):  # 1e400, inf: an int key would fail in round()
        raise GridError(f"{what}: {item!r} is not a finite number")
    return x


def numbers(text: str, what: str) -> tuple[float, ...]:
    """``"1/10, 1/20, 0.05"`` -> (0.1, 0.05, 0.05), as the Experiments tab's sweep fields take
    them; GridError naming the bad item."""
    return tuple(number(item.strip(), what) for item in text.split(","))


def _value(key: str, item: str, what: str):
    """One value of ``key`` from its text: a number (``1/30`` too) or, for a bool or choice
    key, ``true`` / a choice as ``--set`` reads it; an int key takes whole numbers."""
    default = spec_default(key)
    if isinstance(default, bool) or isinstance(default, str):
        return parse_value(item)
    v = number(item, what)
    if isinstance(default, int):
        if v != round(v):
            raise GridError(f"{what}: {item!r}: {key} takes whole numbers")
        return int(round(v))
    return v


def spec_default(key: str):
    section, _, name = key.partition(".")
    return getattr(getattr(Params(), section), name)


def parse_grid(text: str) -> tuple[str, list]:
    """``"KEY=lo:hi:n"`` or ``"KEY=a,b,c"`` -> (key, values); GridError naming what is wrong."""
    what = f"--grid {text!r}"
    key, eq, rhs = text.partition("=")
    key, rhs = key.strip(), rhs.strip()
    if not eq or not key:
        raise GridError(f"{what}: expected KEY=lo:hi:n or KEY=a,b,c")
    section, _, name = key.partition(".")
    if section not in SECTIONS:
        raise GridError(
            f"--grid {key}: unknown section {section!r}; sections: {', '.join(SECTIONS)}"
        )
    names = [f.name for f in dataclasses.fields(getattr(Params(), section))]
    if name not in names:
        raise GridError(f"--grid {key}: unknown key; {section} has {', '.join(names)}")
    if key in RESERVED:
        why = "use --seeds" if key == "loop.seed" else "every point runs SFC, FB and AM-SFC"
        raise GridError(f"{what}: {key} is set by the sweep itself ({why})")
    if not rhs:
        raise GridError(f"{what}: no values")
    if ":" in rhs:
        parts = [s.strip() for s in rhs.split(":")]
        if len(parts) != 3:
            raise GridError(f"{what}: a range is lo:hi:n, three parts")
        lo, hi = (number(s, what) for s in parts[:2])
        try:
            n = int(parts[2])
        except ValueError:
            n = 0
        if n < 1:
            raise GridError(f"{what}: n = {parts[2]!r} must be a whole number, 1 or more")
        if n > MAX_VALUES:
            raise GridError(f"{what}: n = {n} values; at most {MAX_VALUES} in one range")
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise GridError(f"{what}: lo and hi must be finite")
        if n == 1 and lo != hi:
            raise GridError(f"{what}: n = 1 takes lo = hi (or list the one value)")
        values = [_value(key, repr(float(x)), what) for x in np.linspace(lo, hi, n)]
    else:
        items = [s.strip() for s in rhs.split(",")]
        if any(not s for s in items):
            raise GridError(f"{what}: an empty item in the list")
        values = [_value(key, s, what) for s in items]
    if len(set(map(repr, values))) != len(values):
        raise GridError(f"{what}: a value occurs twice")
    return key, values


def grid_of(texts: list[str]) -> dict[str, list]:
    if not texts:
        raise GridError("--grid: give at least one, e.g. --grid plant.load_kg=0.1:1.0:10")
    grid: dict[str, list] = {}
    for t in texts:
        k, v = parse_grid(t)
        if k in grid:
            raise GridError(f"--grid {k}: given twice; list all its values in one --grid")
        grid[k] = v
    return grid


def points(grid: dict[str, list]) -> list[dict]:
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*grid.values())]


def size(grid: dict[str, list]) -> int:
    """The number of points: the product of the keys' numbers of values."""
    return math.prod(len(v) for v in grid.values())


def estimate(p: Params, grid: dict[str, list], seeds: int, workers: int | None) -> str:
    """What the sweep costs, said before it starts: runs, simulated seconds (each run lasts
    ``TrackingRun.cost_s``, (experiment.warmup_periods + experiment.periods) /
    reference.frequency_hz, summed over the grid's values of those keys without making the
    points) and the wall time at SIM_S_PER_WALL_S per worker (``workers`` None: an existing
    cluster, in worker-hours)."""
    ways = len(experiments.ORDER) * seeds
    freqs = grid.get("reference.frequency_hz", [p.reference.frequency_hz])
    periods = grid.get("experiment.periods", [p.experiment.periods])
    warms = grid.get("experiment.warmup_periods", [p.experiment.warmup_periods])
    timed = ("reference.frequency_hz", "experiment.periods", "experiment.warmup_periods")
    rest = size({k: v for k, v in grid.items() if k not in timed})
    length = sum(w + n for w in warms for n in periods)
    sim = ways * rest * length * sum(1 / f for f in freqs if f > 0)
    worker_s = sim / SIM_S_PER_WALL_S
    where = (
        f"about {duration(worker_s)} of one worker on an existing cluster"
        if workers is None
        else f"about {duration(worker_s / workers)} on {workers} workers"
    )
    return (
        f"{size(grid)} points x {len(experiments.ORDER)} controllers x {seeds} seed"
        f"{'s' if seeds != 1 else ''} = "
        f"{size(grid) * ways} runs, {sim:.3g} simulated s: {where} at "
        f"{SIM_S_PER_WALL_S:g} simulated s per wall s each (bench/sweep.py)"
    )


def duration(s: float) -> str:
    for unit, per in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= 2 * per:
            return f"{s / per:.3g} {unit}"
    return f"{s:.0f} s"


def tasks(p: Params, grid: dict[str, list], seeds: int) -> list[dict]:
    """Every (point, seed, controller) as ``{"point", "seed", "controller", "run"}``, each
    point checked (ranges and the cross-key rules) first: GridError naming a refused one."""
    for key, values in grid.items():  # one value at a time names the bad value, not a point
        for v in values:
            try:
                with_values(p, {key: v})
            except ParamError as e:
                raise GridError(f"--grid {key}: {e}") from None
    out = []
    for pt in points(grid):
        try:
            q = with_values(p, pt)
        except ParamError as e:
            raise GridError(f"--grid point {pt}: {e}") from None
        for i in range(seeds):
            seed = p.loop.seed + i
            qs = with_values(q, {"loop.seed": seed})
            for code in experiments.ORDER:
                out.append(
                    {
                        "point": pt,
                        "seed": seed,
                        "controller": code,
                        "run": experiments.TrackingRun(qs, code),
                    }
                )
    return out


def run_one(run: experiments.TrackingRun) -> dict:
    """A run's summary without its trace, or ``{"error": ...}``: one failing point never stops
    the sweep."""
    try:
        r = run.run()
    except Exception as e:  # noqa: BLE001 - reported in the point's row
        return {"error": f"{type(e).__name__}: {e}"}
    r.pop("trace", None)
    return r


def check_scheduler(address: str) -> str:
    """``tcp://HOST:PORT`` that accepts a connection, else GridError naming it."""
    where = f"--scheduler {address}"
    u = urlsplit(address)
    if u.scheme != "tcp" or not u.hostname or u.path not in ("", "/"):
        raise GridError(f"{where}: expected tcp://HOST:PORT")
    try:
        port = u.port
    except ValueError:
        port = None
    if port is None:
        raise GridError(f"{where}: expected tcp://HOST:PORT with a port of 1-65535")
    try:
        socket.create_connection((u.hostname, port), timeout=CONNECT_S).close()
    except OSError as e:
        raise GridError(f"{where}: cannot connect ({e.strerror or e})") from None
    return address


class Cluster:
    """A Dask client: a LocalCluster of ``workers`` processes, or the scheduler at ``address``."""

    def __init__(self, workers: int = 2, address: str | None = None):
        from dask.distributed import Client, LocalCluster

        self.cluster = None
        if address is None:
            self.cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=40,
            )
            self.client = Client(self.cluster)
        else:
            self.client = Client(address, timeout=f"{CONNECT_S}s")

    def map(self, runs: list, progress=None) -> list[dict]:
        """``run_one`` of every run, in order; ``progress(futures)`` (e.g. Dask's progress bar)
        while they run."""
        futures = self.client.map(run_one, runs, pure=False)
        if progress is not None:
            progress(futures)
        return self.client.gather(futures)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def run_sweep(
    p: Params, grid, seeds: int = 1, cluster: Cluster | None = None, progress=None, on_run=None
) -> dict:
    """The sweep's result: ``{"grid", "seeds", "rows", "simulated_s", "wall_s"}``. With no
    ``cluster`` the runs run here one by one, ``on_run(done_s, total_s)`` after each."""
    ts = tasks(p, grid, seeds)
    runs = [t["run"] for t in ts]
    t0 = time.perf_counter()
    if cluster is not None:
        out = cluster.map(runs, progress)
    else:
        out, done, total = [], 0.0, sum(r.cost_s for r in runs)
        for r in runs:
            out.append(run_one(r))
            done += r.cost_s
            if on_run is not None:
                on_run(done, total)
    wall = time.perf_counter() - t0
    return {
        "grid": grid,
        "seeds": seeds,
        "rows": tidy(ts, out),
        "simulated_s": sum(r.cost_s for r in runs),
        "wall_s": wall,
    }


def tidy(ts: list[dict], out: list[dict]) -> list[dict]:
    """One row per point, controller and seed: the point's keys, ``controller``, ``seed``, the
    metrics, ``compensation_pct`` (100 (1 - AM-SFC / FB) at the same point and seed, on each
    of its rows) and ``error`` (None, or why the run failed: its metrics are NaN)."""
    rows = []
    for t, r in zip(ts, out, strict=True):
        row = dict(t["point"]) | {"controller": control.NAMES[t["controller"]], "seed": t["seed"]}
        row |= {k: r.get(k, math.nan) for k in METRICS}
        row["simulated_s"] = t["run"].cost_s
        row["error"] = r.get("error")
        rows.append(row)
    k = len(experiments.ORDER)
    for i in range(0, len(rows), k):
        fb = rows[i + experiments.ORDER.index(control.FB)]["err_mm"]
        am = rows[i + experiments.ORDER.index(control.AMSFC)]["err_mm"]
        comp = (
            metrics.reduction_pct(fb, am) if math.isfinite(fb) and math.isfinite(am) else math.nan
        )
        for row in rows[i : i + k]:
            row["compensation_pct"] = comp
    return rows


def columns(rows: list[dict]) -> list[str]:
    return list(rows[0]) if rows else []


def summary(result: dict) -> str:
    """One line per point: FB's and AM-SFC's Err_track (mean over the seeds), the share the
    compensation buys, the paper's SFC, and the true wire's hottest temperature and share of
    steps above the cut-off (the worst of the point's runs)."""
    keys = list(result["grid"])
    names = ("FB", "AM-SFC", "SFC")
    by: dict[tuple, dict] = {}
    for r in result["rows"]:
        pt = tuple(r[k] for k in keys)
        d = by.setdefault(pt, {n: [] for n in (*names, "comp", "error", "t_max", "above")})
        d[r["controller"]].append(r["err_mm"])
        d["t_max"].append(r["t_max_c"])
        d["above"].append(r["above_cutoff_pct"])
        if r["controller"] == "AM-SFC":
            d["comp"].append(r["compensation_pct"])
        if r["error"]:
            d["error"].append(f"{r['controller']} seed {r['seed']}: {r['error']}")
    head = " ".join(f"{k:>24}" for k in keys)
    lines = [
        f"{head} {'FB mm':>9} {'AM-SFC mm':>9} {'comp. %':>8} {'paper SFC':>9} "
        f"{'T max C':>8} {'> cut %':>8}"
    ]
    for pt, d in by.items():
        cells = " ".join(f"{v:>24.6g}" if isinstance(v, float) else f"{v!s:>24}" for v in pt)
        fb, am, sfc = (f"{_mean(d[n]):>9.4f}" for n in names)
        hot = max((x for x in d["t_max"] if math.isfinite(x)), default=math.nan)
        above = max((x for x in d["above"] if math.isfinite(x)), default=math.nan)
        line = f"{cells} {fb} {am} {_mean(d['comp']):>7.2f}% {sfc} {hot:>8.1f} {above:>8.2f}"
        if d["error"]:
            line += "  FAILED " + "; ".join(d["error"])
        lines.append(line)
    return "\n".join(lines)


def _mean(v) -> float:
    v = [x for x in v if math.isfinite(x)]
    return sum(v) / len(v) if v else math.nan
