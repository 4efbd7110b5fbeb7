"""Issue 21, items 1 and 2: the live charts never go blank, share a cursor and a zoom, and
freeze; the twin's trace and both controllers' Err_track over whole periods.

A real Dashboard in this process (``lab``, so the test reads the engine's time and telemetry
directly) and a real headless Chromium page. What is read is what the page draws: each uPlot
chart's x-scale and data (``CHART_STATE_JS``) and the readouts' text.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from .conftest import ROOT, until
from .page import Dash

pytestmark = pytest.mark.browser

TABS = {  # the live tabs and their charts (panels/charts.CHARTS)
    "Tracking": (
        "Position (mm)",
        "Tracking error y - r (mm)",
        "Current i (A), saturated shaded",
        "Temperature (°C)",
    ),
    "Model error": ("f1 (mm/s)", "f2 (mm/s²)", "f3 (mm/s³)"),
    "Martensite": ("Martensite fraction ξ",),
}
LEARNED = "r learned"  # the Position chart's learned reference (controller.learn), a gap while off
WINDOW_S = 10.0  # the Plot window's shortest (panels/run.py): full after 10 s
# How far (in wall-clock seconds) the newest point a page draws may trail the engine: the
# publisher's frame (1/30 s), the other tabs' third of it, the page's own backlog on a loaded
# 2-core machine. The blank charts of the issue trailed by 27 s or more at x1 (a stale 1 s
# axis at t = 468 s); the checks scale it by the simulation's speed.
LAG_WALL_S = 2.0


@pytest.fixture(scope="module")
def page(lab, browser_context):
    d = Dash(browser_context.new_page(), lab.url)
    d.open()
    until(lambda: lab.guard.operator is not None, "this page to hold control")
    lab.run.window.value = f"{WINDOW_S:g} s"  # as a browser's choice: the same callback
    # x4: a step and the twin's take 0.5-0.7 ms (bench/engine.py), half the 1.25 ms period, so
    # the engine leaves the page and the publisher their share; the waits count in
    # simulated time
    assert lab.control.set({"loop.speed": 4.0}) is None
    until(lambda: lab.engine.status()["t_s"] > WINDOW_S + 2, "a full plot window", 120)
    yield d
    d.page.close()


def shoot_charts(d: Dash, titles, path: Path) -> None:
    """A screenshot of the charts named ``titles`` (one picture around them all)."""
    boxes = [
        d.page.locator(".uplot", has=d.page.locator(".u-title", has_text=t)).bounding_box()
        for t in titles
    ]
    x0, y0 = min(b["x"] for b in boxes), min(b["y"] for b in boxes)
    x1 = max(b["x"] + b["width"] for b in boxes)
    y1 = max(b["y"] + b["height"] for b in boxes)
    d.page.screenshot(path=str(path), clip={"x": x0, "y": y0, "width": x1 - x0, "height": y1 - y0})


def charts_on(d: Dash, tab: str) -> dict[str, dict]:
    return {c["title"]: c for c in d.chart_states() if c["title"] in TABS[tab]}


def assert_live(d: Dash, lab, tab: str) -> None:
    """Every chart of ``tab`` draws its whole window, ending at the newest data, which is the
    engine's time (within LAG_WALL_S), and each series has points inside the drawn range."""

    def drawn():
        cs = charts_on(d, tab)
        st = lab.engine.status()
        t, lag = st["t_s"], LAG_WALL_S * st["rate_hz"] * st["ts_s"]  # sim s per wall s
        ok = len(cs) == len(TABS[tab]) and all(
            c["width"] > 0 and c["xmax"] == c["x1"] and t - lag <= c["x1"] <= t + 0.1
            for c in cs.values()
        )
        return ok and (t, cs)

    t, cs = d.wait_until(drawn, f"the {tab} charts on the engine's time", timeout=10)
    for title, c in cs.items():
        # the whole plot window: from the oldest point sent (the window's start) to the newest
        assert c["xmin"] == c["x0"] and abs((c["xmax"] - c["xmin"]) - WINDOW_S) < 0.1, (title, c)
        # every series holds points in the range (the twin's too, in simulation), but the
        # learned reference: a gap while learning is off, as it is here
        drawn = [n for n, label in zip(c["points"], c["labels"], strict=True) if label != LEARNED]
        assert all(n >= 100 for n in drawn), (title, c)


def test_tab_switches_and_a_reload_keep_every_chart_on_the_engine_time(page, lab):
    """The issue's sequence: Tracking -> Model error -> Martensite -> Tracking, then a reload;
    with viser's own x-range (no page script) the Tracking charts kept a stale range after it."""
    for tab in ("Tracking", "Model error", "Martensite", "Tracking"):
        page.page.get_by_role("tab", name=tab).click()
        page.page.wait_for_timeout(700)  # several frames of the other tabs' third rate
        assert_live(page, lab, tab)
    page.page.reload()
    page.wait_until(lambda: page.readouts() is not None, "the readouts after the reload")
    page.page.get_by_role("tab", name="Tracking").click()
    assert_live(page, lab, "Tracking")


def _drag(d: Dash, title: str, x0: float, x1: float) -> None:
    """A mouse drag across the plot area of chart ``title`` from fraction x0 to x1 of its width."""
    box = d.page.evaluate(
        """(title) => { const v = Object.values(window.__viserTestpoints.uplots).find(v =>
             v.chart.root.querySelector('.u-title').textContent === title);
           const r = v.chart.over.getBoundingClientRect();
           return [r.left, r.top, r.width, r.height]; }""",
        title,
    )
    left, top, w, h = box
    d.page.mouse.move(left + x0 * w, top + h / 2)
    d.page.mouse.down()
    d.page.mouse.move(left + (x0 + x1) / 2 * w, top + h / 2, steps=4)
    d.page.mouse.move(left + x1 * w, top + h / 2, steps=4)
    d.page.mouse.up()


def test_a_zoom_is_shared_and_stays_on_the_newest_data_and_freeze_stops_only_the_drawing(page, lab):
    page.page.get_by_role("tab", name="Tracking").click()
    assert_live(page, lab, "Tracking")
    _drag(page, "Position (mm)", 0.5, 0.75)  # the window's third quarter
    try:

        def zoomed():
            cs = charts_on(page, "Tracking")
            spans = [c["xmax"] - c["xmin"] for c in cs.values()]
            ends = [c["x1"] - c["xmax"] for c in cs.values()]
            # a quarter of the window, the same on all four charts, a quarter before the newest
            same = max(spans) - min(spans) < 1e-6 and max(ends) - min(ends) < 1e-6
            q = WINDOW_S / 4
            return same and abs(spans[0] - q) < 0.3 * q and abs(ends[0] - q) < 0.3 * q and cs

        first = page.wait_until(zoomed, "the four charts zoomed alike", timeout=5)
        t0 = lab.engine.status()["t_s"]
        until(lambda: lab.engine.status()["t_s"] > t0 + 1.0, "more data")
        later = page.wait_until(zoomed, "the zoom to stay on the newest data", timeout=5)
        p0, p1 = first["Position (mm)"], later["Position (mm)"]
        assert p1["x1"] > p0["x1"] and p1["xmax"] > p0["xmax"]
    finally:
        page.page.locator(".u-over").first.dblclick()  # back to the whole window
    assert_live(page, lab, "Tracking")
    page.click("Freeze plots")
    try:
        page.wait_until(lambda: page.page.is_visible("#smaweb-frozen"), "the frozen badge")
        frozen = charts_on(page, "Tracking")["Position (mm)"]
        t0 = lab.engine.status()["t_s"]
        # the loop runs on (2 s of simulation, frames sent all along), this page draws nothing
        until(lambda: lab.engine.status()["t_s"] > t0 + 2.0, "the loop to run on")
        assert charts_on(page, "Tracking")["Position (mm)"]["x1"] == frozen["x1"]
    finally:
        page.click("Resume plots")
    assert_live(page, lab, "Tracking")  # on the newest data again
    assert not page.page.is_visible("#smaweb-frozen")


PERIOD_S = 20.0  # the default reference, 1/20 Hz (params.Reference)


def err_over(s: dict, y: str, t_to: float, periods: int = 2) -> float:
    """Err_track (21) of a loop's ``y`` over the ``periods`` whole periods ending at ``t_to``,
    from the telemetry alone: the mean |y - r| of the valid samples, in mm."""
    m = (s["t"] >= t_to - periods * PERIOD_S) & (s["t"] < t_to)
    m &= (s["ok"] if y == "y" else s["twin_ok"]) > 0.5
    return 1e3 * float(np.mean(np.abs(s[y][m] - s["r"][m])))


def test_the_twin_is_drawn_and_both_controllers_err_track_go_on_across_a_switch(page, lab):
    """AM-SFC live, FB in the twin, on the same plant with the same noise: both Err_track over
    the last two whole periods, as the telemetry gives them, and AM-SFC's the lower (Table 2 at
    1/20 Hz, 0.5 kg: 0.114 against 0.244 mm, README). After a switch the two go on: the same
    figures (the same periods' samples, now from the other loop), not a restart."""
    page.page.get_by_role("tab", name="Tracking").click()

    def both(live: str, twin: str):
        text = page.text()  # one reading: the figures and the ratio from the same moment
        r = page.readouts(text)
        return (
            r
            and r.controller == live
            and r.twin == twin
            and r.span_s == 2 * PERIOD_S
            and not r.partial
            and (r, text)
        )

    until(lambda: lab.engine.status()["t_s"] > 2 * PERIOD_S + 1, "two whole periods", 120)
    r, text = page.wait_until(lambda: both("AM-SFC", "FB"), "AM-SFC live and FB in the twin")
    s = lab.engine.snapshot(3 * PERIOD_S)
    t_to = PERIOD_S * math.floor(s["t"][-1] / PERIOD_S)
    # the readout's periods end at the newest boundary or, if one just passed, the one before
    cands = [(err_over(s, "y", t), err_over(s, "twin_y", t)) for t in (t_to, t_to - PERIOD_S)]
    assert any(abs(r.err_mm - a) < 6e-4 and abs(r.twin_err_mm - b) < 6e-4 for a, b in cands), (
        r,
        cands,
    )
    assert r.err_mm < r.twin_err_mm  # what the compensation buys
    ratio = r.err_mm / r.twin_err_mm
    # the ratio printed to 2 decimals from the unrounded figures (0.01: the readouts' rounding)
    shown = float(text.split("AM-SFC's Err_track is ")[1].split(" ")[0])
    assert abs(shown - ratio) < 0.011, (shown, ratio)
    pos = charts_on(page, "Tracking")["Position (mm)"]
    assert pos["labels"] == ["reference r", "y AM-SFC (live)", "y FB (twin)", LEARNED]
    assert pos["points"][2] >= 100  # the twin's trace is drawn
    data = page.chart("Position (mm)")
    assert not np.allclose(data[2], data[3])  # and it is another path
    if os.environ.get("SMAWEB_UPDATE_DOCS") == "1":  # the README's picture of the twin
        shoot_charts(page, ("Position (mm)", "Tracking error y - r (mm)"), ROOT / "docs/twin.png")
    page.click_checkbox("Compensation (AM-SFC)")  # live: FB; the twin goes on with AM-SFC
    try:
        after, _ = page.wait_until(lambda: both("FB", "AM-SFC"), "FB live, AM-SFC in the twin")
        if lab.engine.status()["t_s"] < t_to + PERIOD_S - 1:  # no new period ended meanwhile
            assert after.twin_err_mm == r.err_mm and after.err_mm == r.twin_err_mm
        page.wait_until(
            lambda: (
                charts_on(page, "Tracking")["Position (mm)"]["labels"][1:]
                == ["y FB (live)", "y AM-SFC (twin)", LEARNED]
            ),
            "the legends to follow the switch",
        )
    finally:
        page.click_checkbox("Compensation (AM-SFC)")
    page.wait_until(lambda: both("AM-SFC", "FB"), "AM-SFC live again")
