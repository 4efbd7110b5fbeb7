"""The rig over a real pseudo-terminal: ``smaweb rig-emulator --pty`` in a subprocess.

No mock of the link anywhere: the emulator is the simulated plant behind the protocol in its own
process, the host is ``smaweb run`` in another (or SerialRig / raw pyserial in this one).
Time limits asserted are only the safety deadlines of issue 4 (two periods to the safe state,
the 50 ms device watchdog), measured in control periods or in device time where possible.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import select
import signal
import socket
import subprocess
import sys
import threading
import time
import tty

import numpy as np
import pytest
import serial
import serial.rfc2217

from smaweb.cli import run as runner
from smaweb.engine import params
from smaweb.engine.closedloop import ClosedLoop
from smaweb.engine.plant import SimulatedPlant
from smaweb.rig import protocol as pr
from smaweb.rig.serial_rig import SerialRig

TS = 0.005  # loop.ts_s, the paper's 5 ms sample time
PY = [sys.executable, "-m", "smaweb"]


class Procs:
    """Subprocesses started by a test, each killed at teardown if still alive."""

    def __init__(self) -> None:
        self.all: list[subprocess.Popen] = []

    def emulator(self, link, *extra: str) -> tuple[subprocess.Popen, str]:
        cmd = [*PY, "rig-emulator", "--pty", "--link", str(link), *extra]
        err_path = f"{link}.{len(self.all)}.err"  # a file: a pipe nobody reads could fill up
        with open(err_path, "w") as err:
            p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
        p.err_path = err_path
        self.all.append(p)
        ready, _, _ = select.select([p.stdout], [], [], 20.0)
        assert ready, "the emulator printed no path within 20 s"
        return p, p.stdout.readline().strip()

    def run(self, rig: str, duration: float, tmp_path, *sets: str) -> subprocess.Popen:
        cmd = [*PY, "run", "--rig", rig, "--duration", str(duration), "--json",
               str(tmp_path / "run.json"), "--record", str(tmp_path / "rec.csv")]  # fmt: skip
        for s in sets:
            cmd += ["--set", s]
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.all.append(p)
        return p

    def close(self) -> None:
        for p in self.all:
            if p.poll() is None:
                p.kill()
            p.wait()
            for f in (p.stdout, p.stderr):
                if f:
                    f.close()


@pytest.fixture
def procs():
    ps = Procs()
    yield ps
    ps.close()


def finish(p: subprocess.Popen, tmp_path, timeout: float) -> tuple[dict, str, list[dict]]:
    _, err = p.communicate(timeout=timeout)
    assert p.returncode == 0, err
    out = json.loads((tmp_path / "run.json").read_text())["run"]
    with open(tmp_path / "rec.csv") as f:
        rows = list(csv.DictReader(f))
    return out, err, rows


def wait_for_commands(log_path, n: int, timeout: float = 20.0) -> None:
    """Until the emulator's log shows n commands from the host."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if log_path.exists() and log_path.read_text().count("\ncmd,") >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"fewer than {n} commands reached the emulator in {timeout} s")


def test_tracking_through_the_emulator_matches_direct_simulation(procs, tmp_path):
    sets = ("reference.frequency_hz=0.1",)
    em, url = procs.emulator(tmp_path / "rig")
    # four reference periods at 0.1 Hz: one warm-up, three measured (21). Each period lost to
    # the machine (u = 0 for it, issue 4's rule for late telemetry) moves Err_track by an amount
    # that depends on where it falls, on the edge of saturation or not; more measured periods
    # average that out (with one, a few per cent of lost periods moved it by up to 15 %).
    duration = 40.0
    out, _, _ = finish(procs.run(url, duration, tmp_path, *sets), tmp_path, 90)
    em.terminate()
    em.wait(timeout=10)
    with open(em.err_path) as f:
        pauses = int(re.search(r"pauses (\d+)", f.read()).group(1))
    # Periods the machine did not run in real time, on either side: the emulator was kept from
    # running for more than a period (its world paused), or the host's sample came late (it
    # sent u = 0 for that period). Unloaded this machine loses about 2 % of periods; beyond 3 %
    # the condition is no longer the one simulated (seen: 3.9 % lost gave Err_track +30 %).
    lost = pauses + out["link"]["not_ok_samples"]
    if lost > 0.03 * duration / TS:
        pytest.skip(f"machine overloaded: {lost} of {duration / TS:.0f} periods lost "
                    f"({pauses} emulator pauses)")  # fmt: skip
    p = params.load(None, list(sets))
    cl = ClosedLoop(p, SimulatedPlant(p))
    recs = [cl.step()[0] for _ in range(round(duration / TS))]
    direct = runner.summarise(
        {
            k: np.array([getattr(r, k) for r in recs], dtype=float)
            for k in ("t", "y", "r", "ok", "saturated", "compensated")
        },
        p,
    )
    err_rig, err_sim = out["rows"][0]["err_amsfc_mm"], direct["err_amsfc_mm"]
    assert out["rows"][0]["err_sfc_mm"] is None  # only the controller that ran is filled
    # issue 4: "an Err_track within 20 % of the same condition in direct simulation"
    assert abs(err_rig - err_sim) <= 0.20 * err_sim, (err_rig, err_sim, out["link"])
    link = out["link"]
    assert link["frames"] > 0.9 * duration / TS  # one telemetry a period, a few may be late
    assert link["crc_errors"] == link["out_of_range"] == link["reconnects"] == 0


def test_killing_the_emulator_is_safe_and_a_restart_reconnects(procs, tmp_path):
    link, log = tmp_path / "rig", tmp_path / "emu.csv"
    em, url = procs.emulator(link, "--log", str(log))
    run = procs.run(url, 7.0, tmp_path)
    wait_for_commands(log, 200)  # 200 periods = 1 s of closed loop before the fault
    os.kill(em.pid, signal.SIGKILL)
    killed = time.time()
    time.sleep(1.0)  # one second without a device, then a new one on the same --link
    procs.emulator(link)
    out, err, rows = finish(run, tmp_path, 30)
    lost = [e for e in out["safe_state"] if e["first_bad_wall"] >= killed - TS]
    assert lost, out["safe_state"]
    e = lost[0]
    assert e["state"] == "reconnecting"
    # issue 4: "killing the emulator mid-run puts the host in the safe state within two
    # periods", counted in control periods: the first period without a valid sample commands 0
    assert e["periods_to_safe"] <= 2
    # and in wall time from the kill: two periods, plus 40 ms for a loaded 2-core machine to
    # deliver the hang-up and schedule the two threads; 50 ms in all is the device watchdog's
    # own time (docs/rig-protocol.md), which the host must not be slower than.
    assert e["safe_wall"] - killed <= 2 * TS + 0.040, e["safe_wall"] - killed
    assert all(float(r["u_a2"]) == 0.0 for r in rows if e["first_bad_wall"] <= float(r["wall_s"])
               and r["link_state"] == "reconnecting")  # fmt: skip
    assert "safe state u = 0" in err and "reconnecting" in err
    # "restarting it reconnects without user action": the link came back and samples flowed
    assert out["link"]["reconnects"] >= 1 and e["recovered"]
    assert out["link"]["state"] in ("connected", "fault")  # up at the end ("fault": one late)
    after = [r for r in rows if float(r["wall_s"]) > killed + 1.0 and r["ok"] == "1"]
    assert len(after) > 100  # of the 5 s left after the restart, at least 0.5 s of samples


def test_bad_frames_from_the_device_are_counted_dropped_and_never_acted_on(procs, tmp_path):
    log = tmp_path / "emu.csv"
    faults = ("garbage:1.0:0.4", "truncate:1.4:0.3", "crc:1.7:0.3:0.5", "range:2.0:0.2")
    extra = [a for f in faults for a in ("--fault", f)]
    _, url = procs.emulator(tmp_path / "rig", "--log", str(log), *extra)
    out, err, rows = finish(procs.run(url, 3.0, tmp_path), tmp_path, 30)
    link = out["link"]
    assert link["crc_errors"] > 0 and link["framing_errors"] > 0 and link["out_of_range"] > 0
    with open(log) as f:
        emu = list(csv.DictReader(f))
    sent = {int(r["seq"]): int(r["counts"]) for r in emu if r["kind"] == "tel"}
    step_m = 2 * math.pi * 0.01 / 2**12  # plant.pulley_radius_m 10 mm, 12-bit encoder
    used = [r for r in rows if r["ok"] == "1"]
    # every sample the controller used is a telemetry the device sent, value for value: no
    # corrupted frame was taken for a good one ...
    assert used and all(float(r["position_m"]) == sent[int(r["tel_seq"])] * step_m for r in used)
    # ... and none of the impossible positions of the "range" fault (2**31 - 1 counts) got in
    assert max(abs(float(r["position_m"])) for r in used) < 0.34  # nominal.wire_length_m
    # every command the device received is one the controller computed, or the safe u = 0
    computed = {int(r["cmd_seq"]): pr.current_to_ua(float(r["u_a2"])) for r in rows}
    got = [(int(r["seq"]), int(r["current_ua"])) for r in emu if r["kind"] == "cmd"]
    assert got and all(ua == 0 or computed.get(seq) == ua for seq, ua in got)


def handshake(port: serial.Serial) -> pr.FrameParser:
    port.write(b"\x00" + pr.encode(pr.Hello(pr.VERSION, 99)))
    parser = pr.FrameParser()
    end = time.monotonic() + 5.0
    while time.monotonic() < end:
        if any(isinstance(m, pr.HelloAck) for m in parser.feed(port.read(port.in_waiting or 1))):
            return parser
    raise AssertionError("no HELLO_ACK")


def telemetry(port, parser, seconds: float, each=None) -> list[pr.DeviceTelemetry]:
    out: list[pr.DeviceTelemetry] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for m in parser.feed(port.read(port.in_waiting or 1)):
            if isinstance(m, pr.DeviceTelemetry):
                out.append(m)
                if each:
                    each(m)
    return out


def test_the_device_drops_bad_commands_and_counts_them(procs, tmp_path):
    _, url = procs.emulator(tmp_path / "rig")
    with serial.serial_for_url(url, timeout=0.01) as port:
        parser = handshake(port)
        state = {"seq": 0, "ua": 200_000}

        def keep_commanding(m):  # a valid command every period keeps the watchdog fed
            state["seq"] += 1
            port.write(pr.encode(pr.CurrentCommand(state["seq"], pr.ENABLE, state["ua"])))

        telemetry(port, parser, 0.2, keep_commanding)
        bad = bytearray(pr.pack_body(pr.CurrentCommand(500, pr.ENABLE, 440_000)))
        bad[-1] ^= 0xFF
        wrong = [pr.cobs_encode(bytes(bad)) + b"\x00",  # a bad CRC
                 pr.encode(pr.CurrentCommand(501, pr.ENABLE, 440_000))[:6] + b"\x00",  # truncated
                 bytes([0x17, 0xFE, 0x03, 0x99, 0x42]) + b"\x00"]  # random bytes  # fmt: skip
        port.write(b"".join(wrong))
        state["ua"] = 250_000
        tel = telemetry(port, parser, 0.2, keep_commanding)
    # three frames were sent wrong, three are counted (device rule 3); none was applied
    assert tel[-1].bad_frames == 3
    assert {t.current_ua for t in tel} <= {200_000, 250_000}
    assert not any(t.status & pr.ST_WATCHDOG for t in tel)


def test_the_device_watchdog_trips_when_the_host_stops_sending(procs, tmp_path):
    _, url = procs.emulator(tmp_path / "rig")
    with serial.serial_for_url(url, timeout=0.01) as port:
        parser = handshake(port)
        seq = {"n": 0}

        def command(m):
            if seq["n"] < 60:  # 60 periods = 0.3 s of commands, then the host goes quiet
                seq["n"] += 1
                port.write(pr.encode(pr.CurrentCommand(seq["n"], pr.ENABLE, 300_000)))
            else:  # heartbeats go on: they show the link alive but do not feed the watchdog
                port.write(pr.encode(pr.Heartbeat(m.seq)))

        tel = telemetry(port, parser, 0.8, command)
    last = next(t for t in tel if t.cmd_seq == 60)  # first period after the last command
    trip = next(t for t in tel if t.status & pr.ST_WATCHDOG)
    assert last.current_ua == 300_000 and trip.current_ua == 0
    # device rule 1: current off when no valid command came for 50 ms. The last command
    # arrived in the period before `last`, the rule is checked at each period start, so in
    # device time the trip comes 45-55 ms after `last` (one 5 ms period either way).
    assert 45_000 < trip.t_us - last.t_us <= 55_000, trip.t_us - last.t_us
    after = tel[tel.index(trip) :]
    assert all(t.current_ua == 0 and t.status & pr.ST_WATCHDOG for t in after)


def test_serial_rig_over_tcp_and_loop(procs):
    em = subprocess.Popen([*PY, "rig-emulator", "--tcp", "0"], stdout=subprocess.PIPE,
                          stderr=subprocess.DEVNULL, text=True)  # fmt: skip
    procs.all.append(em)
    url = em.stdout.readline().strip()
    assert url.startswith("socket://127.0.0.1:")
    p = params.Params()
    rig = SerialRig(url, p)
    try:
        assert rig.open(10.0), rig.stats()
        cl = ClosedLoop(p, rig)
        recs = [cl.step()[0] for _ in range(100)]
        assert sum(r.ok for r in recs) > 50  # most of 100 periods bring a sample
        assert rig.ping(1.0) is not None  # the heartbeat echo
    finally:
        rig.close()
    assert rig.stats()["state"] == "closed"
    # loop:// echoes the host's own HELLO back: no HELLO_ACK, so never connected, never a sample
    lo = SerialRig("loop://", p)
    try:
        assert not lo.open(1.2)
        assert not lo.sample().ok
        lo.command(0.1)  # does not raise, sends nothing: the link is not up
        assert lo.stats()["commands"] == 0
    finally:
        lo.close()


def test_sigterm_ends_the_run_with_u_zero_sent(procs, tmp_path):
    log = tmp_path / "emu.csv"
    _, url = procs.emulator(tmp_path / "rig", "--log", str(log))
    run = procs.run(url, 60.0, tmp_path)
    wait_for_commands(log, 400)  # 2 s of closed loop, heating from rest towards the reference
    run.send_signal(signal.SIGTERM)
    out, _, _ = finish(run, tmp_path, 20)
    assert out["stopped_by"] == "SIGTERM" and out["periods"] < 60.0 / TS
    time.sleep(0.1)  # 20 periods: the emulator logs what arrived
    with open(log) as f:
        emu = list(csv.DictReader(f))
    cmds = [r for r in emu if r["kind"] == "cmd"]
    assert any(int(r["current_ua"]) > 0 for r in cmds)  # the loop did drive the wire
    assert int(cmds[-1]["current_ua"]) == 0  # ... and the last word of the host was u = 0
    last = next(i for i, r in enumerate(emu) if r is cmds[-1])
    tel = [r for r in emu[last:] if r["kind"] == "tel"][:5]
    # the current went off by the host's command, before any watchdog (50 ms = 10 periods)
    assert tel and all(int(r["current_ua"]) == 0 and int(r["status"]) & pr.ST_WATCHDOG == 0
                       for r in tel)  # fmt: skip


def test_run_on_the_embedded_simulation(tmp_path, procs):
    out, _, rows = finish(procs.run("sim", 1.0, tmp_path), tmp_path, 60)
    row = out["rows"][0]
    fields = {
        "frequency_hz",
        "load_kg",
        "err_sfc_mm",
        "err_amsfc_mm",
        "reduction_pct",
        "saturation_sfc_pct",
        "saturation_amsfc_pct",
    }  # smaweb experiment track's row
    assert fields <= set(row)
    assert len(rows) == out["periods"] == 200  # 1 s at Ts = 5 ms
    assert "link" not in out and out["safe_state"] == []


def test_a_dropped_link_and_a_stalled_device_are_ridden_out(procs, tmp_path):
    faults = ("drop:0.5:0.3", "stall:1.5:0.8")  # s from the HELLO; the stall outlasts SILENCE_S
    _, url = procs.emulator(tmp_path / "rig", *[a for f in faults for a in ("--fault", f)])
    p = params.Params()
    rig = SerialRig(url, p)
    try:
        assert rig.open(10.0)
        cl = ClosedLoop(p, rig)
        seen, recs = set(), []
        end = time.monotonic() + 3.5  # the faults are over by 2.3 s, then 1.2 s to come back
        while time.monotonic() < end:
            recs.append(cl.step()[0])
            seen.add(rig.state)
        s = rig.stats()
    finally:
        rig.close()
    assert {"connected", "reconnecting", "fault"} <= seen
    # one reconnection after the drop (a hang-up), one after the stall (0.8 s of silence is
    # more than SILENCE_S = 0.5 s, so the host re-opens the port and runs the handshake again)
    assert s["reconnects"] >= 2 and s["late"] >= 1
    assert all(r.u == 0.0 for r in recs if not r.ok)  # no valid sample: u = 0, every period
    # and at the end samples flow again: most of the last 100 periods (0.5 s) bring one
    assert sum(r.ok for r in recs[-100:]) > 50


def test_a_device_of_another_version_is_a_fault():
    # the device end of a real pty played by this test: it answers HELLO with version 2
    master, slave = os.openpty()
    tty.setraw(slave)
    rig = SerialRig(os.ttyname(slave), params.Params())
    rig.open()
    try:
        parser = pr.FrameParser()
        end = time.monotonic() + 5.0
        hello = None
        while hello is None and time.monotonic() < end:
            if select.select([master], [], [], 0.1)[0]:
                hello = next((m for m in parser.feed(os.read(master, 256))
                              if isinstance(m, pr.Hello)), None)  # fmt: skip
        assert hello is not None and hello.version == pr.VERSION
        os.write(master, pr.encode(pr.HelloAck(2, hello.nonce, 5000, 50, 450_000, 12)))
        assert rig.wait_state("fault", 2.0)
        assert "version 2" in rig.reason
        assert not rig.sample().ok  # never a sample from a device it cannot speak to
    finally:
        rig.close()
        os.close(master)
        os.close(slave)


class PtyPort(serial.Serial):
    """A pty has no modem lines (TIOCMGET fails on it): report CTS and DSR up and take DTR and
    RTS without an ioctl, as a USB CDC port (the rig's usual link) behaves."""

    cts = dsr = True
    ri = cd = False

    def _update_dtr_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass


class Rfc2217Bridge:
    """An RFC 2217 server in front of the emulator's pty, as pyserial's
    ``examples/rfc2217_server.py`` (``serial.rfc2217.PortManager``) builds one: a lab shares a
    rig's serial port over the network this way (ser2net, a terminal server)."""

    def __init__(self, pty_path: str):
        self.ser = PtyPort(pty_path, timeout=0.01)
        self.srv = socket.create_server(("127.0.0.1", 0))
        self.port = self.srv.getsockname()[1]
        self.alive, self.lock, self.conn, self.pm = True, threading.Lock(), None, None
        self.clients = 0
        threading.Thread(target=self._accept, daemon=True).start()
        threading.Thread(target=self._device_to_net, daemon=True).start()

    def write(self, data: bytes) -> None:  # PortManager answers the client through this
        with self.lock:
            if self.conn is not None:
                self.conn.sendall(data)

    def _accept(self) -> None:
        while self.alive:
            try:
                conn, _ = self.srv.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self.lock:
                self.conn, self.clients = conn, self.clients + 1
            self.pm = serial.rfc2217.PortManager(self.ser, self)  # negotiates through write()
            while self.alive:
                try:
                    data = conn.recv(1024)
                except OSError:
                    break
                if not data:
                    break
                self.ser.write(b"".join(self.pm.filter(data)))  # telnet options out, bytes on
            with self.lock:
                self.conn = None
            conn.close()

    def _device_to_net(self) -> None:
        while self.alive:
            try:
                data = self.ser.read(self.ser.in_waiting or 1)
                if data and self.pm is not None:
                    self.write(b"".join(self.pm.escape(data)))  # IAC bytes doubled (RFC 854)
            except (serial.SerialException, OSError, TypeError):
                if not self.alive:
                    return  # closed under us: the test is over
                time.sleep(0.01)  # the client went away; the next one is served

    def close(self) -> None:
        self.alive = False
        self.srv.close()
        with self.lock:
            if self.conn is not None:
                self.conn.close()
        self.ser.close()


def test_the_rig_over_rfc2217(procs, tmp_path):
    em, pty_path = procs.emulator(tmp_path / "rig")
    bridge = Rfc2217Bridge(pty_path)
    try:
        duration = 3.0
        out, _, rows = finish(procs.run(f"rfc2217://127.0.0.1:{bridge.port}", duration,
                                        tmp_path), tmp_path, 60)  # fmt: skip
    finally:
        bridge.close()
    link = out["link"]
    # the handshake ran through the telnet layer and telemetry flowed every period (5 ms,
    # loop.ts_s), a few late on a loaded machine; nothing was mangled by the IAC escaping
    assert bridge.clients == 1 and link["reconnects"] == 0
    assert link["frames"] > 0.8 * duration / TS, link
    assert link["crc_errors"] == link["framing_errors"] == link["out_of_range"] == 0, link
    # commands went the other way: the host closed the loop, the current moved
    ok = [r for r in rows if r["ok"] == "1"]
    assert len(ok) > 0.8 * duration / TS
    assert max(float(r["current_a"]) for r in ok) > 0.1  # the heating current, A
