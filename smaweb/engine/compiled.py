"""The loop of a batch run, compiled: plant, active model and SFC, FB or AM-SFC (or Table 1's
open-loop current) in one numba loop over every step, and the active model's predictions.

What a batch run does each period (``ClosedLoop.step`` on a ``SimulatedPlant``, the steady
gain, no STOP, every sample valid, the law's own u) costs some 60 us in Python, most of it the
interpreter's calls between a few hundred floating-point operations. Here the same period is
one compiled loop: the wire (``wire.advance``), the nominal model (``sma.advance``), the
linearisation (``linearize.command``, ``model_input``) and the estimate of the temperature are
the very functions the Python step calls, compiled by numba (``register_jitable``: they stay
plain Python for every other caller); what is written here is only the glue of one period, the
order of ``ClosedLoop.step``, ``ControlLaw.decide`` and ``TemperatureEstimate.update``.
``tests/engine/test_compiled.py`` holds it to the Python step within 1e-9 over long runs of
every controller; the Python step (and filterpy's filter) stays the checked path and the live
loop's.

The encoder's noise is ``random.Random.gauss``'s: its uniforms drawn in Python from the same
generator, its Box-Muller step (``gauss_pairs``) as CPython writes it; the reference is
``reference.reference`` at the times the plant's clock sums. So the runs are the Python runs'
to the last bit of their inputs. Numba's compile (some seconds, once per process) is kept on disk
where ``NUMBA_CACHE_DIR`` points (``host/compile_cache.py``: smaweb's entry point, the tests
and the benchmarks set it).
"""

from __future__ import annotations

import functools
import math
import types
from collections import namedtuple
from dataclasses import astuple, fields

import numba
import numpy as np
from numba.extending import register_jitable

from . import control, guard, learning, linearize, reference, sma, wire
from .closedloop import ClosedLoop
from .estimator import ActiveModel
from .params import Estimator, Params, Reference
from .plant import Encoder, SimulatedPlant

NUMERICAL = (sma, wire, linearize, reference, learning, guard)  # every numerical function they hold
for _module in NUMERICAL:
    for _f in list(vars(_module).values()):
        if isinstance(_f, types.FunctionType) and _f.__module__ == _module.__name__:
            register_jitable(_f)

# numba takes named tuples, not dataclasses: the two wires' coefficients by the same names
PhysWireT = namedtuple("PhysWireT", [f.name for f in fields(wire.PhysWire)])
WireT = namedtuple("WireT", [f.name for f in fields(sma.Wire)])
ReferenceT = namedtuple("ReferenceT", [f.name for f in fields(Reference)])
TWOPI = 2.0 * math.pi  # random.TWOPI

COLUMNS = ("t", "r", "y", "u", "ok", "saturated", "floored", "held", "T_true", "T_est", "cancel")
# an open-loop run's log: the nominal model's d and state (x1, its branch), the prior's z1 before
# the update, then the prior after the predict (Z_k+1|k, 4 or 6 states)
LOG_COLUMNS = ("d_model", "z1_prior", "x1", "heating", "T_t", "xi_t")
PRIOR_AT = len(LOG_COLUMNS)  # the log's column of the prior's z1


@register_jitable
def _feedback(z, r, k, feedforward):
    """``control.feedback``: (14)/(16), v = -K e, optionally + r'''."""
    v = -(k[0] * (z[0] - r[0]) + k[1] * (z[1] - r[1]) + k[2] * (z[2] - r[2]))
    return v + r[3] if feedforward else v


@register_jitable
def _law(code, r, ms, m, z, f, k, ts, u_max, gamma_min, feedforward, from_position, f3_gain):
    """``ControlLaw.law``: the unguarded Actuation of (15) or (17)."""
    if code == control.SFC:  # (14)-(15) on the nominal model's states
        a3 = sma.acceleration(ms.d, ms.v, sma.xi_at(ms, m), m)
        v = _feedback((ms.d, ms.v, a3), r, k, feedforward)
        x = (ms.x1, ms.d, ms.v, a3)
        return linearize.command(v, x, ms.branch, m, u_max, gamma_min, False, None)
    if code == control.FB:  # (16) on the active model's chain states, f_hat unused
        v = _feedback(z, r, k, feedforward)
    else:  # (16)-(17): the active model's derivatives (12) and f3_hat cancelled
        g = f3_gain
        v = _feedback((z[0], z[1] + g * f[0], z[2] + g * f[1]), r, k, feedforward) - g * f[2]
    imp = linearize.Implicit(ts, f[1], f[2])
    x = (ms.x1, z[0], z[1], z[2])
    return linearize.command(v, x, ms.branch, m, u_max, gamma_min, from_position, imp)


def _run(
    w,
    ps,
    m,
    ms,
    ts,
    n_sub,
    rp,
    noise,
    step_m,
    code,
    k,
    limits,
    flags,
    A,
    B,
    K,
    u_open,
    out,
    log,
    lp,
    gp,
):
    """The periods of a run into ``out`` (``COLUMNS``), compiled by ``kernel()``. With ``u_open``
    (one u per period; empty: the law's) the run is open loop, and ``log`` (``LOG_COLUMNS``, or
    no rows) keeps what a prediction from each period needs (``studies/predict.py``)."""
    u_max, gamma_min, cutoff_c, bumpless_s, f3_gain, t_gain = limits
    feedforward, from_position, full = flags[0], flags[1], flags[2]
    nx, ny = A.shape[0], K.shape[1]
    x = np.zeros(nx)
    x[0] = ms.d
    t_s, t_last, u_last = 0.0, 0.0, 0.0
    h0, h1, n_hist = 0.0, 0.0, 0
    excess, t_offset = 0.0, 0.0  # TemperatureEstimate
    b_offset, was_forced, fault = 0.0, False, False  # ControlLaw
    decay = math.exp(-ts / bumpless_s) if bumpless_s > 0 else 0.0
    n_learn, lead_n, half_w = int(lp[0]), int(lp[1]), int(lp[2])  # ReferenceLearning
    corr, k_last = np.zeros(max(n_learn, 1)), -1
    err, prev = np.zeros(max(n_learn, 1)), np.zeros(max(n_learn, 1))
    wrapped, g_learn = False, lp[3]
    n_win, omega, g_off = int(gp[0]), gp[1], gp[2]  # SaturationGuard; it eases with ``decay``
    g_limits = (gp[3], gp[4], gp[5], gp[6])
    ring, n_sat, down, cancel = np.zeros(max(n_win, 1), dtype=np.bool_), 0, False, 1.0
    parts, sums = np.zeros((max(n_win, 1), 4)), np.zeros(4)
    for i in range(out.shape[0]):
        y = ps.d + noise[i]  # Encoder.read
        if step_m != 0.0:
            y = round(y / step_m) * step_m
        if i > 0:  # ClosedLoop._period, then the model catches up with the sample
            dt = t_s - t_last
            dt = dt if 0.5 * ts <= dt <= 4.0 * ts else ts
            ms = sma.advance(ms, u_last, dt, m, n_sub)
        t_last = t_s
        z1_prior = x[0]
        y1 = h0 if n_hist > 0 else y  # Differencer
        y2 = h1 if n_hist > 1 else y1
        h0, h1, n_hist = y, y1, min(n_hist + 1, 2)
        Y = (y, (y - y1) / ts, (y - 2 * y1 + y2) / (ts * ts))
        e = np.empty(ny)  # (13) update with the steady gain, the products as numpy's (BLAS)
        for j in range(ny):
            e[j] = Y[j] - x[j]
        x += K @ e
        z = (x[0], x[1], x[2])
        f = (x[3], x[4], x[5]) if full else (0.0, 0.0, x[3])
        r = reference.reference(t_s - 0.0, rp)  # the time since the first sample
        rc = r  # the reference the law is given: r plus the learned correction
        if n_learn > 0:  # ReferenceLearning.correct, every sample valid and no STOP
            kl = learning.slot(t_s - 0.0, rp.frequency_hz, n_learn)
            if kl < k_last:
                if wrapped:
                    rho = learning.end_period(corr, err, prev, half_w, g_learn, lp[4], lp[5])
                    g_learn = learning.next_gain(g_learn, rho, lp[3])
                wrapped = True
            k_last = kl
            if wrapped:
                learning.record(err, kl, lead_n, r[0] - y)
            rc = (r[0] + corr[kl], r[1], r[2], r[3])
        T_model = m.T_amb + ms.x1  # TemperatureEstimate.update
        xi_h = sma.xi_holding(z[0], z[1], z[2], m)
        if 0.0 < xi_h < 1.0:
            T_pos = sma.temperature_at(xi_h, ms.branch, m)
            if T_pos is not None:
                excess += t_gain * (max(T_pos - T_model, 0.0) - excess)
                t_offset = max(t_offset, excess)
        T_est = T_model + t_offset
        cutoff = T_est >= cutoff_c  # ControlLaw.decide
        finite = math.isfinite(ms.x1)
        for j in range(nx):
            finite = finite and math.isfinite(x[j])
        if not finite:
            fault = True
        forced = fault or cutoff
        saturated, floored, held = False, False, False
        if u_open.size > 0:  # ControlLaw.decide with u_open: the law is bypassed
            u = u_open[i]
        else:
            g = f3_gain * cancel
            act = _law(
                code, rc, ms, m, z, f, k, ts, u_max, gamma_min, feedforward, from_position, g
            )
            if was_forced and not forced:
                b_offset = u_last - act.u
            b_offset *= decay
            u = act.u + b_offset
            saturated, floored, held = act.saturated, act.floored, act.held
        was_forced = forced
        used = cancel  # the share this period's law cancelled
        if n_win > 0:  # SaturationGuard.update
            n_sat = guard.count(ring, i, n_sat, saturated)
            guard.fundamentals(parts, sums, i, t_last, omega, y - g_off, r[0] - g_off)
            lag = guard.lag_deg(sums)
            down = guard.stands_down(down, n_sat, min(i + 1, n_win), n_win, lag, g_limits)
            cancel = guard.eased(cancel, down, decay)
        if not math.isfinite(u):
            fault = True
        if fault or forced:
            u = 0.0
        u = min(max(u, 0.0), u_max)
        imp = linearize.Implicit(ts, f[1], f[2])
        xp = (ms.x1, z[0], z[1], z[2])
        v = linearize.model_input(u, xp, ms.branch, m, from_position, imp)
        if not math.isfinite(v):
            fault, u, v = True, 0.0, 0.0
        ps = wire.advance(ps, u, ts, w, n_sub)  # SimulatedPlant.command
        t_s += ts
        x = A @ x + B * v  # (13) predict
        u_last = u
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = t_last, r[0], y, u
        out[i, 4], out[i, 5], out[i, 6], out[i, 7] = 1.0, saturated, floored, held
        out[i, 8], out[i, 9], out[i, 10] = w.T_amb + ps.x1, T_est, used
        if log.shape[0] > 0:  # predict.Log.add: the model state this period used, the prior
            log[i, 0], log[i, 1], log[i, 2] = ms.d, z1_prior, ms.x1
            log[i, 3], log[i, 4], log[i, 5] = ms.branch.heating, ms.branch.T_t, ms.branch.xi_t
            for j in range(nx):
                log[i, PRIOR_AT + j] = x[j]


@register_jitable
def gauss_pairs(uniforms, sigma, out):
    """``random.Random.gauss(0, sigma)`` for each of ``out`` from its generator's ``random()``
    draws ``uniforms``, two per pair of normals, as CPython 3.11 computes them."""
    for j in range(0, out.size, 2):
        x2pi = uniforms[j] * TWOPI
        g2rad = math.sqrt(-2.0 * math.log(1.0 - uniforms[j + 1]))
        out[j] = 0.0 + math.cos(x2pi) * g2rad * sigma
        if j + 1 < out.size:
            out[j + 1] = 0.0 + math.sin(x2pi) * g2rad * sigma


def _noise(uniforms, sigma, n):
    out = np.zeros(n)
    if sigma:
        gauss_pairs(uniforms, sigma, out)
    return out


@functools.cache
def kernel():
    """``_run`` compiled, on first use: numba's cache folder (``NUMBA_CACHE_DIR``) is read
    here, so a caller may set it any time before the first run."""
    return numba.njit(cache=True)(_run)


@functools.cache
def predict_kernel():
    """``_predict_z1`` compiled, as ``kernel``."""
    return numba.njit(cache=True)(_predict_z1)


@functools.cache
def noise_kernel():
    """``_noise`` compiled, as ``kernel``."""
    return numba.njit(cache=True)(_noise)


@functools.lru_cache(maxsize=16)
def steady_filter(p: Estimator, ts: float, sigma_m: float):
    """(A^a, B^a, K, full) of the steady-gain active model (``estimator.ActiveModel``): the
    DARE once per filter, not once per run (a gain search runs hundreds on one filter)."""
    am = ActiveModel(p, ts, sigma_m, steady=True)
    return np.ascontiguousarray(am.A), am.B, am.K_ss, am.full


def tracking_columns(p: Params, n: int, f3_gain: float = 1.0) -> np.ndarray:
    """The (n, 11) columns ``COLUMNS`` of a batch tracking run of ``n`` steps under the law
    ``p`` selects, on the simulated plant of ``p`` from rest: ``TrackingRun``'s, compiled."""
    return _columns(p, n, f3_gain, np.empty(0), 0)[0]


def openloop_columns(p: Params, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An open-loop run of ``u.size`` steps under the input ``u`` (one u = i^2 per period; the
    cut-off still holds), on the simulated plant of ``p`` from rest: the columns ``COLUMNS``
    and the log (``LOG_COLUMNS``, then the prior) of Table 1's ``OpenLoopRun``, compiled."""
    return _columns(p, u.size, 1.0, np.ascontiguousarray(u, dtype=float), u.size)


def _columns(p: Params, n: int, f3_gain: float, u_open, log_rows: int):
    plant, ts = SimulatedPlant(p), p.loop.ts_s
    enc = plant.encoder
    A, B, K, full = steady_filter(p.estimator, ts, enc.sigma_m)
    model = sma.nominal_wire(p.nominal)
    uniforms = np.array([enc.rng.random() for _ in range(n + n % 2)] if enc.noise_m else [])
    c = p.controller
    out = np.empty((n, len(COLUMNS)))
    log = np.empty((log_rows, len(LOG_COLUMNS) + A.shape[0]))
    kernel()(
        PhysWireT(*astuple(plant.wire)),
        plant.state,
        WireT(*astuple(model)),
        sma.rest_state(model),
        ts,
        p.plant.substeps,
        ReferenceT(*astuple(p.reference)),
        noise_kernel()(uniforms, enc.noise_m, n),
        enc.step_m,
        control.controller_code(c),
        np.array([c.k1, c.k2, c.k3]),
        np.array(
            [
                c.u_max,
                c.gamma_min,
                c.cutoff_c,
                c.bumpless_s,
                f3_gain,
                control.TemperatureEstimate(ts).gain,
            ]
        ),
        np.array([c.feedforward, c.phase_from == "position", full]),
        A,
        B,
        K,
        u_open,
        out,
        log,
        _learning(c, p.reference, ts),
        _guard(c, p.reference, ts),
    )
    return out, log


def _guard(c, ref, ts: float) -> np.ndarray:
    """``SaturationGuard``'s constants for ``_run``: (window, omega, offset, then its four
    limits); a window of 0 when ``controller.saturation_guard`` is off."""
    return np.array([guard.window(c, ref, ts), *guard.about(ref), *guard.limits_of(c)])


def _learning(c, ref, ts: float) -> np.ndarray:
    """``ReferenceLearning``'s constants for ``_run``: (slots, lead, half width, gain, leak,
    cap); no slots when ``controller.learn`` is off."""
    n, lead, half = learning.sizes(c, ref, ts)
    return np.array([n, lead, half, c.learn_gain, c.learn_leak, c.learn_max_mm * 1e-3])


def _predict_z1(starts, H, log, u, A, B, m, from_position, ts, full, out):
    """``predict._propagate`` from each start k of ``starts``: the prior Z_k+1|k of ``log``
    propagated by (12) over the H - 1 periods to k + H, f held; its z1 into ``out``."""
    nx = A.shape[0]
    for s in range(starts.size):
        k = starts[s]
        x = log[k, PRIOR_AT : PRIOR_AT + nx].copy()
        imp = linearize.Implicit(ts, x[4], x[5]) if full else linearize.Implicit(ts, 0.0, x[3])
        for j in range(k + 1, k + H):
            b = sma.Branch(log[j, 3] != 0.0, log[j, 4], log[j, 5])
            v = linearize.model_input(u[j], (log[j, 2], x[0], x[1], x[2]), b, m, from_position, imp)
            xn = np.empty(nx)
            for i in range(nx):  # summed from the left, as the Python predictor's sum()
                acc = 0.0
                for q in range(nx):
                    acc += A[i, q] * x[q]
                xn[i] = acc + B[i] * v
            x = xn
        out[s] = x[0]


def predicted_z1(p: Params, log: np.ndarray, u: np.ndarray, starts: np.ndarray, H: int):
    """The active model's z1_{k+H|k} from each start k of an ``openloop_columns`` run's log."""
    sigma_m = Encoder(p, p.loop.seed).sigma_m  # the encoder's alone: no plant to build
    A, B, _, full = steady_filter(p.estimator, p.loop.ts_s, sigma_m)
    out = np.empty(starts.size)
    predict_kernel()(
        np.ascontiguousarray(starts, dtype=np.int64),
        H,
        log,
        u,
        A,
        B,
        WireT(*astuple(sma.nominal_wire(p.nominal))),
        p.controller.phase_from == "position",
        p.loop.ts_s,
        full,
        out,
    )
    return out


def stepped_columns(p: Params, n: int, f3_gain: float = 1.0) -> np.ndarray:
    """``tracking_columns`` by ``ClosedLoop.step``, one Python step at a time: the checked path."""
    plant = SimulatedPlant(p)
    loop = ClosedLoop(p, plant, steady=True, f3_gain=f3_gain)
    cols = np.empty((n, len(COLUMNS)))
    for k in range(n):
        rec, _ = loop.step()
        cols[k] = (
            rec.t,
            rec.r,
            rec.y,
            rec.u,
            rec.ok,
            rec.saturated,
            rec.floored,
            rec.held,
            plant.temperature_c,
            rec.T_est,
            rec.cancel,
        )
    return cols
