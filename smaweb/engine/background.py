"""The paper's experiments for the dashboard: one niced worker process beside the live loop.

``ExperimentJob(kind, p, out_dir).start(on_progress, on_done, on_error)`` spawns one process
(``spawn``: the server's threads are not forked) at the lowest priority (nice 19, SCHED_IDLE)
and runs ``experiments.run`` with one worker, faster than real time; progress, then the result,
the tables and the figure files come back through a queue that a watcher thread reads. The
live 5 ms loop stays in the server process at normal priority: the job only takes idle CPU.

``kind`` is ``table1``, ``table2``, ``table3`` or ``sweep`` (the ``track`` experiment for every
frequency by load of ``freqs_hz`` x ``loads_kg``).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import queue
import threading
from pathlib import Path

from .params import Params, with_values

KINDS = ("table1", "table2", "table3", "sweep")
NICE = 19  # the lowest priority: the job never takes the CPU from the engine thread
POLL_S = 0.1


def parse_list(text: str, what: str) -> tuple[float, ...]:
    """``"1/10, 1/20, 0.05"`` -> (0.1, 0.05, 0.05); ValueError naming the bad item."""
    out = []
    for item in (s.strip() for s in text.split(",")):
        num, slash, den = item.partition("/")
        try:
            v = float(num) / float(den) if slash else float(item)
        except (ValueError, ZeroDivisionError):
            raise ValueError(f"{what}: {item!r} is not a number (e.g. 1/20 or 0.05)") from None
        out.append(v)
    if not out:
        raise ValueError(f"{what}: empty")
    return tuple(out)


def _sweep(p: Params, freqs, loads, progress) -> tuple[dict, dict]:
    from . import experiments

    conds = [with_values(p, {"reference.frequency_hz": f, "plant.load_kg": m})
             for f in freqs for m in loads]  # fmt: skip
    rows, traces, sim, wall = [], [], 0.0, 0.0
    n = len(conds)
    for k, c in enumerate(conds):
        res, tr = experiments.run(["track"], c, 1, lambda d, t, k=k: progress(k * t + d, n * t))
        rows += res["track"]["rows"]
        traces += tr["track"]
        sim += res["track"]["simulated_s"]
        wall += res["track"]["wall_s"]
    return {"track": {"simulated_s": sim, "wall_s": wall, "rows": rows}}, {"track": traces}


def lower_priority(pid: int = 0) -> None:
    """Nice 19 and, where Linux has it, SCHED_IDLE: run only on CPU time nobody else wants."""
    os.setpriority(os.PRIO_PROCESS, pid, NICE)
    if hasattr(os, "SCHED_IDLE"):
        try:
            os.sched_setscheduler(pid, os.SCHED_IDLE, os.sched_param(0))
        except OSError:
            pass  # nice alone, then


def _child(kind: str, p: Params, grid, out_dir: str, q) -> None:
    try:
        lower_priority()
        from . import experiments, figures

        def progress(done: float, total: float) -> None:
            q.put(("progress", done / total if total > 0 else 1.0))

        if kind == "sweep":
            result, traces = _sweep(p, grid[0], grid[1], progress)
        else:
            result, traces = experiments.run([kind], p, 1, progress)
        name = next(iter(result))
        table = experiments.format_table(name, result[name]["rows"], p)
        paths = figures.write_all(Path(out_dir), result, traces)
        q.put(("done", result, table, [str(x) for x in paths]))
    except Exception as e:  # noqa: BLE001 - reported to the dashboard, never lost
        q.put(("error", f"{type(e).__name__}: {e}"))


class ExperimentJob:
    """One experiment run in a background process; see the module doc."""

    def __init__(self, kind: str, p: Params, out_dir, grid=None):
        if kind not in KINDS:
            raise ValueError(f"experiment {kind!r}: expected one of {KINDS}")
        self.kind, self.out_dir = kind, Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        ctx = mp.get_context("spawn")
        self._q = ctx.Queue()
        self.proc = ctx.Process(target=_child, args=(kind, p, grid, str(self.out_dir), self._q),
                                name=f"smaweb-experiment-{kind}", daemon=True)  # fmt: skip
        self._cancel = threading.Event()

    def start(self, on_progress, on_done, on_error) -> None:
        """Start the process and a watcher thread that calls back (never in viser's pool)."""
        self.proc.start()
        lower_priority(self.proc.pid)  # at once, for its start-up too (imports numpy, scipy)
        threading.Thread(target=self._watch, args=(on_progress, on_done, on_error),
                         name="smaweb-experiment-watch", daemon=True).start()  # fmt: skip

    def cancel(self) -> None:
        self._cancel.set()
        if self.proc.is_alive():
            self.proc.terminate()

    def _watch(self, on_progress, on_done, on_error) -> None:
        while True:
            try:
                msg = self._q.get(timeout=POLL_S)
            except queue.Empty:
                if self._cancel.is_set() or not self.proc.is_alive():
                    code = self.proc.exitcode
                    on_error("cancelled" if self._cancel.is_set() else
                             f"the experiment process ended (exit code {code})")  # fmt: skip
                    return
                continue
            if msg[0] == "progress":
                on_progress(msg[1])
            elif msg[0] == "done":
                self.proc.join(5.0)
                on_done(msg[1], msg[2], [Path(x) for x in msg[3]])
                return
            else:
                self.proc.join(5.0)
                on_error(msg[1])
                return


def result_json(result: dict) -> bytes:
    """The result as ``smaweb experiment --json`` writes it."""
    return (json.dumps(result, indent=2) + "\n").encode()


class Experiments:
    """The dashboard's experiment runner: one job at a time, with the parameters in force."""

    def __init__(self, params_fn, out_dir):
        self.params_fn, self.out_dir = params_fn, Path(out_dir)
        self.job: ExperimentJob | None = None
        self.runs = 0

    def start(self, kind, values, grid, on_progress, on_done, on_error) -> None:
        """``on_done(result_json, table, paths, note)``; ParamError for refused ``values``."""
        p = with_values(self.params_fn(), values)
        self.runs += 1
        job = ExperimentJob(kind, p, self.out_dir / f"run{self.runs}", grid)

        def done(result, table, paths) -> None:
            r = next(iter(result.values()))
            note = (f"{r['simulated_s']:.0f} s simulated in {r['wall_s']:.1f} s "
                    f"({r['simulated_s'] / max(r['wall_s'], 1e-9):.0f}x real time)")  # fmt: skip
            on_done(result_json(result), table, paths, note)

        self.job = job
        job.start(on_progress, done, on_error)

    def cancel(self) -> None:
        if self.job is not None:
            self.job.cancel()
