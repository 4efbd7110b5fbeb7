"""The parameter sections: one frozen dataclass per section, each field with its default, unit,
allowed range and meaning (``key``). ``params.py`` loads and checks them; the sources of the
defaults are in ``docs/parameters.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

G = 9.80665  # standard gravity, m/s^2 (ISO 80000-3)


def key(default, unit: str, lo=None, hi=None, doc: str = "", *, lo_open=False, choices=None):
    """A parameter field with its unit, its allowed range [lo, hi] (or (lo, hi]) and a doc line."""
    meta = {"unit": unit, "lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices, "doc": doc}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Nominal:
    """The controller's nominal model: the paper's identified values (Sec. IV-A) and the wire."""

    as_c: float = key(93.6017, "degC", -50, 300, "austenite start temperature As (identified)")
    af_c: float = key(104.925, "degC", -50, 300, "austenite finish temperature Af (identified)")
    ms_c: float = key(64.1011, "degC", -50, 300, "martensite start temperature Ms (identified)")
    mf_c: float = key(56.1428, "degC", -50, 300, "martensite finish temperature Mf (identified)")
    hc_w_m2k: float = key(
        82.12, "W/(m^2 K)", 0, 1e4, "convection coefficient hc (held)", lo_open=True
    )
    cp_j_kgk: float = key(
        1119.79, "J/(kg K)", 0, 1e5, "specific heat cp (identified)", lo_open=True
    )
    c_ns_m: float = key(434.827, "N s/m", 0, 1e5, "damping c (identified)", lo_open=True)
    inertia_kg: float = key(0.5, "kg", 0, 100, "inertia I = J/r^2 + M_L (identified)", lo_open=True)
    load_kg: float = key(0.5, "kg", 0, 100, "load M_L the model assumes", lo_open=True)
    ambient_c: float = key(25.0, "degC", -40, 80, "ambient temperature the model assumes")
    wire_diameter_m: float = key(0.25e-3, "m", 0, 0.01, "wire diameter", lo_open=True)
    wire_length_m: float = key(0.34, "m", 0, 10, "wire length in martensite l_wire", lo_open=True)
    density_kg_m3: float = key(6450.0, "kg/m^3", 0, 1e5, "NiTi density", lo_open=True)
    resistance_ohm_m: float = key(
        20.37, "ohm/m", 0, 1e4, "resistance per length R (held)", lo_open=True
    )
    strain_max: float = key(
        0.0441034, "1", 0, 0.2, "Delta = strain_max l_wire (identified)", lo_open=True
    )
    e_austenite_pa: float = key(75e9, "Pa", 0, 1e12, "austenite Young's modulus E_A", lo_open=True)
    e_martensite_pa: float = key(
        2.02447e9, "Pa", 0, 1e12, "effective martensite modulus E_M (identified)", lo_open=True
    )
    stress_aware: bool = key(
        False, "bool", doc="the bands and the stroke move with load_kg (sma.at_load)"
    )
    follow_plant_load: bool = key(
        True, "bool", doc="on the simulated plant, a stress-aware model is told its load"
    )
    stress_ref_kg: float = key(
        0.5, "kg", 0, 100, "load at which As .. Mf and E_M were identified", lo_open=True
    )
    clausius_a_mpa_per_c: float = key(
        12.3033,
        "MPa/degC",
        0,
        1000,
        "Clausius-Clapeyron slope C_A of As, Af (identified)",
        lo_open=True,
    )
    clausius_m_mpa_per_c: float = key(
        8.75544,
        "MPa/degC",
        0,
        1000,
        "Clausius-Clapeyron slope C_M of Ms, Mf (identified)",
        lo_open=True,
    )
    detwin_mpa: float = key(
        26.7582,
        "MPa",
        0,
        1000,
        "stress scale of the stroke's detwinned share (identified)",
        lo_open=True,
    )


@dataclass(frozen=True)
class Plant:
    """The simulated wire (``engine/wire.py``: a physical constitutive law), its load and sensor.

    Independent of ``Nominal``: the controller's model is identified from this wire, never
    copied from it. Sources of every value: ``docs/parameters.md``.
    """

    load_kg: float = key(0.5, "kg", 0, 2.0, "hanging load M_L", lo_open=True)
    ambient_c: float = key(25.0, "degC", -40, 80, "true ambient temperature")
    wire_length_m: float = key(0.34, "m", 0, 10, "free length l0 of the wire", lo_open=True)
    wire_diameter_m: float = key(0.25e-3, "m", 0, 0.01, "wire diameter", lo_open=True)
    density_kg_m3: float = key(6450.0, "kg/m^3", 0, 1e5, "NiTi density", lo_open=True)
    cp_j_kgk: float = key(837.0, "J/(kg K)", 0, 1e5, "specific heat of NiTi", lo_open=True)
    resistivity_m_uohm_cm: float = key(
        80.0, "micro-ohm cm", 0, 1e4, "electrical resistivity, martensite", lo_open=True
    )
    resistivity_a_uohm_cm: float = key(
        100.0, "micro-ohm cm", 0, 1e4, "electrical resistivity, austenite", lo_open=True
    )
    phase_resistance: bool = key(True, "bool", doc="resistivity depends on the phase")
    convection_scale: float = key(
        1.0, "1", 0, 100, "multiplies natural convection's h (1: still air)", lo_open=True
    )
    radiation: bool = key(True, "bool", doc="thermal radiation to the surroundings")
    emissivity: float = key(0.4, "1", 0, 1, "total emissivity of the wire's surface")
    latent_heat: bool = key(True, "bool", doc="latent heat of the transformation")
    latent_heat_k: float = key(28.9, "K", 0, 200, "latent heat over specific heat, L / cp")
    as_c: float = key(70.0, "degC", -50, 300, "austenite start at stress_ref_mpa")
    af_c: float = key(84.5, "degC", -50, 300, "austenite finish at stress_ref_mpa")
    ms_c: float = key(53.9, "degC", -50, 300, "martensite start at stress_ref_mpa")
    mf_c: float = key(44.5, "degC", -50, 300, "martensite finish at stress_ref_mpa")
    stress_shift: bool = key(True, "bool", doc="stress-dependent transformation temperatures")
    clausius_mpa_per_c: float = key(
        8.0, "MPa/degC", 0, 100, "Clausius-Clapeyron slope C_M of Ms, Mf", lo_open=True
    )
    clausius_a_mpa_per_c: float = key(
        13.8, "MPa/degC", 0, 100, "Clausius-Clapeyron slope C_A of As, Af", lo_open=True
    )
    stress_ref_mpa: float = key(0.0, "MPa", 0, 1000, "stress at which as_c .. mf_c hold")
    e_austenite_pa: float = key(75e9, "Pa", 0, 1e12, "austenite Young's modulus E_A", lo_open=True)
    e_martensite_pa: float = key(
        28e9, "Pa", 0, 1e12, "martensite Young's modulus E_M", lo_open=True
    )
    strain_l: float = key(0.045, "1", 0, 0.1, "maximum transformation strain eps_L", lo_open=True)
    detwin_mpa: float = key(
        23.4, "MPa", 0, 1000, "stress scale of the detwinned share 1 - exp(-sigma/s)", lo_open=True
    )
    thermal_expansion: bool = key(True, "bool", doc="thermal expansion of the wire")
    expansion_a_per_k: float = key(11.0e-6, "1/K", 0, 1e-3, "thermal expansion, austenite")
    expansion_m_per_k: float = key(6.6e-6, "1/K", 0, 1e-3, "thermal expansion, martensite")
    damping_ns_m: float = key(100.02, "N s/m", 0, 1e5, "damping c of the load", lo_open=True)
    pulley_inertia_kg: float = key(0.0, "kg", 0, 100, "pulley inertia J/r^2")
    quantise: bool = key(True, "bool", doc="absolute encoder quantisation")
    encoder_bits: int = key(12, "bit", 4, 24, "absolute encoder resolution per turn")
    pulley_radius_m: float = key(0.01, "m", 0, 1, "encoder pulley radius", lo_open=True)
    noise: bool = key(True, "bool", doc="additive position noise")
    noise_mm: float = key(0.005, "mm", 0, 10, "position noise standard deviation")
    substeps: int = key(2, "1", 1, 1000, "integration sub-steps per sample")


@dataclass(frozen=True)
class Estimator:
    """The extended-state Kalman filter (12)-(13)."""

    measurement: str = key(
        "position",
        "",
        choices=("full", "position"),
        doc="Y = (x2, x3, x3') by differences, or the position alone",
    )
    steady_state: bool = key(False, "bool", doc="constant gain from the DARE instead of filterpy")
    q_z: float = key(1e-7, "SI/step", 0, 1e3, "process noise std on z3 per step", lo_open=True)
    q_f1: float = key(0.0, "m/s/step", 0, 1e3, "random-walk std of f1 per step")
    q_f2: float = key(7.476e-4, "m/s^2/step", 0, 1e3, "random-walk std of f2 per step")
    q_f3: float = key(
        0.008751, "m/s^3/step", 0, 1e3, "random-walk std of f3 per step", lo_open=True
    )
    q_scale: float = key(1.0, "1", 1e-6, 1e6, "multiplies Q")
    r_scale: float = key(1.0, "1", 1e-6, 1e6, "multiplies R")


@dataclass(frozen=True)
class Controller:
    """SFC (14)-(15) and AM-SFC (16)-(17), saturation and safety."""

    k1: float = key(8000.0, "1/s^3", 0, 1e9, "state-feedback gain on position", lo_open=True)
    k2: float = key(500.0, "1/s^2", 0, 1e9, "state-feedback gain on velocity", lo_open=True)
    k3: float = key(160.0, "1/s", 0, 1e9, "state-feedback gain on acceleration", lo_open=True)
    u_max: float = key(0.36, "A^2", 0, 4.0, "current cap as u = i^2 (0.6 A)", lo_open=True)
    compensation: bool = key(True, "bool", doc="cancel the estimated f3 (AM-SFC (17))")
    feedback: str = key(
        "active",
        "",
        choices=("nominal", "active"),
        doc="feedback states of (14)/(16): the nominal model's (SFC) or the active model's",
    )
    feedforward: bool = key(False, "bool", doc="add the reference's third derivative to v")
    phase_from: str = key(
        "position",
        "",
        choices=("position", "temperature"),
        doc="AM-SFC's xi: from the estimated position or the model temperature",
    )
    gamma_min: float = key(5.7, "m/(s^3 A^2)", 0, 1e6, "floor on gamma", lo_open=True)
    cutoff_c: float = key(150.0, "degC", 0, 400, "model-temperature cut-off (u = 0 above)")
    bumpless_s: float = key(0.3, "s", 0, 10, "time constant of the switch-over transfer")
    # the saturation guard (engine/guard.py, docs/design.md)
    saturation_guard: bool = key(
        True, "bool", doc="AM-SFC stands its cancellation down while the current is saturated"
    )
    guard_off_pct: float = key(
        65.0, "%", 0, 100, "the cancellation stands down above this saturated share of a period"
    )
    guard_on_pct: float = key(
        50.0, "%", 0, 100, "and comes back below this share (at most guard_off_pct)"
    )
    guard_lag_deg: float = key(
        45.0, "deg", -180, 180, "and only while the position trails r by more than this"
    )
    guard_lag_on_deg: float = key(
        30.0, "deg", -180, 180, "it comes back below this lag too (at most guard_lag_deg)"
    )
    # iterative learning of the reference (engine/learning.py, docs/design.md)
    learn: bool = key(False, "bool", doc="learn a correction of the reference over its periods")
    learn_gain: float = key(0.5, "1", 0, 2, "share of a period's error added to the correction")
    learn_lead_s: float = key(1.0, "s", 0, 10, "the error learned this much ahead of its slot")
    learn_smooth_s: float = key(1.0, "s", 0, 10, "moving average over the correction's period")
    learn_leak: float = key(0.99, "1", 0, 1, "share of the correction kept each period")
    learn_max_mm: float = key(3.0, "mm", 0, 50, "limit on the correction")


@dataclass(frozen=True)
class Reference:
    """The reference trajectory (22) and its alternatives."""

    waveform: str = key("sine", "", choices=("sine", "square", "triangle"), doc="shape")
    frequency_hz: float = key(0.05, "Hz", 0, 10, "reference frequency f", lo_open=True)
    amplitude_mm: float = key(4.0, "mm", 0, 50, "amplitude")
    offset_mm: float = key(6.0, "mm", -50, 50, "offset (mean)")


@dataclass(frozen=True)
class Loop:
    """Sampling and scheduling."""

    # 1 ms floor: an Engine tick costs a median 0.3-0.5 ms and a sleep wakes 0.1 ms late
    # (bench/engine.py, docs/parameters.md); below it no period holds a step and its wake-up
    ts_s: float = key(0.005, "s", 0.001, 1.0, "sample time Ts (1 ms or more)")
    speed: float = key(1.0, "x real time", 0.25, 10, "simulation speed in the live loop")
    seed: int = key(0, "1", 0, 2**31 - 1, "random seed of the sensor noise")
    # real time (smaweb/host/realtime.py, docs/realtime.md): asked for at the engine thread's start;
    # refused (no CAP_SYS_NICE / rtprio limit) the loop runs with normal scheduling and says so
    rt_priority: int = key(50, "1", 0, 99, "SCHED_FIFO priority of the engine thread (0: normal)")
    rt_others: int = key(
        10, "1", 0, 98, "serve, run: SCHED_FIFO priority of their other threads (0: normal)"
    )
    cpu: int = key(-1, "1", -1, 1023, "CPU the engine thread is pinned to (-1: any)")
    # the live engine's twin (engine/twin.py): doubles a step's work (bench/engine.py)
    twin: bool = key(True, "bool", doc="live: the plant's twin under the other controller")


@dataclass(frozen=True)
class OpenLoop:
    """Table 1: the open-loop sine current."""

    current_min_a: float = key(0.25, "A", 0, 2, "lowest current of the sine")
    current_max_a: float = key(0.55, "A", 0, 2, "highest current of the sine", lo_open=True)


@dataclass(frozen=True)
class Experiment:
    """Length of the batch experiments."""

    periods: int = key(3, "1", 1, 100, "reference periods measured after the warm-up")
    warmup_periods: int = key(1, "1", 1, 100, "reference periods run before the measured ones")


@dataclass(frozen=True)
class Bound:
    """The physical bound on tracking (``studies/bound.py``, ``smaweb bound``)."""

    block_s: float = key(
        0.1, "s", 0, 10, "u is piecewise constant on blocks this long", lo_open=True
    )
    lookahead_s: float = key(
        1.0, "s", 0, 60, "receding horizon of the first greedy start", lo_open=True
    )
    starts: int = key(1, "1", 0, 10, "greedy starts, lookahead 1, 2, ... times lookahead_s")
    plan: bool = key(True, "bool", doc="greedy starts cross each hysteresis gap ahead of a turn")
    lead_s: float = key(
        0.0,
        "s",
        0,
        60,
        "how far ahead (0: as long as the reference takes to move by the gap's thermal stroke)",
    )
    from_amsfc: bool = key(True, "bool", doc="also start from AM-SFC's own u on the condition")
    levels: int = key(9, "1", 2, 100, "levels of u in [0, u_max] the greedy start chooses from")
    iterations: int = key(100, "1", 1, 100000, "L-BFGS-B iterations per smoothing stage")


@dataclass(frozen=True)
class Excite:
    """The identification input of Fig. 4 (Sec. IV-A): a 1/800 Hz triangle current for the
    static parameters, then sines at 1/100, 1/50, 1/20 and 1/10 Hz for the dynamic ones.
    A duration of 0 leaves a band out."""

    triangle_period_s: float = key(800.0, "s", 0, 1e5, "triangle period (1/800 Hz)", lo_open=True)
    triangle_periods: int = key(1, "1", 1, 100, "triangle periods played")
    triangle_min_a: float = key(0.0, "A", 0, 2, "lowest current of the triangle")
    triangle_max_a: float = key(0.6, "A", 0, 2, "highest current (the cap)")
    sine_min_a: float = key(0.0, "A", 0, 2, "lowest current of the sines (cools to martensite)")
    sine_max_a: float = key(0.55, "A", 0, 2, "highest current of the sines", lo_open=True)
    sine1_hz: float = key(0.01, "Hz", 0, 10, "first sine frequency (1/100 Hz)", lo_open=True)
    sine1_s: float = key(200.0, "s", 0, 1e5, "duration of the first sine")
    sine2_hz: float = key(0.02, "Hz", 0, 10, "second sine frequency (1/50 Hz)", lo_open=True)
    sine2_s: float = key(200.0, "s", 0, 1e5, "duration of the second sine")
    sine3_hz: float = key(0.05, "Hz", 0, 10, "third sine frequency (1/20 Hz)", lo_open=True)
    sine3_s: float = key(100.0, "s", 0, 1e5, "duration of the third sine")
    sine4_hz: float = key(0.1, "Hz", 0, 10, "fourth sine frequency (1/10 Hz)", lo_open=True)
    sine4_s: float = key(100.0, "s", 0, 1e5, "duration of the fourth sine")


@dataclass(frozen=True)
class Params:
    nominal: Nominal = field(default_factory=Nominal)
    plant: Plant = field(default_factory=Plant)
    estimator: Estimator = field(default_factory=Estimator)
    controller: Controller = field(default_factory=Controller)
    reference: Reference = field(default_factory=Reference)
    loop: Loop = field(default_factory=Loop)
    openloop: OpenLoop = field(default_factory=OpenLoop)
    experiment: Experiment = field(default_factory=Experiment)
    excite: Excite = field(default_factory=Excite)
    bound: Bound = field(default_factory=Bound)
