"""The unchanged host against the compiled firmware in simavr: ``SerialRig`` and ``smaweb run``,
``smaweb excite`` on its pty, exactly as on the Python emulator or a board (no branch for any).
"""

from __future__ import annotations

import math
import re
import subprocess

import numpy as np
import pytest

from smaweb.engine import params
from smaweb.engine.closedloop import ClosedLoop
from smaweb.rig.serial_rig import SerialRig
from tests.rig.procs import PY, TS, emulator_pauses, finish, read_csv


def firmware_pauses(p) -> int:
    """Stop a firmware emulator: how many times it fell more than 5 ms behind the wall clock
    and paused its world (its end-of-run counter: the machine's load, apart from the link)."""
    p.terminate()
    p.wait(timeout=20)
    with open(p.err_path) as f:
        return int(re.search(r"pauses (\d+)", f.read()).group(1))


def device(procs, tmp_path, build, kind: str) -> str:
    """The URL of one device: the firmware (v2 or its v1 build) or the Python emulator."""
    link = tmp_path / kind
    if kind == "firmware":
        return procs.firmware(build.elf, link)[1]
    if kind == "firmware-v1":
        return procs.firmware(build.v1, link)[1]
    return procs.emulator(link, "--protocol", "1" if kind == "emulator-v1" else "2")[1]


@pytest.mark.parametrize(
    ("kind", "host_version"),
    [("firmware", 1), ("firmware-v1", 2), ("emulator-v1", 2), ("emulator", 1), ("firmware", 2)],
)
def test_a_version_1_peer_works_against_a_version_2_one(procs, tmp_path, build, kind, host_version):
    url = device(procs, tmp_path, build, kind)
    p = params.Params()
    rig = SerialRig(url, p, version=host_version)
    try:
        assert rig.open(10.0), rig.link()
        cl = ClosedLoop(p, rig)
        recs: list = []
        while sum(r.ok for r in recs) < 300 and len(recs) < 3000:  # 1.5 s of samples
            recs.append(cl.step()[0])  # closed loop, heating from rest
        agreed = rig.connection.device.version
    finally:
        rig.close()
    # negotiated in HELLO: the lower of the two versions, and the loop running on it
    assert agreed == min(host_version, 1 if kind.endswith("v1") else 2)
    ok = [r for r in recs if r.ok]
    assert len(ok) == 300 and max(r.i_meas for r in ok) > 0.1  # the loop drove the wire
    r_ohm = [r.R_meas for r in ok if math.isfinite(r.R_meas)]
    if agreed == 1:
        assert not r_ohm  # version 1 has no resistance: nan, never a made-up value
    else:  # the simulated wire: 80 micro-ohm cm x 0.34 m / 4.909e-8 m^2 = 5.541 ohm in
        # martensite, 100 micro-ohm cm (x 1.25) = 6.926 ohm in austenite (plant.resistivity_*),
        # each read within 2 % (the device's 10-bit readings)
        lo, hi = 0.98 * 5.541, 1.02 * 6.926
        assert len(r_ohm) > 100 and all(lo < x < hi for x in r_ohm), (min(r_ohm), max(r_ohm))


def test_closed_loop_through_the_firmware_matches_the_python_emulator(procs, tmp_path, build):
    # 1/20 Hz, 0.5 kg, seed 0 (the defaults): four reference periods, one warm-up and three
    # measured (smaweb run's summary), in real time: no speed factor, so every timeout of the
    # host and every device time is what it is on a bench. One device after the other: side by
    # side, two hosts and two devices in real time on 2 cores lost 67-114 periods each and
    # reconnected once each (measured). The devices' plant has its encoder noise off: the two
    # sample it on different schedules (each period, each 5 ms harness step), so the same seed
    # gives two different noise paths, whose spread alone moved Err_track 0.097-0.113 mm
    # between two runs of the same emulator (measured); without it the runs differ only in the
    # device (its current regulation, encoder decoding, timing) and in the runs' timing.
    duration, quiet = 80.0, "plant.noise=false"
    periods = duration / TS
    start = {
        "emulator": lambda d: procs.emulator(d / "rig", "--set", quiet),
        "firmware": lambda d: procs.firmware(build.elf, d / "rig", "--set", quiet),
    }
    stop = {"emulator": lambda p: emulator_pauses(p)[0], "firmware": firmware_pauses}
    out, lost = {}, {}
    for kind in start:
        d = tmp_path / kind
        d.mkdir()
        dev, url = start[kind](d)
        out[kind] = finish(procs.run(url, duration, d), d, 150)[0]
        # periods the machine did not run in real time: a device pausing its world, a host's
        # sample coming late (each costs the wire a period of u = 0)
        lost[kind] = stop[kind](dev) + out[kind]["link"]["not_ok_samples"]
        # Measured in 60 s runs: 9-24 lost periods moved Err_track within 6 % of the runs that
        # lost none (0.111-0.120 mm for the emulator), 35 lost (0.29 %) moved it to 0.139 mm
        # (+22 %). Beyond 0.25 % the condition is not the one simulated: the machine was not
        # quiet, and the comparison would not be one; so the second run is not started
        if lost[kind] > 0.0025 * periods:
            pytest.skip(f"machine not quiet: periods lost {lost} of {periods:.0f}")
    err = {k: o["rows"][0]["err_amsfc_mm"] for k, o in out.items()}
    link = out["firmware"]["link"]
    print(f"Err_track AM-SFC: {err}, periods lost: {lost}")  # for the closing note (-s)
    # the issue: "within 10 % of the Python emulator's Err_track on the same plant and seed"
    # (measured in 60 s runs: firmware 0.109-0.111 mm, emulator 0.111-0.120 mm, 2-9 % apart)
    assert abs(err["firmware"] - err["emulator"]) <= 0.10 * err["emulator"], (err, lost)
    assert link["frames"] > 0.97 * periods and link["device_bad_frames"] == 0
    assert link["crc_errors"] == link["framing_errors"] == link["out_of_range"] == 0
    assert link["device_heat_trips"] == link["device_watchdog_trips"] == 0


def test_excite_records_the_firmware_following_the_input(procs, tmp_path, build):
    # the Fig. 4 input, shortened to 8 s: a 4 s triangle and four 1 s sines, played open loop
    # through the firmware (the host only forwards u, a period at a time)
    log = tmp_path / "fw.csv"
    fw, url = procs.firmware(build.elf, tmp_path / "rig", "--log", str(log))
    out = tmp_path / "excite.csv"
    sets = ["excite.triangle_period_s=4"] + [f"excite.sine{k}_s=1" for k in range(1, 5)]
    cmd = [*PY, "excite", "--rig", url, "--out", str(out)] + [a for s in sets for a in ("--set", s)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    pauses = firmware_pauses(fw)  # stops it: its log is complete
    tripped = [x for x in read_csv(log) if x["kind"] == "tel" and int(x["status"]) & 0x02]
    rows = read_csv(out)
    ok = np.array([x["ok"] == "1" for x in rows])
    # the host answered too late for the device, or the emulated device's world paused (the
    # harness kept from running for more than 5 ms, which no board does: the host's commands
    # then arrive in a burst; one loaded run read one PWM cycle at 0 A there, 0.25 A asked)
    if tripped or pauses or ok.sum() < 0.9 * len(rows):
        pytest.skip(
            f"machine overloaded: {ok.sum()} of {len(rows)} samples on time, "
            f"{len(tripped)} periods of the device's watchdog, {pauses} pauses of the device"
        )
    u = np.array([float(x["u_a2"]) for x in rows])
    i = np.array([float(x["current_a"]) for x in rows])
    # each sample's measured current is the RMS of the PWM cycle the device was in at the
    # sample: the set-point of the command before it, or of the one before that when the host
    # answered after the next period had begun; within 2 % where the pulse is long enough to
    # be measured: 40 us of the 1 ms cycle (config.h MEASURE_MIN_TICKS), i = I_on sqrt(0.04),
    # 0.18 A at the simulated circuit's highest on-current, 6.0 V over 6.72 ohm cold (board.h)
    last, before = np.sqrt(u[1:-1]), np.sqrt(u[:-2])
    on = (np.minimum(last, before) > 0.18) & ok[2:] & ok[1:-1] & ok[:-2]
    off = np.minimum(np.abs(i[2:] - last), np.abs(i[2:] - before))
    assert on.sum() > 400 and np.all(off[on] <= 0.02 * last[on]), np.max(off[on] / last[on])
