"""Runs on a process pool, the longest first so both cores stay busy: the experiments' (with
the bound beside each tracking condition when asked) and the gain search's.

:func:`run_runs` runs any list of runs (a frozen object with ``run()`` and ``cost_s``);
:func:`run_experiments` runs the experiments of ``studies.experiments`` and measures the wall
time (``smaweb experiment``, the dashboard's jobs); :func:`track_beside` runs ``track`` with a
bound already found (``smaweb bound --compare``).
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor, as_completed

from ..engine.params import Params
from . import experiments


def _run(run):
    """A run's result; a bound's with its wall time (``wall_s``), which ``smaweb`` prints."""
    t0 = time.perf_counter()
    out = run.run()
    if "err_bound_mm" in out:
        out["wall_s"] = time.perf_counter() - t0
    return out


def run_runs(runs, workers: int, progress=None) -> list[dict]:
    """Results in the order of ``runs``; ``progress(done_s, total_s)``, if given, after each
    run with the simulated seconds done so far and in all."""
    total, done = sum(r.cost_s for r in runs), 0.0
    if workers <= 1:
        out = []
        for r in runs:
            out.append(_run(r))
            done += r.cost_s
            if progress is not None:
                progress(done, total)
        return out
    order = sorted(range(len(runs)), key=lambda i: -runs[i].cost_s)
    with ProcessPoolExecutor(max_workers=workers) as ex:
        futures = {ex.submit(_run, runs[i]): i for i in order}
        for fut in as_completed(futures):
            done += runs[futures[fut]].cost_s
            if progress is not None:
                progress(done, total)
        by_index = {i: fut.result() for fut, i in futures.items()}
        return [by_index[i] for i in range(len(runs))]


def run_experiments(
    names, p: Params, workers: int = 2, progress=None, bound: bool = False, compiled: bool = True
) -> tuple[dict, dict]:
    """Run the experiments ``names`` in one pool (:func:`run_runs`): (result for the JSON,
    traces). ``bound`` adds the physical bound (``studies/bound.py``) to every tracking
    condition; ``compiled=False`` runs every run by ``ClosedLoop.step`` (the benchmark)."""
    runs = {name: experiments.conditions(name, p, compiled=compiled) for name in names}
    if bound:
        runs = {name: with_bounds(name, r) for name, r in runs.items()}
    t0 = time.perf_counter()
    out = run_runs([r for name in names for r in runs[name]], workers, progress)
    return experiments.assemble(names, runs, out, time.perf_counter() - t0)


def with_bounds(name: str, runs: list) -> list:
    """The runs with a ``bound.BoundRun`` after each tracking condition's three controllers."""
    if name == "table1":
        return runs
    from .bound import BoundRun  # CasADi only when asked for

    k = len(experiments.ORDER)
    return [r for i in range(0, len(runs), k) for r in (*runs[i : i + k], BoundRun(runs[i].p))]


def track_beside(p: Params, b: dict, workers: int = 1, progress=None) -> tuple[dict, dict]:
    """The ``track`` experiment on ``p`` with the bound ``b`` of the same condition in its row
    (``experiments.with_bound``) and the bound's trace after the controllers'."""
    res, traces = run_experiments(["track"], p, workers, progress)
    res["track"]["rows"] = [experiments.with_bound(res["track"]["rows"][0], b)]
    traces["track"] = [experiments.with_bound_trace(traces["track"][0], b)]
    return res, traces
