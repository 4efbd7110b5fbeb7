"""The saturation guard: AM-SFC's cancellation stands down while the current has been at 0 or at
the cap for most of the last reference period and the position trails the reference by much of
it (``controller.saturation_guard``, docs/design.md, "The saturation guard").

Where the input sits on a bound most of the time and the wire lags far behind (a reference that
falls faster than the wire cools, or that goes below the cold wire's rest) no estimate of the
present error can be cancelled to any gain: the cancellation changes u only in the few samples
off the bounds, and there it heats a wire that is late already. For two sines a phase phi apart
the error grows with the position's swing wherever that swing is above the reference's times
cos(phi), and the cancellation's extra swing is then all cost (the sweep's diagnosis). So over a
window of one reference period the guard counts the samples whose law was clipped, and it fits
the fundamentals of the position and the reference (a sliding DFT at the reference's frequency,
about its offset). When the clipped share exceeds ``guard_off_pct`` and the position's
fundamental trails the reference's by more than ``guard_lag_deg``, the share of f3_hat cancelled
falls to 0 (the law is then FB's, on the same active model); when the share falls below
``guard_on_pct`` or the lag below ``guard_lag_on_deg``, it rises to 1. Each change eases with the
time constant of the switch-over transfer, so u never jumps. No decision is taken before half a
window has been seen. Where the current is saturated but the cancellation cuts the lag (the wire
keeps up), it stays: there it wins.

The functions are pure and compiled as they are by ``engine/compiled.py``.
"""

from __future__ import annotations

import math

import numpy as np

from .params import Controller, Reference

MAX_WINDOW = 2**17  # the longest window, as learning.MAX_SLOTS: a longer period is not guarded


def window(p: Controller, ref: Reference, ts: float) -> int:
    """Samples in one reference period; 0 (no guard) when it is off or the period too long."""
    n = round(1.0 / (ref.frequency_hz * ts))
    return n if p.saturation_guard and 0 < n <= MAX_WINDOW else 0


def about(ref: Reference) -> tuple[float, float]:
    """(omega, offset): the reference's angular frequency and the offset the DFT is taken about."""
    return 2.0 * math.pi * ref.frequency_hz, ref.offset_mm * 1e-3


def count(ring, i: int, n_sat: int, saturated: bool) -> int:
    """Sample ``i``'s flag into the ring of the last ``ring.size``; the clipped ones among them."""
    j = i % ring.size
    if i >= ring.size and ring[j]:
        n_sat -= 1
    ring[j] = saturated
    return n_sat + 1 if saturated else n_sat


def fundamentals(parts, sums, i: int, t: float, omega: float, y: float, r: float) -> None:
    """Sample ``i`` (time t) into the sliding DFT at omega of the last ``parts.shape[0]``
    samples: ``sums`` = (Re, Im) of sum (y - offset) e^(-i omega t), then the same of r, with y
    and r given about the reference's offset."""
    j = i % parts.shape[0]
    if i >= parts.shape[0]:
        for q in range(4):
            sums[q] -= parts[j, q]
    c, s = math.cos(omega * t), math.sin(omega * t)
    parts[j, 0], parts[j, 1], parts[j, 2], parts[j, 3] = y * c, -y * s, r * c, -r * s
    for q in range(4):
        sums[q] += parts[j, q]


LEAD_DEG = 90.0  # the most a position is taken to lead r: a causal loop leads by little


def lag_deg(sums) -> float:
    """How far the position's fundamental trails the reference's, in degrees [-90, 270): a
    phase that would read as a lead of more than ``LEAD_DEG`` is a lag of more than 270 deg (a
    wire that barely moves and trails far, not one ahead of the reference)."""
    lag = math.degrees(math.atan2(sums[3], sums[2]) - math.atan2(sums[1], sums[0]))
    return (lag + LEAD_DEG) % 360.0 - LEAD_DEG


def stands_down(down: bool, n_sat: int, seen: int, n: int, lag: float, limits) -> bool:
    """Whether the cancellation stands down after this sample: ``seen`` of the window's ``n``
    samples, ``n_sat`` of them clipped, the position ``lag`` degrees behind; ``limits`` =
    (off %, on %, lag off, lag on)."""
    if 2 * seen < n:
        return down
    share = 100.0 * n_sat / seen
    off_pct, on_pct, lag_off, lag_on = limits[0], limits[1], limits[2], limits[3]
    if not down and share > off_pct and lag > lag_off:
        return True
    if down and (share < on_pct or lag < lag_on):
        return False
    return down


def limits_of(p: Controller) -> tuple[float, float, float, float]:
    return (p.guard_off_pct, p.guard_on_pct, p.guard_lag_deg, p.guard_lag_on_deg)


def eased(gain: float, down: bool, decay: float) -> float:
    """The cancelled share one sample on: towards 0 (down) or 1, ``decay`` = exp(-Ts/tau)."""
    target = 0.0 if down else 1.0
    return target + (gain - target) * decay


def decay_of(p: Controller, ts: float) -> float:
    """exp(-Ts / bumpless_s): the guard eases as a switch among the laws does."""
    return math.exp(-ts / p.bumpless_s) if p.bumpless_s > 0 else 0.0


class SaturationGuard:
    """The share of f3_hat a ``ControlLaw`` cancels: ``gain``, updated once per period."""

    def __init__(self, p: Controller, ref: Reference, ts: float):
        self.ts = ts
        self.n, self.gain, self.kept = -1, 1.0, None
        self.configure(p, ref)

    def reset(self) -> None:
        self._new_window()
        self.gain = 1.0

    def configure(self, p: Controller, ref: Reference) -> None:
        """New parameters: the window is kept while it means the same (its length, the
        reference's frequency and offset), else counted again from empty, the cancellation
        easing back in from where it is (u does not jump)."""
        n = window(p, ref, self.ts)
        self.decay, self.limits = decay_of(p, self.ts), limits_of(p)
        self.omega, self.offset = about(ref)
        if (n, self.omega, self.offset) != self.kept:
            self.n, self.kept = n, (n, self.omega, self.offset)
            self._new_window()

    def _new_window(self) -> None:
        self.ring = np.zeros(max(self.n, 1), dtype=np.bool_)
        self.parts, self.sums = np.zeros((max(self.n, 1), 4)), np.zeros(4)
        self.i, self.n_sat, self.down = 0, 0, False

    def update(self, t: float, y: float, r: float, saturated: bool) -> float:
        """This period's sample (time t, position y, reference r) and whether its law clipped:
        the share cancelled from the next period on."""
        if self.n == 0:  # no guard: back to the whole cancellation, eased
            self.gain = eased(self.gain, False, self.decay)
            return self.gain
        self.n_sat = count(self.ring, self.i, self.n_sat, saturated)
        off = self.offset
        fundamentals(self.parts, self.sums, self.i, t, self.omega, y - off, r - off)
        self.i += 1
        seen = min(self.i, self.n)
        self.down = stands_down(
            self.down, self.n_sat, seen, self.n, lag_deg(self.sums), self.limits
        )
        self.gain = eased(self.gain, self.down, self.decay)
        return self.gain
