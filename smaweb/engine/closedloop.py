"""One control period: sample -> active model update -> control law -> actuate -> predict.

``ClosedLoop.step`` is the whole 5 ms of work, used alike by the batch experiments (faster
than real time) and by the real-time engine thread in ``loop.py``, which only adds the clock.
"""

from __future__ import annotations

import math

from . import sma
from .control import ControlLaw, Decision, NominalModel, TemperatureEstimate
from .estimator import ActiveModel, Differencer
from .guard import SaturationGuard
from .learning import ReferenceLearning
from .params import Params
from .plant import Encoder, PlantInterface
from .reference import reference
from .telemetry import StepRecord

# An outage of this many periods without a valid sample (50 ms, the device watchdog's time)
# counts as a lost link: the command then ramps up from zero and the filter restarts from the
# first sample after it. A shorter gap only zeroes u for the periods it lasts.
OUTAGE_PERIODS = 10


class ClosedLoop:
    """The estimator and the controller around a plant (simulated or the rig)."""

    def __init__(
        self, p: Params, plant: PlantInterface, *, steady: bool | None = None, f3_gain: float = 1.0
    ):
        self.params, self.plant, self.steady = p, plant, steady
        self.ts = p.loop.ts_s
        self.law = ControlLaw(p.controller, self.ts, f3_gain=f3_gain)
        self.temperature = TemperatureEstimate(self.ts)
        self.learning = ReferenceLearning(p.controller, p.reference, self.ts)
        self.guard = SaturationGuard(p.controller, p.reference, self.ts)
        self.stop = False
        self._build(p)
        self.reset(reset_plant=False)

    def _build(self, p: Params) -> None:
        self.wire = sma.nominal_wire(p.nominal)
        self.sigma_m = Encoder(p, 0).sigma_m
        self.am = ActiveModel(p.estimator, self.ts, self.sigma_m, steady=self.steady)

    def reset(self, *, reset_plant: bool = True) -> None:
        if reset_plant:
            self.plant.reset()
        self.model = NominalModel(self.wire, self.params.plant.substeps)
        self.diff = Differencer(self.ts)
        self.law.reset()
        self.learning.reset()
        self.guard.reset()
        self.temperature.reset()
        self.am.reset(self.model.state.d)
        self.t0: float | None = None
        self.t_last: float | None = None
        self.u_last = 0.0
        self.bad_run = 0  # periods in a row without a valid sample
        self.y_last = self.model.state.d

    def retune(self, p: Params) -> None:
        """Take new parameters between steps, keeping every state that still means the same."""
        old, self.params = self.params, p
        self.law.retune(p.controller)
        if self.learning.configure(p.controller, p.reference):
            self.law.transfer_next()  # the correction dropped: no jump in u
        self.guard.configure(p.controller, p.reference)
        self.law.cancel = self.guard.gain
        if p.nominal != old.nominal:
            self.wire = sma.nominal_wire(p.nominal)
            self.model.wire = self.wire
        if p.estimator != old.estimator or p.plant.noise_mm != old.plant.noise_mm:
            x = self.am.x
            self.sigma_m = Encoder(p, 0).sigma_m
            self.am = ActiveModel(p.estimator, self.ts, self.sigma_m, steady=self.steady)
            if len(x) == self.am.n:
                self.am.set_state(x)

    def reset_filter(self) -> None:
        self.am.reset(self.am.x[0])

    def _period(self, t_s: float) -> float:
        """The time since the last sample: the device clock's on a rig, Ts in simulation.
        Outside [Ts/2, 4 Ts] (a clock jump, a reconnect) Ts is taken."""
        if self.t_last is None:
            return self.ts
        dt = t_s - self.t_last
        return dt if 0.5 * self.ts <= dt <= 4.0 * self.ts else self.ts

    def step(self, u_open: float | None = None) -> tuple[StepRecord, Decision]:
        s = self.plant.sample()
        if self.t0 is None:
            self.t0 = s.t_s
        if self.t_last is not None:  # the reference model catches up with the sample's time
            self.model.advance(self.u_last, self._period(s.t_s))
        self.t_last = s.t_s
        t = s.t_s - self.t0
        ok = s.ok and math.isfinite(s.position_m)
        y = s.position_m if ok else self.y_last
        if ok and self.bad_run >= OUTAGE_PERIODS:  # back after an outage: restart from here
            self.diff = Differencer(self.ts)
            self.am.set_state([y, 0.0, 0.0, *self.am.x[3:]])
        self.bad_run = 0 if ok else self.bad_run + 1
        self.y_last = y
        z1_prior = self.am.x_prior[0]
        Y = self.diff(y)
        self.am.update(Y)  # (13) update
        z = self.am.z  # the posterior Z_k|k: what FB and AM-SFC feed back
        r = reference(t, self.params.reference)
        stop = self.stop or self.bad_run >= OUTAGE_PERIODS
        c = self.learning.correct(t, r[0], y, ok and not stop)  # 0 unless controller.learn
        r_law = (r[0] + c, r[1], r[2], r[3])
        T_est = self.temperature.update(self.model, z)
        dec = self.law.decide(
            r_law,
            self.model,
            z,
            self.am.f,
            T_est=T_est,
            u_open=u_open,
            skip=not ok,
            stop=stop,
        )
        self.plant.command(dec.u)
        self.am.predict(dec.v)  # (13) predict with the input the model expects under u
        self.u_last = dec.u
        T_model, xi_model, d_model = self.model.T, self.model.xi, self.model.state.d
        f = self.am.f
        act = dec.actuation
        sat, floored, held = (act.saturated, act.floored, act.held) if act else (False,) * 3
        cancel = self.law.cancel  # the share this period's law cancelled
        self.law.cancel = self.guard.update(t, y, r[0], sat)
        rec = StepRecord(
            t=t,
            r=r[0],
            r_learn=c,
            y=y,
            u=dec.u,
            i_meas=s.current_a,
            R_meas=s.resistance_ohm,
            v_meas=Y[1],
            a_meas=Y[2],
            z1_post=z[0],
            z2_post=z[1],
            z3_post=z[2],
            z1_prior=z1_prior,
            f1=f[0],
            f2=f[1],
            f3=f[2],
            d_model=d_model,
            T_model=T_model,
            xi_model=xi_model,
            T_est=T_est,
            controller=dec.controller,
            cancel=cancel,
            saturated=sat,
            floored=floored,
            held=held,
            cutoff=dec.cutoff,
            fault=dec.fault,
            stop=self.stop,
            ok=s.ok,
        )
        return rec, dec
