"""Issue 3, "What it must show": the dashboard in a real headless Chromium on the real server.

Simulation time (the ``t = ... s`` readout) is what the waits count in, so a slow machine makes
the tests slower, not flaky. Tests share one server and one page and restore what they change.
The test order matters only for speed: the first ones let the start-up transient pass.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

pytestmark = pytest.mark.browser

# The README's picture. A test run writes its screenshot to the test's temporary folder, so
# `make test` leaves the working tree clean; SMAWEB_UPDATE_DOCS=1 writes the README's copy.
DOCS_SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "dashboard.png"
TRACKING_TITLES = (
    "Position (mm)",
    "Tracking error y - r (mm)",
    "Current i (A), saturated shaded",
    "Temperature (°C)",
)


def drawn_charts(dash) -> dict[str, int]:
    """The charts that draw data (points, and a series that is not flat): their point counts.
    A gap is null (NaN on the server): the learned reference is all gap while learning is off."""
    drawn = {}
    for title, data in dash.charts():
        finite = [[v for v in y if v is not None] for y in data[1:]]
        ys = [y for y in finite if len(y) > 2 and max(y) > min(y)]
        if len(data[0]) > 2 and ys:
            drawn[title] = len(data[0])
    return drawn


def test_page_loads_and_four_charts_draw(dash):
    # the four charts of the Tracking tab; the current's is flat while the wire heats at the
    # clamp from the start, so each chart is waited for until it draws
    drawn = dash.wait_until(
        lambda: (c := drawn_charts(dash)) and set(TRACKING_TITLES) <= set(c) and c,
        "the four charts to draw",
    )
    # decimated before sending: at most 2 x 150 points per series (panels/charts.BUCKETS)
    assert max(drawn.values()) <= 300


def test_switching_among_sfc_fb_and_am_sfc(dash):
    """The two controls give the three controllers of control.py; the readouts show the live
    one's Err_track (21) and its partner's in the twin over whole periods. Table 2 at 1/20 Hz,
    0.5 kg (README, smaweb experiment table2 over three periods): AM-SFC 0.114, FB 0.244 mm,
    paper SFC, on the nominal model's states alone, 3.59 mm, so SFC far above both."""
    dash.select("Speed", "x5")

    def shown(live: str, twin: str, whole: bool = True):
        return dash.wait_until(
            lambda: (
                (r := dash.readouts())
                and r.controller == live
                and r.twin == twin
                and (not whole or not r.partial)
                and r
            ),
            f"{live} live, {twin} in the twin",
        )

    try:
        am = shown("AM-SFC", "FB")
        assert am.err_mm < am.twin_err_mm, am
        dash.click_checkbox("Compensation (AM-SFC)")
        fb = shown("FB", "AM-SFC")  # at once: both go on across the switch
        dash.select("Feedback states", "nominal")
        sfc = shown("SFC", "AM-SFC")  # two whole periods of SFC
        assert sfc.err_mm > fb.err_mm and sfc.err_mm > sfc.twin_err_mm, (fb, sfc)
        # Compensation needs the active model's states: checking it selects them
        dash.click_checkbox("Compensation (AM-SFC)")
        shown("AM-SFC", "FB", whole=False)
        dash.wait_until(lambda: dash.selected("Feedback states") == "active", "active states")
        # and choosing the nominal model's unchecks it
        dash.select("Feedback states", "nominal")
        dash.wait_until(lambda: not dash.checked("Compensation (AM-SFC)"), "Compensation off")
    finally:
        if not dash.checked("Compensation (AM-SFC)"):
            dash.click_checkbox("Compensation (AM-SFC)")
        dash.wait_until(lambda: (r := dash.readouts()) and r.controller == "AM-SFC", "AM-SFC")
        dash.select("Speed", "x1")


MARK_CLICK_JS = """(title) => {
  const btn = [...document.querySelectorAll('button')].find(b => b.textContent.trim() === 'STOP');
  btn.addEventListener('pointerdown', () => {
    const u = Object.values(window.__viserTestpoints.uplots)
      .find(v => v.chart.root.querySelector('.u-title').textContent === title);
    window.__smawebClickT = u.chart.data[0][u.chart.data[0].length - 1];
  }, {capture: true, once: true});
}"""


def _current_after(data, t_from: float) -> list[float]:
    t, i = data[0], data[1]
    return [v for x, v in zip(t, i, strict=True) if x >= t_from]


def test_stop_drops_current_to_zero(dash):
    dash.select("Plot window", "10 s")  # 67 ms buckets (10 s / 150, panels/charts.BUCKETS)
    # 0.01 A: clearly heating (the cap is 0.4 A; at u = 0 the readout shows 0.000 A)
    dash.wait_until(lambda: (r := dash.readouts()) and r.i_a > 0.01, "the wire to be heated")
    # the newest sample time the page shows when the click lands (x1: simulation = real time)
    dash.page.evaluate(MARK_CLICK_JS, "Current i (A), saturated shaded")
    dash.click("STOP")
    t_click = dash.page.evaluate("window.__smawebClickT")
    try:
        dash.wait_sim(1.0)
        data = dash.chart("Current i (A), saturated shaded")
        before = [v for x, v in zip(data[0], data[1], strict=True) if t_click - 1 <= x < t_click]
        assert max(before) > 0.01  # it was heating, so the drop is real
        # min/max-decimated buckets starting 0.2 s after the click hold only u = 0 (issue 3)
        after = _current_after(data, t_click + 0.2)
        first_zero = next(
            x for x, v in zip(data[0], data[1], strict=True) if x > t_click and v == 0
        )
        assert after and max(after) == 0.0, (t_click, first_zero)
        assert "STOPPED" in dash.text()
    finally:
        dash.click("Release")
        dash.select("Plot window", "30 s")
    dash.wait_until(lambda: "STOPPED" not in dash.text(), "the STOP to be released")


def test_load_slider_moves_the_position(dash):
    dash.select("Speed", "x5")
    dash.click("STOP")  # u = 0 (and Reset keeps STOP latched)
    try:
        t_before = dash.readouts().t_s
        dash.click("Reset")  # the plant back at rest: ambient, fully martensitic (xi = 1)
        dash.wait_until(lambda: (r := dash.readouts()) and r.t_s < t_before, "the reset")
        y05 = dash.wait_until(_settled(dash), "the position to settle at 0.5 kg")[0]
        dash.set_slider("Load (kg)", 0.3)
        dash.wait_sim(1.0)  # the change is in: the elastic response takes milliseconds
        y03 = dash.wait_until(_settled(dash), "the position to settle at 0.3 kg")[0]
        # The cold wire at rest (wire.py): d = l0 (eps_L (1 - xi_s) - sigma / E_M) with l0 =
        # 340 mm, eps_L = 0.045, E_M = 28 GPa; at 0.5 kg (99.9 MPa) xi_s = phi = 0.986: -1.00
        # mm. Unloading to 0.3 kg keeps the detwinned share (it does not twin back), so only
        # the elastic strain goes: a lift of 0.2 kg g / A l0 / E_M = 40.0 MPa 340 mm / 28 GPa
        # = 0.486 mm. Tolerance: a 15 um encoder count and 5 um noise, averaged by the readout
        assert abs(y05 - -1.00) < 0.05, y05
        assert abs((y03 - y05) - 0.486) < 0.05, (y05, y03)
        assert dash.slider_value("Load (kg)") == 0.3
    finally:
        dash.set_slider("Load (kg)", 0.5)
        dash.click("Release")
        dash.select("Speed", "x1")


def _settled(dash):
    """A predicate: the position readout moved less than 0.05 mm over 1 s of simulation (two
    readings of a wire at rest differ by a 15 um count or two and 5 um noise)."""

    def pred():
        y0 = dash.readouts().y_mm
        y1 = dash.wait_sim(1.0).y_mm
        return [y1] if abs(y1 - y0) < 0.05 else None  # a list: truthy even at y = 0

    return pred


def test_non_hurwitz_gain_is_refused(dash):
    # k2 k3 = 500 * 10 = 5000 < k1 = 8000: s^3 + 10 s^2 + 500 s + 8000 is not Hurwitz
    dash.set_number("k3 (1/s)", 10)
    dash.wait_until(lambda: "not Hurwitz" in dash.text(), "the refusal notification")
    # the previous gain stays, in the control and in force (poles of the paper's gains)
    dash.wait_until(lambda: dash.number_value("k3 (1/s)") == 160.0, "k3 back at 160")
    assert "stable" in dash.text() and "UNSTABLE" not in dash.text()
    dash.close_notifications()


def test_two_pages_see_each_others_changes(dash, second_page):
    a, b = dash, second_page
    try:
        a.set_slider("Amplitude (mm)", 1.0)
        b.wait_until(lambda: b.slider_value("Amplitude (mm)") == 1.0, "page B to show 1 mm")
        b.take_control()  # one operator at a time (docs/security.md)
        b.set_slider("Offset (mm)", 11.0)
        a.wait_until(lambda: a.slider_value("Offset (mm)") == 11.0, "page A to show 11 mm")
        t_set = a.wait_sim(0.5).t_s
        a.wait_sim(1.0)
        # the engine took both: page A's reference now spans 11 +- 1 mm, above the default
        # 6 +- 4 mm (params.Reference) that it followed before
        t, ref = a.chart("Position (mm)")[:2]
        new = [r for x, r in zip(t, ref, strict=True) if x >= t_set]
        assert new and min(new) >= 10.0 - 1e-6 and max(new) <= 12.0 + 1e-6, new
        b.click_checkbox("Compensation (AM-SFC)")
        a.wait_until(lambda: not a.checked("Compensation (AM-SFC)"), "page A to show SFC")
        a.take_control()
        a.click_checkbox("Compensation (AM-SFC)")
        b.wait_until(lambda: b.checked("Compensation (AM-SFC)"), "page B to show AM-SFC")
    finally:
        a.take_control()
        a.set_slider("Amplitude (mm)", 4.0)
        a.set_slider("Offset (mm)", 6.0)
        if not a.checked("Compensation (AM-SFC)"):
            a.click_checkbox("Compensation (AM-SFC)")
    b.wait_until(lambda: b.slider_value("Offset (mm)") == 6.0, "page B back at 6 mm")


def test_screenshot_tracking_under_am_sfc(dash, tmp_path):
    shot = DOCS_SCREENSHOT if os.environ.get("SMAWEB_UPDATE_DOCS") == "1" else tmp_path / "d.png"
    dash.select("Plot window", "30 s")
    dash.select("Speed", "x5")
    try:
        # AM-SFC at 1/20 Hz: 0.114 mm over Table 2's periods (README); wait for two whole
        # periods clear of the transients the tests before left (FB: 0.244 mm)
        dash.wait_until(
            lambda: (
                (r := dash.readouts())
                and r.controller == "AM-SFC"
                and not r.partial
                and r.err_mm < 0.45
            ),
            "two periods of AM-SFC tracking",
        )
        dash.close_notifications()  # the "Software WebGL rendering detected" notice first
        dash.page.get_by_role("button", name="STOP", exact=True).scroll_into_view_if_needed()
        dash.page.wait_for_timeout(300)
        dash.page.screenshot(path=str(shot))
        assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # the PNG signature (RFC 2083)
    finally:
        dash.select("Speed", "x1")


SCHEME_JS = "() => document.documentElement.getAttribute('data-mantine-color-scheme')"
DEV_ICON = ".mantine-ActionIcon-root:has(.tabler-icon-adjustments)"  # viser's settings icon


def test_esc_presses_stop(dash):
    dash.page.keyboard.press("Escape")
    try:
        dash.wait_until(lambda: "STOPPED" in dash.text(), "Esc to press STOP")
    finally:
        dash.click("Release")
    dash.wait_until(lambda: "STOPPED" not in dash.text(), "the STOP to be released")


def test_dark_mode_and_developer_settings_are_this_browsers_own(dash, second_page):
    a, b = dash, second_page
    assert not a.page.locator(DEV_ICON).is_visible()  # hidden until asked for
    a.page.get_by_text("View (this browser)", exact=True).click()
    a.click("Dark mode")
    a.click("Developer settings")
    try:
        a.wait_until(lambda: a.page.evaluate(SCHEME_JS) == "dark", "this page in dark mode")
        a.wait_until(lambda: a.page.locator(DEV_ICON).is_visible(), "the settings icon")
        b.page.wait_for_timeout(500)
        # the other browser keeps its own: light, no developer settings
        assert b.page.evaluate(SCHEME_JS) == "light" and not b.page.locator(DEV_ICON).is_visible()
        # the charts, rebuilt in the dark theme, still draw on the engine's data
        a.wait_until(
            lambda: all(
                c["xmax"] == c["x1"] and c["points"][0] > 2
                for c in a.chart_states()
                if c["width"] > 0
            ),
            "the charts",
        )
    finally:
        a.click("Light mode")
        a.click("Hide developer settings")
    a.wait_until(lambda: a.page.evaluate(SCHEME_JS) == "light", "light again")
    a.wait_until(lambda: not a.page.locator(DEV_ICON).is_visible(), "the settings icon gone")
    a.page.get_by_text("View (this browser)", exact=True).click()  # closed again


def test_learning_the_reference_lowers_the_error_and_draws_the_learned_reference(dash):
    """The Controller panel's Learn the reference (controller.learn): at 1/20 Hz, 0.5 kg the
    batch runs go from 0.106 to 0.046 mm under AM-SFC after six periods learned (docs/design.md,
    "Learning the reference over its periods"); the readouts' two whole periods must fall below
    0.7 times the figure before, and the Position chart draws the reference the law is given."""
    dash.select("Speed", "x10")
    try:
        before = dash.wait_until(
            lambda: (r := dash.readouts()) and r.controller == "AM-SFC" and not r.partial and r,
            "AM-SFC over whole periods",
        )
        dash.click_checkbox("Learn the reference")
        dash.wait_until(lambda: dash.checked("Learn the reference"), "Learn the reference on")
        dash.wait_sim(140.0)  # seven periods: the first (partial) one is not learned
        dash.wait_until(
            lambda: (r := dash.readouts()) and not r.partial and r.err_mm < 0.7 * before.err_mm,
            f"Err_track below 0.7 x {before.err_mm} mm",
            timeout=180.0,
        )
        position = next(c for c in dash.chart_states() if c["title"] == "Position (mm)")
        assert position["points"][position["labels"].index("r learned")] > 2, position
        assert "Learned correction of r: up to " in dash.text()  # the readouts say how far
    finally:
        if dash.checked("Learn the reference"):
            dash.click_checkbox("Learn the reference")
        dash.wait_until(lambda: not dash.checked("Learn the reference"), "learning off")
        dash.select("Speed", "x1")


def test_a_model_that_knows_the_load_is_told_the_plants(dash):
    """The Nominal model panel's Model knows the load (nominal.stress_aware, off by default):
    stress-blind the model keeps the 0.5 kg it was identified at when the plant's load changes;
    switched on, it is told the simulated plant's load, and again at each new load hung
    (nominal.follow_plant_load). The Model load field shows the load the model runs with."""
    folder = dash.page.get_by_text("Nominal model", exact=True)
    folder.click()
    try:
        dash.click("0.8 kg")
        dash.wait_sim(0.5)
        assert dash.number_value("Model load (kg)") == 0.5
        dash.click_checkbox("Model knows the load")
        dash.wait_until(lambda: dash.number_value("Model load (kg)") == 0.8, "model told 0.8 kg")
        dash.click("0.3 kg")
        dash.wait_until(lambda: dash.number_value("Model load (kg)") == 0.3, "model told 0.3 kg")
    finally:
        if dash.checked("Model knows the load"):
            dash.click_checkbox("Model knows the load")
        dash.wait_until(lambda: not dash.checked("Model knows the load"), "stress-blind again")
        dash.click("0.5 kg")
        dash.set_number("Model load (kg)", 0.5)
        dash.wait_until(lambda: dash.number_value("Model load (kg)") == 0.5, "model at 0.5 kg")
        folder.click()


def test_where_the_current_is_saturated_the_readouts_say_the_compensation_stood_down(dash):
    """Issue 20: at the sweep's worst point before the saturation guard (7 +- 2 mm, 1/10 Hz,
    0.1 kg; the current at 0 or at the cap 80 % of the time) AM-SFC's cancellation stands down
    after half a period (5 s), and the readouts say that it is off and why; back on the default
    reference it comes back, and the line goes."""
    line = "Compensation stood down"
    dash.select("Speed", "x5")
    try:
        dash.set_slider("Period 1/f (s)", 10.0)
        dash.set_slider("Amplitude (mm)", 2.0)
        dash.set_slider("Offset (mm)", 7.0)
        dash.set_slider("Load (kg)", 0.1)
        dash.wait_until(lambda: line in dash.text(), "the guard to stand down", timeout=60)
        # the limits of docs/parameters.md (controller.guard_off_pct, guard_lag_deg)
        assert "more than 65 % of the last reference period" in dash.text()
        assert "trailed the reference by more than 45 deg" in dash.text()
    finally:
        dash.set_slider("Load (kg)", 0.5)
        dash.set_slider("Offset (mm)", 6.0)
        dash.set_slider("Amplitude (mm)", 4.0)
        dash.set_slider("Period 1/f (s)", 20.0)
        dash.wait_until(lambda: line not in dash.text(), "the cancellation back", timeout=90)
        dash.select("Speed", "x1")
