"""Telemetry: the one field table of a control period, and the ring buffer that holds the rows.

Every signal the loop produces is one :class:`Field` of :data:`FIELDS`, with its unit, its CSV
column and its meaning. The records are derived from it, so they cannot disagree on an order:

- :data:`StepRecord` (``ClosedLoop.step``): the fields of :data:`STEP`;
- :data:`Timing`, :data:`Truth`, :data:`Link` (``Engine``): the clock, the simulated truth and the
  rig link of the same period; :data:`TwinRecord` (``engine/twin.py``): the twin's fields;
- a telemetry row is ``StepRecord + Timing + Truth + Link + TwinRecord``, in :data:`FIELDS`
  order; the ring buffer, the recorder's CSV columns and the run summaries address it by name
  (:data:`INDEX`, ``snapshot()[name]``).

The ring buffer is one ``(capacity, len(FIELDS))`` float64 array allocated once: appending never
allocates, a snapshot is one fancy-indexed copy. The engine thread is the only writer; any thread
may read. Reads take no lock: ``append`` writes the row first and bumps the counter after, and
``snapshot`` drops the rows that the writer may have overwritten while the copy was being taken.
"""

from __future__ import annotations

import collections
import math
from typing import NamedTuple

import numpy as np


class Field(NamedTuple):
    name: str  # key of the row and of a snapshot
    unit: str
    column: str  # CSV column, its unit in the name
    doc: str
    kind: str = "float"  # "float"; "flag" (0/1); "count" (an integer); "controller", "link"


def _f(name, unit, column, doc, kind="float") -> Field:
    return Field(name, unit, column, doc, kind)


# What ClosedLoop.step knows of one period.
STEP = (
    _f("t", "s", "loop_time_s", "loop time of the sample (device clock on a rig); 0 at a reset"),
    _f("r", "m", "reference_m", "reference r"),
    _f(
        "r_learn", "m", "reference_learned_m", "correction learned for r (controller.learn; 0: off)"
    ),
    _f("y", "m", "position_m", "measured position y"),
    _f("u", "A^2", "u_a2", "applied u = i^2"),
    _f("i_meas", "A", "current_a", "measured current"),
    _f("R_meas", "ohm", "wire_resistance_ohm", "wire resistance (rig v2 or simulated); nan: none"),
    _f("v_meas", "m/s", "velocity_m_s", "measured velocity, backward difference of y"),
    _f("a_meas", "m/s^2", "acceleration_m_s2", "measured acceleration, 2nd backward difference"),
    _f("z1_post", "m", "z1_post_m", "active-model position z1 after the update (13)"),
    _f("z2_post", "m/s", "z2_post_m_s", "active-model velocity z2 after the update (13)"),
    _f("z3_post", "m/s^2", "z3_post_m_s2", "active-model acceleration z3 after the update (13)"),
    _f("z1_prior", "m", "z1_prior_m", "active model's one-step prediction of y (model + error)"),
    _f("f1", "m/s", "f1_m_s", "estimated model error f1"),
    _f("f2", "m/s^2", "f2_m_s2", "estimated model error f2"),
    _f("f3", "m/s^3", "f3_m_s3", "estimated model error f3"),
    _f("d_model", "m", "model_position_m", "nominal-model position"),
    _f("T_model", "degC", "model_temperature_c", "nominal-model temperature"),
    _f("xi_model", "1", "model_xi", "nominal-model martensite fraction"),
    _f("T_est", "degC", "estimated_temperature_c", "the cut-off's estimate of the temperature"),
    _f("controller", "", "controller", "SFC (0), FB (1) or AM-SFC (2)", "controller"),
    _f(
        "cancel",
        "1",
        "cancelled_share",
        "share of f3_hat AM-SFC cancels (0: the saturation guard stood it down)",
    ),
    _f("saturated", "bool", "saturated", "u clipped to 0 or u_max", "flag"),
    _f("floored", "bool", "gamma_floored", "gamma raised to controller.gamma_min", "flag"),
    _f("held", "bool", "temperature_held", "neither branch consistent: temperature held", "flag"),
    _f("cutoff", "bool", "cutoff", "temperature cut-off active on T_est (u = 0)", "flag"),
    _f("fault", "bool", "fault", "controller fault (u = 0 until reset)", "flag"),
    _f("stop", "bool", "stop", "STOP latched (u = 0)", "flag"),
    _f("ok", "bool", "ok", "a valid sample arrived this period", "flag"),
)
# What the engine thread adds: its clock, the simulated plant's truth, the rig's link.
TIMING = (
    _f("wall", "s", "wall_s", "wall-clock time (Unix epoch) at which the step began"),
    _f("sched", "s", "sched_s", "scheduled time of the step since the engine started"),
    _f("late", "s", "late_s", "start minus deadline (a rig: minus the end of the last wait)"),
    _f("compute", "s", "compute_s", "duration of the step, without the wait for data"),
    _f("wait", "s", "wait_s", "time the step waited for the rig's next telemetry (0 in sim)"),
    _f("twin_compute", "s", "twin_compute_s", "duration of the twin's step (nan: no twin)"),
)
TRUTH = (
    _f("d_true", "m", "true_position_m", "true plant position (nan on a rig)"),
    _f("v_true", "m/s", "true_velocity_m_s", "true plant velocity (nan on a rig)"),
    _f("T_true", "degC", "true_temperature_c", "true plant temperature (nan on a rig)"),
    _f("xi_true", "1", "true_xi", "true martensite fraction (nan on a rig)"),
)
LINK = (
    _f("link_state", "", "link_state", "rig link state (sim: no link)", "link"),
    _f("tel_seq", "1", "tel_seq", "seq of the rig telemetry sampled (nan in simulation)", "count"),
    _f("cmd_seq", "1", "cmd_seq", "seq of the last command sent to the rig (nan in sim)", "count"),
)
# The twin (engine/twin.py): the same plant beside the live loop under the live controller's
# partner (control.PARTNER), stepped in the same period. These of its StepRecord's fields go
# into the row, named twin_<field>; nan when there is no twin.
TWIN_OF = ("y", "u", "f3", "controller", "saturated", "ok")
TWIN = tuple(
    _f(f"twin_{f.name}", f.unit, f"twin_{f.column}", f"twin: {f.doc}", f.kind)
    for f in STEP
    if f.name in TWIN_OF
)
FIELDS = STEP + TIMING + TRUTH + LINK + TWIN
# The signal groups of a period, for the formats that keep them apart (an MCAP recording has one
# channel per group). A field of FIELDS in none of them is put in a group "other" by the writer.
GROUPS = {"step": STEP, "timing": TIMING, "truth": TRUTH, "link": LINK, "twin": TWIN}
NAMES = tuple(f.name for f in FIELDS)
INDEX = {name: i for i, name in enumerate(NAMES)}
BY_NAME = {f.name: f for f in FIELDS}


def _record(name: str, fields: tuple[Field, ...]) -> type:
    return collections.namedtuple(name, [f.name for f in fields])


StepRecord = _record("StepRecord", STEP)
Timing = _record("Timing", TIMING)
Truth = _record("Truth", TRUTH)
Link = _record("Link", LINK)
TwinRecord = _record("TwinRecord", TWIN)
NO_TRUTH = Truth(*(math.nan for _ in TRUTH))
NO_LINK = Link(*(math.nan for _ in LINK))
NO_TWIN = TwinRecord(*(math.nan for _ in TWIN))

MIN_SECONDS = 600.0  # the buffer holds at least ten minutes ...
MIN_TS_S = 0.005  # ... at the default 5 ms sample time


def capacity_for(ts_s: float, seconds: float = MIN_SECONDS) -> int:
    """Rows for ``seconds`` of history at ``ts_s``, and never fewer than 10 min at 5 ms."""
    return max(math.ceil(seconds / MIN_TS_S), math.ceil(seconds / ts_s)) + 1


class RingBuffer:
    """The newest ``capacity`` rows of ``fields`` (default :data:`NAMES`), preallocated."""

    def __init__(self, capacity: int, fields: tuple[str, ...] = NAMES):
        if capacity < 2:
            raise ValueError(f"capacity = {capacity!r}: need at least 2 rows")
        self.fields = fields
        self.index = {name: i for i, name in enumerate(fields)}
        self.capacity = capacity
        self._buf = np.full((capacity, len(fields)), np.nan)
        self._n = 0  # rows written since the last clear
        self._generation = 0  # bumped by clear(), so a reader can tell

    @property
    def count(self) -> int:
        """Rows written since the last ``clear`` (may exceed ``capacity``)."""
        return self._n

    def append(self, row) -> None:
        """Write one row (a sequence of ``len(fields)`` numbers). Engine thread only."""
        self._buf[self._n % self.capacity] = row
        self._n += 1  # after the row: a reader never sees a half-written last row

    def clear(self) -> None:
        """Forget every row (the buffer stays allocated). Engine thread only."""
        self._generation += 1
        self._n = 0

    def snapshot(self, last: int | None = None, fields=None) -> dict[str, np.ndarray]:
        """Copies of the newest ``last`` rows (all held rows if None), oldest first.

        Returns a dict ``field -> 1-D float64 array`` of equal length, rows of one fresh array
        (they never alias the ring buffer).
        """
        names = tuple(fields) if fields is not None else self.fields
        cols = [self.index[n] for n in names]
        for _ in range(3):
            gen, n1 = self._generation, self._n
            k = min(n1, self.capacity) if last is None else min(last, n1, self.capacity)
            a = (n1 - k) % self.capacity
            wrap = min(k, self.capacity - a)  # rows before the end of the ring
            out = np.empty((len(cols), k))
            for j, c in enumerate(cols):  # column by column from at most two row ranges
                out[j, :wrap] = self._buf[a : a + wrap, c]
                out[j, wrap:] = self._buf[: k - wrap, c]
            n2 = self._n
            if self._generation != gen:
                continue  # cleared while copying: take it again
            lost = max(0, (n2 - self.capacity) - (n1 - k))  # overwritten during the copy
            return {name: out[j, lost:] for j, name in enumerate(names)}
        return {name: np.empty(0) for name in names}
