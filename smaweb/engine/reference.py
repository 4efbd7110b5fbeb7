"""Reference trajectories: the sine of (22) and a square and a triangle with the same span.

(22) as printed drops the time: ``x_ref = 4 sin(2 pi f t - pi/2) + 6`` mm (docs/paper.md).
Each returns (r, r', r'', r''') in metres and seconds, so the controller can use the derivatives
of (16) and the optional feed-forward.
"""

from __future__ import annotations

import math

from .params import Reference


def reference(t: float, p: Reference) -> tuple[float, float, float, float]:
    """(r, r', r'', r''') at time t (s) in m, m/s, m/s^2, m/s^3."""
    a, m, f = p.amplitude_mm * 1e-3, p.offset_mm * 1e-3, p.frequency_hz
    w = 2 * math.pi * f
    if p.waveform == "sine":  # (22)
        ph = w * t - math.pi / 2
        s, c = math.sin(ph), math.cos(ph)
        return a * s + m, a * w * c, -a * w * w * s, -a * w**3 * c
    phase = (t * f) % 1.0
    if p.waveform == "square":  # low for the first half period, as the sine starts low
        return (m - a if phase < 0.5 else m + a), 0.0, 0.0, 0.0
    # triangle: from the bottom up in the first half period, down in the second
    if phase < 0.5:
        return m - a + 4 * a * phase, 4 * a * f, 0.0, 0.0
    return m + a - 4 * a * (phase - 0.5), -4 * a * f, 0.0, 0.0


def period_s(p: Reference) -> float:
    return 1.0 / p.frequency_hz
