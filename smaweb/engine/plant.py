"""Simulated plant: fixed-step integration of (1)-(5), the encoder, and the Plant interface.

The mechanics of (1) are stiff (a pole near -1000 1/s at 0.1 kg, c/I = 1000 1/s): explicit RK4
at 5 ms diverges there. Each sub-step therefore solves the spring-damper exactly with the
stiffness frozen at the sub-step's mid temperature (an exponential integrator), and the heat
balance (2) exactly when it is linear (the nominal model) or by RK4 otherwise (the plant's
mismatch). Within one sample u is held, so T is monotone and the branch of (3) cannot change.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol

from . import sma
from .params import Params
from .sma import Branch, Wire


class WireState(NamedTuple):
    x1: float  # T - T_amb, K
    d: float  # position, m
    v: float  # velocity, m/s
    branch: Branch


def rest_state(w: Wire) -> WireState:
    """The wire at ambient, fully martensitic, the load hanging at its equilibrium."""
    b = sma.initial_branch(w)
    return WireState(0.0, sma.equilibrium(1.0, w), 0.0, b)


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


def _temperature_step(x1: float, u: float, h: float, b: Branch, w: Wire) -> float:
    """x1 after time h under (2); exact for the linear nominal law, RK4 for the plant's
    (its time constant is about 2 s, so one RK4 step per 5 ms sample is accurate to 1e-9 K)."""
    if w.r_am == 0.0 and w.conv_n == 0.0 and w.latent_k == 0.0:
        e = math.exp(w.A1 * h)
        return x1 * e + w.B1 * u * (e - 1.0) / w.A1

    def rate(x: float) -> float:
        T = w.T_amb + x
        return sma.heat_rate(x, sma.xi_of(T, b, w), u, w, sma.dxi_dT(T, b, w))

    k1 = rate(x1)
    k2 = rate(x1 + 0.5 * h * k1)
    k3 = rate(x1 + 0.5 * h * k2)
    k4 = rate(x1 + h * k3)
    return x1 + h * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0


def advance(s: WireState, u: float, dt: float, w: Wire, n_sub: int, force_n_I: float = 0.0):
    """The state after ``dt`` with ``u`` held; ``force_n_I`` is an extra force over I (m/s^2).

    The temperature goes in one step; the mechanics in ``n_sub`` exact spring-damper steps, each
    with the stiffness at its mid temperature (linear in time between the ends: the error of
    that, h^2 T''/8, is below 1e-4 K at 5 ms).
    """
    x1, d, v, b = s
    T0 = w.T_amb + x1
    rate = sma.heat_rate(x1, sma.xi_of(T0, b, w), u, w)
    if rate != 0.0:  # (3): the branch follows the sign of T'; a change stores the switch point
        b = sma.switched(b, rate > 0.0, T0, w)
    x1_end = _temperature_step(x1, u, dt, b, w)
    dT = x1_end - x1
    h = dt / n_sub
    for j in range(n_sub):
        xi = sma.xi_of(T0 + dT * (j + 0.5) / n_sub, b, w)
        k = sma.k_I(xi, w)
        d_eq = w.delta - (w.g_I - force_n_I) / k  # (1) at rest: K (Delta - d) = M_L g - F
        y, v = spring_step(d - d_eq, v, k, w.c_I, h)
        d = d_eq + y
    return WireState(x1_end, d, v, b)


def xi_at(s: WireState, w: Wire) -> float:
    return sma.xi_of(w.T_amb + s.x1, s.branch, w)


@dataclass(frozen=True)
class Sample:
    """What the controller gets each period, on the rig as in simulation."""

    t_s: float  # time of the sample (device clock on the rig), s
    position_m: float  # measured position (quantised, noisy), m
    current_a: float  # measured current, A
    ok: bool = True  # False: no valid sample this period (link fault, out of range)


class PlantInterface(Protocol):
    """What the engine drives: the simulation here, ``SerialRig`` over a serial port."""

    ts_s: float

    def sample(self) -> Sample: ...

    def command(self, u: float) -> None: ...

    def reset(self) -> None: ...


class Encoder:
    """12-bit absolute encoder on the pulley plus additive noise; seeded, so runs repeat."""

    def __init__(self, p: Params, seed: int):
        pp = p.plant
        self.step_m = 2 * math.pi * pp.pulley_radius_m / 2**pp.encoder_bits if pp.quantise else 0.0
        self.noise_m = pp.noise_mm * 1e-3 if pp.noise else 0.0
        self.rng = random.Random(seed)

    def read(self, d: float) -> float:
        y = d + (self.rng.gauss(0.0, self.noise_m) if self.noise_m else 0.0)
        return round(y / self.step_m) * self.step_m if self.step_m else y

    @property
    def sigma_m(self) -> float:
        """Standard deviation of one reading: quantisation (q^2/12) and noise."""
        return math.sqrt(self.step_m**2 / 12.0 + self.noise_m**2)


class SimulatedPlant:
    """The embedded plant: the nominal wire plus mismatch, driven at ``ts_s`` by ``command``."""

    def __init__(self, p: Params, *, seed: int | None = None, wire: Wire | None = None):
        self.params = p
        self.ts_s = p.loop.ts_s
        self.seed = p.loop.seed if seed is None else seed
        self.wire = wire or sma.plant_wire(p.nominal, p.plant)
        self.force_n: Callable[[float], float] | None = None  # injected disturbance, tests
        self.reset()

    def reset(self) -> None:
        self.state = rest_state(self.wire)
        self.t_s = 0.0
        self.u = 0.0
        self.encoder = Encoder(self.params, self.seed)

    def retune(self, p: Params, wire: Wire | None = None) -> None:
        """New plant parameters (load, ambient, mismatch) keeping the present state."""
        self.params = p
        self.wire = wire or sma.plant_wire(p.nominal, p.plant)
        rng = self.encoder.rng
        self.encoder = Encoder(p, 0)
        self.encoder.rng = rng  # the noise sequence goes on

    def sample(self) -> Sample:
        return Sample(self.t_s, self.encoder.read(self.state.d), math.sqrt(self.u))

    def command(self, u: float) -> None:
        self.u = u
        f = 0.0 if self.force_n is None else self.force_n(self.t_s + 0.5 * self.ts_s) / self.wire.I
        self.state = advance(self.state, u, self.ts_s, self.wire, self.params.plant.substeps, f)
        self.t_s += self.ts_s

    @property
    def temperature_c(self) -> float:
        return self.wire.T_amb + self.state.x1

    @property
    def xi(self) -> float:
        return xi_at(self.state, self.wire)
