"""The SMA model (1)-(5) and its linearisation (6)-(9) against the paper's numbers."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from smaweb.engine import linearize, params, plant, sma
from smaweb.engine.params import G

P = params.Params()
W = sma.nominal_wire(P.nominal)


def test_nominal_reproduces_the_coefficients_of_19():
    # (19): dx1 = -0.48 x1 + 567.85 u ; dx3 = -200.04 x3 + (0.08 - 2 x2) K(xi) - 9.8
    assert abs(W.B1 / 567.85 - 1) < 1e-3  # 0.1 %
    assert abs(W.c_I / 200.04 - 1) < 1e-3  # c / I = 100.02 / 0.5
    assert abs(W.g_I / 9.8 - 1) < 1e-3  # M_L g / I at 0.5 kg, standard gravity
    # A1 = -hc pi d / (rho pi d^2/4 cp) = -0.4777 with the paper's hc, cp and NiTi's 6450 kg/m^3:
    # (19) prints it to two digits, -0.48, and that is all it can be held to (0.5 % off).
    assert round(W.A1, 2) == -0.48
    # Delta = 0.04 l_wire with l_wire = 340 mm (Sec. IV): 13.6 mm (docs/paper.md: the units of (19))
    assert math.isclose(W.delta, 0.0136)


def test_stiffness_makes_2_to_10_mm_reachable_at_every_load_within_u_max():
    """Every point of the 2-10 mm reference holds at a steady current within u_max, below the
    cut-off, at every load from 0.1 to 1.0 kg (issue 2, item 3), on the nominal model."""
    c = P.controller
    for load in np.linspace(0.1, 1.0, 19):
        n = params.with_values(P, {"nominal.load_kg": load, "nominal.inertia_kg": load}).nominal
        w = sma.nominal_wire(n)
        # coldest: cooled to ambient on the cooling branch of (3) from full austenite at 150 C
        xi_cold = sma.xi_of(w.T_amb, sma.Branch(False, 150.0, 0.0), w)
        assert sma.equilibrium(xi_cold, w) <= 2e-3
        for d in np.linspace(2e-3, 10e-3, 17):
            k = w.g_I / (w.delta - d)  # K/I that holds the load at d, from (1)
            xi = (w.kA_I - k) / (w.kA_I - w.kM_I)
            assert 0.0 < xi < 1.0
            # heating from full martensite (xi_M = 1): T where the heating branch of (3) has xi
            # from full martensite at ambient: xi = s_A(T) + 1 - s_A(T_amb), invert for s_A(T)
            s = xi - 1.0 + sma.logistic(w.aA * (w.T_amb - w.cA))
            T = w.cA + math.log(1 / s - 1) / w.aA
            u_ss = -w.A1 * (T - w.T_amb) / w.B1  # (2) at rest: A1 x1 + B1 u = 0
            assert 0.0 < u_ss < c.u_max
            assert T < c.cutoff_c


currents = st.lists(st.floats(0.0, 0.16), min_size=5, max_size=40)


@settings(max_examples=40, deadline=None)
@given(levels=currents, load=st.sampled_from([0.1, 0.5, 1.0]))
def test_xi_stays_in_unit_interval_and_is_continuous_at_switches(levels, load):
    p = params.with_values(P, {"plant.load_kg": load})
    w = sma.plant_wire(p.nominal, p.plant)
    s = plant.rest_state(w)
    for u in levels:  # each level held 0.5 s
        for _ in range(100):
            xi_before = plant.xi_at(s, w)
            T = w.T_amb + s.x1
            rate = sma.heat_rate(s.x1, xi_before, u, w)
            if rate != 0.0:  # the switch the plant makes at the start of the step
                b = sma.switched(s.branch, rate > 0, T, w)
                assert abs(sma.xi_of(T, b, w) - xi_before) < 1e-12  # (3): no jump at T_t
            s = plant.advance(s, u, 0.005, w, 2)
            xi = plant.xi_at(s, w)
            assert 0.0 <= xi <= 1.0


def _deriv(w, x, u, b):
    """x' of (6) on branch b."""
    T = w.T_amb + x[0]
    xi = sma.xi_of(T, b, w)
    return np.array([w.A1 * x[0] + w.B1 * u, x[2], sma.acceleration(x[1], x[2], xi, w)])


def _a3(w, x, b):
    return sma.acceleration(x[1], x[2], sma.xi_of(w.T_amb + x[0], b, w), w)


def test_lie_derivatives_make_z3_dot_equal_v_inside_the_band():
    """On the nominal model with the true state: d/dt a3(x) = L_a^3 c + gamma u (= v), (9).

    d/dt a3 is taken numerically along x' (central difference, h = 1e-7 s), independently of
    the analytic Lie derivatives in linearize.py; both branches, several points in the band.
    """
    for heating, T, u in [(True, 95.0, 0.08), (True, 110.0, 0.1), (False, 55.0, 0.01),
                          (False, 48.0, 0.0)]:  # fmt: skip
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
    inside = linearize.linearise((100.0 - W.T_amb, 0.006, 0.0, 0.0), b, W, False).gamma
    cold = linearize.linearise((0.0, 0.006, 0.0, 0.0), b, W, False).gamma
    assert inside > 100.0  # about 1e3 m/(s^3 A^2) at mid band
    assert 0.0 < cold < 1e-2 * inside


def test_gravity_constant():
    assert G == 9.80665  # standard gravity (ISO 80000-3)
