"""The SMA wire: martensite fraction with switch-point memory (3), stiffness (4)-(5), heat (2).

Pure functions of plain floats: the 5 ms loop calls them thousands of times a second.
State ``x = (x1, x2, x3) = (T - T_amb, d, d')`` as in (6); ``u = i^2`` in A^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from .params import G, Nominal, Plant

STRESS_PA_PER_MPA = 1e6


@dataclass(frozen=True)
class Wire:
    """Coefficients of (1)-(5) for one wire and load, plus the plant's mismatch terms.

    The nominal model has ``shift_c = r_am = conv_n = 0``: then (2) is the linear
    ``x1' = A1 x1 + B1 u`` of (6) and (19).
    """

    A1: float  # -hc A / (m cp), 1/s                                  (6)
    B1: float  # R / (m cp), K/(A^2 s)                                (6)
    c_I: float  # c / I, 1/s                                          (1)
    kA_I: float  # K_A / I, 1/s^2, austenite stiffness over inertia    (5)
    kM_I: float  # K_M / I, 1/s^2                                     (5)
    delta: float  # Delta = 0.04 l_wire, m                            (1)
    g_I: float  # M_L g / I, m/s^2                                    (1)
    aA: float  # 6.2 / (Af - As), 1/K                                 (3)
    cA: float  # (Af + As) / 2, degC                                  (3)
    aM: float  # 6.2 / (Ms - Mf), 1/K                                 (3)
    cM: float  # (Ms + Mf) / 2, degC                                  (3)
    T_amb: float  # degC
    I: float  # inertia, kg
    shift_c: float = 0.0  # transformation temperatures shift (Clausius-Clapeyron), K
    r_am: float = 0.0  # R_A / R_M - 1: resistance grows as martensite turns austenite
    conv_n: float = 0.0  # h = hc (x1 / conv_ref)^n
    conv_ref: float = 60.0  # K
    latent_k: float = 0.0  # latent heat over specific heat, L / cp, K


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


def nominal_wire(n: Nominal) -> Wire:
    """The controller's nominal model: the load and ambient it assumes, no mismatch."""
    A1, B1 = heat_coefficients(n)
    kA, kM = stiffness_pair(n)
    I = n.inertia_kg
    return Wire(
        A1=A1,
        B1=B1,
        c_I=n.c_ns_m / I,
        kA_I=kA / I,
        kM_I=kM / I,
        delta=n.strain_max * n.wire_length_m,
        g_I=n.load_kg * G / I,
        aA=6.2 / (n.af_c - n.as_c),
        cA=(n.af_c + n.as_c) / 2,
        aM=6.2 / (n.ms_c - n.mf_c),
        cM=(n.ms_c + n.mf_c) / 2,
        T_amb=n.ambient_c,
        I=I,
    )


def plant_wire(n: Nominal, p: Plant) -> Wire:
    """The simulated wire: the nominal wire with the plant's load, ambient and mismatch."""
    base = nominal_wire(n)
    # I = J/r^2 + M_L (1): the pulley's J/r^2 is what the identified I holds beyond the load.
    I = max(n.inertia_kg - n.load_kg, 0.0) + p.load_kg
    kA, kM = stiffness_pair(n)
    stress_mpa = p.load_kg * G / wire_area(n) / STRESS_PA_PER_MPA
    shift = (stress_mpa - p.stress_ref_mpa) / p.clausius_mpa_per_c if p.stress_shift else 0.0
    return Wire(
        A1=base.A1,
        B1=base.B1,
        c_I=n.c_ns_m / I,
        kA_I=kA / I,
        kM_I=kM / I,
        delta=base.delta,
        g_I=p.load_kg * G / I,
        aA=base.aA,
        cA=base.cA,
        aM=base.aM,
        cM=base.cM,
        T_amb=p.ambient_c,
        I=I,
        shift_c=shift,
        r_am=p.resistance_ratio_am - 1.0 if p.phase_resistance else 0.0,
        conv_n=p.convection_exponent if p.hot_convection else 0.0,
        conv_ref=p.convection_ref_k,
        latent_k=p.latent_heat_k if p.latent_heat else 0.0,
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
    Ts = T - w.shift_c
    Tt = b.T_t - w.shift_c
    if b.heating:  # xi = xi_M s_A(T) + k_M, k_M = xi_M - xi_M s_A(T_t)
        return b.xi_t * (1.0 + logistic(w.aA * (Ts - w.cA)) - logistic(w.aA * (Tt - w.cA)))
    # cooling: xi = (1 - xi_A) s_M(T) + k_A, k_A = xi_A - (1 - xi_A) s_M(T_t)
    return b.xi_t + (1.0 - b.xi_t) * (logistic(w.aM * (Ts - w.cM)) - logistic(w.aM * (Tt - w.cM)))


def dxi_dT(T: float, b: Branch, w: Wire) -> float:
    """d xi / dT on branch ``b`` (1/K), from (3); negative on both branches."""
    Ts = T - w.shift_c
    if b.heating:
        s = logistic(w.aA * (Ts - w.cA))
        return -b.xi_t * w.aA * s * (1.0 - s)
    s = logistic(w.aM * (Ts - w.cM))
    return -(1.0 - b.xi_t) * w.aM * s * (1.0 - s)


def dxi_dT_at(xi: float, b: Branch, w: Wire) -> float:
    """d xi / dT on branch ``b`` at the point where the branch has the value ``xi`` (1/K)."""
    eps = 1e-9
    if b.heating:  # invert xi = xi_M (1 + s_A(T) - s_A(T_t)) for s_A(T)
        s = xi / b.xi_t - 1.0 + logistic(w.aA * (b.T_t - w.shift_c - w.cA)) if b.xi_t > 0 else eps
        s = min(max(s, eps), 1.0 - eps)
        return -b.xi_t * w.aA * s * (1.0 - s)
    if b.xi_t >= 1.0:
        return 0.0
    s = (xi - b.xi_t) / (1.0 - b.xi_t) + logistic(w.aM * (b.T_t - w.shift_c - w.cM))
    s = min(max(s, eps), 1.0 - eps)
    return -(1.0 - b.xi_t) * w.aM * s * (1.0 - s)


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


def heat_rate(x1: float, xi: float, u: float, w: Wire, dxi: float = 0.0) -> float:
    """x1' (K/s) from (2): A1 x1 + B1 u, with the plant's phase resistance, convection law and
    latent heat: m (cp + L |dxi/dT|) T' = i^2 R(xi) - h(T) A (T - T_amb)."""
    heating = w.B1 * u * (1.0 + w.r_am * (1.0 - xi))
    if w.conv_n == 0.0 or x1 <= 0.0:
        rate = w.A1 * x1 + heating
    else:
        rate = w.A1 * x1 * (x1 / w.conv_ref) ** w.conv_n + heating
    return rate / (1.0 - w.latent_k * dxi)


def acceleration(d: float, v: float, xi: float, w: Wire) -> float:
    """x3' = a3 (m/s^2) from (1): -(c/I) d' + K(xi)/I (Delta - d) - M_L g / I."""
    return -w.c_I * v + k_I(xi, w) * (w.delta - d) - w.g_I


def equilibrium(xi: float, w: Wire) -> float:
    """Static position d = Delta - M_L g / K(xi) (m), from (1) with d' = d'' = 0."""
    return w.delta - w.g_I / k_I(xi, w)
