"""Identification of the nominal model from a recording, in the paper's two phases (Sec. IV-A).

Cost (18): Err_est = sum (x - x_est)^2 over the samples, x measured by the encoder, x_est the
nominal model (1)-(5) simulated from rest with the recorded current. Levenberg-Marquardt
(``scipy.optimize.least_squares(method="lm")``) minimises it as the paper does, first over the
static parameters on the triangle band, then over the dynamic ones (cp, c, I) on the sines; the
paper's static set is (As, Af, Ms, Mf, hc), here without hc (next paragraph). Confidence
intervals come from each phase's Jacobian at the optimum: cov = s^2 (J^T J)^-1.

Identifiability (measured, see ``joint_check`` and tests/studies/test_identify.py): position and
current alone fix the thermal parameters only up to one common scale. (2) and (3) are unchanged
when hc and cp grow by a factor k and every transformation temperature moves towards ambient,
T - T_amb -> (T - T_amb) / k: x1 shrinks by k, xi(t) and so d(t) stay the same (``rescaled``).
So one thermal parameter must come from outside the data. The fit holds hc at its start value
(``--config``/``--set nominal.hc_w_m2k``): phase 1 fits (As, Af, Ms, Mf) and phase 2 (cp, c, I).
Holding cp instead and fitting hc in phase 1 was tried: phase 1 then sets the thermal time
constant from the slow triangle alone, with c and I still wrong, and the alternation diverged.
c and I are identifiable when the sines cool the wire into martensite, where K(xi)/c is slow
(about 0.7 1/s) and the position moves most (hence ``excite.sine_min_a = 0``).

Given recordings of the same wire under other loads (``others``), a third phase fits how the
model moves with the load (``sma.at_load``: the bands' Clausius-Clapeyron slopes C_A, C_M and
the stroke's detwinning stress sigma_d) on their triangles together, the model told each load.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ..engine import sma
from ..engine.params import G, Nominal, Params, spec
from . import modelsim
from .excitation import PHASE_DYNAMIC, PHASE_STATIC, ExcitationRecord
from .excitation import segments as excite_segments


class IdentificationError(ValueError):
    """A record identification cannot use (a phase missing); the message says what."""


def _quiet(line: str) -> None:
    pass


# The paper's symbols -> nominal.* keys.
FIELDS = {
    "As": "as_c",
    "Af": "af_c",
    "Ms": "ms_c",
    "Mf": "mf_c",
    "hc": "hc_w_m2k",
    "E_A": "e_austenite_pa",
    "E_M": "e_martensite_pa",
    "Delta": "strain_max",
    "cp": "cp_j_kgk",
    "c": "c_ns_m",
    "I": "inertia_kg",
    "C_A": "clausius_a_mpa_per_c",
    "C_M": "clausius_m_mpa_per_c",
    "sigma_d": "detwin_mpa",
}
UNITS = {
    "As": "degC",
    "Af": "degC",
    "Ms": "degC",
    "Mf": "degC",
    "hc": "W/(m^2 K)",
    "E_A": "Pa",
    "E_M": "Pa",
    "Delta": "1 (of l_wire)",
    "cp": "J/(kg K)",
    "c": "N s/m",
    "I": "kg",
    "C_A": "MPa/degC",
    "C_M": "MPa/degC",
    "sigma_d": "MPa",
}
STATIC = ("As", "Af", "Ms", "Mf", "hc", "E_A", "E_M", "Delta")
DYNAMIC = ("cp", "c", "I")
# phase 3: how the bands and the stroke move with the load, from triangles at other loads
STRESS = ("C_A", "C_M", "sigma_d")
Z95 = 1.959963984540054  # two-sided 95 % quantile of the normal distribution
REL_STEP = 1e-6  # forward-difference step on the scaled parameters theta = value / start
MIN_VALID = 10  # valid position samples a phase needs at least (read_excitation's 10 samples)


# The start of ``--start paper``: the paper's identified values (Sec. IV-A), its Delta = 0.04
# l_wire, the elastic E_A, and the E_M whose stiffness spans that Delta under the paper's 0.5 kg
# from the cold end (K_M Delta = M_L g, so the cold wire rests at d = 0): E_M = M_L g l0 /
# (A_wire Delta) with l0 = 0.96 l_wire. The paper's hc, cp and temperatures are one member of
# the temperature-scale family (``rescaled``); the start is the member with the held hc of the
# parameters (the wire's own loss coefficient), so it predicts the same d(t) as the paper's
# model, on the physical temperature scale.
PAPER_START = {
    "As": 84.864,
    "Af": 144.02,
    "Ms": 59.692,
    "Mf": 41.891,
    "hc": 19.815,
    "cp": 102.9,
    "c": 100.02,
    "I": 0.5,
    "Delta": 0.04,
    "E_A": 75e9,
    # phase 3, which the paper does not have: NiTi's Clausius-Clapeyron slopes (Brinson) and the
    # detwinning stress Dynalloy designs for (70 MPa = 3 sigma_d), docs/parameters.md
    "C_A": 13.8,
    "C_M": 8.0,
    "sigma_d": 23.4,
}
Q_START = {"q_f1": 1e-4, "q_f2": 1e-3, "q_f3": 2e-3}  # the hand-picked random walks before


def paper_start(p: Params) -> Params:
    """``p`` with the nominal model and the estimator's q at the start of ``--start paper``."""
    n = with_fit(p.nominal, PAPER_START)
    n = rescaled(n, p.nominal.hc_w_m2k / n.hc_w_m2k)
    l0 = n.wire_length_m * (1.0 - n.strain_max)
    e_m = n.load_kg * G * l0 / (sma.wire_area(n) * n.strain_max * n.wire_length_m)
    n = dataclasses.replace(n, e_martensite_pa=e_m)
    return dataclasses.replace(p, nominal=n, estimator=dataclasses.replace(p.estimator, **Q_START))


def with_fit(n: Nominal, values: dict[str, float]) -> Nominal:
    return dataclasses.replace(n, **{FIELDS[k]: float(v) for k, v in values.items()})


def ordered(n: Nominal) -> bool:
    """(3) needs As < Af and Mf < Ms, (5) E_M < E_A; positive hc, cp, c, I, E_M, Delta."""
    pos = min(n.hc_w_m2k, n.cp_j_kgk, n.c_ns_m, n.inertia_kg, n.e_martensite_pa, n.strain_max) > 0
    return n.as_c < n.af_c and n.mf_c < n.ms_c and n.e_martensite_pa < n.e_austenite_pa and pos


def simulate(n: Nominal, u: np.ndarray, ts: float, n_sub: int) -> np.ndarray:
    """x_est of (18): the nominal model's position (m) at the sample times, from rest."""
    return modelsim.positions(u, sma.nominal_wire(n), ts, n_sub)


class Coordinates:
    """The fitted coordinates z = value / |start| (1 at the start) and the values they stand for."""

    def __init__(self, n: Nominal, names):
        self.n, self.names = n, tuple(names)
        self.scale = np.array([abs(getattr(n, FIELDS[k])) or 1.0 for k in self.names])
        self.z0 = np.array([getattr(n, FIELDS[k]) for k in self.names]) / self.scale

    def values(self, z) -> dict[str, float]:
        return dict(zip(self.names, np.asarray(z, dtype=float) * self.scale, strict=True))

    def nominal(self, z) -> Nominal:
        return with_fit(self.n, self.values(z))


class Problem:
    """Residuals x_est - x of (18) on a subset of samples, as a function of coordinates z."""

    def __init__(self, rec: ExcitationRecord, n: Nominal, names, mask, n_sub: int, upto: int):
        self.rec, self.coords, self.n_sub = rec, Coordinates(n, names), n_sub
        self.mask = mask & np.isfinite(rec.position)
        self.upto = upto  # simulate samples [0, upto): no further than the residuals need
        self.sims = 0

    def residuals(self, z) -> np.ndarray:
        n = self.coords.nominal(z)
        m = self.mask[: self.upto]
        if not ordered(n):  # outside the model's domain: a large, flat cost LM steps back from
            return np.full(int(m.sum()), 1.0)
        self.sims += 1
        d = simulate(n, self.rec.u[: self.upto], self.rec.ts, self.n_sub)
        return d[m] - self.rec.position[: self.upto][m]

    def jacobian(self, z, r0=None) -> np.ndarray:
        """Forward differences in z, one simulation per coordinate."""
        z = np.asarray(z, dtype=float)
        r0 = self.residuals(z) if r0 is None else r0
        J = np.empty((r0.size, z.size))
        for j in range(z.size):
            t = z.copy()
            t[j] += REL_STEP
            J[:, j] = (self.residuals(t) - r0) / REL_STEP
        return J


class Stacked:
    """Several problems on the same coordinates as one: their residuals one after the other."""

    def __init__(self, problems: list[Problem]):
        self.problems, self.coords = problems, problems[0].coords
        # where each problem's residuals end in the stacked vector (their count is fixed)
        self.ends = np.cumsum([int(q.mask[: q.upto].sum()) for q in problems])

    @property
    def sims(self) -> int:
        return sum(q.sims for q in self.problems)

    def residuals(self, z) -> np.ndarray:
        return np.concatenate([q.residuals(z) for q in self.problems])

    def jacobian(self, z, r0=None) -> np.ndarray:
        """Each problem's forward differences, from its part of ``r0`` when given."""
        r0 = self.residuals(z) if r0 is None else r0
        parts = np.split(r0, self.ends[:-1])
        return np.vstack([q.jacobian(z, r) for q, r in zip(self.problems, parts, strict=True)])


@dataclass
class PhaseResult:
    label: str
    names: tuple[str, ...]
    values: np.ndarray
    ci_half: np.ndarray  # half-width of the 95 % interval, same units as values
    iterations: int
    sims: int
    rms_m: float
    status: str


def covariance(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """cov = s^2 (J^T J)^-1, s^2 = r^T r / (m - n): the Gauss-Newton covariance at the optimum."""
    m, k = J.shape
    s2 = float(r @ r) / max(m - k, 1)
    return s2 * np.linalg.pinv(J.T @ J)


def fit_phase(prob: Problem, label: str, log=_quiet, max_nfev: int = 60) -> PhaseResult:
    """Levenberg-Marquardt on (18) over the problem's coordinates; a progress line per iteration."""
    last: dict[str, np.ndarray] = {}
    it = [0]

    def fun(z):
        last["z"], last["r"] = np.array(z), prob.residuals(z)
        return last["r"]

    def jac(z):  # MINPACK's lmder asks once per iteration, right after fun at the same z
        r0 = last["r"] if np.array_equal(last.get("z"), z) else prob.residuals(z)
        it[0] += 1
        cost = float(r0 @ r0)
        log(
            f"  {label}: iteration {it[0]:2d}, Err_est (18) = {cost:.6g} m^2, "
            f"rms {1e6 * math.sqrt(cost / r0.size):.3f} um, {prob.sims} simulations"
        )
        return prob.jacobian(z, r0)

    res = least_squares(
        fun, prob.coords.z0, jac=jac, method="lm", max_nfev=max_nfev, ftol=1e-7, xtol=1e-7
    )
    scale = prob.coords.scale
    cov = covariance(res.jac, res.fun) * np.outer(scale, scale)  # z -> values
    v = prob.coords.values(res.x)
    return PhaseResult(
        label=label,
        names=prob.coords.names,
        values=np.array([v[k] for k in prob.coords.names]),
        ci_half=Z95 * np.sqrt(np.maximum(np.diag(cov), 0.0)),
        iterations=it[0],
        sims=prob.sims,
        rms_m=float(np.sqrt(np.mean(res.fun**2))),
        status=res.message,
    )


def phase_masks(rec: ExcitationRecord, p: Params) -> tuple[np.ndarray, np.ndarray]:
    """Samples of the triangle (phase 1) and of the sines (phase 2)."""
    if rec.phase is not None:
        return rec.phase == PHASE_STATIC, rec.phase == PHASE_DYNAMIC
    t_tri = excite_segments(p.excite)[0].duration_s  # no phase column: split by the excite keys
    return rec.t < t_tri - 0.5 * rec.ts, rec.t >= t_tri - 0.5 * rec.ts


def band_labels(rec: ExcitationRecord, p: Params) -> list[tuple[str, np.ndarray]]:
    """(label, mask) per frequency band, in the order played."""
    if rec.band_hz is None:
        return [("all", np.ones(rec.n, dtype=bool))]
    out = []
    for f in dict.fromkeys(rec.band_hz.tolist()):
        out.append((f"1/{1.0 / f:.4g} Hz" if f > 0 else "0 Hz", rec.band_hz == f))
    return out


def err_model(rec: ExcitationRecord, d: np.ndarray, bands) -> dict[str, float]:
    """Err_model (20) per band: mean |x_model - x_actual|, in m."""
    ok = np.isfinite(rec.position)
    return {k: float(np.mean(np.abs(d[m & ok] - rec.position[m & ok]))) for k, m in bands}


@dataclass
class Identification:
    start: Nominal
    result: Nominal
    phases: list[PhaseResult]
    rounds: int
    err_start: dict[str, float]  # Err_model (20) per band of the start model, m
    err_fit: dict[str, float]  # ... of the identified model, m
    joint: dict[str, object]
    # Err_model (20) per band at each other load (phase 3), the identified model told the
    # load: (without the stress terms, with them), m
    at_loads: dict[float, tuple[dict[str, float], dict[str, float]]] = dataclasses.field(
        default_factory=dict
    )

    def values(self) -> dict[str, float]:
        return {k: getattr(self.result, FIELDS[k]) for k in FIELDS}

    def ci(self) -> dict[str, tuple[float, float] | None]:
        """95 % interval of each parameter from the last phase that fitted it (None: held)."""
        out: dict[str, tuple[float, float] | None] = dict.fromkeys(FIELDS)
        for ph in self.phases:
            for k, v, h in zip(ph.names, ph.values, ph.ci_half, strict=True):
                out[k] = (float(v - h), float(v + h))
        return out


# Taken from outside the data, each for a reason the module docstring gives.
HELD_WHY = {
    "hc": "not identifiable from position and current (temperature scale)",
    "E_A": "not identifiable: the fit sends it to infinity (the elastic E_A, literature)",
    "I": "not identifiable: the mechanics are quasi-static (the load's mass, weighed)",
}
HELD = tuple(HELD_WHY)
NO_OTHER_LOAD = "needs recordings at other loads (smaweb identify --other-load)"


def rescaled(n: Nominal, k: float) -> Nominal:
    """The member of the temperature-scale family with hc and cp times k: the same d(t)."""
    T0 = n.ambient_c
    return dataclasses.replace(
        n,
        hc_w_m2k=n.hc_w_m2k * k,
        cp_j_kgk=n.cp_j_kgk * k,
        as_c=T0 + (n.as_c - T0) / k,
        af_c=T0 + (n.af_c - T0) / k,
        ms_c=T0 + (n.ms_c - T0) / k,
        mf_c=T0 + (n.mf_c - T0) / k,
    )


def check_record(rec: ExcitationRecord, p: Params) -> None:
    """Refuse data no wire of the parameters can produce, naming the line (sample k is on line
    k + 2 of the CSV): u = i^2 outside [0, the highest current cap the parameters allow], a
    position farther than the wire's whole length l_wire (``nominal.wire_length_m``, 340 mm,
    paper Sec. IV) from rest, or a phase without enough valid positions to fit."""
    u_hi = spec("controller.u_max")["hi"]  # 4 A^2: a 2 A cap, the highest the range allows
    bad = np.flatnonzero(~((rec.u >= 0) & (rec.u <= u_hi)))
    if bad.size:
        k = int(bad[0])
        raise IdentificationError(
            f"line {k + 2}: u_a2 = {float(rec.u[k])!r} A^2 is outside [0, "
            f"{u_hi:g}] (i^2 under the highest current cap "
            "controller.u_max allows)"
        )
    l_wire = p.nominal.wire_length_m
    bad = np.flatnonzero(np.abs(rec.position) > l_wire)  # NaN (not valid) compares False
    if bad.size:
        k = int(bad[0])
        x = float(rec.position[k])
        raise IdentificationError(
            f"line {k + 2}: position_m = {x!r} m is not a "
            f"position a {1e3 * l_wire:g} mm wire can have "
            "(nominal.wire_length_m)"
        )
    valid = np.isfinite(rec.position)
    for mask, what in zip(
        phase_masks(rec, p), ("phase 1 (triangle)", "phase 2 (sines)"), strict=True
    ):
        n = int((mask & valid).sum())
        if mask.any() and n < MIN_VALID:
            raise IdentificationError(
                f"{what}: {n} valid position samples of {int(mask.sum())}"
                f" (NaN or ok = 0); at least {MIN_VALID} are needed"
            )


def identify(
    rec: ExcitationRecord,
    p: Params,
    *,
    others: tuple[tuple[float, ExcitationRecord], ...] = (),
    rounds: int = 6,
    tol: float = 1e-5,
    log=_quiet,
) -> Identification:
    """The paper's two phases with hc held at its start value (see the module docstring), at
    the recording's load ``nominal.load_kg``; then, given ``others`` (load in kg, recording of
    the same wire under it), phase 3 on their triangles: C_A, C_M and sigma_d of
    ``sma.at_load``, with ``stress_aware`` on.

    Phase 1 fits (As, Af, Ms, Mf) on the triangle with cp, c, I held; phase 2 fits (cp, c, I)
    on the sines with the static ones held. Each phase holds what the other fits, so the pair
    is repeated (block coordinate descent) until no parameter moves by more than ``tol``
    relative, at most ``rounds`` times. Phases 1 and 2 run at the reference load, where phase
    3's parameters do nothing, so phase 3 moves nothing they fitted.
    """
    n_sub = p.plant.substeps
    check_record(rec, p)
    for _, other in others:
        check_record(other, p)
    m1, m2 = phase_masks(rec, p)
    if not m1.any() or not m2.any():
        raise IdentificationError("the recording needs both the triangle (phase 1) and the sines")
    upto1 = int(np.flatnonzero(m1)[-1]) + 1
    free_static = [k for k in STATIC if k not in HELD]
    free_dynamic = [k for k in DYNAMIC if k not in HELD]
    plan = (
        (free_static, m1, upto1, "phase 1 (static, triangle)"),
        (free_dynamic, m2, rec.n, "phase 2 (dynamic, sines)"),
    )
    n = dataclasses.replace(
        p.nominal,
        stress_ref_kg=p.nominal.load_kg,
        stress_aware=p.nominal.stress_aware or bool(others),
    )
    phases = []
    for r in range(1, rounds + 1):
        before = np.array([getattr(n, FIELDS[k]) for k in FIELDS])
        for names, mask, upto, what in plan:
            ph = fit_phase(Problem(rec, n, names, mask, n_sub, upto), f"{what} round {r}", log)
            n = with_fit(n, dict(zip(names, ph.values, strict=True)))
            phases.append(ph)
        after = np.array([getattr(n, FIELDS[k]) for k in FIELDS])
        if np.max(np.abs(after / before - 1.0)) < tol:
            break
    final = phases[-len(plan) :]  # the last round's phases hold the values returned
    if others:
        ph = fit_phase(stress_problem(n, others, p), stress_label(others), log)
        check_range(ph)
        n = with_fit(n, dict(zip(STRESS, ph.values, strict=True)))
        final.append(ph)
    bands = band_labels(rec, p)
    err_start = err_model(rec, simulate(p.nominal, rec.u, rec.ts, n_sub), bands)
    err_fit = err_model(rec, simulate(n, rec.u, rec.ts, n_sub), bands)
    joint = joint_check(rec, n, n_sub)
    at_loads = {}  # Err_model per band at each other load, without and with the stress terms
    for load, other in others:
        b = band_labels(other, p)
        told = dataclasses.replace(n, load_kg=load)
        blind = simulate(dataclasses.replace(told, stress_aware=False), other.u, other.ts, n_sub)
        aware = simulate(told, other.u, other.ts, n_sub)
        at_loads[load] = (err_model(other, blind, b), err_model(other, aware, b))
    return Identification(p.nominal, n, final, r, err_start, err_fit, joint, at_loads)


def check_range(ph: PhaseResult) -> None:
    """Refuse a fit outside its keys' ranges: a slope sent towards infinity says the recordings
    show no shift of the bands with the load (the same wire at the same load, or no load
    change reaching the wire)."""
    for k, v in zip(ph.names, ph.values, strict=True):
        s = spec(f"nominal.{FIELDS[k]}")
        if not (s["lo"] < v <= s["hi"]):
            raise IdentificationError(
                f"{ph.label}: {k} = {v:.6g} {UNITS[k]} is outside ({s['lo']:g}, {s['hi']:g}]: "
                "the recordings at the other loads do not show the model's bands or stroke "
                "moving with the load"
            )


def stress_label(others) -> str:
    return f"phase 3 (stress, triangles at {', '.join(f'{m:g}' for m, _ in others)} kg)"


def stress_problem(n: Nominal, others, p: Params) -> Stacked:
    """Phase 3's residuals: the model told each other load, on that recording's triangle."""
    problems = []
    for load, other in others:
        m3 = phase_masks(other, p)[0] & np.isfinite(other.position)
        if not m3.any():
            raise IdentificationError(f"the recording at {load:g} kg has no triangle (phase 1)")
        upto = int(np.flatnonzero(m3)[-1]) + 1
        problems.append(
            Problem(other, dataclasses.replace(n, load_kg=load), STRESS, m3, p.plant.substeps, upto)
        )
    return Stacked(problems)


def joint_check(rec: ExcitationRecord, n: Nominal, n_sub: int) -> dict[str, object]:
    """Identifiability of all eight together: the Jacobian's weakest direction and joint CIs.

    J is taken on all samples in relative parameters (value / identified value), so a singular
    value s means that a 1 % move along its direction changes the position by 0.01 s / sqrt(m)
    rms; compare with the noise.
    """
    names = tuple(k for k in FIELDS if k not in STRESS)  # phase 3's do nothing at this load
    prob = Problem(rec, n, names, np.ones(rec.n, dtype=bool), n_sub, rec.n)
    z = np.ones(len(names))
    r = prob.residuals(z)
    J = prob.jacobian(z, r)
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    v = Vt[-1] * np.sign(Vt[-1][np.argmax(np.abs(Vt[-1]))])
    s2 = float(r @ r) / max(r.size - len(names), 1)
    half = Z95 * np.sqrt(s2 * np.sum((Vt.T / s) ** 2, axis=1)) * prob.coords.scale
    return {
        "weakest_direction": dict(zip(names, (round(float(x), 4) for x in v), strict=True)),
        "weakest_rms_m_per_pct": float(0.01 * s[-1] / math.sqrt(r.size)),
        "strongest_rms_m_per_pct": float(0.01 * s[0] / math.sqrt(r.size)),
        "noise_rms_m": float(math.sqrt(s2)),
        "ci_half": dict(zip(names, (float(h) for h in half), strict=True)),
    }


def report_lines(res: Identification) -> list[str]:
    """The printed result: each parameter with its 95 % interval, Err_model per band."""
    ci, v = res.ci(), res.values()
    out = [f"{'param':<8}{'unit':<11}{'start':>11}{'identified':>13}   95 % interval"]
    for k in FIELDS:
        iv = f"held: {HELD_WHY.get(k, NO_OTHER_LOAD if k in STRESS else 'held')}"
        if ci[k] is not None:
            iv = f"[{ci[k][0]:.6g}, {ci[k][1]:.6g}]"
        out.append(
            f"{k:<8}{UNITS[k]:<11}{getattr(res.start, FIELDS[k]):>11.6g}{v[k]:>13.6g}   {iv}"
        )
    out.append(f"Err_model (20) per band, mm: {'start':>10} {'identified':>11}")
    for band, e in res.err_fit.items():
        out.append(f"  {band:<27}{1e3 * res.err_start[band]:>11.4f} {1e3 * e:>11.4f}")
    for load, (before, after) in res.at_loads.items():
        title = f"Err_model (20), told {load:g} kg:"
        out.append(f"{title:<29}{'blind':>10} {'aware':>11}")
        for band, e in after.items():
            out.append(f"  {band:<27}{1e3 * before[band]:>11.4f} {1e3 * e:>11.4f}")
    j = res.joint
    w = ", ".join(f"{k} {x:+.2f}" for k, x in j["weakest_direction"].items() if abs(x) > 0.01)
    out.append(
        f"joint Jacobian of all eight: weakest direction ({w}) moves the position by "
        f"{j['weakest_rms_m_per_pct']:.2g} m rms per 1 % (noise {j['noise_rms_m']:.2g} m, "
        f"strongest direction {j['strongest_rms_m_per_pct']:.2g} m)"
    )
    sims = sum(ph.sims for ph in res.phases)
    out.append(f"{res.rounds} rounds of the two phases; last round {sims} simulations")
    return out


def to_json(res: Identification, recording: str) -> dict:
    ci, v = res.ci(), res.values()
    out: dict = {}
    for k in FIELDS:
        lo, hi = ci[k] if ci[k] is not None else (None, None)
        out[k] = {
            "value": v[k],
            "ci_low": lo,
            "ci_high": hi,
            "unit": UNITS[k],
            "start": getattr(res.start, FIELDS[k]),
            "held": ci[k] is None,
        }
    out["Err_model"] = {
        b: {"start_m": res.err_start[b], "identified_m": e} for b, e in res.err_fit.items()
    }
    out["Err_model_at_loads"] = {
        f"{load:g} kg": {b: {"blind_m": blind[b], "aware_m": e} for b, e in aware.items()}
        for load, (blind, aware) in res.at_loads.items()
    }
    out["confidence"] = 0.95
    out["held"] = list(HELD)
    out["joint"] = res.joint
    out["rounds"] = res.rounds
    out["recording"] = recording
    return out


def to_toml(res: Identification, recording: str, q: dict | None = None) -> str:
    """A [nominal] table that ``--config`` accepts: every nominal key, identified or as used;
    and, with ``q`` (``noise_fit.fit``), an [estimator] table of the q by likelihood."""
    lines = [
        f"# smaweb identify {recording}: the nominal model fitted by (18), "
        + ("three phases (the third at other loads)" if res.at_loads else "two phases"),
        f"# {', '.join(HELD)} held at their start values (see smaweb/studies/identify.py)",
        "[nominal]",
    ]
    for f in dataclasses.fields(Nominal):
        value = getattr(res.result, f.name)
        tag = [k for k, name in FIELDS.items() if name == f.name]
        note = f"  # {tag[0]}, identified" if tag and tag[0] not in HELD else ""
        text = ("true" if value else "false") if isinstance(value, bool) else repr(value)
        lines.append(f"{f.name} = {text}{note}")
    if q is not None:
        lines += [
            "",
            "# the active model's process noise by innovation likelihood (noise_fit.py)",
            "[estimator]",
        ] + [f"{k} = {v!r}" for k, v in q["q"].items()]
    return "\n".join(lines) + "\n"
