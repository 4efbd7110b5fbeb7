"""The fixed-step integrator against scipy's Radau (rtol 1e-9), as issue 2 item 5 asks.

The reference integrates (1)-(3) with ``solve_ivp`` piecewise between the instants where u
changes (a branch of (3) can only switch there: with u held, T is monotone), with the same
switch rule as the plant. Loads 0.1, 0.5 and 1.0 kg on the default plant (mismatch on).
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from smaweb.engine import params, plant, sma

TS = 0.005  # the paper's sample time, s


def reference_run(w, u_of_step, n_steps):
    """solve_ivp(Radau, rtol=1e-9) over segments of constant u; returns d at each sample."""
    s = plant.rest_state(w)
    x = np.array([s.x1, s.d, s.v])
    b = s.branch
    out, switches = [], 0
    k = 0
    while k < n_steps:
        u = u_of_step(k)
        k_end = k
        while k_end < n_steps and u_of_step(k_end) == u:
            k_end += 1
        T = w.T_amb + x[0]
        rate = sma.heat_rate(x[0], sma.xi_of(T, b, w), u, w)
        if rate != 0.0:
            nb = sma.switched(b, rate > 0.0, T, w)
            switches += nb != b
            b = nb

        def rhs(_t, y, b=b, u=u):
            T = w.T_amb + y[0]
            xi = sma.xi_of(T, b, w)
            return [
                sma.heat_rate(y[0], xi, u, w, sma.dxi_dT(T, b, w)),
                y[2],
                sma.acceleration(y[1], y[2], xi, w),
            ]

        t_eval = TS * np.arange(1, k_end - k + 1)
        sol = solve_ivp(
            rhs,
            (0.0, t_eval[-1]),
            x,
            method="Radau",
            rtol=1e-9,
            atol=[1e-9, 1e-12, 1e-12],
            t_eval=t_eval,
        )
        assert sol.success
        out.extend(sol.y[1])
        x = sol.y[:, -1]
        k = k_end
    return np.array(out), switches


def fixed_step_run(w, u_of_step, n_steps, n_sub):
    s = plant.rest_state(w)
    out, switches = [], 0
    for k in range(n_steps):
        b = s.branch
        s = plant.advance(s, u_of_step(k), TS, w, n_sub)
        switches += s.branch != b
        out.append(s.d)
    return np.array(out), switches


def ramp(k):
    """A heating ramp: u steps up every 0.5 s from 0.02 to 0.1 A^2 over 30 s (T' > 0 always)."""
    return 0.02 + 0.08 * (k // 100) / 60


def switching_profile(seed=3):
    rng = np.random.default_rng(seed)
    levels = rng.uniform(0.0, 0.1, size=40)  # a new level every 1.5 s, u in [0, 0.1] A^2
    return lambda k: float(levels[k // 300])


@pytest.mark.parametrize("load_kg", [0.1, 0.5, 1.0])
def test_heating_ramp_matches_radau_to_one_micrometre(load_kg):
    p = params.load(sets=[f"plant.load_kg={load_kg}"])
    w = sma.plant_wire(p.nominal, p.plant)
    n = int(30 / TS)
    ref, sw_ref = reference_run(w, ramp, n)
    got, sw = fixed_step_run(w, ramp, n, p.plant.substeps)
    assert sw == sw_ref == 0  # a ramp up never leaves the heating branch
    assert np.max(np.abs(got - ref)) < 1e-6  # issue 2, item 5: within 1 micrometre over 30 s


@pytest.mark.parametrize("load_kg", [0.1, 0.5, 1.0])
def test_switching_profile_matches_radau_to_ten_micrometres(load_kg):
    p = params.load(sets=[f"plant.load_kg={load_kg}"])
    w = sma.plant_wire(p.nominal, p.plant)
    u = switching_profile()
    n = int(60 / TS)
    ref, sw_ref = reference_run(w, u, n)
    got, sw = fixed_step_run(w, u, n, p.plant.substeps)
    assert sw == sw_ref and sw >= 10  # the profile switches branch many times, both agree
    assert np.max(np.abs(got - ref)) < 10e-6  # issue 2, item 5: within 10 micrometres over 60 s
