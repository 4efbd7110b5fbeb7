"""``smaweb identify RECORDING [--start paper] [--json PATH] [--toml PATH]``: fit the
nominal model by (18), then the active model's Q by innovation likelihood (``--no-q`` skips it)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from ..engine.params import ParamError, with_values
from ..recording.format import RecordingError, TooLong, sidecar_path
from ..recording.reader import read_excitation
from ..studies import identify, noise_fit
from . import checks, config

# a longer recording runs only with --yes: twice the default excitation (Fig. 4: 1400 s at 5 ms,
# 280,000 samples), which took 33 s to identify with its Q on the 2-core machine (about
# 0.12 ms of wall time per sample, docs/parameters.md)
MAX_SAMPLES = 600_000
WALL_S_PER_SAMPLE = 33.0 / 280_000


def check_outputs(args, others: list[tuple[float, str]]) -> None:
    """--json and --toml writable, apart, and none of the recordings (``others``: the parsed
    --other-load) nor the recording's sidecar."""
    outputs = {
        o: checks.writable(v, o) if v else None
        for o, v in (("--json", args.json), ("--toml", args.toml))
    }
    inputs = {
        "the recording": Path(args.recording),
        "the recording's sidecar": sidecar_path(args.recording),
    } | {f"--other-load {load:g}={path}": Path(path) for load, path in others}
    checks.distinct(outputs, inputs)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "identify", help="fit the nominal model to a recording, as the paper does"
    )
    p.add_argument(
        "recording",
        metavar="RECORDING",
        help="a recording of smaweb excite, CSV or MCAP (time_s, u_a2, position_m)",
    )
    p.add_argument(
        "--json",
        metavar="PATH",
        help="write the identified values and their 95 %% intervals as JSON",
    )
    p.add_argument(
        "--toml",
        metavar="PATH",
        help="write the identified model as a [nominal] table for --config",
    )
    p.add_argument(
        "--start",
        choices=("params", "paper"),
        default="params",
        help="start values: the parameters (default) or the paper's (Sec. IV-A)",
    )
    p.add_argument(
        "--other-load",
        metavar="KG=RECORDING",
        action="append",
        default=[],
        help="a recording of the same wire under another load M_L (kg): its triangle fits how "
        "the bands and the stroke move with the load (C_A, C_M, sigma_d; repeatable)",
    )
    p.add_argument(
        "--no-q",
        dest="tune_q",
        action="store_false",
        help="skip the estimator's Q by likelihood (studies/noise_fit.py)",
    )
    p.add_argument(
        "--yes",
        action="store_true",
        help=f"identify a recording of more than {MAX_SAMPLES} samples (refused without it, "
        "with the estimated time)",
    )
    return p


def other_loads(values: list[str], p) -> list[tuple[float, str]]:
    """``--other-load KG=RECORDING`` as (load, path), each load one nominal.load_kg takes."""
    out = []
    for v in values:
        kg, sep, path = v.partition("=")
        if not sep or not path:
            raise checks.UsageError(f"--other-load {v!r}: give KG=RECORDING, e.g. 0.8=w08.csv")
        try:
            load = with_values(p, {"nominal.load_kg": float(kg)}).nominal.load_kg
        except (ValueError, ParamError) as e:
            raise checks.UsageError(f"--other-load {v!r}: the load: {e}") from None
        if load == p.nominal.load_kg:
            raise checks.UsageError(
                f"--other-load {v!r}: the recording's own load (nominal.load_kg); give another"
            )
        out.append((load, path))
    return out


def main(args) -> int:
    p = config.build_params(args)
    others = other_loads(args.other_load, p)
    check_outputs(args, others)
    wall = time.perf_counter()
    if args.start == "paper":
        p = identify.paper_start(p)
    log = lambda line: print(line, flush=True)  # noqa: E731
    try:
        limit = None if args.yes else MAX_SAMPLES
        rec = read_excitation(args.recording, limit)
        identify.check_record(rec, p)
        at_loads = tuple((load, read_excitation(path, limit)) for load, path in others)
    except TooLong as e:
        print(
            f"smaweb identify: {e}, the most it takes without --yes (twice the default "
            f"excitation; about {WALL_S_PER_SAMPLE * 1e3:.2g} ms of identification per sample: "
            f"over {WALL_S_PER_SAMPLE * e.limit:.0f} s for this one)",
            file=sys.stderr,
        )
        return 2
    except RecordingError as e:  # the message names the file
        print(f"smaweb identify: {e}", file=sys.stderr)
        return 2
    except identify.IdentificationError as e:
        print(f"smaweb identify: {args.recording}, {e}", file=sys.stderr)
        return 2
    print(
        f"smaweb identify {args.recording}: {rec.n} samples at {1e3 * rec.ts:g} ms, "
        f"{rec.n * rec.ts:.0f} s; start: {args.start}"
    )
    try:
        res = identify.identify(rec, p, others=at_loads, log=log)
        q = None
        if args.tune_q:
            q = noise_fit.fit(rec, dataclasses.replace(p, nominal=res.result), log=log)
    except (identify.IdentificationError, noise_fit.NoiseFitError) as e:
        print(f"smaweb identify: {args.recording}, {e}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - wall
    lines = identify.report_lines(res)
    if q is not None:
        lines.append(
            "Q by innovation likelihood over "
            + "-".join(f"{t:.0f}" for t in q["span_s"])
            + " s: "
            + ", ".join(f"{k} = {v:.4g}" for k, v in q["q"].items())
            + f" (log-likelihood per sample {q['loglik_start']:.4f} -> {q['loglik']:.4f})"
        )
    print("\n".join(lines) + f"; {wall:.1f} s")
    if args.json:
        out = identify.to_json(res, args.recording) | {"wall_s": wall, "Q": q}
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    if args.toml:
        Path(args.toml).write_text(identify.to_toml(res, args.recording, q))
    return 0
