"""The compiled batch loop (engine/compiled.py) is ClosedLoop.step, to 1e-9, for every law.

1e-9 is issue 23's tolerance for the compiled step against the Python step. With the filter's
products through BLAS on both sides (numpy's matmul, numba's np.dot) they agree bit for bit here;
with the products summed in a loop of their own they did not: the hold of ``linearize.command``
sets u so that T' = 0, and the sign of that zero's rounding then picks the nominal model's
branch (a new switch point), so one ulp became a different trajectory after 6550 steps. A change
of the physics, the law or the guards on either side moves a column by far more (a sign of f3
alone moves u by 1e-2 A^2, below).
"""

from __future__ import annotations

import numpy as np
import pytest

from smaweb.engine import compiled, control, learning, params
from smaweb.engine.params import with_values
from smaweb.studies import experiments, predict

TOL = 1e-9  # issue 23: the compiled step against today's Python step
STEPS = 8000  # 40 s: the warm-up and a period of 1/10 Hz, the heating and cooling branches


def both(p, f3_gain: float = 1.0, steps: int = STEPS) -> tuple[np.ndarray, np.ndarray]:
    return (
        compiled.tracking_columns(p, steps, f3_gain),
        compiled.stepped_columns(p, steps, f3_gain),
    )


CASES = {
    "SFC": {},
    "FB": {},
    "AM-SFC": {},
    # the differenced measurement, feed-forward, xi from the temperature, a square reference,
    # and a cut-off low enough to trip and release (the forced u = 0, the bumpless resume)
    "AM-SFC full, cut-off": {
        "estimator.measurement": "full",
        "controller.feedforward": True,
        "controller.phase_from": "temperature",
        "controller.cutoff_c": 75.0,
        "reference.waveform": "square",
        "reference.frequency_hz": 0.1,
    },
    # the reference learned over its periods (engine/learning.py): 8000 steps are four periods
    # of 1/10 Hz, so three corrections are learned and applied; at three times the default gain
    # on the triangle the first correction overshoots (the third period's error turns its sign),
    # the gain is halved (1.5 -> 0.75), and the halved gain learns at the end of the fourth
    # period (so that run is six periods: LONGER)
    "AM-SFC, learning": {"controller.learn": True, "reference.frequency_hz": 0.1},
    "FB, learning, triangle": {
        "controller.learn": True,
        "controller.learn_gain": 1.5,
        "reference.frequency_hz": 0.1,
        "reference.waveform": "triangle",
    },
    # the sweep's worst point before the saturation guard (docs/design.md): the current at 0 or
    # the cap 83 % of the time, so the guard stands the cancellation down and brings it back
    "AM-SFC, guarded": {
        "reference.offset_mm": 7.0,
        "reference.amplitude_mm": 2.0,
        "reference.frequency_hz": 0.1,
        "plant.load_kg": 0.1,
    },
}
LONGER = {"FB, learning, triangle": 12000}
CODE = {"SFC": control.SFC, "FB": control.FB, "FB, learning, triangle": control.FB}


@pytest.mark.parametrize("case", list(CASES))
def test_compiled_is_the_python_step(case, monkeypatch):
    code = CODE.get(case, control.AMSFC)
    p = with_values(params.load(), control.SELECT[code] | CASES[case])
    steps = LONGER.get(case, STEPS)
    fast, checked = both(p, steps=steps)
    diff = np.abs(fast - checked).max(axis=0)
    assert (diff <= TOL).all(), dict(zip(compiled.COLUMNS, diff, strict=True))
    if "cut-off" in case:  # the guard really ran: u = 0 above the cut-off, then resumed
        above = checked[:, compiled.COLUMNS.index("T_est")] >= 75.0
        assert above.any() and (~above).any()
    if "learning" in case:  # the correction really acted: the run is not the one without it
        plain = compiled.tracking_columns(with_values(p, {"controller.learn": False}), steps)
        u = compiled.COLUMNS.index("u")
        assert np.abs(plain[:, u] - checked[:, u]).max() > 1e-2
    if "guarded" in case:  # the guard really acted: the run is not the one without it
        plain = compiled.tracking_columns(
            with_values(p, {"controller.saturation_guard": False}), steps
        )
        u = compiled.COLUMNS.index("u")
        assert np.abs(plain[:, u] - checked[:, u]).max() > 1e-2
    if "triangle" in case:  # the halving really acted: without it the run is another one
        monkeypatch.setattr(learning, "next_gain", lambda gain, rho, gain_max: gain)
        fixed = compiled.stepped_columns(p, steps)
        assert np.abs(fixed[:, u] - checked[:, u]).max() > 1e-2


def test_the_comparison_sees_the_cancellation():
    """The check can fail: AM-SFC with f3_hat's sign flipped is not AM-SFC."""
    p = with_values(params.load(), control.SELECT[control.AMSFC])
    u = compiled.COLUMNS.index("u")
    wrong = compiled.tracking_columns(p, STEPS, f3_gain=-1.0)[:, u]
    right = compiled.stepped_columns(p, STEPS)[:, u]
    assert np.abs(wrong - right).max() > 1e-2


def test_compiled_open_loop_and_its_predictions_are_the_python_step():
    """Table 1's open-loop run (``OpenLoopRun``) compiled and by ``ClosedLoop.step``: its
    columns and the active model's predictions at both horizons, to 1e-9 (issue 23)."""
    p = params.load()
    f = 1 / 15  # Table 1's fastest sine: 9000 steps, the wire heated and cooled three times
    n, warm = experiments.run_steps(p, f)
    u = np.array([experiments.sine_current(k * p.loop.ts_s, f, p) for k in range(n)])
    out, log = compiled.openloop_columns(p, u)
    fast = np.column_stack((out[:, 0], out[:, 2], log[:, 0], log[:, 1]))
    checked, python_active = experiments.OpenLoopRun(p, f, compiled=False).stepped(u)
    assert np.abs(fast - checked).max(axis=0).max() <= TOL
    heating = log[:, compiled.LOG_COLUMNS.index("heating")]
    assert heating.min() == 0.0 and heating.max() == 1.0  # both branches of (3) were run
    for h_s in predict.HORIZONS_S:
        H = round(h_s / p.loop.ts_s)
        ks = np.arange(warm, n - H, 7)
        fast_z1 = compiled.predicted_z1(p, log, u, ks, H)
        assert np.abs(fast_z1 - python_active(ks, H)).max() <= TOL
        # the tolerance tells predictions apart: the next start's differs by more than 1 um
        assert (
            np.abs(compiled.predicted_z1(p, log, u, ks + 1, H) - python_active(ks, H)).max() > 1e-6
        )
