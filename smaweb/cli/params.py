"""``smaweb params``: every parameter with its default, unit and allowed range."""

from __future__ import annotations

from ..engine import params as params_mod


def main(args, p: params_mod.Params) -> int:
    rows = params_mod.table(p)
    w = max(len(r[0]) for r in rows)
    for name, value, unit, allowed, doc in rows:
        shown = f"{value!r}" if isinstance(value, str) else f"{value}"
        print(f"{name:<{w}}  {shown:<12} {unit:<14} {allowed:<22} {doc}")
    return 0
