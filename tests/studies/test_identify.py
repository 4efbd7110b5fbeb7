"""Excitation (Fig. 4) and two-phase identification by (18): issue 5, item 3.

The recordings are simulated with ``--plant nominal`` (the nominal model is the plant, no
mismatch) from known parameters, with the default sensor noise (12-bit encoder quantisation and
5 um noise, ``params.Plant``).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from smaweb.__main__ import main
from smaweb.cli import config
from smaweb.engine import params, sma
from smaweb.recording.format import RecordingError
from smaweb.recording.reader import read_excitation as read_recording
from smaweb.studies import excitation as excite
from smaweb.studies import identify, modelsim

# The known parameters of the simulated wire: each fitted one 2-10 % away from the start values
# (params.Nominal's defaults, the identification of the plant wire), both signs; E_A and I are
# held (identify.HELD) at the defaults, which are the truth here.
TRUTH = {
    "As": 90.0,
    "Af": 109.0,
    "Ms": 61.0,
    "Mf": 58.5,
    "hc": 86.0,
    "E_M": 2.15e9,
    "Delta": 0.043,
    "cp": 1200.0,
    "c": 400.0,
}
TOL = 0.03  # the target: each parameter within 3 %
# Fig. 4's input at half length (700 s: a 1/400 Hz triangle, then 100, 100, 60, 40 s of the
# sines), to keep the suite's time: the method, not the shipped values, is under test here
SHORT = [
    a
    for kv in ("triangle_period_s=400", "sine1_s=100", "sine2_s=100", "sine3_s=60", "sine4_s=40")
    for a in ("--set", f"excite.{kv}")
]
ERR_TOL = 1.10  # the target: validation Err_model within 10 % of the true model's


def sets(values: dict[str, float]) -> list[str]:
    out = []
    for k, v in values.items():
        out += ["--set", f"nominal.{identify.FIELDS[k]}={v}"]
    return out


def true_params() -> params.Params:
    return params.load(None, [a for a in sets(TRUTH) if a != "--set"])


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    d = tmp_path_factory.mktemp("identify")
    fit, val = d / "fit.csv", d / "validation.csv"
    for path, seed in ((fit, 1), (val, 2)):  # the validation run has fresh noise (seed)
        argv = ["excite", "--plant", "nominal", "--out", str(path), "--seed", str(seed)] + SHORT
        assert main(argv + sets(TRUTH)) == 0
    return d, fit, val


def run_identify(d, fit, name: str, start: list[str]):
    j, t = d / f"{name}.json", d / f"{name}.toml"
    argv = ["identify", str(fit), "--json", str(j), "--toml", str(t), "--no-q"]
    assert main(argv + start) == 0
    return json.loads(j.read_text()), config.load(t)


@pytest.fixture(scope="module")
def known_hc(recordings):
    """Start from the defaults, except the held hc, which is given its true value."""
    d, fit, _ = recordings
    return run_identify(d, fit, "known_hc", sets({"hc": TRUTH["hc"]}))


@pytest.fixture(scope="module")
def paper_hc(recordings):
    """Start from the defaults for all eight, hc included (82.12 vs the true 86)."""
    d, fit, _ = recordings
    return run_identify(d, fit, "paper_hc", [])


def validation_err(rec, n: params.Nominal) -> dict[str, float]:
    p = params.Params()
    d = identify.simulate(n, rec.u, rec.ts, p.plant.substeps)
    return identify.err_model(rec, d, identify.band_labels(rec, p))


def test_recovers_every_parameter_within_3_percent_given_hc(known_hc):
    out, _ = known_hc
    for k, v in TRUTH.items():
        assert out[k]["value"] == pytest.approx(v, rel=TOL), k
        if k not in identify.HELD:  # the 95 % interval is finite and holds the value
            assert out[k]["ci_low"] <= out[k]["value"] <= out[k]["ci_high"]
    for k in identify.HELD:
        assert out[k]["held"] and out[k]["ci_low"] is None


def test_validation_err_model_within_10_percent_of_true_model(recordings, known_hc, paper_hc):
    _, _, val = recordings
    rec = read_recording(val)
    err_true = validation_err(rec, true_params().nominal)
    for _, p_fit in (known_hc, paper_hc):
        err_fit = validation_err(rec, p_fit.nominal)
        for band, e in err_true.items():
            assert err_fit[band] <= ERR_TOL * e, band


# Phase 3's known values: each 6-9 % away from its start (params.Nominal's defaults), both signs.
STRESS_TRUTH = {"C_A": 11.5, "C_M": 9.4, "sigma_d": 24.5}
OTHER_LOADS = (0.2, 0.9)  # kg: one on each side of the reference load, 0.5 kg


@pytest.fixture(scope="module")
def at_other_loads(recordings):
    """Recordings of the same known model under two other loads, and phase 3 on them."""
    d, fit, _ = recordings
    others = []
    for m in OTHER_LOADS:
        path = d / f"load-{m:g}.csv"
        argv = ["excite", "--plant", "nominal", "--out", str(path), "--seed", "3"] + SHORT
        load = ["--set", f"nominal.load_kg={m}", "--set", "nominal.stress_aware=true"]
        assert main(argv + sets(TRUTH | STRESS_TRUTH) + load) == 0
        others += ["--other-load", f"{m:g}={path}"]
    return run_identify(d, fit, "other_loads", sets({"hc": TRUTH["hc"]}) + others)


def test_phase_3_refuses_recordings_that_show_no_load(recordings, capsys):
    """The same stress-blind model recorded "at another load" (its bands do not move): the
    slope the fit wants goes towards infinity, and identify says so instead of writing it."""
    d, fit, _ = recordings
    path = d / "blind-0.9.csv"
    argv = ["excite", "--plant", "nominal", "--out", str(path), "--seed", "4"] + SHORT
    assert main(argv + sets(TRUTH) + ["--set", "nominal.load_kg=0.9"]) == 0
    argv = ["identify", str(fit), "--no-q", "--other-load", f"0.9={path}"]
    assert main(argv + sets({"hc": TRUTH["hc"]})) == 2
    assert "do not show the model's bands or stroke moving with the load" in capsys.readouterr().err


def test_phase_3_recovers_the_stress_terms_from_two_other_loads(at_other_loads):
    """C_A, C_M and sigma_d (``sma.at_load``) within 3 % from triangles at 0.2 and 0.9 kg; the
    model told those loads then predicts them better with the stress terms than without."""
    out, p_fit = at_other_loads
    for k, v in STRESS_TRUTH.items():
        assert out[k]["value"] == pytest.approx(v, rel=TOL), k
        assert out[k]["ci_low"] <= out[k]["value"] <= out[k]["ci_high"]
    for k, v in TRUTH.items():  # phases 1 and 2 at the reference load, as without phase 3
        assert out[k]["value"] == pytest.approx(v, rel=TOL), k
    assert p_fit.nominal.stress_aware and p_fit.nominal.stress_ref_kg == 0.5
    for m in OTHER_LOADS:
        for band, e in out["Err_model_at_loads"][f"{m:g} kg"].items():
            assert e["aware_m"] < e["blind_m"], (m, band)


def test_json_and_toml_outputs(known_hc):
    out, p_fit = known_hc  # params.load accepted the TOML: it is a valid --config
    assert set(identify.FIELDS) <= set(out)
    assert set(out["Err_model"]) == {"1/400 Hz", "1/100 Hz", "1/50 Hz", "1/20 Hz", "1/10 Hz"}
    for k, name in identify.FIELDS.items():
        assert getattr(p_fit.nominal, name) == pytest.approx(out[k]["value"], rel=1e-12)


def test_wrong_hc_gives_the_equivalent_model_of_the_temperature_scale_family(paper_hc):
    """With hc started at the default 82.12 (true 86), the fit lands on the member of the
    family ``identify.rescaled`` with k = 82.12 / 86: the temperatures are then 2-3 % off and
    cp 4.5 % off, which no fit of position can tell from the truth (next test)."""
    out, _ = paper_hc
    k = out["hc"]["value"] / TRUTH["hc"]
    n_true = true_params().nominal
    member = identify.rescaled(n_true, k)
    for name, field in identify.FIELDS.items():
        assert out[name]["value"] == pytest.approx(getattr(member, field), rel=TOL), name
    for k in ("c", "E_M", "Delta"):  # the mechanics need no temperature scale
        assert out[k]["value"] == pytest.approx(TRUTH[k], rel=TOL), k
    w = out["joint"]["weakest_direction"]  # the joint Jacobian finds the same direction:
    assert w["hc"] == pytest.approx(w["cp"], abs=0.02)  # hc and cp move together
    assert all(w[t] < 0 for t in ("As", "Af", "Ms", "Mf"))  # temperatures towards ambient
    # ... and it moves the position far less than the noise (1e-9 m vs 6.6e-6 m, measured)
    assert out["joint"]["weakest_rms_m_per_pct"] < 1e-3 * out["joint"]["noise_rms_m"]


def test_temperature_scale_symmetry_is_exact():
    """hc, cp times k and T - T_amb over k: the same position to rounding (1e-12 of 70 mm)."""
    p = params.Params()
    t, i, _, _ = excite.signal(p.excite, p.loop.ts_s)
    u = i * i
    d0 = identify.simulate(p.nominal, u, p.loop.ts_s, 5)
    d1 = identify.simulate(identify.rescaled(p.nominal, 1.08), u, p.loop.ts_s, 5)
    assert np.max(np.abs(d1 - d0)) < 1e-9  # m; the encoder step is 15 um


def test_vectorised_model_matches_the_plant_step():
    """modelsim.positions against sma.advance on the nominal wire, branch switches included."""
    p = params.with_values(params.Params(), {"nominal.c_ns_m": 30.0})  # under-damped too
    w = sma.nominal_wire(p.nominal)
    ts, n_sub = p.loop.ts_s, p.plant.substeps
    t = np.arange(8000) * ts
    i = np.clip(0.16 + 0.16 * np.sin(2 * np.pi * t / 8.0), 0.0, 0.32)
    u = i * i
    s, ref = sma.rest_state(w), np.empty(t.size)
    for k in range(t.size):
        ref[k] = s.d
        s = sma.advance(s, float(u[k]), ts, w, n_sub)
    assert np.max(np.abs(modelsim.positions(u, w, ts, n_sub) - ref)) < 1e-12  # m, rounding


def test_signal_is_fig4():
    e = params.Excite()
    t, i, band, phase = excite.signal(e, 0.005)
    assert t[-1] + 0.005 == pytest.approx(800 + 200 + 200 + 100 + 100)  # s, the default keys
    assert i[t == 400.0][0] == pytest.approx(e.triangle_max_a)  # triangle top at half period
    assert list(dict.fromkeys(band.tolist())) == [1 / 800, 0.01, 0.02, 0.05, 0.1]  # Fig. 4
    assert set(phase[t < 800]) == {1} and set(phase[t >= 800]) == {2}
    assert i.min() >= 0 and i.max() <= 0.6  # within the 0.6 A cap (controller.u_max)


def test_sidecar_is_complete(recordings):
    _, fit, _ = recordings
    meta = json.loads(fit.with_suffix(".json").read_text())
    assert meta["seed"] == 1 and meta["samples"] == 140000  # SHORT: 700 s at 5 ms
    assert {"version", "start_time", "params", "columns"} <= set(meta)
    assert meta["params"]["nominal"]["as_c"] == TRUTH["As"]


def test_malformed_recording_names_the_line(recordings, tmp_path, capsys):
    _, fit, _ = recordings
    lines = fit.read_text().splitlines()[:50]
    bad = tmp_path / "truncated.csv"
    bad.write_text("\n".join(lines[:40] + [lines[40][:12]]) + "\n")  # cut inside line 41
    with pytest.raises(RecordingError, match="line 41"):
        read_recording(bad)
    fields = lines[20].split(",")
    fields[lines[0].split(",").index("position_m")] = "1.2.3"
    bad.write_text("\n".join(lines[:20] + [",".join(fields)]) + "\n")
    with pytest.raises(RecordingError, match="line 21.*not a number"):
        read_recording(bad)
    assert main(["identify", str(bad)]) == 2
    assert "line 21" in capsys.readouterr().err


def test_excite_checks_its_keys(tmp_path):
    with pytest.raises(params.ParamError, match="excite.sine_min_a"):
        excite.check(params.load(None, ["excite.sine_min_a=0.56"]))  # above sine_max_a, 0.55
    p = params.load(
        None, ["excite.triangle_max_a=0.5", "controller.u_max=0.2", "openloop.current_max_a=0.4"]
    )
    with pytest.raises(params.ParamError, match="current cap"):
        excite.check(p)
    assert dataclasses.asdict(params.Params())["excite"]["triangle_period_s"] == 800.0


def test_the_shipped_nominal_model_is_the_documented_identification(tmp_path):
    """params.Nominal and the estimator's q are the output of the command in docs/parameters.md:
    ``smaweb excite --out wire.csv``, the same at Table 3's other loads (``--set
    plant.load_kg=M``), then ``smaweb identify wire.csv --start paper --toml ... --other-load
    M=wire-M.csv ...`` on the default plant (seed 0). The defaults are that output rounded to 6
    significant digits (q_f3 to 4); Levenberg-Marquardt stops at 1e-7 and Nelder-Mead at 0.05
    decades, on recordings that the seed makes the same on every run."""
    rec, out = tmp_path / "wire.csv", tmp_path / "nominal.toml"
    assert main(["excite", "--out", str(rec)]) == 0
    others = []
    for m in (0.1, 0.3, 0.8, 1.0):  # Table 3's loads besides the reference
        path = tmp_path / f"wire-{m:g}.csv"
        assert main(["excite", "--out", str(path), "--set", f"plant.load_kg={m}"]) == 0
        others += ["--other-load", f"{m:g}={path}"]
    assert main(["identify", str(rec), "--start", "paper", "--toml", str(out)] + others) == 0
    got, shipped = config.load(out), params.Params()
    for k, name in identify.FIELDS.items():
        assert getattr(got.nominal, name) == pytest.approx(
            getattr(shipped.nominal, name), rel=1e-5
        ), k
    # the identification switches the stress terms on; the shipped model has them off by
    # default (docs/design.md, "A nominal model that knows the load", says why)
    assert got.nominal.stress_aware and not shipped.nominal.stress_aware
    assert got.nominal.stress_ref_kg == shipped.nominal.stress_ref_kg == 0.5
    assert got.estimator.q_f3 == pytest.approx(shipped.estimator.q_f3, rel=1e-3)
