"""Nominal model panel: the controller's model (19). Edits reach the controller, not the plant."""

from __future__ import annotations

from dataclasses import dataclass

from .common import Context, bind

FIELDS = (  # key, label, step
    ("nominal.as_c", "As (°C)", 0.1),
    ("nominal.af_c", "Af (°C)", 0.1),
    ("nominal.ms_c", "Ms (°C)", 0.1),
    ("nominal.mf_c", "Mf (°C)", 0.1),
    ("nominal.hc_w_m2k", "hc (W/m²K)", 0.1),
    ("nominal.cp_j_kgk", "cp (J/kg K)", 0.1),
    ("nominal.c_ns_m", "c (N s/m)", 0.1),
    ("nominal.inertia_kg", "I (kg)", 0.01),
    ("nominal.load_kg", "Model load (kg)", 0.01),
    ("nominal.ambient_c", "Model ambient (°C)", 0.5),
)


@dataclass
class NominalPanel:
    fields: dict


def build(ctx: Context) -> NominalPanel:
    gui = ctx.server.gui
    fields = {}
    with gui.add_folder("Nominal model", expand_by_default=False):
        gui.add_markdown("The controller's model; the simulated plant keeps its own wire.")
        for key, label, step in FIELDS:
            lo, hi = ctx.bounds(key)
            h = gui.add_number(label, float(ctx.get(key)), min=lo, max=hi, step=step)
            fields[key] = bind(ctx, h, key)
        aware = gui.add_checkbox(
            "Model knows the load",
            bool(ctx.get("nominal.stress_aware")),
            hint="its bands and stroke move with the model load (identified at other loads); "
            "in simulation it is told the plant's load",
        )
        fields["nominal.stress_aware"] = bind(ctx, aware, "nominal.stress_aware")
    return NominalPanel(fields)
