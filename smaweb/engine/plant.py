"""Simulated plant: fixed-step integration of (1)-(5), the encoder, and the PlantInterface.

The mechanics of (1) are stiff (a pole near -1000 1/s at 0.1 kg, c/I = 1000 1/s): explicit RK4
at 5 ms diverges there. Each sub-step therefore solves the spring-damper exactly with the
stiffness frozen at the sub-step's mid temperature (an exponential integrator), and the heat
balance (2) exactly when it is linear (the nominal model) or by RK4 otherwise (the plant's
mismatch). Within one sample u is held, so T is monotone and the branch of (3) cannot change.
"""

from __future__ import annotations

import enum
import math
import random
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

from . import sma
from .params import Params
from .sma import Branch, Wire
from .telemetry import Truth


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


def advance(s: WireState, u: float, dt: float, w: Wire, n_sub: int) -> WireState:
    """The state after ``dt`` with ``u`` held.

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
        d_eq = w.delta - w.g_I / k  # (1) at rest: K (Delta - d) = M_L g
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


class LinkState(enum.IntEnum):
    """States of a rig's link (the code is what the telemetry's ``link_state`` holds)."""

    HANDSHAKE = 1  # port open, HELLO sent, waiting for HELLO_ACK
    CONNECTED = 2  # telemetry flowing
    FAULT = 3  # connected, but the last telemetry was late or out of range (or a bad device)
    RECONNECTING = 4  # no port: opening it again after a back-off
    CLOSED = 5  # closed by the host


@dataclass(frozen=True)
class LinkStatus:
    """A rig link as the engine and the reports see it (a copy: safe to keep)."""

    state: LinkState
    reason: str  # a sentence: why the link is in this state
    url: str
    tel_seq: int  # seq of the telemetry the last sample() returned
    cmd_seq: int  # seq of the last controller command sent
    counters: Mapping[str, int] = field(default_factory=dict)  # frames, crc_errors, late, ...
    events: tuple = ()  # the last state changes, {"wall", "state", "reason"}


class PlantInterface(Protocol):
    """What the engine drives: :class:`SimulatedPlant` here, the serial rig over a port.

    ``paced``: True when ``command`` waits for the device's next sample (a rig sets the rate
    itself, so the loop must not sleep); False for the simulation, which the loop clocks.
    ``truth()``: the simulated true state, None on real hardware. ``link()``: the rig link's
    status, None in simulation. ``open(timeout_s)`` starts the plant (a rig's link) and says
    whether it is ready within the timeout; ``close()`` leaves the actuator off (u = 0).
    ``retune(p)``: new plant parameters (load, ambient, mismatch): a real wire ignores them.
    """

    ts_s: float
    paced: bool

    def open(self, timeout_s: float = 0.0) -> bool: ...

    def sample(self) -> Sample: ...

    def command(self, u: float) -> None: ...

    def reset(self) -> None: ...

    def retune(self, p: Params) -> None: ...

    def truth(self) -> Truth | None: ...

    def link(self) -> LinkStatus | None: ...

    def close(self) -> None: ...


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
    """The embedded plant: the plant wire (``sma.plant_wire``) driven at ``ts_s``.

    ``wire`` replaces the plant wire (``--plant nominal`` runs the nominal model itself); the
    wire's own parameters (``p.nominal`` at construction, or ``wire``) stay with the plant when
    ``retune`` brings new plant parameters, so the Nominal model panel edits only the model.
    """

    paced = False

    def __init__(self, p: Params, *, seed: int | None = None, wire: Wire | None = None):
        self.params = p
        self.ts_s = p.loop.ts_s
        self.seed = p.loop.seed if seed is None else seed
        self._nominal = p.nominal  # the wire's own parameters
        self._fixed_wire = wire
        self.wire = wire or sma.plant_wire(p.nominal, p.plant)
        self.reset()

    def open(self, timeout_s: float = 0.0) -> bool:
        return True

    def close(self) -> None:
        self.hold(0.0)

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def reset(self) -> None:
        self.state = rest_state(self.wire)
        self.t_s = 0.0
        self.u = 0.0
        self.encoder = Encoder(self.params, self.seed)

    def retune(self, p: Params) -> None:
        """New plant parameters (load, ambient, mismatch, sensor) keeping the present state."""
        if p.plant == self.params.plant:
            return
        self.params = p
        self.wire = self._fixed_wire or sma.plant_wire(self._nominal, p.plant)
        rng = self.encoder.rng
        self.encoder = Encoder(p, 0)
        self.encoder.rng = rng  # the noise sequence goes on

    def sample(self) -> Sample:
        return Sample(self.t_s, self.encoder.read(self.state.d), math.sqrt(self.u))

    def hold(self, u: float) -> None:
        """Apply u (A^2) from now on, without advancing time (the emulated device's set-point)."""
        self.u = u

    def integrate(self, dt: float, n_sub: int | None = None) -> None:
        """Advance the wire by ``dt`` (s) under the u held."""
        n = self.params.plant.substeps if n_sub is None else n_sub
        self.state = advance(self.state, self.u, dt, self.wire, n)
        self.t_s += dt

    def command(self, u: float) -> None:
        self.hold(u)
        self.integrate(self.ts_s)

    def truth(self) -> Truth:
        s = self.state
        return Truth(s.d, s.v, self.temperature_c, self.xi)

    def link(self) -> None:
        return None

    @property
    def temperature_c(self) -> float:
        return self.wire.T_amb + self.state.x1

    @property
    def xi(self) -> float:
        return xi_at(self.state, self.wire)
