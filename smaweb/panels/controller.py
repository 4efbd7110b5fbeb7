"""Controller panel: gains k1, k2, k3 with their closed-loop poles, the controller, feed-forward.

The three controllers of ``engine/control.py`` are two choices: *Feedback states* (the nominal
model's, the paper's SFC, or the active model's) and *Compensation* (cancel f3_hat). SFC is
(nominal, off), FB (active, off), AM-SFC (active, on). Compensation needs the active model's
states, so checking it selects them and choosing the nominal model's unchecks it.

The closed loop of (14)/(16) on the chain of integrators (9) has the characteristic polynomial
``s^3 + k3 s^2 + k2 s + k1``; it is Hurwitz iff all gains are positive and ``k2 k3 > k1``
(Routh). The engine's parameter check refuses other gains; this panel shows the poles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .common import Context, bind

PAPER_GAINS = {"controller.k1": 8000.0, "controller.k2": 500.0, "controller.k3": 160.0}
GAIN_MIN = 1.0  # every gain slider's lowest value
CONTROLLERS_LINE = (
    "**SFC**: the nominal model alone, no encoder · **FB**: on the Kalman filter of the "
    "encoder · **AM-SFC**: FB cancelling the estimated error f3. Faint: the other on the "
    "same plant."
)
GAIN_SLIDERS = (  # key, label, max: a number field for the value, a slider over its log10
    ("controller.k1", "k1 (1/s³)", 50000.0),
    ("controller.k2", "k2 (1/s²)", 5000.0),
    ("controller.k3", "k3 (1/s)", 1000.0),
)
LOG_STEP = 0.01  # the log sliders' step: 2.3 % of the gain


def _decade(d: int) -> str:
    return f"{10**d // 1000}k" if d >= 3 else f"{10**d}"


def log_gain(ctx: Context, key: str, label: str, hi: float):
    """A gain as a number field (its exact value) over a slider on log10 of it (a drag moves
    it by a factor, as gains are tuned); both set the same parameter."""
    gui, v = ctx.server.gui, float(ctx.get(key))
    number = gui.add_number(label, v, min=GAIN_MIN, max=hi, step=1.0)
    top = round(math.log10(hi), 2)
    marks = tuple((float(d), _decade(d)) for d in range(0, int(top) + 1))
    slider = gui.add_slider(
        f"log₁₀ {label.split()[0]}", 0.0, top, LOG_STEP, round(math.log10(v), 2), marks=marks
    )
    return number, slider


def slider_limits() -> tuple[tuple[str, float, float], ...]:
    """(key, lo, hi) of each gain slider: what Suggest gains searches within."""
    return tuple((key, GAIN_MIN, hi) for key, _, hi in GAIN_SLIDERS)


def poles(k1: float, k2: float, k3: float) -> np.ndarray:
    """Roots of s^3 + k3 s^2 + k2 s + k1, the eigenvalues of A_c - B_c K."""
    return np.roots([1.0, k3, k2, k1])


def poles_markdown(k1: float, k2: float, k3: float) -> str:
    p = poles(k1, k2, k3)
    stable = bool(np.all(p.real < 0))
    shown = ", ".join(
        f"{z.real:.3g}{z.imag:+.3g}j" if abs(z.imag) > 1e-9 else f"{z.real:.4g}"
        for z in sorted(p, key=lambda z: (z.real, z.imag))
    )
    flag = "**stable**" if stable else "**UNSTABLE**"
    return f"Closed-loop poles (1/s): {shown} — {flag}"


@dataclass
class ControllerPanel:
    gains: dict
    compensation: object
    feedback: object
    feedforward: object
    learn: object
    poles_md: object
    preset: object

    def refresh_poles(self, ctx: Context) -> None:
        k = [ctx.get(key) for key, *_ in GAIN_SLIDERS]
        text = poles_markdown(*k)
        if self.poles_md.content != text:
            self.poles_md.content = text


def build(ctx: Context) -> ControllerPanel:
    gui = ctx.server.gui
    with gui.add_folder("Controller"):
        gains, logs = {}, {}
        for key, label, hi in GAIN_SLIDERS:
            gains[key], logs[key] = log_gain(ctx, key, label, hi)
        poles_md = gui.add_markdown("")
        preset = gui.add_button("Paper gains (8000, 500, 160)")
        fb = gui.add_dropdown(
            "Feedback states",
            ctx.choices("controller.feedback"),
            initial_value=ctx.get("controller.feedback"),
            hint="active: the Kalman filter of the encoder (FB, AM-SFC); "
            "nominal: the nominal model's, as the paper's SFC",
        )
        comp = gui.add_checkbox(
            "Compensation (AM-SFC)",
            bool(ctx.get("controller.compensation")),
            hint="on: AM-SFC (16)-(17), f3_hat cancelled; off: FB or SFC, per Feedback states",
        )
        gui.add_markdown(CONTROLLERS_LINE)
        ff = gui.add_checkbox("Reference feedforward", bool(ctx.get("controller.feedforward")))
        learn = gui.add_checkbox(
            "Learn the reference",
            bool(ctx.get("controller.learn")),
            hint="iterative learning: each period corrects the reference by the error of the one "
            "before, taken controller.learn_lead_s ahead; forgotten when the reference changes",
        )
    panel = ControllerPanel(gains, comp, fb, ff, learn, poles_md, preset)
    for key, h in gains.items():
        bind(ctx, h, key, after=lambda: panel.refresh_poles(ctx))
        bind(
            ctx,
            logs[key],
            key,
            after=lambda: panel.refresh_poles(ctx),
            to_engine=lambda x: float(f"{10.0**x:.3g}"),
            to_gui=lambda k: round(math.log10(k), 2),
        )
    active_states = {"controller.feedback": "active"}
    no_compensation = {"controller.compensation": False}
    bind(ctx, comp, "controller.compensation", implies=lambda on: active_states if on else {})
    bind(
        ctx, fb, "controller.feedback", implies=lambda v: no_compensation if v == "nominal" else {}
    )
    bind(ctx, ff, "controller.feedforward")
    bind(ctx, learn, "controller.learn")

    @preset.on_click
    def _(event) -> None:
        if ctx.apply(event, dict(PAPER_GAINS)):
            for key, h in gains.items():
                h.value = PAPER_GAINS[key]
            panel.refresh_poles(ctx)

    panel.refresh_poles(ctx)
    return panel
