"""The paper's experiments (Tables 1-3), faster than real time, on the simulated plant.

Each run discards its first reference (or current) period as warm-up and measures the
``experiment.periods`` periods after it. A run is a small frozen object (:class:`OpenLoopRun`,
:class:`TrackingRun`) whose ``run()`` is a pure function of its parameters; the runs of a table
are independent, so ``studies/pool.py`` hands them to a process pool. Every run uses ``loop.seed``
for the sensor noise, so the same seed gives the same JSON.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..engine import compiled, control, metrics
from ..engine.closedloop import ClosedLoop
from ..engine.params import ParamError, Params, with_values
from ..engine.plant import SimulatedPlant, told_the_load
from . import predict

TABLE1_HZ = (1 / 50, 1 / 20, 1 / 15)  # Table 1 / Fig. 6
TABLE2_HZ = (1 / 10, 1 / 20, 1 / 30)  # Table 2 / Fig. 7, load 0.5 kg
TABLE3_KG = (0.1, 0.3, 0.5, 0.8, 1.0)  # Table 3 / Fig. 9, f = 1/20 Hz
TRACE_EVERY = 10  # keep every 10th sample (50 ms) for the figures
NAMES = ("table1", "table2", "table3", "track")


def run_periods(p: Params) -> int:
    """The reference periods of a run: ``experiment.warmup_periods`` then ``periods``."""
    return p.experiment.warmup_periods + p.experiment.periods


def run_steps(p: Params, f: float) -> tuple[int, int]:
    """(total steps, warm-up steps) of a run at the reference frequency f (``run_periods``)."""
    per = round(1.0 / f / p.loop.ts_s)
    return per * run_periods(p), per * p.experiment.warmup_periods


def sine_current(t: float, f: float, p: Params) -> float:
    """Table 1's open-loop input: i from current_min_a up to current_max_a and back, as u = i^2."""
    lo, hi = p.openloop.current_min_a, p.openloop.current_max_a
    i = lo + (hi - lo) * 0.5 * (1.0 - math.cos(2 * math.pi * f * t))
    return i * i


@dataclass(frozen=True)
class OpenLoopRun:
    """Table 1: the nominal model and the active model against the encoder, open loop.

    Besides (20) it measures prediction (``predict.py``): the active model's H-step prediction
    from its state, f held, against the nominal model's displacement over the same H.
    """

    p: Params
    frequency_hz: float
    compiled: bool = True  # engine/compiled.py's loop; False: ClosedLoop.step, the checked path

    @property
    def cost_s(self) -> float:
        """Simulated seconds."""
        return run_periods(self.p) / self.frequency_hz

    def run(self) -> dict:
        p, f = told_the_load(self.p), self.frequency_hz
        n, warm = run_steps(p, f)
        u = np.array([sine_current(k * p.loop.ts_s, f, p) for k in range(n)])
        if self.compiled:
            out, log = compiled.openloop_columns(p, u)
            cols = np.column_stack((out[:, 0], out[:, 2], log[:, 0], log[:, 1]))

            def active(ks, H):
                return compiled.predicted_z1(p, log, u, ks, H)

        else:
            cols, active = self.stepped(u)
        m = cols[warm:]
        out = {
            "frequency_hz": f,
            "err_model_mm": 1e3 * metrics.mean_abs_error(m[:, 2], m[:, 1]),  # (20)
            "err_estm_mm": 1e3 * metrics.mean_abs_error(m[:, 3], m[:, 1]),  # (20)
            "trace": cols[::TRACE_EVERY].tolist(),
        }
        return out | predict.errors(cols[:, 1], cols[:, 2], warm, p.loop.ts_s, active)

    def stepped(self, u: np.ndarray):
        """(t, y, d_model, z1_prior) columns and the active predictor by ``ClosedLoop.step``."""
        p = told_the_load(self.p)
        loop = ClosedLoop(p, SimulatedPlant(p), steady=True)
        cols = np.empty((u.size, 4))
        log = predict.Log(u.size)
        for k in range(u.size):
            rec, _ = loop.step(u_open=float(u[k]))
            cols[k] = rec.t, rec.y, rec.d_model, rec.z1_prior
            log.add(k, u[k], loop)
        return cols, predict.python_predictor(log, loop)


@dataclass(frozen=True)
class TrackingRun:
    """One tracking run of (22) under one controller (``control.SFC``, ``FB`` or ``AMSFC``):
    Err_track (21) and the shares of steps saturated, on the gamma floor, in the hold."""

    p: Params
    controller: int
    f3_gain: float = 1.0  # 1 cancels f3_hat; the tests set 0 or -1 to show what it buys
    compiled: bool = True  # engine/compiled.py's loop; False: ClosedLoop.step, the checked path

    @property
    def cost_s(self) -> float:
        return run_periods(self.p) / self.p.reference.frequency_hz

    def run(self) -> dict:
        p = told_the_load(with_values(self.p, CONTROLLER_KEYS[self.controller]))
        n, warm = run_steps(p, p.reference.frequency_hz)
        run = compiled.tracking_columns if self.compiled else compiled.stepped_columns
        cols = run(p, n, self.f3_gain)
        c = dict(zip(compiled.COLUMNS, cols.T, strict=True))
        c["controller"] = np.full(len(cols), self.controller)  # one law throughout
        t_from = (warm - 0.5) * p.loop.ts_s  # the first period is warm-up
        heat = metrics.temperature_summary(c["T_true"], c["T_est"], p.controller.cutoff_c)
        return (
            metrics.tracking_summary(c, t_from) | heat | {"trace": cols[::TRACE_EVERY, :4].tolist()}
        )


CONTROLLER_KEYS = {  # controller code -> the keys that select it
    control.SFC: {"controller.feedback": "nominal", "controller.compensation": False},
    control.FB: {"controller.feedback": "active", "controller.compensation": False},
    control.AMSFC: {"controller.feedback": "active", "controller.compensation": True},
}
ORDER = (control.SFC, control.FB, control.AMSFC)  # the runs of one tracking condition


def check_openloop(p: Params) -> None:
    """Table 1's sine current within the current cap (the cap may be lowered in the dashboard
    below it; Table 1 then refuses to run rather than clip its input)."""
    cap = math.sqrt(p.controller.u_max)
    if p.openloop.current_max_a > cap:
        raise ParamError(
            f"openloop.current_max_a = {p.openloop.current_max_a!r}: above the "
            f"current cap sqrt(controller.u_max) = {cap:.4g} A"
        )


def conditions(
    name: str, p: Params, f3_gain: float = 1.0, compiled: bool = True
) -> list[OpenLoopRun | TrackingRun]:
    """The runs of one experiment: SFC, FB and AM-SFC for each tracking condition
    (``compiled``: ``OpenLoopRun.compiled``, ``TrackingRun.compiled``)."""
    if name == "table1":
        check_openloop(p)
        return [OpenLoopRun(p, f, compiled) for f in TABLE1_HZ]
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
    return [TrackingRun(c, code, f3_gain, compiled) for c in conds for code in ORDER]


def table1_row(r: dict) -> dict:
    return {
        "frequency_hz": r["frequency_hz"],
        "err_model_mm": r["err_model_mm"],
        "err_estm_mm": r["err_estm_mm"],
        "reduction_pct": metrics.reduction_pct(r["err_model_mm"], r["err_estm_mm"]),
        "horizon_s": r["horizon_s"],
        **{f"err_pred_{m}_mm": r[f"err_pred_{m}_mm"] for m in predict.PREDICTORS},
        "_traces": r["trace"],
    }


def tracking_row(p: Params, out: list[dict]) -> dict:
    """One row of Table 2 or 3 from the SFC, FB and AM-SFC results of one condition."""
    row: dict = {"frequency_hz": p.reference.frequency_hz, "load_kg": p.plant.load_kg}
    by = dict(zip(ORDER, out, strict=True))
    for code, r in by.items():
        s = control.SUFFIX[code]
        row[f"err_{s}_mm"] = r["err_mm"]
        for k in ("saturation", "stood_down", "gamma_floor", "hold", "acting", "above_cutoff"):
            row[f"{k}_{s}_pct"] = r[f"{k}_pct"]
        row[f"err_acting_{s}_mm"] = r["err_acting_mm"]
        row[f"t_max_{s}_c"] = r["t_max_c"]
        row[f"t_est_low_{s}_k"] = r["t_est_low_k"]
    sfc, fb, am = (by[c]["err_mm"] for c in ORDER)
    row["reduction_pct"] = metrics.reduction_pct(sfc, am)  # AM-SFC against the paper's SFC
    row["compensation_pct"] = metrics.reduction_pct(fb, am)  # what cancelling f3_hat buys
    row["_traces"] = tuple(by[c]["trace"] for c in ORDER)
    return row


def with_bound(row: dict, b: dict) -> dict:
    """The row with the bound's Err_track and each controller's distance to it (a ratio)."""
    row = dict(row) | {
        "err_bound_mm": b["err_bound_mm"],
        "bound_t_max_c": b["t_max_c"],
        "_bound": {k: v for k, v in b.items() if k not in ("u", "trace")},
    }
    for code in ORDER:
        s = control.SUFFIX[code]
        err = row[f"err_{s}_mm"]
        row[f"err_{s}_over_bound"] = err / b["err_bound_mm"] if err is not None else None
    return row


def with_bound_trace(traces: tuple, b: dict) -> tuple:
    """The traces of a row with the bound's (t, r, y, u) after the controllers'."""
    return (*traces, b["trace"])


def rows_of(name: str, runs, out) -> list[dict]:
    """Table rows from the results of ``conditions(name, p)``, or of those runs with a
    ``bound.BoundRun`` after each condition's three (``pool.with_bounds``)."""
    if name == "table1":
        return [table1_row(r) for r in out]
    k = len(ORDER)
    if len(runs) > k and not isinstance(runs[k], TrackingRun):  # a BoundRun after each three
        rows = []
        for i in range(0, len(runs), k + 1):
            row = tracking_row(runs[i].p, out[i : i + k])
            row = with_bound(row, out[i + k])
            row["_traces"] = with_bound_trace(row["_traces"], out[i + k])
            rows.append(row)
        return rows
    return [tracking_row(runs[i].p, out[i : i + k]) for i in range(0, len(runs), k)]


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


@dataclass(frozen=True)
class Table:
    """A table as the paper prints it: a title, notes on its columns, a header and rows of
    cells in groups, each column right in its width in the text (``text()``, what the CLI
    prints); the dashboard draws the cells as an HTML table that fits its tab."""

    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    widths: tuple[int, ...]
    notes: tuple[str, ...] = ()  # lines under the title: what the columns mean
    groups: tuple[int, ...] = ()  # the columns that start a group (a "|" before each)

    def text(self) -> str:
        def line(cells) -> str:
            out = []
            for k, (c, w) in enumerate(zip(cells, self.widths, strict=True)):
                out += ["|"] * (k in self.groups) + [c.rjust(w)]
            return " ".join(out)

        return "\n".join([self.title, *self.notes, line(self.header), *map(line, self.rows)])


def table(name: str, rows: list[dict], p: Params) -> Table:
    """The rows shaped like the paper's tables, with FB and the audit columns beside them."""
    n, w = p.experiment.periods, p.experiment.warmup_periods
    first = "first period" if w == 1 else f"first {w} periods"
    warm = f"({first} discarded as warm-up; {n} period{'s' * (n != 1)} measured)"
    if name == "table1":
        hs = rows[0]["horizon_s"] if rows else []
        return Table(
            f"Table 1  Err_model / Err_estm (20), open-loop sine current, mm  {warm}",
            ("f (Hz)", "Err_model", "Err_estm", "Reduced")
            + tuple(f"pred {h:g}s model/active/hold/linear" for h in hs),
            tuple(
                (
                    hz_label(r["frequency_hz"]),
                    f"{r['err_model_mm']:.4f}",
                    f"{r['err_estm_mm']:.4f}",
                    f"{r['reduction_pct']:.2f}%",
                )
                + tuple(
                    "/".join(f"{r[f'err_pred_{m}_mm'][i]:.4f}" for m in predict.PREDICTORS)
                    for i in range(len(hs))
                )
                for r in rows
            ),
            (9, 10, 10, 9) + (36,) * len(hs),
        )
    title = {
        "table2": "Table 2  Err_track (21), load 0.5 kg",
        "table3": "Table 3  Err_track (21), f = 1/20 Hz",
        "track": "Track  Err_track (21)",
    }[name]
    bounded = bool(rows) and "err_bound_mm" in rows[0]
    cut = p.controller.cutoff_c
    notes = (
        "  Comp. = 1 - AM-SFC/FB: what cancelling f3_hat buys, the same feedback on the same "
        "states.",
        "  paper SFC = (14)-(15) on the nominal model's states only, as printed; Reduced = "
        "1 - AM-SFC/paper SFC.",
        f"  T max = the true wire's hottest; > cut = its share of steps at or above the {cut:g} "
        "degC cut-off.",
    )
    header = ("f (Hz)", "kg", "FB", "AM-SFC", "Comp.", "paper SFC", "Reduced", "sat F/A/S %")
    header += ("floor F/A %", "hold F/A %", "T max F/A/S C", "> cut %")
    header += ("Bound", "x bound F/A/S") if bounded else ()
    codes = ("fb", "amsfc", "sfc")
    body = []
    for r in rows:
        sat = "/".join(f"{r[f'saturation_{s}_pct']:.0f}" for s in codes)
        floor = "/".join(f"{r[f'gamma_floor_{s}_pct']:.0f}" for s in ("fb", "amsfc"))
        hold = "/".join(f"{r[f'hold_{s}_pct']:.0f}" for s in ("fb", "amsfc"))
        t_max = "/".join(f"{r[f't_max_{s}_c']:.0f}" for s in codes)
        above = max(r[f"above_cutoff_{s}_pct"] for s in codes)
        cells = (hz_label(r["frequency_hz"]), f"{r['load_kg']:.2f}")
        cells += (f"{r['err_fb_mm']:.4f}", f"{r['err_amsfc_mm']:.4f}")
        cells += (f"{r['compensation_pct']:.2f}%", f"{r['err_sfc_mm']:.4f}")
        cells += (f"{r['reduction_pct']:.2f}%", sat, floor, hold, t_max, f"{above:.2f}")
        body.append(cells + ((f"{r['err_bound_mm']:.4f}", _ratios(r)) if bounded else ()))
    widths = (7, 5, 8, 8, 8, 9, 8, 12, 12, 11, 14, 8) + ((8, 17) if bounded else ())
    return Table(f"{title}, mm  {warm}", header, tuple(body), widths, notes, groups=(5, 7))


def format_table(name: str, rows: list[dict], p: Params) -> str:
    """:func:`table` as text, as the CLI prints it."""
    return table(name, rows, p).text()


def _ratios(r: dict) -> str:
    """Each controller's Err_track over the bound's, FB/AM-SFC/SFC, e.g. ``7.1/2.0/26.4``."""
    return "/".join(f"{r[f'err_{s}_over_bound']:.1f}" for s in ("fb", "amsfc", "sfc"))


def hz_label(f: float) -> str:
    """0.05 -> "1/20"; a frequency that is no whole period's inverse -> "0.07"."""
    inv = 1.0 / f
    return f"1/{inv:.0f}" if abs(inv - round(inv)) < 1e-9 else f"{f:.4g}"
