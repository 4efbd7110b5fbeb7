"""``smaweb rig-emulator --pty | --tcp PORT``: the simulated plant behind the rig protocol."""

from __future__ import annotations

import sys

from ..engine.params import Params
from ..rig import emulator


def main(args, params: Params) -> int:
    try:
        faults = [emulator.Fault.parse(f) for f in args.fault]
    except ValueError as e:
        print(f"smaweb: {e}", file=sys.stderr)
        return 2
    return emulator.run(params, tcp=args.tcp, link_path=args.link, log_path=args.log,
                        faults=faults, limit_a=args.limit_a)  # fmt: skip
