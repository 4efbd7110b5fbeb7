"""The SMA model (1)-(5) and its linearisation (6)-(9) against the paper's numbers."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smaweb.engine import linearize, params, sma, wire
from smaweb.engine.params import G

P = params.Params()
W = sma.nominal_wire(P.nominal)


def test_the_nominal_model_has_the_wires_temperature_scale():
    """The shipped nominal model is the identification of the plant (docs/parameters.md). Its
    hc and R are held, so that its temperature is the wire's where the cut-off acts: hc is the
    wire's loss coefficient (convection and radiation) at a rise of 100 K, R the hot wire's
    100 micro-ohm cm / A = 20.37 ohm/m (F1140). The fit absorbs the latent heat into cp: it lies
    between the wire's 837 and 837 (1 + (L/cp) / (Af - As)) = 2505 J/(kg K), the latent heat
    spread over the 14.5 K heating band; and under the cap its steady temperature is within 5 K
    of the wire's (wire.steady_rise: 136.6 degC)."""
    n, pl = P.nominal, P.plant
    w = wire.build(pl)
    assert n.hc_w_m2k == pytest.approx(wire.loss_coefficient(100.0, w), rel=1e-4)
    assert n.resistance_ohm_m == pytest.approx(1e-6 / sma.wire_area(n), rel=1e-3)
    assert pl.cp_j_kgk < n.cp_j_kgk < pl.cp_j_kgk * (1 + pl.latent_heat_k / 14.5)
    T_model = W.T_amb + W.B1 / -W.A1 * P.controller.u_max
    T_wire = w.T_amb + wire.steady_rise(P.controller.u_max, w)
    assert abs(T_model - T_wire) < 5.0
    assert abs(W.c_I / (n.c_ns_m / 0.5) - 1) < 1e-12 and abs(W.g_I / 9.80665 - 1) < 1e-12
    # Delta = strain_max l_wire: the identified 15.0 mm against (19)'s 0.04 l_wire = 13.6 mm
    assert math.isclose(W.delta, n.strain_max * 0.34)


def test_the_gamma_floor_is_two_percent_of_mid_band():
    """controller.gamma_min is 2 % of gamma at the middle of the nominal heating band as FB and
    AM-SFC see it (linearize.Implicit, Ts = 5 ms) at mid stroke (docs/parameters.md)."""
    b = sma.initial_branch(W)
    mid = (W.cA - W.T_amb, 0.006, 0.0, 0.0)
    gamma = linearize.linearise(mid, b, W, False, linearize.Implicit(0.005, 0.0, 0.0)).gamma
    assert P.controller.gamma_min == pytest.approx(0.02 * gamma, rel=0.01)


currents = st.lists(st.floats(0.0, 0.16), min_size=5, max_size=40)


@settings(max_examples=40, deadline=None)
@given(levels=currents)
def test_xi_stays_in_unit_interval_and_is_continuous_at_switches(levels):
    """The nominal model's (3): xi in [0, 1] and no jump where the branch switches."""
    s = sma.rest_state(W)
    for u in levels:  # each level held 0.5 s
        for _ in range(100):
            xi_before = sma.xi_at(s, W)
            T = W.T_amb + s.x1
            rate = sma.heat_rate(s.x1, u, W)
            if rate != 0.0:  # the switch the model makes at the start of the step
                b = sma.switched(s.branch, rate > 0, T, W)
                assert abs(sma.xi_of(T, b, W) - xi_before) < 1e-12  # (3): no jump at T_t
            s = sma.advance(s, u, 0.005, W, 2)
            assert 0.0 <= sma.xi_at(s, W) <= 1.0


def _deriv(w, x, u, b):
    """x' of (6) on branch b."""
    T = w.T_amb + x[0]
    xi = sma.xi_of(T, b, w)
    return np.array([sma.heat_rate(x[0], u, w), x[2], sma.acceleration(x[1], x[2], xi, w)])


def _a3(w, x, b):
    return sma.acceleration(x[1], x[2], sma.xi_of(w.T_amb + x[0], b, w), w)


def test_lie_derivatives_make_z3_dot_equal_v_inside_the_band():
    """On the nominal model with the true state: d/dt a3(x) = L_a^3 c + gamma u (= v), (9).

    d/dt a3 is taken numerically along x' (central difference, h = 1e-7 s), independently of
    the analytic Lie derivatives in linearize.py; both branches, several points in the band.
    """
    for heating, T, u in [
        (True, 115.0, 0.08),
        (True, 130.0, 0.1),
        (False, 52.0, 0.01),
        (False, 48.0, 0.0),
    ]:
        b = sma.Branch(heating, T + (-5 if heating else 5), 0.9 if heating else 0.3)
        x = np.array([T - W.T_amb, 0.006, 0.001])
        xd = _deriv(W, x, u, b)
        h = 1e-7
        num = (_a3(W, x + h * xd, b) - _a3(W, x - h * xd, b)) / (2 * h)
        for from_position in (False, True):
            xx = (x[0], x[1], x[2], _a3(W, x, b))
            lin = linearize.linearise(xx, b, W, from_position)
            v = lin.La3c + lin.gamma * u
            assert abs(v - num) <= 1e-6 * max(1.0, abs(num))  # issue 2: z3' = v to 1e-6


def test_gamma_is_positive_in_the_band_and_vanishes_outside():
    """gamma = (Delta - d)/I (K_M - K_A) dxi/dT B1 > 0 (docs/paper.md: gamma vanishes)."""
    b = sma.initial_branch(W)
    mid = (W.cA - W.T_amb, 0.006, 0.0, 0.0)  # the middle of the identified heating band
    inside = linearize.linearise(mid, b, W, False).gamma
    cold = linearize.linearise((0.0, 0.006, 0.0, 0.0), b, W, False).gamma
    assert inside > 100.0  # about 1.5e3 m/(s^3 A^2) at mid band, (Delta - d) K_A/I a_A/4 B1
    # at ambient, 74 K below the band, the logistic's tail is 1e-18 of its peak (0 in float64)
    assert 0.0 <= cold < 1e-2 * inside


def test_the_implicit_input_solves_the_end_of_sample_equation():
    """linearize.Implicit: v = P + gamma u - K/I z2+ - c/I z3+ with z2+, z3+ from (12) after
    the sample, i.e. the mechanical terms taken at its end (linearize.py's derivation)."""
    ts, f2, f3, u = 0.005, 1e-3, 0.3, 0.36  # heating: T' = A1 x1 + B1 u > 0 keeps branch b
    b = sma.Branch(True, 100.0, 1.0)
    x = (115.0 - W.T_amb, 0.006, 0.002, 0.01)  # x1, d, d', z3
    v = linearize.model_input(u, x, b, W, True, linearize.Implicit(ts, f2, f3))
    lin = linearize.linearise(x, b, W, True)
    xi = sma.xi_holding(x[1], x[2], x[3], W)
    kI = sma.k_I(xi, W)
    z2n = x[2] + ts * (x[3] + f2) + ts**2 / 2 * (v + f3)  # (12), estimator.extended_model
    z3n = x[3] + ts * (v + f3)
    P_ = lin.La3c + kI * x[2] + W.c_I * x[3]  # the explicit L_a^3 c without its mechanical terms
    assert abs(v - (P_ + lin.gamma * u - kI * z2n - W.c_I * z3n)) < 1e-9 * max(1.0, abs(v))


def test_gravity_constant():
    assert G == 9.80665  # standard gravity (ISO 80000-3)


def test_the_stress_aware_model_at_another_load():
    """``sma.at_load`` (docs/design.md, "A nominal model that knows the load"), by hand: at the
    reference load the identified model exactly; at 0.8 kg the bands move by d sigma / C with
    d sigma = 0.3 kg g / A_wire = 59.94 MPa, the hot position is the paper's spring under the
    new load (Delta - M g / K_A), the cold one is the hot one less the reference stroke scaled
    by the detwinned share (1 - exp(-sigma / sigma_d)) against its value at the reference, and
    I = J/r^2 + M_L moves with the load. Stress-blind, only M_L g moves."""
    aware = params.with_values(P, {"nominal.stress_aware": True})
    n = aware.nominal
    assert n.stress_ref_kg == 0.5 and not P.nominal.stress_aware  # off by default
    assert sma.nominal_wire(n) == W  # at the reference load, the identified model exactly
    assert sma.at_load(n) == (0.0, 0.0, sma.stiffness_pair(n)[1], n.inertia_kg)
    heavy = params.with_values(aware, {"nominal.load_kg": 0.8}).nominal
    w, area = sma.nominal_wire(heavy), math.pi * 0.25e-3**2 / 4  # the 0.25 mm wire, m^2
    d_sigma = 0.3 * G / area / 1e6
    assert d_sigma == pytest.approx(59.94, abs=0.01)
    assert w.cA - W.cA == pytest.approx(d_sigma / n.clausius_a_mpa_per_c, rel=1e-12)
    assert w.cM - W.cM == pytest.approx(d_sigma / n.clausius_m_mpa_per_c, rel=1e-12)
    assert (w.aA, w.aM, w.kA_I * w.I) == pytest.approx((W.aA, W.aM, W.kA_I * W.I), rel=1e-12)
    assert w.I == pytest.approx(0.8) and w.g_I * w.I == pytest.approx(0.8 * G)
    hot, cold = (sma.equilibrium(xi, w) for xi in (0.0, 1.0))
    hot_ref, cold_ref = (sma.equilibrium(xi, W) for xi in (0.0, 1.0))
    kA = sma.stiffness_pair(n)[0]
    assert hot == pytest.approx(W.delta - 0.8 * G / kA, rel=1e-12)
    share = [1 - math.exp(-m * G / area / 1e6 / n.detwin_mpa) for m in (0.8, 0.5)]
    assert hot - cold == pytest.approx((hot_ref - cold_ref) * share[0] / share[1], rel=1e-12)
    blind = params.with_values(P, {"nominal.load_kg": 0.8})
    wb = sma.nominal_wire(blind.nominal)
    assert (wb.cA, wb.cM, wb.kM_I, wb.I) == (W.cA, W.cM, W.kM_I, W.I)
    assert wb.g_I == pytest.approx(0.8 * G / W.I)
