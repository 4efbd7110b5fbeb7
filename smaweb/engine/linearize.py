"""Feedback linearisation (6)-(9): z3' = L_a^3 c + gamma u, so u = (v - L_a^3 c) / gamma.

With ``c(x) = x2`` the Lie derivatives of (8) are
``L_a c = x3``, ``L_a^2 c = a3(x)`` (the acceleration of (1)), and, with ``dxi = dxi/dT``,

    gamma     = L_b L_a^2 c = (Delta - x2)/I * (K_M - K_A) * dxi * B1
    L_a^3 c   = (Delta - x2)/I * (K_M - K_A) * dxi * A1 x1 - K(xi)/I x3 - c/I z3

where ``z3`` is the acceleration: the model's a3 for the reference model, the filter's estimate
for the active model (using a3(d, d') of estimated states there closes a (c/I)^2 = 4e4 1/s^2
loop on the velocity that diverged in trials, see PAPER-NOTES). alpha = -L_a^3 c / gamma.
"""

from __future__ import annotations

from typing import NamedTuple

from . import sma
from .sma import Branch, Wire


class Linearisation(NamedTuple):
    La3c: float  # L_a^3 c, m/s^3
    gamma: float  # L_b L_a^2 c, m/(s^3 A^2)


class Command(NamedTuple):
    u: float  # the current squared to apply, A^2, in [0, u_max]
    heating: bool  # the branch of (3) the command was computed on
    v: float  # z3' the model expects under u: L_a^3 c + gamma u, m/s^3
    gamma: float  # gamma after the floor
    saturated: bool  # u was clipped to 0 or u_max
    floored: bool  # gamma was raised to gamma_min
    held: bool  # neither branch was consistent: temperature held


def linearise(x1: float, d: float, dd: float, z3: float, dxi: float, xi: float, w: Wire):
    """gamma and L_a^3 c of (9) at x = (x1, d, d'), acceleration z3, slope dxi = dxi/dT."""
    dadx1 = (w.delta - d) * (w.kM_I - w.kA_I) * dxi  # d a3 / d x1
    La3c = dadx1 * w.A1 * x1 - sma.k_I(xi, w) * dd - w.c_I * z3
    return Linearisation(La3c, dadx1 * w.B1)


def candidate(v: float, x1, d, dd, z3, b: Branch, heating: bool, w: Wire, u_max, gamma_min):
    """The command on one branch of (3), as if switched to it at the present temperature."""
    T = w.T_amb + x1
    bb = sma.switched(b, heating, T, w)
    xi = sma.xi_of(T, bb, w)
    lin = linearise(x1, d, dd, z3, sma.dxi_dT(T, bb, w), xi, w)
    gamma = max(lin.gamma, gamma_min)
    u_raw = (v - lin.La3c) / gamma  # (15): u = alpha + v / gamma
    u = min(max(u_raw, 0.0), u_max)
    return u, u != u_raw, gamma != lin.gamma, lin


def command(v: float, x1, d, dd, z3, b: Branch, w: Wire, u_max: float, gamma_min: float):
    """u for the virtual input v, with the branch choice of PAPER-NOTES.

    Compute u on the heating and on the cooling branch; keep the one whose T' = A1 x1 + B1 u
    has that branch's sign (the present branch first); if neither does, hold the temperature.
    """
    rate0 = w.A1 * x1
    order = (b.heating, not b.heating)
    for heating in order:
        u, sat, floor, lin = candidate(v, x1, d, dd, z3, b, heating, w, u_max, gamma_min)
        rate = rate0 + w.B1 * u
        if (rate > 0.0) if heating else (rate < 0.0):
            return Command(u, heating, lin.La3c + lin.gamma * u, max(lin.gamma, gamma_min),
                           sat, floor, False)  # fmt: skip
    u_hold = min(max(-rate0 / w.B1, 0.0), u_max)
    lin = linearise(x1, d, dd, z3, sma.dxi_dT(w.T_amb + x1, b, w), sma.xi_of(w.T_amb + x1, b, w), w)
    return Command(u_hold, b.heating, lin.La3c + lin.gamma * u_hold, max(lin.gamma, gamma_min),
                   False, lin.gamma < gamma_min, True)  # fmt: skip


def model_input(u: float, x1, d, dd, z3, b: Branch, w: Wire) -> float:
    """z3' = L_a^3 c + gamma u that the model expects under an applied u (the filter's input)."""
    T = w.T_amb + x1
    bb = sma.switched(b, w.A1 * x1 + w.B1 * u > 0.0, T, w) if u != -w.A1 * x1 / w.B1 else b
    lin = linearise(x1, d, dd, z3, sma.dxi_dT(T, bb, w), sma.xi_of(T, bb, w), w)
    return lin.La3c + lin.gamma * u
