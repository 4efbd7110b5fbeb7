"""Charts panel: live uPlot charts in tabs, docked right, and the readouts beside them.

``update(snap)`` takes a telemetry window (dict of equal-length arrays, SI units, see
``engine/telemetry.py``), decimates it to a few hundred points per series and assigns each
chart's data. uPlot resends every array on each assignment, so only the window goes out.

The live charts share one cursor and one zoom (``SYNC_KEY``; the page script ``page.js`` keeps
every chart's x-range on its newest data). On the position and error charts each controller
has its colour: the live loop's solid, the twin's (``engine/twin.py``, the other controller on
the same plant) faint; the legends name them and follow a switch. A value the loop does not
have (the plant's temperature on a rig) is NaN and drawn as a gap, never as a number.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import viser.uplot as up

from .common import Context
from .view import ViewPanel, freeze_button

BUCKETS = 150  # min/max pairs per series: 300 points per series on the wire
OTHER_TABS_EVERY = 3  # charts outside the first tab at a third of the publisher rate
MM = 1e3
SYNC_KEY = "smaweb-live"  # the live charts' cursor and zoom group (page.js LIVE)
# each controller's colour (control.NAMES); a controller not listed gets one of OTHER_COLOURS
COLOURS = {"SFC": "#ae3ec9", "FB": "#e8590c", "AM-SFC": "#1c7ed6"}
OTHER_COLOURS = ("#2f9e44", "#f08c00", "#0c8599", "#c2255c")
TWIN_ALPHA = "66"  # the twin's traces: the controller's colour at 40 % opacity


def colour(name: str) -> str:
    if name in COLOURS:
        return COLOURS[name]
    return OTHER_COLOURS[sum(map(ord, name)) % len(OTHER_COLOURS)]


def _sqrt_u(s):
    return np.sqrt(np.clip(s["u"], 0.0, None))


def _learned_reference(s):
    """r plus the learned correction (``controller.learn``), mm; a gap where nothing is learned."""
    c = s["r_learn"]
    return np.where(c != 0.0, (s["r"] + c) * MM, np.nan)


def _sat_band(s):
    return np.where(s["saturated"] > 0.5, np.sqrt(s["u_max"]), 0.0)


# label, colour, values from a snapshot; the label "live" or "twin" marks a trace of the live
# loop or of the twin, drawn in its controller's colour and named after it
Series = tuple[str, str, Callable[[dict], np.ndarray]]
CHARTS: dict[str, tuple[tuple[str, str, tuple[Series, ...]], ...]] = {
    "Tracking": (
        (
            "Position (mm)",
            "mm",
            (
                ("reference r", "#868e96", lambda s: s["r"] * MM),
                ("live", "y", lambda s: s["y"] * MM),
                ("twin", "y", lambda s: s["twin_y"] * MM),
                ("r learned", "#2f9e44", _learned_reference),
            ),
        ),
        (
            "Tracking error y - r (mm)",
            "mm",
            (
                ("live", "e", lambda s: (s["y"] - s["r"]) * MM),
                ("twin", "e", lambda s: (s["twin_y"] - s["r"]) * MM),
            ),
        ),
        (
            "Current i (A), saturated shaded",
            "A",
            (
                ("i", "#2f9e44", _sqrt_u),
                ("saturated", "rgba(250,82,82,0.35)", _sat_band),
            ),
        ),
        (
            "Temperature (°C)",
            "°C",
            (
                ("plant T", "#e8590c", lambda s: s["T_true"]),
                ("model T", "#7048e8", lambda s: s["T_model"]),
            ),
        ),
    ),
    "Model error": (
        ("f1 (mm/s)", "mm/s", (("f1", "#1098ad", lambda s: s["f1"] * MM),)),
        ("f2 (mm/s²)", "mm/s²", (("f2", "#1098ad", lambda s: s["f2"] * MM),)),
        ("f3 (mm/s³)", "mm/s³", (("f3", "#1098ad", lambda s: s["f3"] * MM),)),
    ),
    "Martensite": (
        (
            "Martensite fraction ξ",
            "",
            (
                ("plant ξ", "#e8590c", lambda s: s["xi_true"]),
                ("model ξ", "#7048e8", lambda s: s["xi_model"]),
            ),
        ),
        # the wire's own view of its phase: its resistance changes with it (rig protocol 2)
        ("Wire resistance R (Ω), measured", "Ω", (("R", "#2f9e44", lambda s: s["R_meas"]),)),
    ),
}
ROLES = ("live", "twin")
NOTES = {  # a line at the top of a tab
    "Model error": "With the position measurement (the default) the active model keeps only "
    "f3, which carries the whole model error: f1 and f2 stay at 0. With the paper's full "
    "measurement (Estimator) all three are estimated.",
}


def role_series(label: str, quantity: str, names: dict[str, str]) -> up.Series:
    """The live or the twin trace of ``quantity`` in its controller's colour;
    ``names``: role -> controller name ("" when that loop has none: the trace is empty)."""
    name = names.get(label, "")
    c = colour(name) if name else "#adb5bd"
    shown = f"{quantity} {name} ({label})" if name else f"{quantity} ({label}: none)"
    if label == "twin":
        return up.Series(label=shown, stroke=c + TWIN_ALPHA, width=1.5, dash=(5.0, 3.0))
    return up.Series(label=shown, stroke=c, width=1.75)


def series_spec(series: tuple[Series, ...], names: dict[str, str], hide: tuple[str, ...] = ()):
    """uPlot's series for ``series``; those whose label ends in a word of ``hide`` not shown
    (nor in the legend)."""
    spec = [up.Series(label="t (s)")]
    for label, colour_or_q, _ in series:
        if label in ROLES:
            spec.append(role_series(label, colour_or_q, names))
        elif label.split()[-1] in hide:
            spec.append(up.Series(label=label, show=False, stroke=colour_or_q))
        else:
            extra = {"fill": colour_or_q} if label == "saturated" else {}
            spec.append(up.Series(label=label, stroke=colour_or_q, width=1.5, **extra))
    return tuple(spec)


def decimate(t: np.ndarray, ys: list[np.ndarray], buckets: int = BUCKETS):
    """Min/max per bucket, in time order, so spikes and saturation survive the decimation.

    Returns ``(x, [y...])`` with 2 points per bucket (at the bucket's first and last time). NaN
    (a value the loop does not have) is left out of a bucket's min and max; a bucket of NaN
    alone stays NaN, which the page draws as a gap.
    """
    n = t.size
    if n <= 2 * buckets:
        return t, [np.asarray(y, dtype=float) for y in ys]
    start = np.linspace(0, n, buckets + 1).astype(np.int64)
    first, last = start[:-1], start[1:] - 1
    x = np.empty(2 * buckets)
    x[0::2], x[1::2] = t[first], t[last]
    out = []
    with np.errstate(invalid="ignore"):
        for y in ys:
            y = np.asarray(y, dtype=float)
            lo, hi = np.fmin.reduceat(y, first), np.fmax.reduceat(y, first)
            rising = ~(y[last] < y[first])  # NaN at either end: as rising
            d = np.empty(2 * buckets)
            d[0::2], d[1::2] = np.where(rising, lo, hi), np.where(rising, hi, lo)
            out.append(d)
    return x, out


def make_chart(
    gui,
    title: str,
    unit: str,
    series,
    x_label="time (s)",
    sync: str = SYNC_KEY,
    names: dict[str, str] | None = None,
):
    """A uPlot chart; the charts of one ``sync`` key share the cursor and the zoom (page.js)."""
    spec = series_spec(series, names or {})
    empty = tuple(np.zeros(2) for _ in spec)
    return gui.add_uplot(
        empty,
        spec,
        title=title,
        height=165,
        scales={"x": up.Scale(time=False, auto=True), "y": up.Scale(auto=True)},
        axes=(up.Axis(label=x_label), up.Axis(label=unit)),
        legend=up.Legend(show=True),
        cursor=up.Cursor(sync=up.Cursor_Sync(key=sync, scales=("x", None))),
        padding=(10, 16, 0, 0),  # room above for the top tick's label
    )


@dataclass
class ChartsPanel:
    panel: object
    readouts: object
    charts: list  # (handle, series, tab) triples
    names: dict  # controller code -> name (control.NAMES, from the server)
    frames: int = 0
    shown: dict = field(default_factory=dict)  # role -> controller name the legends show

    def update(self, snap: dict[str, np.ndarray]) -> None:
        """Decimate and assign the charts (call inside ``server.atomic()``).

        The first tab's charts go out every call; the other tabs' every ``OTHER_TABS_EVERY``-th
        (the server cannot see which tab a browser shows, and each assignment is a message).
        """
        t = snap["t"]
        if t.size < 2:
            return
        first = next(iter(CHARTS))
        self.frames += 1
        roles = self._roles(snap)
        relabel = roles != self.shown
        self.shown = roles
        for handle, series, tab in self.charts:
            if relabel and any(label in ROLES for label, _, _ in series):
                handle.series = series_spec(series, roles)  # a switch: the legends follow
            elif tab != first and self.frames % OTHER_TABS_EVERY:
                continue
            x, ys = decimate(t, [np.asarray(fn(snap), dtype=float) for _, _, fn in series])
            handle.data = (x, *ys)

    def _roles(self, snap) -> dict[str, str]:
        out = {}
        for role, key in (("live", "controller"), ("twin", "twin_controller")):
            code = snap[key][-1]
            out[role] = self.names.get(int(code), "?") if np.isfinite(code) else ""
        return out

    def show_readouts(self, text: str) -> None:
        if self.readouts.content != text:
            self.readouts.content = text


def build(
    ctx: Context, names: dict[int, str], view: ViewPanel, width: float = 560.0
) -> ChartsPanel:
    gui = ctx.server.gui
    panel = gui.add_panel()
    charts = []
    for tab, specs in CHARTS.items():
        with panel.add_tab(tab, icon="chart-line"):
            freeze_button(ctx, view)
            if tab in NOTES:
                gui.add_markdown(NOTES[tab])
            for title, unit, series in specs:
                charts.append((make_chart(gui, title, unit, series), series, tab))
    top = gui.add_panel()
    with top.add_tab("Readouts", icon="gauge"):
        readouts = gui.add_markdown("waiting for data")
    panel.dock_right()
    panel.set_width(width)
    top.float(x=8, y=8, width=300)  # over the 3D view's empty top left; as tall as its text
    return ChartsPanel(panel, readouts, charts, dict(names))
