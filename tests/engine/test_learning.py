"""The reference learned over its periods (engine/learning.py, ``controller.learn``)."""

from __future__ import annotations

import numpy as np
import pytest

from smaweb.engine import control, learning, params
from smaweb.engine.closedloop import ClosedLoop
from smaweb.engine.params import with_values
from smaweb.engine.plant import SimulatedPlant
from smaweb.studies.experiments import TrackingRun

ReferenceLearning = learning.ReferenceLearning
BOUND_1_20_MM = 0.0306  # smaweb bound at 1/20 Hz, 0.5 kg, seed 0 (docs/design.md's bound table)


def test_end_period_adds_the_error_averaged_around_the_period_times_the_leak_within_the_cap():
    rng = np.random.default_rng(0)
    corr0, err0 = rng.normal(0.0, 1e-3, 50), rng.normal(0.0, 1e-3, 50)
    corr, err, prev = corr0.copy(), err0.copy(), np.zeros(50)
    # no last period to compare with: the whole error is learned (rho 1)
    assert learning.end_period(corr, err, prev, 3, 0.5, 0.9, 2e-3) == 1.0

    # numpy as reference: the period repeats, so the average wraps around its ends
    def around(x):
        return np.convolve(np.concatenate((x[-3:], x, x[:3])), np.ones(7) / 7, mode="valid")

    expected = np.clip(0.9 * around(corr0 + 0.5 * err0), -2e-3, 2e-3)
    assert np.allclose(corr, expected, rtol=0, atol=1e-15)
    assert np.allclose(prev, around(err0), rtol=0, atol=1e-15) and np.all(err == 0.0)
    big = np.full(50, 1.0)  # 1 m everywhere: the cap holds it at 2 mm
    learning.end_period(corr, big, prev, 3, 0.5, 0.9, 2e-3)
    assert np.all(corr == 2e-3)


def test_an_error_that_turns_its_sign_is_not_learned_and_halves_the_gain():
    shape = np.sin(np.linspace(0.0, 2.0 * np.pi, 400, endpoint=False)) * 1e-3
    corr, prev = np.zeros(400), np.zeros(400)
    learning.end_period(corr, shape.copy(), prev, 5, 0.5, 1.0, 3e-3)
    learned = corr.copy()
    # the same error again: it repeats (rho 1, hand: the correlation of a signal with itself)
    rho = learning.end_period(corr, shape.copy(), prev, 5, 0.5, 1.0, 3e-3)
    assert rho == pytest.approx(1.0, abs=1e-12)
    # the error turned: the last correction overshot; nothing is added, the gain is halved
    before = corr.copy()
    rho = learning.end_period(corr, -shape, prev, 5, 0.5, 1.0, 3e-3)
    assert rho == pytest.approx(-1.0, abs=1e-12)
    assert np.allclose(corr, learning.average(before, 5), rtol=0, atol=1e-18)
    assert np.abs(learned).max() > 0.4e-3  # the first period did learn (0.5 x 1 mm, averaged)
    assert learning.next_gain(0.5, -0.3, 0.5) == 0.25
    # back up by half while the error repeats, never above the set gain
    assert learning.next_gain(0.25, 0.9, 0.5) == 0.375
    assert learning.next_gain(0.375, 0.9, 0.5) == 0.5
    assert learning.next_gain(0.25, 0.2, 0.5) == 0.25  # mostly noise: kept


def test_a_slot_is_the_phase_in_the_period_rounded_to_a_sample():
    # 1/20 Hz at 5 ms: 4000 slots (hand: 20 s / 5 ms)
    ref = params.load().reference
    n = learning.slots(ref, 0.005)
    assert n == 4000
    assert [learning.slot(t, 0.05, n) for t in (0.0, 0.005, 10.0, 19.995, 20.0, 20.0024)] == [
        0,
        1,
        2000,
        3999,
        0,
        0,
    ]
    assert (
        learning.slots(
            with_values(params.load(), {"reference.frequency_hz": 1e-4}).reference, 0.005
        )
        == 0
    )


def run_periods(learn: ReferenceLearning, t: float, periods: int, error_m: float) -> float:
    """``periods`` of a steady error from time t (s), a sample every ts: the time after them."""
    n = round(periods / learn.ref.frequency_hz / learn.ts)
    for k in range(n):
        learn.correct(t + k * learn.ts, error_m, 0.0, True)
    return t + n * learn.ts


def test_the_first_period_is_not_learned_and_a_steady_error_is_corrected_from_the_third():
    p = with_values(params.load(), {"controller.learn": True, "reference.frequency_hz": 0.5})
    learn = ReferenceLearning(p.controller, p.reference, 0.005)
    t = run_periods(learn, 0.0, 1, 1e-3)  # the first period: from rest, not learned
    assert learn.correct(t, 1e-3, 0.0, True) == 0.0
    t = run_periods(learn, t + learn.ts, 1, 1e-3)
    # a steady 1 mm error: the gain's share of it, times the leak (hand: 0.5 x 0.99 x 1 mm)
    assert learn.correct(t, 1e-3, 0.0, True) == pytest.approx(0.5 * 0.99 * 1e-3, rel=1e-9)


def test_the_correction_is_kept_for_new_gains_and_forgotten_for_a_new_reference_or_when_off():
    p = with_values(params.load(), {"controller.learn": True, "reference.frequency_hz": 0.5})
    learn = ReferenceLearning(p.controller, p.reference, 0.005)
    run_periods(learn, 0.0, 3, 1e-3)
    assert np.abs(learn.corr).max() > 0
    learn.configure(with_values(p, {"controller.learn_gain": 0.2}).controller, p.reference)
    assert np.abs(learn.corr).max() > 0
    assert learn.gain == 0.2  # a lower gain set holds from the next period's end
    q = with_values(p, {"reference.amplitude_mm": 3.0})
    learn.configure(q.controller, q.reference)
    assert np.abs(learn.corr).max() == 0
    run_periods(learn, 0.0, 3, 1e-3)
    off = with_values(q, {"controller.learn": False})
    learn.configure(off.controller, off.reference)
    assert learn.correct(1.0, 1e-3, 0.0, True) == 0.0


def err_mm_plain_and_learned(code: int, values: dict | None = None) -> tuple[float, float]:
    """The law's Err_track (mm) over periods 7-9 without and with learning (seed 0)."""
    p = with_values(params.load(), {"experiment.warmup_periods": 6} | (values or {}))
    learned = with_values(p, {"controller.learn": True})
    return TrackingRun(p, code).run()["err_mm"], TrackingRun(learned, code).run()["err_mm"]


@pytest.mark.parametrize("code", [control.FB, control.AMSFC])
def test_learning_the_reference_brings_the_loop_within_three_times_the_bound(code):
    """Six periods learned at 1/20 Hz, 0.5 kg (Table 2's middle row): FB 0.284 -> 0.064 mm,
    AM-SFC 0.106 -> 0.046 mm (docs/design.md); without learning both are above three times
    the bound, so the test fails when the learning is switched off."""
    plain, learned = err_mm_plain_and_learned(code)
    assert plain > 3 * BOUND_1_20_MM
    assert learned < 3 * BOUND_1_20_MM
    assert learned < 0.7 * plain


def test_an_error_that_does_not_repeat_is_not_learned():
    """9 +- 1 mm, 1/40 Hz, 0.4 kg: AM-SFC's error there is half an oscillation of the loop at
    0.1-0.2 Hz, not locked to the period. Learned at the full gain it grew (the last stop's
    sweep: +66 % on AM-SFC alone); weighted by the share that repeats, learning lowers it
    (0.078 -> 0.069 mm, docs/design.md). Fails without the weighting (0.097 mm, tried)."""
    small_slow = {
        "reference.offset_mm": 9.0,
        "reference.amplitude_mm": 1.0,
        "reference.frequency_hz": 1 / 40,
        "plant.load_kg": 0.4,
    }
    plain, learned = err_mm_plain_and_learned(control.AMSFC, small_slow)
    assert learned < plain


def test_a_gain_that_overshoots_is_halved_until_the_learning_converges():
    """Three times the default gain at 1/30 Hz, 0.5 kg: each correction overshoots the last.
    Halved at each overshoot, the learning still lowers AM-SFC's error (0.053 -> 0.039 mm,
    docs/design.md); at the fixed gain it raised it (0.069 mm, tried)."""
    too_high = {"reference.frequency_hz": 1 / 30, "controller.learn_gain": 1.5}
    plain, learned = err_mm_plain_and_learned(control.AMSFC, too_high)
    assert learned < 0.85 * plain


def u_jump_at_switch_off(bumpless_s: float, t_s: float) -> float:
    """|u step| where learning is switched off at t_s (s), after three periods of 1/20 Hz."""
    p = with_values(params.load(), {"controller.learn": True, "controller.bumpless_s": bumpless_s})
    loop = ClosedLoop(p, SimulatedPlant(p), steady=True)
    k_off, us = round(t_s / p.loop.ts_s), []
    for k in range(k_off + 1):
        if k == k_off:
            loop.retune(with_values(p, {"controller.learn": False}))
        us.append(loop.step()[0].u)
    return abs(us[-1] - us[-2])


def test_switching_learning_off_drops_the_correction_without_a_jump_in_u():
    """As a switch among the laws (test_control.py): the bumpless transfer moves u by less than
    5 % of the jump the dropped correction gives without it, on the rising half of the fourth
    period where u is mostly not clipped."""
    for t_s in (63.3, 64.1, 66.7):
        raw = u_jump_at_switch_off(0.0, t_s)
        assert raw > 1e-3  # the correction was acting: dropping it moves the law's command
        assert u_jump_at_switch_off(0.3, t_s) < 0.05 * raw
