"""The simulated plant (the physical wire of ``wire.py`` behind an encoder) and the
PlantInterface every plant has.

The plant integrates ``wire.advance`` at the loop's sample time; ``--plant nominal`` (identification
tests) puts the controller's own nominal model (``sma.advance``) there instead. Both solve the
stiff spring-damper of (1) exactly per sub-step (a pole near -1000 1/s at 0.1 kg, where explicit
RK4 at 5 ms diverges); ``tests/engine/test_integration.py`` holds them to scipy's Radau.
"""

from __future__ import annotations

import copy
import enum
import math
import random
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

from . import sma, wire
from .params import Params, with_values
from .telemetry import Truth


def _law(w):
    """The module that steps ``w``: the nominal model (``sma``) or the physical wire."""
    return sma if isinstance(w, sma.Wire) else wire


@dataclass(frozen=True)
class Sample:
    """What the controller gets each period, on the rig as in simulation."""

    t_s: float  # time of the sample (device clock on the rig), s
    position_m: float  # measured position (quantised, noisy), m
    current_a: float  # measured current, A
    ok: bool = True  # False: no valid sample this period (link fault, out of range)
    resistance_ohm: float = math.nan  # the wire's, measured (rig protocol 2); nan if none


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
    ``waited_s``: how long the last ``command`` waited for the device's next sample (0 in
    simulation). ``copy()``: a plant in the same state that steps on its own (the twin's
    start, ``engine/twin.py``), None for hardware.
    """

    ts_s: float
    paced: bool
    waited_s: float

    def open(self, timeout_s: float = 0.0) -> bool: ...

    def sample(self) -> Sample: ...

    def command(self, u: float) -> None: ...

    def reset(self) -> None: ...

    def retune(self, p: Params) -> None: ...

    def truth(self) -> Truth | None: ...

    def link(self) -> LinkStatus | None: ...

    def close(self) -> None: ...

    def copy(self) -> PlantInterface | None: ...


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


def told_the_load(p: Params) -> Params:
    """The parameters a run on the simulated plant uses: a stress-aware nominal model
    (``nominal.stress_aware``) is told the plant's load, as an operator weighs the mass hung
    (``nominal.follow_plant_load``); a model identified at one load keeps the load it was
    identified at, since it does not know what a load changes."""
    n = p.nominal
    if not (n.stress_aware and n.follow_plant_load) or n.load_kg == p.plant.load_kg:
        return p
    return with_values(p, {"nominal.load_kg": p.plant.load_kg})


class SimulatedPlant:
    """The embedded plant: the physical wire of ``p.plant`` (``wire.build``) driven at ``ts_s``.

    ``wire`` replaces it with a fixed wire (``--plant nominal`` runs the nominal model itself, a
    ``sma.Wire``). The plant reads only ``p.plant``: the controller's model (``p.nominal``) never
    reaches it, in the live engine as in the batch experiments.
    """

    paced = False
    waited_s = 0.0

    def __init__(self, p: Params, *, seed: int | None = None, wire: object | None = None):
        self.params = p
        self.ts_s = p.loop.ts_s
        self.seed = p.loop.seed if seed is None else seed
        self._fixed_wire = wire
        self.wire = wire or _build(p)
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
        self.state = _law(self.wire).rest_state(self.wire)
        self.t_s = 0.0
        self.u = 0.0
        self.encoder = Encoder(self.params, self.seed)

    def copy(self) -> SimulatedPlant:
        """A plant in this state that steps on its own: the same wire, time, input and the same
        noise to come (the encoder's generator in the same state)."""
        twin = SimulatedPlant.__new__(SimulatedPlant)  # the simulation, whatever subclass this is
        twin.__dict__.update(vars(self))  # parameters, wire and state: immutable, shared
        twin.encoder = copy.copy(self.encoder)
        twin.encoder.rng = random.Random()
        twin.encoder.rng.setstate(self.encoder.rng.getstate())  # (a deep copy: 4 ms)
        return twin

    def retune(self, p: Params) -> None:
        """New plant parameters (load, ambient, wire, sensor) keeping the present state."""
        if p.plant == self.params.plant:
            return
        self.params = p
        self.wire = self._fixed_wire or _build(p)
        rng = self.encoder.rng
        self.encoder = Encoder(p, 0)
        self.encoder.rng = rng  # the noise sequence goes on

    def sample(self) -> Sample:
        d = self.encoder.read(self.state.d)
        return Sample(self.t_s, d, math.sqrt(self.u), True, self.resistance_ohm)

    def hold(self, u: float) -> None:
        """Apply u (A^2) from now on, without advancing time (the emulated device's set-point)."""
        self.u = u

    def integrate(self, dt: float, n_sub: int | None = None) -> None:
        """Advance the wire by ``dt`` (s) under the u held."""
        n = self.params.plant.substeps if n_sub is None else n_sub
        self.state = _law(self.wire).advance(self.state, self.u, dt, self.wire, n)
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
        return _law(self.wire).xi_at(self.state, self.wire)

    @property
    def resistance_ohm(self) -> float:
        """The wire's electrical resistance now (ohm), what a rig's device measures: the
        martensite's resistivity over the wire's area times l0, times the phase ratio
        (``wire.resistance_ratio``). nan for the nominal model (``--plant nominal``), which
        has no phase resistance to show."""
        if _law(self.wire) is sma:
            return math.nan
        pp = self.params.plant
        r_m = pp.resistivity_m_uohm_cm * wire.OHM_M_PER_UOHM_CM / wire.area(pp) * pp.wire_length_m
        return r_m * wire.resistance_ratio(self.state.xi, self.wire)


def _build(p: Params) -> wire.PhysWire:
    return wire.build(p.plant)
