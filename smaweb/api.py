"""The engine from Python (a notebook, a script): the public API, documented in docs/api.md.

Everything here is the same code the dashboard and the command line run, without their
threads, clocks or files (except :func:`load_recording`): a closed loop runs as fast as the
machine, exactly repeatable for a seed.

    import smaweb.api as sma
    p = sma.params({"controller.k1": 9000.0, "plant.load_kg": 0.5})
    run = sma.run(p, seconds=40.0)            # AM-SFC on the simulated wire
    run["y"], run["r"], run.column("position_m")
    run.err_track_mm()                        # Err_track (21) after one warm-up period
    rows = sma.table("table2", p)             # the paper's Table 2 (rows as dicts)
    print(sma.format_table("table2", rows, p))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .engine import control, metrics
from .engine import params as params_mod
from .engine.closedloop import ClosedLoop
from .engine.params import Params, to_dict
from .engine.plant import SimulatedPlant, told_the_load
from .engine.reference import period_s
from .engine.telemetry import BY_NAME, NO_TRUTH, STEP, TRUTH
from .studies.experiments import CONTROLLER_KEYS, format_table
from .studies.pool import run_experiments

__all__ = [
    "CONTROLLERS",
    "Params",
    "Run",
    "as_dict",
    "controller",
    "err_track_mm",
    "format_table",
    "load_recording",
    "params",
    "plant",
    "run",
    "table",
    "with_controller",
]

CONTROLLERS = {"SFC": control.SFC, "FB": control.FB, "AM-SFC": control.AMSFC}
FIELDS = STEP + TRUTH  # what a run keeps: the closed loop's record and the plant's truth


def params(values: dict | None = None, config: str | None = None) -> Params:
    """Parameters: the defaults, then a TOML file ``config`` (as ``--config``), then
    ``values`` ``{"section.key": value}`` (as ``--set``). A value out of range raises
    ``ParamError`` naming the key and the range; ``smaweb params`` lists every key."""
    p = params_mod.load(params_mod.parse_toml(_read(config), config) if config else None)
    return params_mod.with_values(p, values or {})


def _read(path: str) -> str:
    with open(path, encoding="utf-8") as f:
        return f.read()


def with_controller(p: Params, name: str) -> Params:
    """``p`` with the controller ``name`` (SFC, FB or AM-SFC: docs/design.md) selected."""
    if name not in CONTROLLERS:
        raise ValueError(f"controller {name!r}: one of {', '.join(CONTROLLERS)}")
    return params_mod.with_values(p, CONTROLLER_KEYS[CONTROLLERS[name]])


def plant(p: Params) -> SimulatedPlant:
    """The simulated wire of ``p`` (its load, ambient, encoder noise with ``loop.seed``)."""
    return SimulatedPlant(p)


def controller(p: Params, the_plant=None) -> ClosedLoop:
    """The active model (the Kalman filter) and the control law of ``p`` around ``the_plant``
    (default: :func:`plant`, whose load a stress-aware model is then told: ``told_the_load``);
    ``.step()`` runs one period and returns its record."""
    if the_plant is None:
        p = told_the_load(p)
        the_plant = plant(p)
    return ClosedLoop(p, the_plant, steady=True)


@dataclass(frozen=True)
class Run:
    """A closed-loop run: every period's fields (``telemetry.STEP`` and ``TRUTH`` by name,
    ``run["y"]``), the parameters it ran with."""

    p: Params
    columns: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def column(self, csv_name: str) -> np.ndarray:
        """A field by its recording's column name (the unit in the name: ``position_m``)."""
        for f in FIELDS:
            if f.column == csv_name:
                return self.columns[f.name]
        raise KeyError(csv_name)

    @property
    def units(self) -> dict[str, str]:
        return {name: BY_NAME[name].unit for name in self.columns}

    def err_track_mm(self, t_from: float | None = None) -> float:
        """Err_track (21), in mm, from ``t_from`` (default: after the first reference period,
        the warm-up every experiment discards)."""
        return err_track_mm(self, t_from)


def run(p: Params, seconds: float, controller_name: str | None = None, the_plant=None) -> Run:
    """``seconds`` of loop time (``seconds / loop.ts_s`` periods) of the closed loop on the
    simulated wire (or ``the_plant``), under ``controller_name`` (SFC, FB, AM-SFC; default: as
    ``p`` selects, AM-SFC by default)."""
    if controller_name is not None:
        p = with_controller(p, controller_name)
    pl = the_plant if the_plant is not None else plant(p)
    loop = controller(p, pl)
    n = max(0, round(seconds / p.loop.ts_s))
    out = np.empty((n, len(FIELDS)))
    for k in range(n):
        rec, _ = loop.step()
        out[k] = rec + (pl.truth() or NO_TRUTH)
    return Run(p, {f.name: out[:, j].copy() for j, f in enumerate(FIELDS)})


def err_track_mm(r: Run, t_from: float | None = None) -> float:
    """Err_track (21) of a run in mm, by the one sample rule (``engine/metrics.py``)."""
    if t_from is None:
        t_from = period_s(r.p.reference) - 0.5 * r.p.loop.ts_s
    c = r.columns
    return metrics.err_track_mm(c["t"], c["y"], c["r"], c["ok"], c["controller"], t_from=t_from)


def table(name: str, p: Params | None = None, workers: int = 1) -> list[dict]:
    """The rows of an experiment table (table1, table2, table3, track) as ``smaweb experiment``
    computes them, on ``workers`` processes (1: in this process). Each row is a dict: the
    condition, Err_track per controller (``err_fb_mm``, ``err_amsfc_mm``, ``err_sfc_mm``),
    ``compensation_pct`` (AM-SFC against FB), ``reduction_pct`` (against the paper's SFC), the
    shares saturated, floored and held, and the true wire's hottest temperature (``t_max_*_c``)
    and share at or above the cut-off (``above_cutoff_*_pct``)."""
    result, _ = run_experiments([name], p if p is not None else params(), workers)
    return result[name]["rows"]


def load_recording(path):
    """A recording (CSV or MCAP) as arrays: ``.columns`` by column name, ``.units``,
    ``.meta`` (every parameter, the gains, the seed ...), ``.changes`` (docs/recordings.md)."""
    from .recording.reader import load

    return load(path)


def as_dict(p: Params) -> dict:
    """Every parameter as ``{section: {key: value}}``."""
    return to_dict(p)
