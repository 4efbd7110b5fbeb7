"""Iterative learning of the reference: a correction of the position reference, learned from the
tracking error of the periods before (``controller.learn``, docs/design.md).

Every reference here repeats with its period (``reference.period_s``). Feedback acts on an error
only once it has built up, and the wire's hysteresis gaps make that too late at each turn: the
bound starts each crossing seconds before the reference turns. A learning law looks one period
back instead of ahead: the error at phase ``t + lead`` of the last period is added to the
correction at phase ``t`` of the next one,

    c_{j+1}(t) = leak * Q[c_j + g_j max(rho_j, 0) e_j(. + lead)](t),    r_j(t) = r(t) + c_j(t),

with Q a moving average over ``smooth_s`` (it keeps what repeats and drops the encoder's noise)
and ``leak`` < 1 so that a part the wire cannot follow (the reference below the cold wire's rest)
cannot grow without end; ``max_mm`` caps it as well. rho_j, the correlation of the period's
averaged error with the last period's, says how much of it repeats: what does not (noise, or an
oscillation of the loop not locked to the period) is not learned, and a negative rho (the error
turned its sign: the last correction overshot) halves the gain g_j, which climbs back to
``learn_gain`` while the error clearly repeats. The correction is one value per sample of the
period (its slot); the controller then tracks ``r + c`` with the same law, current cap and
cut-off. These functions are pure and compiled as they are by ``engine/compiled.py``.
"""

from __future__ import annotations

import math

import numpy as np

from .params import Controller, Reference

# the longest period learned: 2^17 slots (11 min at 5 ms); a longer reference is not corrected
MAX_SLOTS = 2**17
# the gain after an overshoot, and back up while the error repeats (rho above REPEATS): the first
# values tried; the others measured change little (docs/design.md, "What repeats, and an overshoot")
GAIN_DOWN, GAIN_UP, REPEATS = 0.5, 1.5, 0.5


def slots(p: Reference, ts: float) -> int:
    """The correction's samples per reference period, 0 if the period is too long to learn."""
    n = round(1.0 / (p.frequency_hz * ts))
    return n if 0 < n <= MAX_SLOTS else 0


def sizes(p: Controller, ref: Reference, ts: float) -> tuple[int, int, int]:
    """(slots, lead, half width of the average), in samples: 0 slots when learning is off."""
    n = slots(ref, ts) if p.learn else 0
    return n, round(p.learn_lead_s / ts), round(0.5 * p.learn_smooth_s / ts)


def slot(t: float, f: float, n: int) -> int:
    """The slot of time t (s): its phase in the reference's period, rounded to a sample."""
    return int(math.floor((t * f) % 1.0 * n + 0.5)) % n


def record(err, k: int, lead_n: int, e: float) -> None:
    """The error e (m) at slot k into this period's errors, ``lead_n`` slots earlier."""
    n = err.size
    err[(k - lead_n) % n] += e


def average(x, half_w: int):
    """x averaged over 2 half_w + 1 slots, around the period (which repeats)."""
    n = x.size
    h = min(half_w, (n - 1) // 2)
    padded = np.concatenate((x[n - h :], x, x[:h])) if h > 0 else x.copy()
    sums = np.concatenate((np.zeros(1), np.cumsum(padded)))
    w = 2 * h + 1
    return (sums[w:] - sums[:-w]) / w


def correlation(err, prev) -> float:
    """The correlation of this period's averaged errors with the last period's, in [-1, 1]: 1
    when there is no last period to compare with (the first learned one)."""
    a, b = float(np.dot(err, err)), float(np.dot(prev, prev))
    if b == 0.0:
        return 1.0
    if a == 0.0:
        return 0.0
    return float(np.dot(err, prev)) / math.sqrt(a * b)


def end_period(corr, err, prev, half_w: int, gain: float, leak: float, cap_m: float) -> float:
    """The next period's correction into ``corr``: ``corr`` plus ``gain`` times the period's
    errors ``err`` times the share rho of them that repeats, averaged over 2 half_w + 1 slots,
    times ``leak``, within +-cap_m. The averaged errors move to ``prev`` and ``err`` is cleared
    for the next period. Returns rho."""
    averaged = average(err, half_w)
    rho = correlation(averaged, prev)
    corr[:] = np.minimum(
        np.maximum(leak * average(corr + gain * max(rho, 0.0) * err, half_w), -cap_m), cap_m
    )
    prev[:] = averaged
    err[:] = 0.0
    return rho


def next_gain(gain: float, rho: float, gain_max: float) -> float:
    """The gain for the next period: halved when the error turned its sign (rho < 0: the last
    correction overshot), back up towards ``gain_max`` while the error clearly repeats."""
    if rho < 0.0:
        return GAIN_DOWN * gain
    if rho > REPEATS:
        return min(GAIN_UP * gain, gain_max)
    return gain


class ReferenceLearning:
    """The learned correction of a ``ClosedLoop``: ``correct`` once per period."""

    def __init__(self, p: Controller, ref: Reference, ts: float):
        self.ts = ts
        self.ref: Reference | None = None
        self.n, self.corr = -1, np.zeros(1)
        self.configure(p, ref)

    def configure(self, p: Controller, ref: Reference) -> bool:
        """New parameters: the correction learned so far is kept while it still means the same
        (the same reference and sampling), and forgotten otherwise or when learning is off.
        True when a correction that was acting is dropped (the law's reference jumps)."""
        n, self.lead_n, self.half_w = sizes(p, ref, self.ts)
        keep = self.ref == ref and self.n == n
        self.p, self.ref, self.n = p, ref, n
        dropped = not keep and bool(np.any(self.corr != 0.0))
        if keep:
            self.gain = min(self.gain, p.learn_gain)  # a lower gain set holds from now
        else:
            self.reset()
        return dropped

    def reset(self) -> None:
        self.corr = np.zeros(max(self.n, 1))
        self.err = np.zeros(max(self.n, 1))
        self.prev = np.zeros(max(self.n, 1))
        self.k_last = -1
        self.gain = self.p.learn_gain
        self.wrapped = False  # the first (partial) period is not learned: it starts from rest

    def correct(self, t: float, r: float, y: float, learn: bool) -> float:
        """The correction (m) to add to r at time t; the error r - y is learned when ``learn``
        (a valid sample, no STOP and no lost link: their u = 0 is not the law's to learn from)."""
        if self.n == 0:
            return 0.0
        k = slot(t, self.ref.frequency_hz, self.n)
        if k < self.k_last:  # the period wrapped: the next period's correction takes over
            if self.wrapped:
                self._end_period()
            self.wrapped = True
        self.k_last = k
        if learn and self.wrapped:
            record(self.err, k, self.lead_n, r - y)
        return float(self.corr[k])  # a float: a numpy scalar would slow every step after it

    def _end_period(self) -> None:
        p = self.p
        cap_m = p.learn_max_mm * 1e-3
        rho = end_period(
            self.corr, self.err, self.prev, self.half_w, self.gain, p.learn_leak, cap_m
        )
        self.gain = next_gain(self.gain, rho, p.learn_gain)
