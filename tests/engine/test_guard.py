"""The saturation guard (engine/guard.py): AM-SFC's cancellation stands down where the current is
on a bound most of a period, so that AM-SFC is not worse than FB there (issue 20), and nowhere
else does it change a thing."""

from __future__ import annotations

import numpy as np
import pytest

from smaweb.engine import compiled, control, guard, params
from smaweb.engine.params import ParamError, with_values
from smaweb.studies.experiments import TrackingRun

# the sweep's worst point before the guard (docs/design.md, "The saturation guard"): FB 1.3407,
# AM-SFC 1.7637 mm over two seeds, +31.6 %; the current at 0 or at the cap 80-83 % of the time
SATURATED = {
    "reference.offset_mm": 7.0,
    "reference.amplitude_mm": 2.0,
    "reference.frequency_hz": 0.1,
    "plant.load_kg": 0.1,
}
NOISE_PCT = 2.0  # issue 20: the noise floor between seeds


def test_it_stands_down_above_the_off_share_and_lag_and_comes_back_below_either():
    """A hand count: a window of 10 samples, 65 % and 50 %, 45 and 30 degrees."""
    n, lim = 10, (65.0, 50.0, 45.0, 30.0)
    assert not guard.stands_down(False, 4, 4, n, 90.0, lim)  # under half a window: no decision
    assert guard.stands_down(False, 5, 5, n, 90.0, lim)  # 100 % of half a window, 90 degrees
    assert not guard.stands_down(False, 5, 5, n, 40.0, lim)  # saturated, but the wire keeps up
    assert not guard.stands_down(False, 6, 10, n, 90.0, lim)  # 60 %: stays on
    assert guard.stands_down(True, 6, 10, n, 40.0, lim)  # 60 %, 40 degrees: stays down
    assert not guard.stands_down(True, 4, 10, n, 90.0, lim)  # 40 %: back on
    assert not guard.stands_down(True, 9, 10, n, 20.0, lim)  # 20 degrees: back on
    ring, n_sat = np.zeros(3, dtype=np.bool_), 0
    for i, sat in enumerate((True, True, False, False)):  # the oldest flag leaves the window
        n_sat = guard.count(ring, i, n_sat, sat)
    assert n_sat == 1
    assert guard.eased(1.0, True, 0.5) == 0.5 and guard.eased(0.5, False, 0.5) == 0.75


def test_the_lag_is_the_fundamentals_phase():
    """y = sin(w t - 0.3 s w), r = sin(w t) over one period of 1 Hz in 200 samples: the
    position trails by 0.3 s, 108 degrees; a full window forgets what came before it. A wire
    0.7 s late trails by 252 degrees (guard.LEAD_DEG: a causal loop does not lead by 108)."""
    n, w = 200, 2 * np.pi
    parts, sums = np.zeros((n, 4)), np.zeros(4)
    for i in range(3 * n):
        t = i / n
        y = 5.0 if i < n else np.sin(w * (t - 0.3))  # a first period that is not a sine
        guard.fundamentals(parts, sums, i, t, w, y, np.sin(w * t))
    assert guard.lag_deg(sums) == pytest.approx(108.0, abs=1e-9)
    sums[:] = 0.0
    for i in range(n):  # 0.7 s late: 252 degrees behind, not 108 ahead
        t = i / n
        guard.fundamentals(parts, sums, i, t, w, np.sin(w * (t - 0.7)), np.sin(w * t))
    assert guard.lag_deg(sums) == pytest.approx(252.0, abs=1e-9)


def test_the_on_share_above_the_off_share_is_refused():
    with pytest.raises(ParamError, match="guard_on_pct"):
        with_values(params.Params(), {"controller.guard_on_pct": 70.0})
    with pytest.raises(ParamError, match="guard_lag_on_deg"):
        with_values(params.Params(), {"controller.guard_lag_on_deg": 50.0})


def err(p, code: int) -> dict:
    return TrackingRun(with_values(p, SATURATED), code).run()


def test_where_the_current_is_saturated_am_sfc_is_no_worse_than_fb():
    """With the guard AM-SFC is within the noise of FB; without it, the loss it removes."""
    p = params.Params()
    fb = err(p, control.FB)["err_mm"]
    guarded = err(p, control.AMSFC)
    plain = err(with_values(p, {"controller.saturation_guard": False}), control.AMSFC)
    assert guarded["err_mm"] <= fb * (1 + NOISE_PCT / 100)
    assert guarded["stood_down_pct"] > 90.0  # down through the measured periods
    assert plain["err_mm"] > fb * 1.2  # measured +31 % (seed 0: FB 1.341, AM-SFC 1.765 mm)
    assert plain["stood_down_pct"] == 0.0


def test_where_the_current_is_free_the_guard_changes_nothing():
    """Table 2's 1/20 Hz row (the current at a bound 20 % of the time): the same run, to the bit,
    with the guard or without it, and the compensation's 53 % stays."""
    p = with_values(params.Params(), control.SELECT[control.AMSFC])
    off = with_values(p, {"controller.saturation_guard": False})
    n = 4 * 4000  # four periods of 1/20 Hz at 5 ms
    on_cols, off_cols = compiled.tracking_columns(p, n), compiled.tracking_columns(off, n)
    assert np.array_equal(on_cols, off_cols)
    assert (on_cols[:, compiled.COLUMNS.index("cancel")] == 1.0).all()


def test_the_guard_eases_the_cancellation_in_and_out():
    """Standing down moves the cancelled share as a switch among the laws moves u
    (``bumpless_s``, 0.3 s): by at most 1 - exp(-Ts / 0.3 s) = 1.65 % per sample, so u, which is
    continuous in it, never jumps; and after three time constants it is down to 5 %."""
    p = with_values(params.Params(), control.SELECT[control.AMSFC] | SATURATED)
    cols = compiled.tracking_columns(p, 8000)
    cancel = cols[:, compiled.COLUMNS.index("cancel")]
    step = 1.0 - np.exp(-p.loop.ts_s / p.controller.bumpless_s)
    assert np.abs(np.diff(cancel)).max() <= step + 1e-12
    falls = np.flatnonzero((cancel[:-1] > 0.99) & (cancel[1:] <= 0.99))
    assert falls.size >= 1  # it stood down: after half a window (5 s), 80 % saturated
    assert cancel[falls[0] + round(3 * 0.3 / p.loop.ts_s)] < 0.05


# the sweep's worst point with the guard before guard.LEAD_DEG (docs/design.md): running as FB
# the wire trails by 220-240 deg, which read as a lead of 120-140 deg brought the cancellation
# back, and the guard cycled between the modes every two periods
CYCLED = {
    "reference.offset_mm": 5.0,
    "reference.amplitude_mm": 3.0,
    "reference.frequency_hz": 0.1,
    "plant.load_kg": 0.1,
}


def test_a_wire_that_trails_far_is_not_read_as_leading(monkeypatch):
    """Ten measured periods at 5 +- 3 mm, 1/10 Hz, 0.1 kg (seed 0, the Python step): AM-SFC
    within the noise of FB (measured FB 2.0795, AM-SFC 2.0806 mm, +0.05 %); with the lag read
    in (-180, 180] instead, +6.7 % (2.2196 mm, the cycle)."""
    p = with_values(params.Params(), CYCLED | {"experiment.periods": 10})
    fb = TrackingRun(p, control.FB, compiled=False).run()["err_mm"]
    am = TrackingRun(p, control.AMSFC, compiled=False).run()["err_mm"]
    assert am <= fb * (1 + NOISE_PCT / 100)
    monkeypatch.setattr(guard, "LEAD_DEG", 180.0)
    cycling = TrackingRun(p, control.AMSFC, compiled=False).run()["err_mm"]
    assert cycling > fb * 1.05
