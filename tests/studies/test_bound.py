"""The bound on tracking (issue 13, item 3), on short horizons: the optimiser's plant is the
plant, no controller beats the bound, two starts reach the same value within 1 %, and on a
reference the wire can follow the bound is the encoder's resolution."""

import numpy as np
import pytest

from smaweb.engine import control, params, wire
from smaweb.studies import bound, experiments

# One measured period at 1/10 Hz (Table 2's fastest), few iterations: a short horizon.
SHORT = {"experiment.periods": 1, "reference.frequency_hz": 0.1, "bound.iterations": 20}


def test_surrogate_steps_as_the_plant():
    """The CasADi step the optimiser differentiates, with the play exact (eps = 0), is
    wire.advance stepped in the enthalpy instead of with the kink steps (studies/bound.py): on a
    random blocky input, at the lightest and a heavy load, the positions stay within one
    encoder count (15.3 um, docs/parameters.md); measured 0.29 um at 0.1 kg and 1.3 um at
    0.8 kg (the plant's RK4 with kink steps and the enthalpy step differ that much)."""
    rng = np.random.default_rng(1)
    u = np.repeat(rng.uniform(0.0, 0.36, 40), 50)  # 10 s in 0.25 s blocks up to u_max
    for kg in (0.1, 0.8):
        p = params.with_values(params.Params(), {"plant.load_kg": kg})
        w = wire.build(p.plant)
        F = bound.step_function(w, p.loop.ts_s, p.plant.substeps)
        s = wire.rest_state(w)
        x = bound.state_vector(s)
        worst = 0.0
        for uk in u:
            s = wire.advance(s, float(uk), p.loop.ts_s, w, p.plant.substeps)
            x = np.asarray(F(x, uk, 0.0)).ravel()
            worst = max(worst, abs(x[1] - s.d))
        assert worst < 15.3e-6, (kg, worst)


def test_no_controller_beats_the_bound(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # CasADi's compile of the objective works in the cwd
    p = params.with_values(params.Params(), SHORT)
    r = bound.solve(p, jit=True)
    errs = {c: experiments.TrackingRun(p, c).run()["err_mm"] for c in experiments.ORDER}
    for code, err in errs.items():
        assert err > r["err_bound_mm"], (control.SUFFIX[code], err, r["err_bound_mm"])
    assert r["t_max_c"] <= params.Params().controller.cutoff_c  # the true wire's limit


def test_the_bound_follows_a_reference_the_wire_can_follow(tmp_path, monkeypatch):
    """7 +- 1 mm at 1/30 Hz: each turn's hysteresis gap (22.8 K at xi = 1/2, 0.5 kg) moves d by
    the thermal expansion alone, 0.34 m x 8.8e-6 /K x 22.8 K = 68 um, in the direction the
    reference goes in its last 1.8 s before the turn (1 mm x (1 - cos(2 pi 1.76 s / 30 s)) =
    68 um, on the 501-point grid of bound.planned_lead), at a rate natural cooling can reach:
    the wire can follow it exactly (docs/design.md). So the bound is the encoder's: below one
    count (15.3 um, docs/parameters.md)."""
    monkeypatch.chdir(tmp_path)
    slow = {
        "experiment.periods": 1,
        "reference.frequency_hz": 1 / 30,
        "reference.offset_mm": 7.0,
        "reference.amplitude_mm": 1.0,
        "bound.starts": 1,
        "bound.lookahead_s": 1.0,
        "bound.from_amsfc": False,
        "bound.iterations": 30,
    }
    p = params.with_values(params.Params(), slow)
    assert bound.planned_lead(p, wire.build(p.plant)) == pytest.approx(1.8)  # the stroke rule
    r = bound.solve(p, jit=True)
    assert r["err_bound_mm"] < 15.3e-3, r["err_bound_mm"]


def test_the_bound_is_reached_from_several_starts(tmp_path, monkeypatch):
    """7 +- 1 mm at 1/5 Hz, one measured period, 0.2 s blocks, 100 iterations per stage: from
    AM-SFC's u (0.541 mm) and from FB's u (0.675 mm) the optimiser ends at 0.41956 and 0.41842
    mm, 0.27 % apart (issue 13 asks for 1 %), each below 0.8 of its start (measured 0.78 and
    0.62). (On the paper's 6 +- 4 mm at 1/5 Hz, beyond what the wire's 6.4 s relaxation can
    follow, the two starts end 12 % apart, in two local minima: docs/design.md.)"""
    monkeypatch.chdir(tmp_path)
    fast = {
        "experiment.periods": 1,
        "reference.frequency_hz": 0.2,
        "bound.block_s": 0.2,
        "bound.iterations": 100,
        "reference.offset_mm": 7.0,
        "reference.amplitude_mm": 1.0,
        # the starts measured above are the laws as printed: at 1/5 Hz the saturation guard
        # stands AM-SFC's cancellation down, and its start (0.688 mm) is then FB's
        "controller.saturation_guard": False,
    }
    p = params.with_values(params.Params(), fast)
    prob = bound.Problem(p)
    starts = [bound.controller_start(prob, c) for c in (control.AMSFC, control.FB)]
    r = bound.solve(p, jit=True, starts=starts)
    errs = [s["err_mm"] for s in r["starts"]]
    assert all(s["err_mm"] < 0.8 * s["start_err_mm"] for s in r["starts"]), r["starts"]
    assert max(errs) < 1.01 * min(errs), errs
