"""The paper's experiments from the command line: JSON shape, determinism, figures, targets."""

import json
import struct
import subprocess
import sys

import pytest

from smaweb.engine import control, params, wire
from smaweb.engine.params import with_values
from smaweb.engine.plant import SimulatedPlant
from smaweb.studies import experiments, pool

CODES = ("sfc", "fb", "amsfc")
TRACK_FIELDS = (  # issue 2, item 11; issue 9: FB, the compensation's share and the audit
    {"frequency_hz", "load_kg", "reduction_pct", "compensation_pct"}
    | {f"err_{c}_mm" for c in CODES}
    | {f"err_acting_{c}_mm" for c in CODES}
    | {f"{k}_{c}_pct" for k in ("saturation", "gamma_floor", "hold", "acting") for c in CODES}
    | {f"stood_down_{c}_pct" for c in CODES}  # issue 20: the saturation guard
    | {f"above_cutoff_{c}_pct" for c in CODES}  # issue 19: the true wire's temperature
    | {f"t_max_{c}_c" for c in CODES}
    | {f"t_est_low_{c}_k" for c in CODES}
)
TABLE1_FIELDS = {
    "frequency_hz",
    "err_model_mm",
    "err_estm_mm",
    "reduction_pct",
    "horizon_s",
    "err_pred_model_mm",
    "err_pred_active_mm",
    "err_pred_hold_mm",  # issue 20: the naive predictors beside the models
    "err_pred_linear_mm",
}


def smaweb(*args):
    r = subprocess.run(
        [sys.executable, "-m", "smaweb", *args], capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stderr
    return r.stdout


@pytest.fixture(scope="module")
def all_tables(tmp_path_factory):
    out = tmp_path_factory.mktemp("all") / "all.json"
    text = smaweb("experiment", "all", "--json", str(out))
    return text, json.loads(out.read_text())


def test_all_prints_the_three_tables_and_says_what_is_warm_up(all_tables):
    text, data = all_tables
    assert set(data) == {"table1", "table2", "table3"}
    for title in ("Table 1", "Table 2", "Table 3", "first period discarded as warm-up"):
        assert title in text
    assert [r["frequency_hz"] for r in data["table2"]["rows"]] == [0.1, 0.05, 1 / 30]
    assert [r["load_kg"] for r in data["table3"]["rows"]] == [0.1, 0.3, 0.5, 0.8, 1.0]
    for name in ("table2", "table3"):
        for row in data[name]["rows"]:
            assert set(row) == TRACK_FIELDS
    for row in data["table1"]["rows"]:
        assert set(row) == TABLE1_FIELDS
        assert row["horizon_s"] == [0.1, 1.0]  # one error per horizon (docs/design.md)
    for v in data.values():
        assert v["simulated_s"] > 0 and v["wall_s"] > 0


def compensation_failures(data) -> list[str]:
    """Where cancelling f3_hat does not beat FB, the uncompensated active-model SFC."""
    return [
        f"{name} {r['frequency_hz']:.3g} Hz {r['load_kg']} kg: {r['compensation_pct']:.1f} %"
        for name in ("table2", "table3")
        for r in data[name]["rows"]
        if not r["compensation_pct"] > 0.0
    ]


# Where the cancellation lost on the wire of issue 19 before the saturation guard (seed 0): two
# rows saturated most of the time (FB 66 % at 1/10 Hz, where the 6.4 s relaxation cannot follow
# a 5 s fall; 84 % at 0.1 kg, where the reference's lower part is below the cold wire's rest),
# -6.75 % and -6.99 %. With the guard (engine/guard.py) the cancellation stands down there while
# the wire lags the reference: measured +1.37 % and +0.07 %. Issue 20: above 0 at every row.
GUARDED = {(0.1, 0.5), (0.05, 0.1)}  # (frequency Hz, load kg)


def test_default_plant_against_the_papers_tables(all_tables):
    _, data = all_tables
    for row in data["table1"]["rows"]:
        assert 0.3 <= row["err_model_mm"] <= 10.0  # issue 2, item 4: the paper's range
        assert row["reduction_pct"] >= 96.0  # Table 1: more than 96 % at every frequency
        # the active model predicts 0.1 s ahead better than the nominal model (docs/design.md;
        # over 1 s it does not, and the notes say why)
        assert row["err_pred_active_mm"][0] < row["err_pred_model_mm"][0]
    for row in data["table2"]["rows"]:
        assert row["reduction_pct"] >= 58.0  # Table 2: more than 58 % at every frequency
    for row in data["table3"]["rows"]:
        stroke = stroke_mm(row["load_kg"])
        assert all(row[f"err_{c}_mm"] < stroke for c in CODES)  # no error exceeds the stroke
        if row["load_kg"] >= 0.3:
            assert row["reduction_pct"] >= 89.0  # Table 3: more than 89 % at every load
        else:
            # short of the paper's 89 % (measured 73 %) where the reference is partly out of
            # the wire's reach (docs/design.md)
            assert row["reduction_pct"] >= 70.0
    assert compensation_failures(data) == []
    for name in ("table2", "table3"):
        for r in data[name]["rows"]:  # the guard stood down only at the saturated rows
            guarded = (r["frequency_hz"], r["load_kg"]) in GUARDED
            assert (r["stood_down_amsfc_pct"] > 0.0) == guarded, r


def test_the_true_wire_stays_below_the_cutoff_in_every_row(all_tables):
    """Issue 19: every run of Tables 2 and 3 reports the true wire's hottest temperature and
    its share of steps at or above the cut-off (150 degC, the memory-safe limit of
    docs/parameters.md): the share is 0 and the hottest below the limit, for all three."""
    _, data = all_tables
    cut = params.Params().controller.cutoff_c
    for name in ("table2", "table3"):
        for row in data[name]["rows"]:
            for c in CODES:
                assert row[f"above_cutoff_{c}_pct"] == 0.0
                assert params.Params().plant.ambient_c < row[f"t_max_{c}_c"] < cut


def stroke_mm(load_kg: float) -> float:
    """The wire's stroke at the load, cold (rest) to hot (austenite), from wire.py's law."""
    w = wire.build(params.with_values(params.Params(), {"plant.load_kg": load_kg}).plant)
    return 1e3 * (wire.equilibrium(0.0, 0.0, w.T_amb, w) - wire.rest_state(w).d)


def broken_rows(data, f3_gain: float, only=None, guard: bool = True) -> dict:
    """The rows of Tables 2 and 3 with AM-SFC rerun at ``f3_gain`` (only AM-SFC's runs change;
    ``only``: the (frequency, load) conditions to rerun, the others left out; ``guard``: the
    saturation guard on or off)."""
    p, out = with_values(params.Params(), {"controller.saturation_guard": guard}), {}
    for name in ("table2", "table3"):
        runs = [
            r for r in experiments.conditions(name, p, f3_gain) if r.controller == control.AMSFC
        ]
        rows = [dict(row) for row in data[name]["rows"]]
        cond = [(r.p.reference.frequency_hz, r.p.plant.load_kg) for r in runs]
        keep = [i for i, c in enumerate(cond) if only is None or c in only]
        for i, res in zip(keep, pool.run_runs([runs[i] for i in keep], workers=2), strict=True):
            rows[i]["err_amsfc_mm"] = res["err_mm"]
            rows[i]["compensation_pct"] = 100.0 * (1.0 - res["err_mm"] / rows[i]["err_fb_mm"])
        out[name] = {"rows": [rows[i] for i in keep]}
    return out


def test_a_flipped_compensation_fails_the_table_test(all_tables):
    """f3_gain = -1 (the sign of (17) flipped): compensation_failures names every row where the
    guard does not stand the cancellation down (the six unsaturated rows of Tables 2 and 3, all
    above 0 with the right sign); without the guard, the two saturated rows as well."""
    _, data = all_tables
    broken = broken_rows(data, -1.0)
    failing = compensation_failures(broken)
    assert len(failing) >= 6, failing
    unguarded = broken_rows(data, -1.0, only=GUARDED, guard=False)
    assert len(compensation_failures(unguarded)) == 2


def test_a_compensation_switched_off_fails_the_table_test(all_tables):
    """f3_gain = 0 turns AM-SFC into FB bit for bit (control.py: the cancellation and the
    derivatives of (12) are all that differ), so compensation_pct = 0 fails at every row; one
    row is rerun to show it."""
    _, data = all_tables
    broken = broken_rows(data, 0.0, only={(0.05, 1.0)})
    row = broken["table3"]["rows"][0]
    assert row["err_amsfc_mm"] == row["err_fb_mm"] and compensation_failures(broken)


def test_track_takes_its_condition_from_set_and_the_seed_repeats(tmp_path):
    args = [
        "experiment",
        "track",
        "--set",
        "plant.load_kg=0.65",
        "--set",
        "reference.frequency_hz=0.1",
        "--set",
        "experiment.periods=1",
    ]
    a, b, c = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "c.json"
    smaweb(*args, "--seed", "7", "--json", str(a), "--workers", "1")
    smaweb(*args, "--seed", "7", "--json", str(b))
    smaweb(*args, "--seed", "8", "--json", str(c))
    ja, jb, jc = (json.loads(p.read_text())["track"] for p in (a, b, c))
    assert ja["rows"] == jb["rows"]  # same seed: identical results (wall_s is a measurement)
    assert ja["simulated_s"] == jb["simulated_s"] == 3 * 2 * 10.0  # SFC, FB, AM-SFC; 2 periods
    assert ja["rows"] != jc["rows"]  # another seed: other sensor noise
    row = ja["rows"][0]
    assert row["load_kg"] == 0.65 and row["frequency_hz"] == 0.1


def test_nominal_settings_change_only_the_model():
    """--set nominal.* reaches the controller's model and never the plant (issue 9, item 6): the
    batch runs' plant wire is the same, SFC (which sees only the model) runs differently."""
    p0 = params.Params()
    p1 = params.with_values(p0, {"nominal.as_c": 97.0, "nominal.e_martensite_pa": 3e9})
    assert SimulatedPlant(p1).wire == SimulatedPlant(p0).wire
    runs = [
        experiments.TrackingRun(params.with_values(p, {"experiment.periods": 1}), control.SFC)
        for p in (p0, p1)
    ]
    a, b = (r.run()["err_mm"] for r in runs)
    assert a != b


def test_plot_writes_the_figures(tmp_path):
    smaweb(
        "experiment",
        "track",
        "--set",
        "experiment.periods=1",
        "--set",
        "reference.frequency_hz=0.1",
        "--plot",
        str(tmp_path),
    )
    png = (tmp_path / "track.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"  # the PNG signature (RFC 2083)
    # its pHYs chunk: pixels per metre, 300 dpi / 0.0254 m = 11811 (RFC 2083, 4.2.4.2)
    at = png.index(b"pHYs") + 4
    assert struct.unpack(">II", png[at : at + 8]) == (11811, 11811)
    assert (tmp_path / "track.svg").read_bytes().startswith(b"<?xml")
    assert (tmp_path / "track.pdf").read_bytes()[:5] == b"%PDF-"
