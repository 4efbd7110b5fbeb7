"""Telemetry: a preallocated ring buffer of one row per control period.

The engine thread is the only writer (``append``); any thread may read (``snapshot``). The
buffer is one ``(capacity, n_fields)`` float64 array allocated once, so appending never
allocates and a snapshot is one fancy-indexed copy. Reads take no lock: ``append`` writes the
row first and bumps the counter after, and ``snapshot`` drops the rows that the writer may have
overwritten while the copy was being taken.
"""

from __future__ import annotations

import math

import numpy as np

# One row per control period. Times in s, positions in m, u in A^2, temperatures in degC.
FIELDS = (
    "t",  # simulation (or rig) time of the sample, s
    "sched",  # scheduled wall time of the step, s since the engine started
    "late",  # lateness: start of the step minus its deadline, s
    "compute",  # compute time of the step, s
    "r",  # reference, m
    "y",  # measured position, m
    "u",  # applied u = i^2, A^2
    "z1",  # active-model position, m
    "f1",  # estimated model error, m/s
    "f2",  # m/s^2
    "f3",  # m/s^3
    "d_model",  # reference-model position, m
    "T_model",  # reference-model temperature, degC
    "xi_model",
    "d_true",  # true plant position (NaN on a rig), m
    "T_true",  # true plant temperature (NaN on a rig), degC
    "xi_true",  # true martensite fraction (NaN on a rig)
    "compensated",  # 1 AM-SFC, 0 SFC
    "saturated",  # 1 when u was clipped to 0 or u_max
    "cutoff",
    "fault",
    "ok",
    "stop",  # 1 while STOP is latched
    "z2",  # active-model velocity, m/s
    "z3",  # active-model acceleration, m/s^2
    "v_meas",  # measured velocity (backward difference of y), m/s
    "a_meas",  # measured acceleration (second backward difference of y), m/s^2
    "i_meas",  # measured current, A
    "v_true",  # true plant velocity (NaN on a rig), m/s
)
INDEX = {name: i for i, name in enumerate(FIELDS)}

MIN_SECONDS = 600.0  # the buffer holds at least ten minutes ...
MIN_TS_S = 0.005  # ... at the default 5 ms sample time


def capacity_for(ts_s: float, seconds: float = MIN_SECONDS) -> int:
    """Rows for ``seconds`` of history at ``ts_s``, and never fewer than 10 min at 5 ms."""
    return max(math.ceil(seconds / MIN_TS_S), math.ceil(seconds / ts_s)) + 1


class Telemetry:
    """Ring buffer of :data:`FIELDS`; ``capacity`` rows are preallocated."""

    def __init__(self, capacity: int, fields: tuple[str, ...] = FIELDS):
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

        Returns a dict ``field -> 1-D float64 array`` of equal length; the arrays own their
        memory (they never alias the ring buffer).
        """
        names = tuple(fields) if fields is not None else self.fields
        cols = [self.index[n] for n in names]
        for _ in range(3):
            gen, n1 = self._generation, self._n
            k = min(n1, self.capacity) if last is None else min(last, n1, self.capacity)
            idx = np.arange(n1 - k, n1) % self.capacity
            rows = self._buf[np.ix_(idx, cols)]  # fancy indexing: a copy
            n2 = self._n
            if self._generation != gen:
                continue  # cleared while copying: take it again
            lost = max(0, (n2 - self.capacity) - (n1 - k))  # overwritten during the copy
            rows = rows[lost:]
            return {name: rows[:, j].copy() for j, name in enumerate(names)}
        return {name: np.empty(0) for name in names}

    def latest(self) -> dict[str, float] | None:
        """The newest row as floats, or None when empty."""
        s = self.snapshot(1)
        if s[self.fields[0]].size == 0:
            return None
        return {k: float(v[0]) for k, v in s.items()}
