"""Controllers: SFC (14)-(15), FB and AM-SFC (16)-(17).

Temperature is not measured: every law takes x1 from the *nominal model* (the paper's "reference
model": the identified model (19) driven by the applied current). The three differ in where the
feedback states come from (``controller.feedback``) and whether f3_hat is cancelled
(``controller.compensation``):

- **SFC** (nominal, off): (14)-(15) on the nominal model's d, d', d'', as the paper prints it; it
  never sees the encoder, so its error is the model error.
- **FB** (active, off): the same law on the active model's states (the Kalman filter of the
  encoder), without the cancellation: what feedback alone buys.
- **AM-SFC** (active, on): (16)-(17), FB with the estimated f3 cancelled: with (11)
  ``z3' = v + f3``, the applied virtual input is ``v - f3_hat`` (docs/paper.md, slip 4: (17)'s
  sign depends on the convention of (10); this one cancels the error).

FB minus AM-SFC is what the compensation buys; SFC minus FB is what the encoder buys.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from . import linearize, sma
from .params import Controller as ControllerParams
from .sma import Wire


class NominalModel:
    """The controller's nominal model, integrated with the applied u, one period at a time."""

    def __init__(self, wire: Wire, n_sub: int):
        self.wire, self.n_sub = wire, n_sub
        self.state = sma.rest_state(wire)

    def advance(self, u: float, dt: float) -> None:
        self.state = sma.advance(self.state, u, dt, self.wire, self.n_sub)

    @property
    def T(self) -> float:
        return self.wire.T_amb + self.state.x1

    @property
    def xi(self) -> float:
        return sma.xi_at(self.state, self.wire)

    @property
    def a3(self) -> float:
        s = self.state
        return sma.acceleration(s.d, s.v, self.xi, self.wire)


class TemperatureEstimate:
    """The cut-off's estimate of the wire's temperature: the nominal model's, raised by what the
    encoder has shown of the phase.

    Temperature is not measured. The nominal model, driven by the applied current, gives a
    temperature on the physical scale (its hc is held at the wire's loss coefficient near the
    cut-off, its R at the hot wire's), but open loop: an ambient warmer than it assumes, weaker
    convection or a higher resistance leave it low. The position is a second view, inside the
    transformation only: the active model's state (z1, z2, z3) holds the wire at the fraction
    ``sma.xi_holding``, and the model's present branch of (3) puts that fraction at a
    temperature. While the wire is inside the band (away from its tails, where a small change of
    xi means many kelvin) the excess of that temperature over the model's is low-passed with
    ``tau_s``; ``offset`` is the highest value it has reached since the reset. Above Af the
    position says nothing about the temperature (the wire is austenitic however hot), so the
    offset is held there, and it is never lowered: the estimate ``T_model + offset`` is never
    colder than the model and stays as warm as the wire has shown itself to be. Its limits
    (the nominal model has no stress shift; the hot end's mechanics differ) are in
    docs/design.md."""

    def __init__(self, ts: float, tau_s: float = 0.5):
        self.gain = min(ts / tau_s, 1.0)
        self.reset()

    def reset(self) -> None:
        self.excess = 0.0  # the low-passed excess of the position's temperature, K
        self.offset = 0.0  # the highest excess since the reset, K

    def update(self, model: NominalModel, z) -> float:
        """The estimate (degC) after this period's active-model state ``z``."""
        w = model.wire
        xi = sma.xi_holding(z[0], z[1], z[2], w)
        T_pos = sma.temperature_at(xi, model.state.branch, w) if 0.0 < xi < 1.0 else None
        if T_pos is not None:
            self.excess += self.gain * (max(T_pos - model.T, 0.0) - self.excess)
            self.offset = max(self.offset, self.excess)
        return model.T + self.offset


SFC, FB, AMSFC = 0, 1, 2  # the telemetry's "controller" codes
NAMES = {SFC: "SFC", FB: "FB", AMSFC: "AM-SFC"}
SUFFIX = {SFC: "sfc", FB: "fb", AMSFC: "amsfc"}  # in the experiments' JSON fields


# The parameter values that select each controller (the inverse of controller_code), and the
# controller each one is compared with live (the twin, engine/twin.py): FB and AM-SFC differ
# only in the cancellation, so each is the other's partner (what compensation buys); SFC, the
# paper's law on the nominal model alone, is compared with AM-SFC, as the paper's "Reduced" is.
# A new controller adds its code, name, selection and partner here.
SELECT = {
    SFC: {"controller.feedback": "nominal", "controller.compensation": False},
    FB: {"controller.feedback": "active", "controller.compensation": False},
    AMSFC: {"controller.feedback": "active", "controller.compensation": True},
}
PARTNER = {SFC: AMSFC, FB: AMSFC, AMSFC: FB}


def controller_code(p: ControllerParams) -> int:
    """The code of the law ``p`` selects (params refuses feedback "nominal" with compensation)."""
    if p.feedback == "nominal":
        return SFC
    return AMSFC if p.compensation else FB


class Decision(NamedTuple):
    u: float  # applied, A^2
    v: float  # z3' the active model expects under u (the filter's input), m/s^3
    actuation: (
        linearize.Actuation | None
    )  # None when u was forced (STOP, cut-off, fault, open loop)
    controller: int  # SFC, FB or AMSFC
    cutoff: bool  # estimated temperature at or above the cut-off: u = 0
    fault: bool  # a NaN or inf was caught: u = 0


def feedback(z, r, k: ControllerParams, feedforward: bool) -> float:
    """(14)/(16): v = -K e, e = (z1 - r, z2 - r', z3 - r''); optionally + r''' (slip 5)."""
    v = -(k.k1 * (z[0] - r[0]) + k.k2 * (z[1] - r[1]) + k.k3 * (z[2] - r[2]))
    return v + r[3] if feedforward else v


class ControlLaw:
    """SFC or AM-SFC with bumpless switching, the current cap, the cut-off and the NaN guard."""

    def __init__(self, p: ControllerParams, ts: float, *, f3_gain: float = 1.0):
        self.p, self.ts = p, ts
        self.f3_gain = f3_gain  # 1 cancels f3; tests set 0 or -1 to show the sign matters
        self.reset()

    def reset(self) -> None:
        self.u_last = 0.0
        self.mode: int | None = None
        self.offset = 0.0  # bumpless transfer: decays from the jump at a switch to zero
        self.was_forced = False
        self.fault = False
        self.transfer = False  # the next command starts from the last u (``transfer_next``)
        self.cancel = 1.0  # the share of f3_hat cancelled: the saturation guard's (``ClosedLoop``)

    def retune(self, p: ControllerParams) -> None:
        self.p = p

    def transfer_next(self) -> None:
        """Start the next command from the last applied u, as at a switch: the reference the
        law is given changed at once (a learned correction dropped)."""
        self.transfer = True

    def law(self, r, model: NominalModel, z, f, code: int):
        """The unguarded command of (15) (SFC, FB) or (17) (AM-SFC)."""
        p, s = self.p, model.state
        if code == SFC:  # (14)-(15) on the reference model's states
            v = feedback((s.d, s.v, model.a3), r, p, p.feedforward)
        elif code == FB:  # (16) on the active model's chain states, f_hat unused
            v = feedback(z, r, p, p.feedforward)
        else:  # (16)-(17): the active model's derivatives (12) and f3_hat cancelled
            g = self.f3_gain * self.cancel  # the saturation guard's share (engine/guard.py)
            zeta = (z[0], z[1] + g * f[0], z[2] + g * f[1])
            v = feedback(zeta, r, p, p.feedforward) - g * f[2]
        x, from_position, imp = self.point(model, z, f, code == SFC)
        return linearize.command(
            v, x, s.branch, model.wire, p.u_max, p.gamma_min, from_position, imp
        )

    def point(self, model: NominalModel, z, f, on_model: bool = False):
        """Where alpha and gamma are evaluated: ``(x, from_position, imp)``.

        SFC: the nominal model's own state (its exact a3). FB, AM-SFC and the filter's input:
        the active model's states with x1 from the model, xi per ``phase_from`` and the
        mechanical terms at the end of the sample (``linearize.Implicit``)."""
        s = model.state
        if on_model:
            return (s.x1, s.d, s.v, model.a3), False, None
        imp = linearize.Implicit(self.ts, f[1], f[2])
        return (s.x1, *z), self.p.phase_from == "position", imp

    def decide(
        self, r, model: NominalModel, z, f, *, T_est=None, stop=False, skip=False, u_open=None
    ):
        """The command to apply this period; ``u_open`` bypasses the law (open loop).

        ``T_est`` is the estimated wire temperature the cut-off acts on (``TemperatureEstimate``;
        None: the nominal model's).

        ``stop`` (STOP, a lost link) and ``skip`` (one period without a valid sample) both give
        u = 0. A switch among SFC, FB and AM-SFC and the end of a stop (STOP released, the link
        back, the estimate cooled below the cut-off) start from the last applied u: the offset from
        there to the law's command decays with ``bumpless_s``, so u never jumps.
        """
        p = self.p
        code = controller_code(p)
        cutoff = (model.T if T_est is None else T_est) >= p.cutoff_c
        values = (model.state.x1, *z, *f)
        if not all(math.isfinite(x) for x in values):
            self.fault = True
        forced = self.fault or stop or cutoff
        act = None
        if u_open is not None:
            u = u_open
        else:
            act = self.law(r, model, z, f, code)
            switched = self.mode is not None and code != self.mode
            if switched or self.transfer or (self.was_forced and not forced):
                self.offset = self.u_last - act.u  # no jump at the switch or the resume
            self.transfer = False
            self.offset *= math.exp(-self.ts / p.bumpless_s) if p.bumpless_s > 0 else 0.0
            u = act.u + self.offset
            self.mode = code
        self.was_forced = forced
        if not math.isfinite(u):
            self.fault = True
        if self.fault or forced or skip:
            u = 0.0
        u = min(max(u, 0.0), p.u_max)  # the current cap holds in every mode
        x, from_position, imp = self.point(model, z, f)
        v = linearize.model_input(u, x, model.state.branch, model.wire, from_position, imp)
        if not math.isfinite(v):
            self.fault, u, v = True, 0.0, 0.0
        self.u_last = u
        return Decision(u, v, act, code, cutoff, self.fault)
