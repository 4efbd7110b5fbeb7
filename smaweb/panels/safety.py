"""Safety panel: current cap, model-temperature cut-off, and the latching STOP button."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .common import Context, bind


@dataclass
class SafetyPanel:
    cap: object
    cutoff: object
    stop: object
    release: object
    state_md: object

    def update(self, stopped: bool, cutoff: bool) -> None:
        text = ("**STOPPED** — u = 0 until released" if stopped else
                "**cut-off**: model temperature above the limit, u = 0" if cutoff else
                "running")  # fmt: skip
        if self.state_md.content != text:
            self.state_md.content = text
        if self.release.disabled == stopped:  # only on a change: each assignment is a message
            self.release.disabled = not stopped


def build(ctx: Context) -> SafetyPanel:
    gui = ctx.server.gui
    with gui.add_folder("Safety"):
        stop = gui.add_button("STOP", color="red", icon="hand-stop",
                              hint="latches u = 0 until Release")  # fmt: skip
        release = gui.add_button("Release", color="green", disabled=True)
        state_md = gui.add_markdown("running")
        i_max = math.sqrt(ctx.get("controller.u_max"))
        i0 = round(min(max(i_max, 0.26), 1.0), 2)
        cap = gui.add_slider("Current cap (A)", 0.26, 1.0, 0.01, i0)
        cutoff = gui.add_slider("Cut-off T_model (°C)", 60.0, 250.0, 1.0,
                                float(ctx.get("controller.cutoff_c")))  # fmt: skip
    bind(ctx, cap, "controller.u_max", to_engine=lambda i: i * i,
         to_gui=lambda u: round(math.sqrt(u), 2))  # fmt: skip
    bind(ctx, cutoff, "controller.cutoff_c")
    panel = SafetyPanel(cap, cutoff, stop, release, state_md)

    @stop.on_click
    def _(event) -> None:
        ctx.command("estop", True)
        release.disabled = False

    @release.on_click
    def _(event) -> None:
        ctx.command("estop", False)

    return panel
