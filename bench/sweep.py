"""Sweep benchmark (issue 12): run `python bench/sweep.py`.

Runs one grid (10 loads x 3 frequencies, SFC, FB and AM-SFC at each point, the tables' three
periods after the warm-up: 90 runs, 7200 simulated s; with the compiled step a grid this size is
what it takes for the runs, not Dask's overhead per task, to set the rate) on a Dask
LocalCluster of 1 and then 2 worker processes (twice each, interleaved, the best kept), the same
code as `smaweb sweep`, and prints for each the throughput in simulated seconds per wall second
(the cluster's start-up timed apart), the speedup of 2 workers over 1, and what a 10,000-point
grid at the tables' length would take at the measured rate. The machine is shared and noisy: the
figures are one run's, not a bound.
"""

from __future__ import annotations

import os
import time

from smaweb.engine import params
from smaweb.studies import sweep

GRID = ["plant.load_kg=0.1:1.0:10", "reference.frequency_hz=1/10,1/20,1/30"]
REPEAT = 2


def measure(workers: int, p, grid) -> dict:
    t0 = time.perf_counter()
    with sweep.Cluster(workers) as c:
        c.client.wait_for_workers(workers)
        start = time.perf_counter() - t0
        r = sweep.run_sweep(p, grid, 1, c)
    failed = sum(1 for row in r["rows"] if row["error"])
    assert failed == 0, [row["error"] for row in r["rows"] if row["error"]]
    return {
        "workers": workers,
        "runs": len(r["rows"]),
        "sim_s": r["simulated_s"],
        "wall_s": r["wall_s"],
        "start_s": start,
        "rate": r["simulated_s"] / r["wall_s"],
    }


def main() -> None:
    p = params.load()
    grid = sweep.grid_of(GRID)
    load = os.getloadavg()[0]
    print(
        f"smaweb sweep benchmark: {' '.join('--grid ' + g for g in GRID)} "
        f"({os.cpu_count()} cores, load average {load:.1f})"
    )
    trials = [measure(w, p, grid) for _ in range(REPEAT) for w in (1, 2)]  # interleaved
    res = [max((t for t in trials if t["workers"] == w), key=lambda t: t["rate"]) for w in (1, 2)]
    print(
        f"best of {REPEAT} interleaved trials each (other sessions share the cores); all: "
        + ", ".join(f"{t['workers']}w {t['rate']:.0f}" for t in trials)
    )
    for r in res:
        print(
            f"{r['workers']} worker(s): {r['runs']} runs, {r['sim_s']:.0f} simulated s in "
            f"{r['wall_s']:.2f} s wall = {r['rate']:.0f} simulated s per wall s "
            f"(cluster start {r['start_s']:.1f} s, not counted)"
        )
    speedup = res[1]["rate"] / res[0]["rate"]
    print(f"speedup 2 workers / 1: {speedup:.2f}x")
    # a 10,000-point grid at 1/20 Hz and the tables' 3 periods: (1 + 3) * 20 s = 80 s per run
    per_point = 3 * (1 + 3) * 20.0
    total = 10_000 * per_point
    per_worker = res[0]["rate"]
    print(
        f"10,000 points at 1/20 Hz, 3 periods, 3 controllers: {total:.3g} simulated s = "
        f"{total / res[1]['rate'] / 60:.0f} min here on 2 workers; at {per_worker:.0f} "
        f"simulated s per wall s per worker, {total / per_worker / 64:.0f} s on 64 "
        f"workers, {total / per_worker / 256:.0f} s on 256 (linear, no start-up)"
    )


if __name__ == "__main__":
    main()
