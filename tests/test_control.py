"""SFC and AM-SFC (14)-(17): the poles of the gains, the sign of the compensation, safety."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from smaweb.engine import control, estimator, params, plant, sma
from smaweb.engine.closedloop import ClosedLoop
from smaweb.engine.plant import SimulatedPlant

P = params.Params()
TS = P.loop.ts_s


def test_gains_place_the_poles_of_the_paper():
    """A_c - B_c K with K = [8000, 500, 160]: eigenvalues are the roots of
    s^3 + 160 s^2 + 500 s + 8000 (Sec. IV-C), all in the left half plane."""
    c = P.controller
    Ac = np.diag([1.0, 1.0], k=1)
    Bc = np.array([[0.0], [0.0], [1.0]])
    K = np.array([[c.k1, c.k2, c.k3]])
    poles = np.sort_complex(np.linalg.eigvals(Ac - Bc @ K))
    roots = np.sort_complex(np.roots([1.0, 160.0, 500.0, 8000.0]))
    np.testing.assert_allclose(poles, roots, rtol=1e-9)
    assert np.all(poles.real < 0)


def chain_run(f3_true, f3_gain, seconds=20.0):
    """The linearised plant of (11), z''' = v + f3, with a known constant f3 injected at 2 s,
    measured through the 12-bit encoder model, under AM-SFC (16)-(17)."""
    am = estimator.ActiveModel(P.estimator, TS, 4.4e-6, steady=True)
    diff = estimator.Differencer(TS)
    enc = plant.Encoder(P, seed=5)
    Ad, Bd = estimator.chain_matrices(TS)
    z = np.array([6e-3, 0.0, 0.0])
    am.reset(z[0])
    r = (6e-3, 0.0, 0.0, 0.0)  # hold 6 mm
    errs, f3s = [], []
    for k in range(int(seconds / TS)):
        am.update(diff(enc.read(z[0])))
        v = control.feedback(am.z, r, P.controller, False) - f3_gain * am.f[2]
        f = f3_true if k * TS >= 2.0 else 0.0
        z = Ad @ z + Bd * (v + f)  # (11) with B_f = I: the error enters where v does
        am.predict(v)
        errs.append(z[0] - r[0])
        f3s.append(am.f[2])
    n = int(10 / TS)
    return float(np.mean(errs[-n:])), float(np.mean(f3s[-n:]))


def test_active_model_estimates_a_known_disturbance_and_compensation_cancels_it():
    f3 = 4.0  # m/s^3: without compensation a static error of f3 / k1 = 0.5 mm (final value)
    e_on, f3_hat = chain_run(f3, 1.0)
    e_off, _ = chain_run(f3, 0.0)
    e_wrong, _ = chain_run(f3, -1.0)
    assert abs(f3_hat - f3) < 0.05 * f3  # the estimate converges to the injected error
    assert abs(e_off - f3 / P.controller.k1) < 0.1 * f3 / P.controller.k1  # e = f3/k1: 0.5 mm
    # compensation removes most of it (measured: 8.5 % is left, because the random walks f1
    # and f2 of (12) take a share of the error that the f3 cancellation then does not see)
    assert abs(e_on) < 0.15 * abs(e_off)
    assert abs(e_wrong - 2 * f3 / P.controller.k1) < 0.1 * f3 / P.controller.k1  # sign flip: x2


def heat_offset_run(f3_gain, du=0.004):
    """The nominal model as the plant with an unmodelled heat input (u + du, du = 4e-3 A^2,
    like a current-source offset of 63 mA): Err_track (21) of AM-SFC over 20-60 s."""
    p = params.with_values(P, {"reference.frequency_hz": 0.05})
    pl = SimulatedPlant(p, wire=sma.nominal_wire(p.nominal))
    plain = pl.command

    def command(u):
        plain(u + du)
        pl.u = u

    pl.command = command
    loop = ClosedLoop(p, pl, steady=True, f3_gain=f3_gain)
    e = [abs(r.y - r.r) for r, _ in (loop.step() for _ in range(int(60 / TS)))]
    return float(np.mean(e[int(20 / TS) :]))


def test_compensation_reduces_the_error_on_the_sma_plant_and_a_wrong_sign_makes_it_worse():
    on, off, wrong = heat_offset_run(1.0), heat_offset_run(0.0), heat_offset_run(-1.0)
    assert on < off < wrong  # the sign of (17) matters: docs/paper.md, slip 4
    assert wrong > 1.5 * off  # measured 0.80 vs 0.32 mm; a factor 1.5 leaves room for noise


def make_loop(**sets):
    p = params.with_values(P, {f"controller.{k}": v for k, v in sets.items()})
    return ClosedLoop(p, SimulatedPlant(p), steady=True)


def test_nan_never_reaches_the_plant():
    loop = make_loop()
    for _ in range(200):
        loop.step()
    loop.am.set_state([math.nan] * loop.am.n)  # a NaN anywhere in the estimate
    rec, dec = loop.step()
    assert dec.u == 0.0 and loop.plant.u == 0.0 and rec.fault
    for _ in range(10):  # the fault latches until a reset
        rec, dec = loop.step()
        assert dec.u == 0.0 and rec.fault
    loop.reset()
    assert not loop.law.fault


def test_stop_and_cutoff_force_zero_current():
    loop = make_loop()
    for _ in range(400):
        loop.step()
    loop.stop = True
    rec, _ = loop.step()
    assert rec.u == 0.0 and loop.plant.u == 0.0
    loop.stop = False
    hot = make_loop(cutoff_c=60.0)  # the model passes 60 degC within 1 s at full current
    seen = False
    for _ in range(1000):
        rec, _ = hot.step()
        if rec.cutoff:
            seen = True
            assert rec.u == 0.0 and rec.T_model >= 60.0
    assert seen


@settings(max_examples=30, deadline=None)
@given(k1=st.floats(1.0, 1e6), r_mm=st.floats(-50, 50), comp=st.booleans())
def test_u_stays_within_the_current_cap_for_any_input(k1, r_mm, comp):
    p = params.with_values(P, {"controller.k1": k1, "controller.k2": 1e4, "controller.k3": 1e3,
                               "controller.compensation": comp})  # fmt: skip
    law = control.ControlLaw(p.controller, TS)
    model = control.NominalModel(sma.nominal_wire(p.nominal), 2)
    dec = law.decide((r_mm * 1e-3, 0.0, 0.0, 0.0), model, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert 0.0 <= dec.u <= p.controller.u_max


def switch_jump(bumpless_s, start_compensated):
    p = params.with_values(P, {"controller.bumpless_s": bumpless_s,
                               "controller.compensation": start_compensated})  # fmt: skip
    loop = ClosedLoop(p, SimulatedPlant(p), steady=True)
    k_switch = int(23.3 / TS)  # on the rising half of the 1/20 Hz reference, u is not clipped
    us = []
    for k in range(k_switch + 2):
        if k == k_switch:
            loop.retune(params.with_values(p, {"controller.compensation": not start_compensated}))
        us.append(loop.step()[0].u)
    return abs(us[k_switch] - us[k_switch - 1])


def test_switching_between_sfc_and_amsfc_has_no_jump():
    for start in (False, True):
        jump = switch_jump(0.3, start)
        raw = switch_jump(0.0, start)  # the same switch without the transfer
        assert raw > 0.01  # the two laws disagree there (measured 0.048 and 0.11 A^2)
        assert jump < 0.05 * raw  # with the transfer the first step moves < 5 % of that


def test_position_only_measurement_still_compensates():
    """estimator.measurement = "position": a lumped f3 from the encoder alone still beats SFC."""
    p = params.with_values(P, {"estimator.measurement": "position",
                               "reference.frequency_hz": 0.1})  # fmt: skip
    errs = {}
    for comp in (False, True):
        q = params.with_values(p, {"controller.compensation": comp})
        loop = ClosedLoop(q, SimulatedPlant(q), steady=True)
        e = [abs(r.y - r.r) for r, _ in (loop.step() for _ in range(int(30 / TS)))]
        errs[comp] = float(np.mean(e[int(10 / TS) :]))  # after the 10 s warm-up period
    assert errs[True] < 0.5 * errs[False]  # measured about 0.5 vs 3.9 mm at 1/10 Hz


class FlakyPlant(SimulatedPlant):
    """The simulated plant with ``gap`` periods from period 4600 without a valid sample."""

    gap = 40  # 0.2 s: a lost link

    def sample(self):
        import dataclasses

        s = super().sample()
        k = round(self.t_s / self.ts_s)
        return dataclasses.replace(s, ok=False) if 4600 <= k < 4600 + self.gap else s


def test_an_outage_gives_u_zero_and_the_resume_has_no_jump():
    def run(bumpless_s):
        p = params.with_values(P, {"controller.bumpless_s": bumpless_s})
        loop = ClosedLoop(p, FlakyPlant(p), steady=True)
        return np.array([loop.step()[0].u for _ in range(4800)])

    u, raw = run(0.3), run(0.0)
    assert np.all(u[4600:4640] == 0.0) and np.all(raw[4600:4640] == 0.0)  # safe during it
    assert raw[4640] > 0.03  # without the transfer u jumps back (measured 0.042 A^2)
    assert np.max(np.abs(np.diff(u[4639:4800]))) < 0.1 * raw[4640]  # with it: a ramp from 0


def test_a_late_sample_zeroes_u_for_its_period_only():
    """Gaps shorter than OUTAGE_PERIODS (late telemetry on a busy link) are not a lost link:
    u = 0 while they last, then the law goes on at once, without a ramp from zero."""

    class Late(FlakyPlant):
        gap = 2

    p = params.with_values(P, {"controller.bumpless_s": 0.3})
    ref = ClosedLoop(p, SimulatedPlant(p), steady=True)
    late = ClosedLoop(p, Late(p), steady=True)
    u_ref = np.array([ref.step()[0].u for _ in range(4700)])
    u = np.array([late.step()[0].u for _ in range(4700)])
    assert np.all(u[4600:4602] == 0.0)
    # right after the gap u is back near the undisturbed run's (a ramp would start at 0)
    assert abs(u[4602] - u_ref[4602]) < 0.25 * u_ref[4602]
