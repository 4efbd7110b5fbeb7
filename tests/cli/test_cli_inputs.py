"""Issue 11, items 5 and 6: every bad input gets a clear message and exit 2 before any work starts.

Each test runs the real command line (``python -m smaweb ...``) in a subprocess and asserts the
exit status, words of the message naming the input, no traceback, and that no work was done
(nothing on stdout: every command prints its results there; no file left behind).
"""

from __future__ import annotations

import json
import os
import random
import re
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smaweb.__main__ import parser
from smaweb.engine import params
from smaweb.recording.format import RecordingError
from smaweb.recording.reader import read_excitation
from smaweb.studies import identify

ROOT = Path(__file__).resolve().parents[2]


def cli(*args: str, timeout: float = 120.0, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "smaweb", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd or ROOT,
    )


def refused(r: subprocess.CompletedProcess, *words: str) -> None:
    """Exit status 2 (the CLI's status for refused input), the words in the message, no work."""
    assert r.returncode == 2, (r.returncode, r.stderr)
    for w in words:
        assert w in r.stderr, (w, r.stderr)
    assert "Traceback" not in r.stderr
    assert r.stdout == ""  # nothing ran: no table, no JSON summary, no fit


# -- --config ---------------------------------------------------------------------------------
def test_config_that_is_a_folder(tmp_path):
    refused(cli("params", "--config", str(tmp_path)), f"--config {tmp_path}", "is a folder")


def test_config_that_is_a_binary_file(tmp_path):
    path = tmp_path / "x.toml"
    data = b"a = 1\n" + bytes([0xFF, 0xFE, 0x00, 0x80]) * 64  # 0xFF never occurs in UTF-8
    path.write_bytes(data)
    refused(cli("params", "--config", str(path)), f"--config {path}, line 2", "not UTF-8")


# -- run --------------------------------------------------------------------------------------
@pytest.mark.parametrize("duration", ["nan", "inf", "-5", "0"])
def test_run_duration_must_be_finite_and_positive(duration):
    refused(
        cli("run", "--duration", duration),
        "--duration",
        duration,
        "finite number of seconds above 0",
    )


def test_run_duration_shorter_than_one_period():
    # 0.001 s of the 5 ms period (loop.ts_s default) rounds to no period at all
    refused(cli("run", "--duration", "0.001"), "--duration 0.001", "shorter than one period")


@pytest.mark.parametrize("where", ["proc", "folder", "missing folder"])
def test_run_json_that_cannot_be_written_is_refused_before_the_run(tmp_path, where):
    path, words = {
        "proc": ("/proc/x.json", ["--json /proc/x.json", "cannot be written"]),
        "folder": (str(tmp_path), [f"--json {tmp_path}", "is a folder"]),
        "missing folder": (str(tmp_path / "no" / "x.json"), ["the folder", "does not exist"]),
    }[where]
    refused(cli("run", "--duration", "30", "--json", path), *words)  # refused at once, not 30 s


def test_record_to_a_read_only_disk(read_only_disk):
    path = read_only_disk / "r.csv"
    refused(
        cli("run", "--duration", "30", "--record", str(path)),
        f"--record {path}",
        "cannot be written (Read-only file system)",
    )
    refused(cli("serve", "--port", "0", "--record", str(path)), "Read-only file system")


def test_record_to_proc():
    refused(
        cli("run", "--duration", "30", "--record", "/proc/x.csv"),
        "--record /proc/x.csv",
        "cannot be written",
    )


def test_record_and_json_that_collide_are_refused_before_the_run(tmp_path):
    csv_path, json_path = tmp_path / "same.csv", tmp_path / "same.json"
    r = cli("run", "--duration", "30", "--record", str(csv_path), "--json", str(json_path))
    refused(r, f"--json {json_path} is also --record's sidecar")  # format.sidecar_path: .json
    assert list(tmp_path.iterdir()) == []  # the write checks left no file behind


def test_record_never_overwrites(tmp_path):
    old = tmp_path / "keep.csv"
    old.write_text("time_s\n0\n")
    refused(
        cli("run", "--duration", "30", "--record", str(old)),
        f"--record {old}",
        "exists; choose another name",
    )
    refused(cli("serve", "--port", "0", "--record", str(old)), "exists; choose another name")
    refused(cli("excite", "--out", str(old)), f"--out {old}", "exists")
    assert old.read_text() == "time_s\n0\n"
    side = tmp_path / "other.json"  # a free CSV name whose sidecar exists is refused too
    side.write_text("{}")
    refused(
        cli("run", "--duration", "30", "--record", str(tmp_path / "other.csv")),
        "its sidecar",
        "exists",
    )
    assert side.read_text() == "{}" and not (tmp_path / "other.csv").exists()


def test_rig_that_never_answers_exits_1_with_the_reason():
    # nothing listens on TCP port 1 of the loopback (a privileged port no test opens)
    r = cli("run", "--rig", "socket://127.0.0.1:1", "--duration", "2")
    assert r.returncode == 1, r.stderr  # run's status for "did not run" (cli/run.py)
    assert "did not answer within 5 s" in r.stderr  # plant_factory.CONNECT_S
    assert "nothing run" in r.stderr and r.stdout == ""


def test_a_run_too_short_to_measure_says_why():
    r = cli("run", "--duration", "3")
    assert r.returncode == 0, r.stderr
    # reference.frequency_hz 0.05: one period of 20 s is warm-up, two periods (40 s) measure one
    note = (
        "the first reference period (20 s at 0.05 Hz) is warm-up and not measured, so a 3 s "
        "run measures nothing (Err_track null); run 40 s or more"
    )
    assert note in r.stderr
    run = json.loads(r.stdout)["run"]
    assert run["warmup_s"] == 20.0 and note in run["note"]
    assert run["rows"][0]["err_amsfc_mm"] is None and run["rows"][0]["samples"] == 0


# -- experiment -------------------------------------------------------------------------------
def test_experiment_plot_to_a_file(tmp_path):
    f = tmp_path / "plots"
    f.write_text("not a folder")
    refused(cli("experiment", "table1", "--plot", str(f)), f"--plot {f}", "is a file")


@pytest.mark.parametrize("n", ["0", "-3"])
def test_experiment_workers_at_least_one(n):
    refused(cli("experiment", "table1", "--workers", n), "--workers", "at least 1 worker")


# -- identify ---------------------------------------------------------------------------------
def excitation_csv(path: Path, edit=None) -> Path:
    """A small excite-like recording: 40 samples at 5 ms, the first 20 of the triangle (phase
    1), then 20 of the sines (phase 2); u and the position at values a wire can have.
    ``edit(rows)`` spoils it (a row is [time_s, u_a2, position_m, band_hz, phase, ok])."""
    rows = [
        [
            f"{0.005 * k:.6f}",
            "0.01",
            "0.006",
            "0.00125" if k < 20 else "0.01",
            "1" if k < 20 else "2",
            "1",
        ]
        for k in range(40)
    ]
    if edit is not None:
        edit(rows)
    head = "time_s,u_a2,position_m,band_hz,phase,ok\n"
    path.write_text(head + "".join(",".join(r) + "\n" for r in rows))
    return path


def spoil(col: int, value: str, at=None):
    def edit(rows):
        for k in range(len(rows)) if at is None else [at]:
            rows[k][col] = value

    return edit


IDENTIFY_BAD = {  # case: (edit, words); sample k is on line k + 2 (header on line 1)
    "NaN time": (spoil(0, "nan", 7), ["line 9: time_s = nan is not a finite number"]),
    "NaN current": (spoil(1, "nan", 5), ["line 7: u_a2 = nan is not a finite number"]),
    # 4 A^2: the top of controller.u_max's range (a 2 A cap), the most any run can command
    "negative current": (spoil(1, "-0.5", 3), ["line 5: u_a2 = -0.5 A^2 is outside [0, 4]"]),
    "all NaN positions": (spoil(2, "nan"), ["phase 1 (triangle): 0 valid position samples"]),
    # 1e300 m: no position of the 340 mm wire (nominal.wire_length_m, paper Sec. IV)
    "huge position": (
        spoil(2, "1e300", 12),
        ["line 14: position_m = 1e+300 m", "not a position a 340 mm wire can have"],
    ),
}


def test_the_clean_excitation_passes_the_checks(tmp_path):
    rec = read_excitation(excitation_csv(tmp_path / "ok.csv"))
    identify.check_record(rec, params.Params())  # no exception: each refusal below is the edit


@pytest.mark.parametrize("case", list(IDENTIFY_BAD))
def test_identify_refuses_data_no_wire_has(tmp_path, case):
    edit, words = IDENTIFY_BAD[case]
    path = excitation_csv(tmp_path / "bad.csv", edit)
    refused(cli("identify", str(path)), f"{path}, ", *words)


def test_identify_binary_garbage(tmp_path):
    data = random.Random(0).randbytes(4096)
    path = tmp_path / "garbage.csv"
    path.write_bytes(data)
    try:  # the reference: Python's own UTF-8 decoder says where the first bad byte is
        data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
    refused(cli("identify", str(path)), f"{path}, line {line}: not UTF-8 text")


def test_identify_outputs_never_replace_the_recording_or_its_sidecar(tmp_path):
    path = excitation_csv(tmp_path / "fit.csv")
    side = tmp_path / "fit.json"
    side.write_text("{}")
    refused(cli("identify", str(path), "--json", str(side)), "is also the recording's sidecar")
    refused(cli("identify", str(path), "--toml", str(path)), "is also the recording")
    assert side.read_text() == "{}"


# -- serve ------------------------------------------------------------------------------------
def test_serve_replay_of_a_binary_file(tmp_path):
    path = tmp_path / "x.csv"
    path.write_bytes(b"time_s,reference_m,position_m\n\x00\xff\xfe")
    refused(cli("serve", "--port", "0", "--replay", str(path)), f"{path}, line 2: not UTF-8")


@pytest.mark.parametrize("port", ["70000", "-1"])
def test_serve_port_out_of_range(port):
    refused(cli("serve", "--port", port), "--port", "a port is 0 (any free one) to 65535")


@pytest.mark.parametrize(
    ("host", "words"),
    [
        ("999.1.1.1", ["--host 999.1.1.1", "not an IPv4 address"]),
        ("", ["--host ''", "empty"]),
        ("192.0.2.1", ["--host 192.0.2.1", "cannot listen there"]),  # TEST-NET-1, RFC 5737
    ],
)
def test_serve_host_that_cannot_be_served(host, words):
    refused(cli("serve", "--host", host, "--port", "0"), *words)


# -- parameters -------------------------------------------------------------------------------
@pytest.mark.parametrize("ts", ["1e-9", "1e-5"])
def test_sample_time_below_what_the_loop_can_run(ts):
    # the 1 ms floor of loop.ts_s: docs/parameters.md, measured by bench/engine.py
    refused(cli("run", "--duration", "1", "--set", f"loop.ts_s={ts}"), "loop.ts_s", "[0.001, 1]")


def test_one_millisecond_is_allowed():
    p = params.load(None, ["loop.ts_s=0.001"])  # the 1 kHz loop of a faster rig
    assert p.loop.ts_s == 0.001


# -- help and smaweb params -------------------------------------------------------------------
def test_every_option_of_every_subcommand_has_help():
    sub = next(a for a in parser()._actions if a.choices and isinstance(a.choices, dict))
    missing = [
        f"{name} {a.option_strings or a.dest}"
        for name, p in sub.choices.items()
        for a in p._actions
        if not a.help
    ]
    assert missing == []
    r = cli("run", "--help")
    assert "seconds to run; the first reference period is warm-up" in r.stdout


def test_params_columns_are_aligned_and_ranges_readable():
    r = cli("params")
    assert r.returncode == 0
    lines = r.stdout.splitlines()
    col = lines[0].index("allowed")
    rows = {name: allowed for name, _, _, allowed, _ in params.table()}
    for line in lines[1:]:
        name = line.split()[0]
        assert line.index(rows[name], len(name)) == col, line  # every range starts in one column
    seed = next(line for line in lines if line.startswith("loop.seed "))
    assert "[0, 2147483647]" in seed  # loop.seed's range, 0 .. 2^31 - 1, in full
    assert not re.search(r"\d\.\d+e\+", r.stdout)  # no %g form such as 2.14748e+09


def test_a_recording_error_is_a_value_error():
    # the panels catch the session's refusals as ValueError (panels never import the engine)
    assert issubclass(RecordingError, ValueError)


def test_checks_leave_no_stray_file(tmp_path):
    from smaweb.cli import checks

    checks.writable(tmp_path / "a.json", "--json")
    checks.folder(tmp_path / "plots", "--plot")
    assert os.listdir(tmp_path) == []  # tried for real, removed at once


# -- issue 17: the rough edges of the command line --------------------------------------------
def one_line(r: subprocess.CompletedProcess, *words: str) -> None:
    """``refused`` with the message on one line (argparse's usage lines before it aside)."""
    refused(r, *words)
    lines = [x for x in r.stderr.splitlines() if x.startswith("smaweb")]
    assert len(lines) == 1 and all(w in lines[0] for w in words), r.stderr


HUGE = "9" * 400  # a whole number no float holds (the largest float is about 1.8e308)


def test_a_number_too_large_for_any_float_is_refused(tmp_path):
    one_line(
        cli("params", "--set", f"controller.k1={HUGE}"),
        "controller.k1 = 999",
        "400 digits",
        "too large",
        "(0, 1e9]",
    )
    toml = tmp_path / "big.toml"
    toml.write_text(f"[controller]\nk1 = {HUGE}\n")
    one_line(cli("params", "--config", str(toml)), "controller.k1", "400 digits", "too large")


def test_rig_emulator_on_a_port_in_use_is_refused():
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        one_line(
            cli("rig-emulator", "--tcp", str(port)),
            f"--tcp {port}",
            "cannot listen on 127.0.0.1",
            "choose another port",
        )


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--tcp", "70000"], ["--tcp", "a port is 0 (any free one) to 65535"]),
        (["--tcp", "-1"], ["--tcp", "a port is 0 (any free one) to 65535"]),
        (["--limit-a", "nan"], ["--limit-a", "above 0 and at most 2 A"]),
        (["--limit-a", "-0.1"], ["--limit-a", "above 0 and at most 2 A"]),
    ],
)
def test_rig_emulator_port_and_limit_out_of_range(args, words):
    one_line(cli("rig-emulator", *args), *words)


def test_a_sweep_above_the_points_bound_says_its_cost_and_needs_yes():
    grid = [
        "--grid",
        "plant.load_kg=0.1:1.0:1000",
        "--grid",
        "reference.frequency_hz=1/30:1/10:1000",
    ]
    r = cli("sweep", *grid)
    # 10^6 points x 3 controllers; a run lasts (1 + 3 periods) / f: sum of 4/f over the
    # frequencies, times 1000 loads, times 3, at 2000 simulated s per wall s (bench/sweep.py)
    sim = 3 * 1000 * sum(4 / f for f in np.linspace(1 / 30, 1 / 10, 1000))
    one_line(
        r,
        "1000000 points x 3 controllers x 1 seed = 3000000 runs",
        f"{sim:.3g} simulated s",
        "on 2 workers",
        "above 10000 points",
        "--yes",
    )
    # with --yes it goes on to the checks of the values (one refused here, so nothing runs)
    r = cli("sweep", *grid, "--grid", "controller.k1=-1", "--yes")
    one_line(r, "--grid controller.k1", "out of range")


def test_identify_refuses_more_samples_than_its_bound_unless_yes(tmp_path):
    path = tmp_path / "long.csv"
    n = 600_001  # cli/identify.py MAX_SAMPLES + 1
    with path.open("w") as f:
        f.write("time_s,u_a2,position_m\n5e-3,5,0\n")  # u = 5 A^2: a current no run commands
        f.writelines(f"{0.005 * k:.3f},0.01,0.001\n" for k in range(2, n + 1))
    one_line(
        cli("identify", str(path)),
        f"{path}: more than 600000 samples",
        "--yes",
        "0.12 ms of identification per sample",
    )
    # with --yes the whole file is read, and its data checked (refused at line 2, so no fit)
    one_line(cli("identify", str(path), "--yes"), "line 2: u_a2 = 5.0 A^2 is outside [0, 4]")
