"""The physical bound on tracking: the lowest Err_track (21) any input u(t) in [0, u_max] reaches.

For one condition (the parameters ``p``), over the horizon of ``experiments.TrackingRun`` (one
warm-up period, then ``experiment.periods`` measured periods, the same sample rule), with the
plant's true model and its true initial state (``wire.rest_state``). u is piecewise constant on
blocks of ``bound.block_s`` (20 control periods at the default 0.1 s).

**The model the optimiser differentiates** (:func:`step_function`) is ``wire.advance`` written
in CasADi (the same heat balance, kinetics, detwinning and exact spring-damper sub-steps) with
two changes. The heat balance is stepped in the enthalpy ``x1 - (L/cp) xi`` (Heun, x1 from it
by Newton) where the plant takes RK4 and re-takes in ``KINK_STEPS`` the sample in which the
latent term jumps: in RK4 the jump made the objective discontinuous in u (jumps of ~2e-4 mm
within 1e-7 of u; L-BFGS-B stopped on failed line searches, ``ABNORMAL``). And the play is
written without the direction, xi clamped between the cooling and the heating curve, each
clamp smoothed over ``eps`` (in xi, :func:`push_down`). At ``eps = 0`` the step is the plant's
within 0.3-1.4 um of position on a random input (``tests/studies/test_bound.py``); CasADi's
reverse-mode gradient matches central differences.

**The optimiser.** SciPy's L-BFGS-B, bounds [0, 1] x u_max, in the stages of ``STAGES``: the
play smoothed over eps = 0.01 .. 0 and ``|e|`` as ``sqrt(e^2 + delta^2) - delta`` with delta
0.1 .. 0.001 mm, the last stage on the exact play. A local method: the branch sequence (when
each hysteresis gap is crossed) comes from the start. The starts: AM-SFC's own u
(``bound.from_amsfc``) and the greedy receding horizon (:func:`Problem.greedy`, ``bound.starts``)
with the branches planned (``bound.plan``): each gap crossed :func:`planned_lead` before the
reference turns, so that its thermal stroke goes the way the reference goes.

**What is reported** is the exact plant (``plant.SimulatedPlant``, ``wire.advance`` with its
kink steps) driven by the optimised u, read through the same encoder (quantisation and noise,
``loop.seed``) and measured by ``metrics.err_track_mm``: the figure a controller's Err_track
is compared with. The noise-free figure (true position) is reported beside it. The optimiser
never sees the noise (it tracks the true position), so the encoder's share is in the bound as
it is in every controller's figure.

**Temperature.** The bound respects the controllers' safety limit on the *true* wire:
``controller.cutoff_c``. The optimiser pays a penalty above it, and the re-simulation sets
u = 0 in any sample that starts at or above it (and counts them), so the reported sequence is
one a physical rig could run. The controllers' own cut-off is on the model's temperature.

The value is an *achieved* minimum (an upper estimate of the infimum over all u): local
optimisation of a non-convex problem. ``tests/studies/test_bound.py`` checks that no controller
beats it, that two starts reach it within 1 %, and that it falls below one encoder count on a
reference the wire can follow; docs/design.md gives the figures and the limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from ..engine import control, metrics, wire
from ..engine.params import Params
from ..engine.plant import SimulatedPlant
from ..engine.reference import reference
from .experiments import TRACE_EVERY, TrackingRun, hz_label, run_periods, run_steps

# the polishing stages: (eps, the play's smoothing in xi; delta, |e|'s in mm), the last exact
STAGES = ((0.01, 0.1), (0.003, 0.03), (0.001, 0.01), (0.0, 0.001))
T_PENALTY = 1.0  # mm per K^2 (mean over the samples) above the cut-off: steep next to 0.1 mm
COARSE_S = 0.02  # the greedy start's step (its lookahead only chooses a level)
NEWTON_STEPS = (1, 2)  # Newton steps of the predictor, corrector: as close to the plant as (4, 4)


def _heating_curve(T, w: wire.PhysWire):
    """The major heating curve's martensite fraction and its slope (``wire.xi_and_slope``)."""
    k = math.pi / (w.Af - w.As)
    a = k * (ca.fmin(ca.fmax(T, w.As), w.Af) - w.As)
    return 0.5 * (1 + ca.cos(a)), -0.5 * k * ca.sin(a)


def _cooling_curve(T, w: wire.PhysWire):
    """The major cooling curve's austenite fraction and its slope."""
    k = math.pi / (w.Ms - w.Mf)
    a = k * (w.Ms - ca.fmin(ca.fmax(T, w.Mf), w.Ms))
    return 0.5 * (1 + ca.cos(a)), 0.5 * k * ca.sin(a)


def _spring(y0, v0, k, h, c_I):
    """``sma.spring_step`` in CasADi, the over- and the under-damped branch both built."""
    s = -0.5 * c_I
    disc = s * s - k
    q = ca.sqrt(ca.fabs(disc) + 1e-12)
    l1, l2 = s + q, s - q
    a = (v0 - l2 * y0) / (l1 - l2)
    b = y0 - a
    e1, e2 = ca.exp(l1 * h), ca.exp(l2 * h)
    es, cs, sn = ca.exp(s * h), ca.cos(q * h), ca.sin(q * h)
    g = (v0 - s * y0) / q
    over = disc > 0
    y_u, v_u = es * (y0 * cs + g * sn), es * (v0 * cs + (s * g - q * y0) * sn)
    return ca.if_else(over, a * e1 + b * e2, y_u), ca.if_else(over, a * l1 * e1 + b * l2 * e2, v_u)


def push_down(x, eps):
    """min(x, 0), C1-smoothed by a quadratic over |x| < eps; exactly min(x, 0) at eps = 0."""
    c = ca.fmin(ca.fmax(x, -eps), eps)
    return ca.fmin(x + eps, 0) - (c - eps) ** 2 / (4 * eps + 1e-300)


def step_function(w: wire.PhysWire, dt: float, n_sub: int) -> ca.Function:
    """``x+ = F(x, u, eps)``: ``wire.advance`` in CasADi, x = (x1, d, v, xi, xi_s, heating).

    xi is the play of ``wire.xi_and_slope`` written without the direction (clamped between the
    cooling and the heating curve), its clamps smoothed over ``eps`` (:func:`push_down`). The
    heat balance (2) is stepped in the enthalpy ``E = x1 - (L / cp) xi``, for which it reads
    ``E' = (loss + heating) / (m cp)`` without the latent term: Heun's step in E, each end's
    x1 from ``x1 - (L / cp) xi(x1) = E`` by Newton (monotone, slope >= 1). So x1 is continuous
    in u where the plant's latent term jumps (its ``KINK_STEPS``)."""
    x, u, eps = ca.SX.sym("x", 6), ca.SX.sym("u"), ca.SX.sym("eps")
    x1, d, v, xi0, xs0, h_prev = (x[i] for i in range(6))
    L = w.latent_k

    def play(T):  # xi in [1 - a_c(T), m_h(T)] from xi0
        lo = 1 - _cooling_curve(T, w)[0]
        return xi0 + push_down(_heating_curve(T, w)[0] - xi0, eps) - push_down(xi0 - lo, eps)

    def q(xx, xi):  # wire.heat_rate's numerator
        return wire.heat_loss(xx, w) + w.B1 * u * (1 + w.r_am * (1 - xi))

    xx, E = ca.SX.sym("xx"), ca.SX.sym("E")
    res = xx - L * play(w.T_amb + xx) - E
    newton = ca.Function("newton", [xx, E, x, eps], [xx - res / ca.jacobian(res, xx)])

    def temperature(E, steps):  # from the plateau's x1 = E + L xi0
        xe = E + L * xi0
        for _ in range(steps):
            xe = newton(xe, E, x, eps)
        return xe

    k1 = q(x1, xi0)
    x_pred = temperature(x1 - L * xi0 + dt * k1, NEWTON_STEPS[0])
    x1_end = temperature(
        x1 - L * xi0 + 0.5 * dt * (k1 + q(x_pred, play(w.T_amb + x_pred))), NEWTON_STEPS[1]
    )

    def detwinned(xs, xi1):  # wire.detwinned
        shrunk = xs * xi1 / ca.fmax(xi0, 1e-12)
        xs = ca.if_else(xi1 > xi0, xs + w.phi * (xi1 - xi0), ca.if_else(xi1 < xi0, shrunk, xs))
        return ca.fmin(ca.fmax(xs, w.phi * xi1), xi1)

    T0, dT, h = w.T_amb + x1, x1_end - x1, dt / n_sub
    for j in range(n_sub):  # wire.advance's mechanics
        T = T0 + dT * (j + 0.5) / n_sub
        xi = play(T)
        k = xi * w.kM_I + (1 - xi) * w.kA_I
        alpha = xi * w.alpha_M + (1 - xi) * w.alpha_A
        d_eq = w.l0 * (w.eps_L * (1 - detwinned(xs0, xi)) - alpha * (T - wire.T_ZERO)) - w.g_I / k
        y, v = _spring(d - d_eq, v, k, h, w.c_I)
        d = d_eq + y
    xi_end = play(T0 + dT)
    heating = ca.if_else(k1 != 0, k1 > 0, h_prev)
    out = ca.vertcat(x1_end, d, v, xi_end, detwinned(xs0, xi_end), heating)
    return ca.Function("step", [x, u, eps], [out])


def state_vector(s: wire.WireState) -> np.ndarray:
    return np.array([s.x1, s.d, s.v, s.xi, s.xi_s, 1.0 if s.heating else 0.0])


@dataclass
class Problem:
    """One condition's horizon: the surrogate, the reference, the objective and its gradient."""

    p: Params
    jit: bool = False

    def __post_init__(self) -> None:
        p, b = self.p, self.p.bound
        self.w = wire.build(p.plant)
        self.ts = p.loop.ts_s
        self.n, self.warm = run_steps(p, p.reference.frequency_hz)
        self.m = max(1, round(b.block_s / self.ts))  # control periods per block
        self.nb = -(-self.n // self.m)
        self.u_max = p.controller.u_max
        self.t_cap = p.controller.cutoff_c
        self.x0 = state_vector(wire.rest_state(self.w))
        self.r = np.array([reference(k * self.ts, p.reference)[0] for k in range(self.n)])
        self.step = step_function(self.w, self.ts, p.plant.substeps)
        self._fg = None

    def _objective(self):
        """(J, dJ/dz) of the block levels z in [0, 1] (u = z u_max), delta the smoothing of
        |e| (mm), eps that of the play."""
        z, delta, eps = ca.MX.sym("z", self.nb), ca.MX.sym("delta"), ca.MX.sym("eps")
        u = ca.reshape(ca.repmat(z.T, self.m, 1), 1, self.nb * self.m)[:, : self.n]
        X = self.step.mapaccum(self.n)(ca.DM(self.x0), u * self.u_max, ca.repmat(eps, 1, self.n))
        # the sample of step k reads the position after k steps: X[:, k - 1]
        e = (X[1, self.warm - 1 : self.n - 1] - ca.DM(self.r[self.warm :]).T) * 1e3  # mm
        J = ca.sum2(ca.sqrt(e**2 + delta**2) - delta) / (self.n - self.warm)
        hot = ca.fmax(X[0, :] + self.w.T_amb - self.t_cap, 0)
        J = J + T_PENALTY * ca.sum2(hot**2) / self.n
        opts = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"]}}
        return ca.Function("fg", [z, delta, eps], [J, ca.gradient(J, z)], opts if self.jit else {})

    def fg(self, z: np.ndarray, delta_mm: float, eps: float = 0.0) -> tuple[float, np.ndarray]:
        if self._fg is None:
            self._fg = self._objective()
        f, g = self._fg(z, delta_mm, eps)
        return float(f), np.asarray(g).ravel()

    def greedy(self, lookahead_s: float, lead_s: float | None = None) -> np.ndarray:
        """Block levels of the perfect-model receding horizon: per block the level (out of
        ``bound.levels`` in [0, 1]) that, held for ``lookahead_s``, tracks best, on a coarse
        step of the surrogate. With ``lead_s`` the branch is planned: heating while the
        reference rises ``lead_s`` ahead (``r(t + 2 lead) > r(t)``), cooling otherwise; where the
        plan turns, the gap is crossed at u_max or 0 until xi moves, then the levels are spread
        from the level that holds T (``wire.heat_rate`` = 0) to u_max or 0, dense near it."""
        n_lv = self.p.bound.levels
        levels = np.linspace(0.0, 1.0, n_lv)
        cs = self.m * self.ts / max(1, round(self.m * self.ts / COARSE_S))  # divides a block
        per_block = round(self.m * self.ts / cs)
        n_look = max(per_block, round(lookahead_s / cs))
        coarse = step_function(self.w, cs, self.p.plant.substeps)
        x, uu, rr = ca.MX.sym("x", 6), ca.MX.sym("u"), ca.MX.sym("r", 1, n_look)
        X = coarse.mapaccum(n_look)(
            x, ca.repmat(uu * self.u_max, 1, n_look), ca.DM.zeros(1, n_look)
        )
        hot = ca.fmax(X[0, :] + self.w.T_amb - self.t_cap, 0)
        cost = ca.sum2(ca.fabs(X[1, :] - rr)) * 1e3 + T_PENALTY * ca.sum2(hot**2)
        one = ca.Function("one", [x, uu, rr], [cost, X[:, per_block - 1]])
        many = one.map(n_lv)
        t_of = np.arange(1, n_look + 1) * cs
        z = np.empty(self.nb)
        # the start is a crossing too: from the cold rest to As, where the lookahead sees only
        # the martensite's thermal expansion, which moves d the wrong way
        xk, crossing, rising = self.x0, True, True
        for b in range(self.nb):
            t0 = b * self.m * self.ts
            r = np.array([reference(t0 + t, self.p.reference)[0] for t in t_of])
            lv = levels
            if lead_s is not None:
                plan = reference(t0 + 2 * lead_s, self.p.reference)[0] > r[0]
                crossing, rising = crossing or plan != rising, plan
                hold = self.hold_level(xk)
                lv = hold + (1.0 - hold) * levels**2 if rising else hold * (1.0 - levels**2)
            cost, xs = many(ca.repmat(ca.DM(xk), 1, n_lv), lv.reshape(1, -1), r.reshape(1, -1))
            cost = np.asarray(cost).ravel()
            if lead_s is not None:
                crossing = crossing and (np.asarray(xs)[3, -1] - xk[3]) * (1 - 2 * rising) < 1e-6
                if crossing:  # the extreme level, until it moves xi the planned way
                    cost = np.where(np.arange(n_lv) == n_lv - 1, 0.0, np.inf)
            j = int(np.argmin(cost))
            z[b] = lv[j]
            xk = np.asarray(xs)[:, j]
        return z

    def hold_level(self, x: np.ndarray) -> float:
        """The level z at which T stands still in the state x (heat balance (2))."""
        loss = wire.heat_rate(float(x[0]), float(x[3]), 0.0, 0.0, self.w)
        gain = self.w.B1 * self.u_max * (1.0 + self.w.r_am * (1.0 - float(x[3])))
        return float(np.clip(-loss / gain, 0.0, 1.0))

    def polish(self, z0: np.ndarray, tick=None) -> tuple[np.ndarray, list[dict]]:
        """L-BFGS-B on the block levels with bounds [0, 1], in the stages of ``STAGES``;
        ``tick(n)``, if given, after each iteration (n = 1) and at a stage's end (the
        iterations it left unused), ``bound.iterations`` per stage in all."""
        z, stages, its = np.clip(z0, 0.0, 1.0), [], self.p.bound.iterations
        for eps, delta in STAGES:
            res = minimize(
                self.fg,
                z,
                args=(delta, eps),
                jac=True,
                method="L-BFGS-B",
                bounds=[(0.0, 1.0)] * self.nb,
                callback=None if tick is None else lambda *_: tick(1),
                options={"maxiter": its, "ftol": 1e-10, "gtol": 1e-9},
            )
            if tick is not None:
                tick(max(0, its - int(res.nit)))
            z = res.x
            stages.append(
                {
                    "eps": eps,
                    "delta_mm": delta,
                    "objective_mm": float(res.fun),
                    "iterations": int(res.nit),
                    "evaluations": int(res.nfev),
                }
            )
        return z, stages

    def u_steps(self, z: np.ndarray) -> np.ndarray:
        return np.repeat(np.asarray(z) * self.u_max, self.m)[: self.n]

    def resimulate(self, z: np.ndarray) -> dict:
        """The exact plant under the blocks ``z``, as ``TrackingRun`` measures a controller:
        Err_track through the encoder, the noise-free error, the hottest true temperature."""
        u = self.u_steps(z)
        plant = SimulatedPlant(self.p)
        cols = np.empty((self.n, 5))  # t, r, y, u, d
        capped, t_max = 0, plant.temperature_c
        for k in range(self.n):
            d = plant.state.d
            y = plant.sample().position_m
            uk = float(u[k])
            if plant.temperature_c >= self.t_cap and uk > 0.0:
                uk, capped = 0.0, capped + 1
            cols[k] = k * self.ts, self.r[k], y, uk, d
            plant.command(uk)
            t_max = max(t_max, plant.temperature_c)
        t_from = (self.warm - 0.5) * self.ts  # as TrackingRun: the first period is warm-up
        t = cols[:, 0]
        return {
            "err_mm": metrics.err_track_mm(t, cols[:, 2], cols[:, 1], t_from=t_from),
            "err_true_mm": metrics.err_track_mm(t, cols[:, 4], cols[:, 1], t_from=t_from),
            "t_max_c": float(t_max),
            "capped_steps": capped,
            "saturation_pct": metrics.saturation_pct(
                (cols[self.warm :, 3] <= 0.0) | (cols[self.warm :, 3] >= self.u_max)
            ),
            "trace": cols[::TRACE_EVERY, :4].tolist(),
        }


def planned_lead(p: Params, w: wire.PhysWire) -> float | None:
    """The greedy starts' lead (``bound.plan``, ``bound.lead_s``); by default the time the
    reference takes to rise by the thermal stroke of the gap before its top, the gap taken at
    xi = 1/2 and the expansion as the mean of the two phases'."""
    if not p.bound.plan:
        return None
    if p.bound.lead_s > 0:
        return p.bound.lead_s
    stroke = w.l0 * 0.5 * (w.alpha_A + w.alpha_M) * 0.5 * (w.As + w.Af - w.Ms - w.Mf)
    top = 0.5 / p.reference.frequency_hz  # the sine's, the triangle's top; the square's rise
    r_top = reference(top, p.reference)[0]
    for tau in np.linspace(0.0, top, 501)[1:]:
        if r_top - reference(top - tau, p.reference)[0] >= stroke:
            return float(tau)
    return top


def lookaheads(p: Params) -> tuple[float, ...]:
    """The receding horizons of the starts: ``bound.lookahead_s`` times 1, 2, ... ``starts``."""
    return tuple(p.bound.lookahead_s * (i + 1) for i in range(p.bound.starts))


def controller_start(prob: Problem, code: int) -> np.ndarray:
    """Block levels from a controller's own u on this condition (its trace's u, every
    ``TRACE_EVERY``-th sample, averaged per block): a start the optimiser can only improve."""
    trace = np.asarray(TrackingRun(prob.p, code).run()["trace"])
    k = np.minimum((trace[:, 0] / (prob.m * prob.ts)).astype(int), prob.nb - 1)
    s = np.bincount(k, trace[:, 3], prob.nb)
    c = np.bincount(k, None, prob.nb)
    z = np.where(c > 0, s / np.maximum(c, 1), np.nan) / prob.u_max
    return np.clip(np.nan_to_num(z, nan=float(np.nanmean(z))), 0.0, 1.0)


def solve(
    p: Params, *, jit: bool = False, starts: list[np.ndarray] | None = None, progress=None
) -> dict:
    """The bound for the condition ``p``: every start polished, the best re-simulated.

    The starts: the greedy of each of :func:`lookaheads`, and with ``bound.from_amsfc`` AM-SFC's
    own u. ``starts`` (block levels in [0, 1]) replaces them. ``progress(done, total)``, if
    given, after each L-BFGS-B iteration (``total``: every stage's ``bound.iterations`` of every
    start; a stage that converges early counts in full)."""
    prob = Problem(p, jit)
    if starts is None:
        lead = planned_lead(p, prob.w)
        plan = "" if lead is None else f", lead {lead:.2f} s"
        named = [(f"greedy {h:g} s{plan}", prob.greedy(h, lead)) for h in lookaheads(p)]
        if p.bound.from_amsfc:
            named.append(("AM-SFC's u", controller_start(prob, control.AMSFC)))
    else:
        named = [(f"given {i}", np.asarray(z, float)) for i, z in enumerate(starts)]
    runs, done, total = [], [0], len(named) * len(STAGES) * p.bound.iterations

    def tick(n: int) -> None:
        done[0] += n
        if progress is not None and n:
            progress(done[0], total)

    for name, z0 in named:
        z, stages = prob.polish(z0, tick)
        start = prob.resimulate(z0)["err_mm"]
        runs.append(
            {"start": name, "start_err_mm": start, "z": z, "stages": stages} | prob.resimulate(z)
        )
    best = min(runs, key=lambda r: r["err_mm"])
    return {
        "frequency_hz": p.reference.frequency_hz,
        "load_kg": p.plant.load_kg,
        "block_s": prob.m * prob.ts,
        "blocks": prob.nb,
        "err_bound_mm": best["err_mm"],
        "err_bound_true_mm": best["err_true_mm"],
        "t_max_c": best["t_max_c"],
        "capped_steps": best["capped_steps"],
        "saturation_pct": best["saturation_pct"],
        "starts": [{k: v for k, v in r.items() if k not in ("z", "trace")} for r in runs],
        "u": (best["z"] * prob.u_max).tolist(),
        "trace": best["trace"],
    }


@dataclass(frozen=True)
class BoundRun:
    """The bound of one condition as a run for ``pool.run_runs`` (beside the TrackingRuns)."""

    p: Params
    jit: bool = True  # CasADi compiles the objective with the C compiler (5x faster)

    @property
    def cost_s(self) -> float:  # the pool's ordering: two starts, about twenty tracking runs
        return 20.0 * run_periods(self.p) / self.p.reference.frequency_hz

    def run(self) -> dict:
        return solve(self.p, jit=self.jit)


def format_bound(r: dict, wall_s: float) -> str:
    """The bound of one condition as ``smaweb bound`` prints it, a line per start."""
    hz = hz_label(r["frequency_hz"])
    lines = [
        f"Bound  f = {hz} Hz, load {r['load_kg']:g} kg: Err_track {r['err_bound_mm']:.4f} mm "
        f"(true position {r['err_bound_true_mm']:.4f} mm), hottest {r['t_max_c']:.1f} degC, "
        f"{r['blocks']} blocks of {r['block_s']:g} s, {wall_s:.1f} s wall",
    ]
    for s in r["starts"]:
        its = "+".join(str(st["iterations"]) for st in s["stages"])
        lines.append(
            f"  start {s['start']:<24} {s['start_err_mm']:>9.4f} mm -> "
            f"{s['err_mm']:.4f} mm  (L-BFGS-B iterations {its})"
        )
    return "\n".join(lines)
