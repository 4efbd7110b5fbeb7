"""Command line: ``smaweb params | experiment | serve | run | rig-emulator | excite | identify``.

Argument parsing only: each subcommand lives in ``smaweb/cli/`` and is imported when it runs.
Every command takes ``--config FILE`` and ``--set section.key=value``; a refused value prints
one line naming the key, the value and the allowed range, exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .cli import config
from .engine import params as params_mod


def add_param_options(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--config", metavar="FILE", help="TOML file of parameters")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="override a parameter, e.g. plant.load_kg=0.65")  # fmt: skip
    ap.add_argument("--seed", type=int, default=None, help="random seed (loop.seed)")


def build_params(args) -> params_mod.Params:
    sets = list(args.sets)
    if getattr(args, "seed", None) is not None:
        sets.append(f"loop.seed={args.seed}")
    return config.load(args.config, sets)


def lazy(module: str):
    """The subcommand ``main(args, params)`` of ``module``, imported only when it runs (so
    ``smaweb params`` does not load viser, scipy or pyserial)."""

    def run(args) -> int:
        return importlib.import_module(module, __package__).main(args, build_params(args))

    return run


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="smaweb", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("params", help="print every parameter with its default, unit and range")
    add_param_options(p)
    p.set_defaults(func=lazy(".cli.params"))

    p = sub.add_parser("experiment", help="the paper's experiments, faster than real time")
    p.add_argument("name", choices=("table1", "table2", "table3", "track", "all"))
    p.add_argument("--json", metavar="PATH", help="write the results as JSON")
    p.add_argument("--plot", metavar="DIR", help="write PNG figures like the paper's")
    p.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    add_param_options(p)
    p.set_defaults(func=lazy(".cli.experiment"))

    p = sub.add_parser("serve", help="the live dashboard in the browser")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--rig", default="sim", metavar="URL", help="serial URL of a rig, or sim")
    p.add_argument("--record", metavar="PATH", help="record every sample to a CSV file")
    p.add_argument("--replay", action="append", default=[], metavar="PATH",
                   help="show a recording in the Replay tab (up to two)")  # fmt: skip
    p.add_argument("--no-token", action="store_true",
                   help="serve without the access token (loopback hosts only; any local user "
                   "and any page of this machine's own origin can then connect)")  # fmt: skip
    add_param_options(p)
    p.set_defaults(func=lazy(".cli.serve"))

    p = sub.add_parser("run", help="headless closed loop through the real-time engine")
    p.add_argument("--rig", default="sim", metavar="URL")
    p.add_argument("--duration", type=float, required=True, metavar="S")
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--record", metavar="PATH")
    add_param_options(p)
    p.set_defaults(func=lazy(".cli.run"))

    p = sub.add_parser("rig-emulator", help="the simulated plant behind the rig protocol")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--pty", action="store_true", help="on a pseudo-terminal (default)")
    g.add_argument("--tcp", type=int, metavar="PORT", help="on a TCP port")
    p.add_argument("--link", metavar="PATH", help="keep a symlink PATH to the pty (stable --rig)")
    p.add_argument("--log", metavar="PATH", help="CSV of every telemetry and command")
    p.add_argument("--limit-a", type=float, default=0.45, metavar="A",
                   help="the device's own current clamp (default 0.45 A)")  # fmt: skip
    p.add_argument("--fault", action="append", default=[], metavar="KIND:START:DURATION[:VALUE]",
                   help="fault switch, s from the first HELLO: drop, stall, garbage, truncate, "
                   "crc, delay, range (docs/rig-protocol.md)")  # fmt: skip
    add_param_options(p)
    p.set_defaults(func=lazy(".cli.emulator"))

    p = sub.add_parser("excite", help="play the identification input (Fig. 4) and record it")
    p.add_argument("--rig", default="sim", metavar="URL")
    p.add_argument("--plant", choices=("default", "nominal"), default="default")
    p.add_argument("--out", required=True, metavar="PATH")
    add_param_options(p)
    p.set_defaults(func=lazy(".cli.excite"))

    p = sub.add_parser("identify", help="fit the nominal model to a recording, as the paper does")
    p.add_argument("recording", metavar="RECORDING.csv")
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--toml", metavar="PATH")
    add_param_options(p)
    p.set_defaults(func=lazy(".cli.identify"))
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except params_mod.ParamError as e:
        print(f"smaweb: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
