"""The paper's SMA model (1)-(5): the controller's nominal model and its integration.

Martensite fraction with switch-point memory (3), stiffness (4)-(5), the linear heat balance (2)
of (6) and (19), the spring-damper load (1). The simulated plant is a different, physical wire
(``engine/wire.py``); this is the model the controller linearises and integrates.

Pure functions of plain floats: the 5 ms loop calls them thousands of times a second.
State ``x = (x1, x2, x3) = (T - T_amb, d, d')`` as in (6); ``u = i^2`` in A^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from .params import G, Nominal

STRESS_PA_PER_MPA = 1e6


@dataclass(frozen=True)
class Wire:
    """Coefficients of (1)-(6) for the nominal model: x1' = A1 x1 + B1 u, as in (19)."""

    A1: float  # -hc A / (m cp), 1/s                                  (6)
    B1: float  # R / (m cp), K/(A^2 s)                                (6)
    c_I: float  # c / I, 1/s                                          (1)
    kA_I: float  # K_A / I, 1/s^2, austenite stiffness over inertia    (5)
    kM_I: float  # K_M / I, 1/s^2                                     (5)
    delta: float  # Delta = strain_max l_wire, m                      (1)
    g_I: float  # M_L g / I, m/s^2                                    (1)
    aA: float  # 6.2 / (Af - As), 1/K                                 (3)
    cA: float  # (Af + As) / 2, degC                                  (3)
    aM: float  # 6.2 / (Ms - Mf), 1/K                                 (3)
    cM: float  # (Ms + Mf) / 2, degC                                  (3)
    T_amb: float  # degC
    I: float  # inertia, kg


def wire_area(n: Nominal) -> float:
    return math.pi * n.wire_diameter_m**2 / 4.0


def stiffness_pair(n: Nominal) -> tuple[float, float]:
    """(K_A, K_M) in N/m from (5): K = E A_wire / l0, l0 = l_wire (1 - strain_max)."""
    l0 = n.wire_length_m * (1.0 - n.strain_max)
    a = wire_area(n)
    return n.e_austenite_pa * a / l0, n.e_martensite_pa * a / l0


def heat_coefficients(n: Nominal) -> tuple[float, float]:
    """(A1, B1) of (6): A1 = -hc A / (m cp), B1 = R / (m cp), per unit length of wire."""
    m = n.density_kg_m3 * wire_area(n)  # kg/m
    perimeter = math.pi * n.wire_diameter_m  # external area per length, m^2/m
    return -n.hc_w_m2k * perimeter / (m * n.cp_j_kgk), n.resistance_ohm_m / (m * n.cp_j_kgk)


def stress_mpa(load_kg: float, n: Nominal) -> float:
    """The dead load's stress in the wire, MPa."""
    return load_kg * G / wire_area(n) / STRESS_PA_PER_MPA


def detwinned_share(sigma_mpa: float, n: Nominal) -> float:
    """1 - exp(-sigma / detwin_mpa): the share of the martensite a stress detwins."""
    return 1.0 - math.exp(-sigma_mpa / n.detwin_mpa)


def at_load(n: Nominal) -> tuple[float, float, float, float]:
    """(dA, dM, K_M, I) of the nominal model under ``load_kg`` (``stress_aware``).

    The parameters were identified at ``stress_ref_kg``. Under another load the bands move by
    Clausius-Clapeyron, dT = d sigma / C (C_A for As, Af; C_M for Ms, Mf), as the wire's do. The
    stroke of (1)-(5) between the hot and the cold wire is M_L g (1/K_M - 1/K_A); the wire's is
    carried by the martensite the load detwins, so the stroke is scaled by the detwinned share
    1 - exp(-sigma / detwin_mpa) against its value at the reference load, and K_M is the
    stiffness that gives that stroke. I = J/r^2 + M_L moves with the load. At the reference
    load (or with ``stress_aware`` off) these are the identified values exactly."""
    kA, kM = stiffness_pair(n)
    if not n.stress_aware or n.load_kg == n.stress_ref_kg:
        return 0.0, 0.0, kM, n.inertia_kg
    s, s_ref = stress_mpa(n.load_kg, n), stress_mpa(n.stress_ref_kg, n)
    dA = (s - s_ref) / n.clausius_a_mpa_per_c
    dM = (s - s_ref) / n.clausius_m_mpa_per_c
    stroke_ref = n.stress_ref_kg * G * (1.0 / kM - 1.0 / kA)
    stroke = stroke_ref * detwinned_share(s, n) / detwinned_share(s_ref, n)
    kM_load = 1.0 / (1.0 / kA + stroke / (n.load_kg * G))
    I = max(n.inertia_kg + n.load_kg - n.stress_ref_kg, n.load_kg)
    return dA, dM, kM_load, I


def nominal_wire(n: Nominal) -> Wire:
    """The controller's nominal model: the load and ambient it assumes, no mismatch; with
    ``stress_aware``, its bands and stroke at that load (``at_load``)."""
    A1, B1 = heat_coefficients(n)
    kA, _ = stiffness_pair(n)
    dA, dM, kM, I = at_load(n)
    return Wire(
        A1=A1,
        B1=B1,
        c_I=n.c_ns_m / I,
        kA_I=kA / I,
        kM_I=kM / I,
        delta=n.strain_max * n.wire_length_m,
        g_I=n.load_kg * G / I,
        aA=6.2 / (n.af_c - n.as_c),
        cA=(n.af_c + n.as_c) / 2 + dA,
        aM=6.2 / (n.ms_c - n.mf_c),
        cM=(n.ms_c + n.mf_c) / 2 + dM,
        T_amb=n.ambient_c,
        I=I,
    )


class Branch(NamedTuple):
    """Switch-point memory of (3): the branch and where it began (T_t, xi_M or xi_A)."""

    heating: bool
    T_t: float  # degC
    xi_t: float  # xi at the switch: xi_M when heating, xi_A when cooling


def logistic(z: float) -> float:
    """1 / (1 + exp(z)) without overflow."""
    if z > 0:
        e = math.exp(-z)
        return e / (1.0 + e)
    return 1.0 / (1.0 + math.exp(z))


def xi_of(T: float, b: Branch, w: Wire) -> float:
    """Martensite fraction (3) on branch ``b`` at temperature T (degC)."""
    Ts, Tt = T, b.T_t
    if b.heating:  # xi = xi_M s_A(T) + k_M, k_M = xi_M - xi_M s_A(T_t)
        return b.xi_t * (1.0 + logistic(w.aA * (Ts - w.cA)) - logistic(w.aA * (Tt - w.cA)))
    # cooling: xi = (1 - xi_A) s_M(T) + k_A, k_A = xi_A - (1 - xi_A) s_M(T_t)
    return b.xi_t + (1.0 - b.xi_t) * (logistic(w.aM * (Ts - w.cM)) - logistic(w.aM * (Tt - w.cM)))


def dxi_dT(T: float, b: Branch, w: Wire) -> float:
    """d xi / dT on branch ``b`` (1/K), from (3); negative on both branches."""
    Ts = T
    if b.heating:
        s = logistic(w.aA * (Ts - w.cA))
        return -b.xi_t * w.aA * s * (1.0 - s)
    s = logistic(w.aM * (Ts - w.cM))
    return -(1.0 - b.xi_t) * w.aM * s * (1.0 - s)


def _s_at(xi: float, b: Branch, w: Wire) -> float | None:
    """The logistic s_A (heating) or s_M (cooling) of (3) at which branch ``b`` has the value
    ``xi``; None where the branch never reaches it (xi_M = 0 heating, xi_A = 1 cooling)."""
    if b.heating:  # invert xi = xi_M (1 + s_A(T) - s_A(T_t)) for s_A(T)
        if b.xi_t <= 0.0:
            return None
        return xi / b.xi_t - 1.0 + logistic(w.aA * (b.T_t - w.cA))
    if b.xi_t >= 1.0:
        return None
    return (xi - b.xi_t) / (1.0 - b.xi_t) + logistic(w.aM * (b.T_t - w.cM))


def dxi_dT_at(xi: float, b: Branch, w: Wire) -> float:
    """d xi / dT on branch ``b`` at the point where the branch has the value ``xi`` (1/K)."""
    eps = 1e-9
    s = _s_at(xi, b, w)
    if s is None:
        return 0.0
    s = min(max(s, eps), 1.0 - eps)
    a, xi_span = (w.aA, b.xi_t) if b.heating else (w.aM, 1.0 - b.xi_t)
    return -xi_span * a * s * (1.0 - s)


def temperature_at(xi: float, b: Branch, w: Wire, s_min: float = 0.05) -> float | None:
    """The temperature (degC) at which branch ``b`` of (3) has the value ``xi``; None where the
    branch is flat there (its logistic outside [s_min, 1 - s_min]: the band's tails, where a
    small change of xi means many kelvin)."""
    s = _s_at(xi, b, w)
    if s is None or not s_min <= s <= 1.0 - s_min:
        return None
    a, c = (w.aA, w.cA) if b.heating else (w.aM, w.cM)
    return c + math.log(1.0 / s - 1.0) / a  # logistic(z) = 1 / (1 + e^z) = s


def xi_holding(d: float, dd: float, a: float, w: Wire) -> float:
    """The xi whose stiffness satisfies (1) at position d, velocity dd, acceleration a:
    K(xi) (Delta - d) = M_L g + I a + c d'."""
    k = (w.g_I + a + w.c_I * dd) / max(w.delta - d, 1e-6)
    return min(max((w.kA_I - k) / (w.kA_I - w.kM_I), 0.0), 1.0)


def switched(b: Branch, heating: bool, T: float, w: Wire) -> Branch:
    """The branch after the sign of T' is ``heating``; a change stores the switch point (3)."""
    if heating == b.heating:
        return b
    return Branch(heating, T, xi_of(T, b, w))


def initial_branch(w: Wire, T: float | None = None) -> Branch:
    """Fully martensitic wire at T (default ambient), ready to heat: xi = 1."""
    T = w.T_amb if T is None else T
    return Branch(True, T, 1.0)


def k_I(xi: float, w: Wire) -> float:
    """K(xi) / I (1/s^2) from (5): K = (1 - xi) K_A + xi K_M."""
    return (1.0 - xi) * w.kA_I + xi * w.kM_I


def heat_rate(x1: float, u: float, w: Wire) -> float:
    """x1' (K/s) from (2) as in (6): A1 x1 + B1 u."""
    return w.A1 * x1 + w.B1 * u


def acceleration(d: float, v: float, xi: float, w: Wire) -> float:
    """x3' = a3 (m/s^2) from (1): -(c/I) d' + K(xi)/I (Delta - d) - M_L g / I."""
    return -w.c_I * v + k_I(xi, w) * (w.delta - d) - w.g_I


def equilibrium(xi: float, w: Wire) -> float:
    """Static position d = Delta - M_L g / K(xi) (m), from (1) with d' = d'' = 0."""
    return w.delta - w.g_I / k_I(xi, w)


class WireState(NamedTuple):
    x1: float  # T - T_amb, K
    d: float  # position, m
    v: float  # velocity, m/s
    branch: Branch


def rest_state(w: Wire) -> WireState:
    """The model wire at ambient, fully martensitic, the load hanging at its equilibrium."""
    return WireState(0.0, equilibrium(1.0, w), 0.0, initial_branch(w))


def spring_step(y0: float, v0: float, k: float, c: float, h: float) -> tuple[float, float]:
    """Exact solution after time h of y'' + c y' + k y = 0 (y measured from equilibrium)."""
    s = -0.5 * c
    disc = s * s - k
    if disc > 1e-9 * s * s:  # over-damped: two real poles s +- q
        q = math.sqrt(disc)
        l1, l2 = s + q, s - q
        a = (v0 - l2 * y0) / (l1 - l2)
        b = y0 - a
        e1, e2 = math.exp(l1 * h), math.exp(l2 * h)
        return a * e1 + b * e2, a * l1 * e1 + b * l2 * e2
    es = math.exp(s * h)
    if disc < -1e-9 * s * s:  # under-damped: s +- j w
        w = math.sqrt(-disc)
        cs, sn = math.cos(w * h), math.sin(w * h)
        g = (v0 - s * y0) / w
        return es * (y0 * cs + g * sn), es * (v0 * cs + (s * g - w * y0) * sn)
    g = v0 - s * y0  # critically damped
    return es * (y0 + g * h), es * (v0 + s * g * h)


def advance(s: WireState, u: float, dt: float, w: Wire, n_sub: int) -> WireState:
    """The model's state after ``dt`` with ``u`` held.

    The linear heat balance (2) in one exact step; the mechanics (1) in ``n_sub`` exact
    spring-damper steps, each with the stiffness at its mid temperature (linear in time between
    the ends: the error of that, h^2 T''/8, is below 1e-4 K at 5 ms). With u held T is
    monotone, so the branch of (3) cannot change inside the sample.
    """
    x1, d, v, b = s
    T0 = w.T_amb + x1
    rate = heat_rate(x1, u, w)
    if rate != 0.0:  # (3): the branch follows the sign of T'; a change stores the switch point
        b = switched(b, rate > 0.0, T0, w)
    e = math.exp(w.A1 * dt)
    x1_end = x1 * e + w.B1 * u * (e - 1.0) / w.A1
    dT = x1_end - x1
    h = dt / n_sub
    for j in range(n_sub):
        k = k_I(xi_of(T0 + dT * (j + 0.5) / n_sub, b, w), w)
        d_eq = w.delta - w.g_I / k  # (1) at rest: K (Delta - d) = M_L g
        y, v = spring_step(d - d_eq, v, k, w.c_I, h)
        d = d_eq + y
    return WireState(x1_end, d, v, b)


def xi_at(s: WireState, w: Wire) -> float:
    return xi_of(w.T_amb + s.x1, s.branch, w)
