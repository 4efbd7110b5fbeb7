"""``SerialRig``: the real rig over pyserial, behind the same PlantInterface as the simulation.

A reader thread owns the connection (pyserial's ``threaded.ReaderThread`` is the model): it opens
``serial.serial_for_url`` (a device path, ``socket://``, ``rfc2217://``, ``loop://``), runs the
version handshake, parses frames as they come and reconnects with back-off when the port goes
away or falls silent. The engine thread calls ``sample()`` and ``command(u)``; writes go under a
lock. ``command`` waits (bounded) for the next telemetry, so a loop around ``ClosedLoop.step`` is
paced by the device clock. Any fault sends u = 0 at once; ``close`` sends u = 0 last.
"""

from __future__ import annotations

import collections
import logging
import math
import random
import threading
import time
from dataclasses import dataclass

import serial
import serial.rfc2217

from ..engine.params import Params
from ..engine.plant import LinkState, LinkStatus, Sample
from . import protocol as pr

BACKOFF_S = (0.05, 1.0)  # first and longest wait between reconnection attempts
SILENCE_S = 0.5  # no telemetry for this long on an open port: reconnect (and re-handshake)
WRITE_TIMEOUT_S = 0.1  # a device that takes no bytes for this long is a fault

HANDSHAKE_S = 0.3  # wait for HELLO_ACK per attempt; three attempts
STATES = ("handshake", "connected", "fault", "reconnecting", "closed")

log = logging.getLogger(__name__)


def open_port(url: str, baudrate: int):
    """``serial_for_url`` with a write timeout where the port has one. pyserial's ``rfc2217://``
    client refuses any (NotImplementedError at open): there a stalled peer is caught by the
    telemetry deadline instead, and the socket's buffer holds seconds of 5 ms commands."""
    ser = serial.serial_for_url(url, baudrate=baudrate, timeout=0.02, do_not_open=True)
    if not isinstance(ser, serial.rfc2217.Serial):
        ser.write_timeout = WRITE_TIMEOUT_S
    ser.open()
    return ser


class _Lost(Exception):
    """The connection has to be given up (silence)."""


class _Mismatch(_Lost):
    """The device is not one this host can drive (version, period): stay in "fault"."""


@dataclass(frozen=True)
class _Rx:
    """One accepted or rejected telemetry frame, in host units and host time."""

    n: int  # running count of telemetry received, to tell a fresh one
    t_s: float  # continuous device time, s
    position_m: float
    current_a: float
    ok: bool
    seq: int
    status: int


class SerialRig:
    """A rig on a serial URL; ``ts_s``, ``sample()``, ``command(u)``, ``reset()`` as the plant.

    Parameters
    ----------
    url : str
        Anything ``serial.serial_for_url`` opens: ``/dev/ttyACM0``, ``socket://host:port``,
        ``rfc2217://host:port``, ``loop://``.
    params : Params
        ``loop.ts_s`` (expected telemetry period), ``controller.u_max`` (host current cap, A^2),
        ``plant.pulley_radius_m`` (counts to metres), ``nominal.wire_length_m`` (position range).
    baudrate : int
        For a UART; USB CDC, sockets and ``loop://`` ignore it.
    grace_s : float
        How long past its due time (last arrival + Ts) a telemetry may come before it is late;
        one period by default.
    clock : callable
        Monotonic seconds, for the deadlines and the round-trip times.

    The link is read from ``state`` ("handshake", "connected", "fault", "reconnecting",
    "closed"), ``reason`` (a sentence), ``stats()`` (a dict of both and every counter) and
    ``events`` (the last 200 state changes with their wall time).
    """

    paced = True  # command() waits for the device: a loop around it needs no sleep of its own

    def __init__(self, url: str, params: Params, *, baudrate: int = 921600,
                 grace_s: float | None = None, clock=time.monotonic):  # fmt: skip
        self.url, self.params, self.baudrate, self.clock = url, params, baudrate, clock
        self.ts_s = params.loop.ts_s
        self.u_max = params.controller.u_max
        self.grace_s = self.ts_s if grace_s is None else grace_s
        self.position_limit_m = params.nominal.wire_length_m  # farther than the wire is long
        self.current_limit_a = 1.25 * math.sqrt(self.u_max)  # 25 % above what the host asks
        self.step_m = 2 * math.pi * params.plant.pulley_radius_m / 2**params.plant.encoder_bits
        self.device: pr.HelloAck | None = None
        self.state, self.reason = "reconnecting", "not yet connected"
        self.events: collections.deque = collections.deque(maxlen=200)
        self.rtt_s: collections.deque = collections.deque(maxlen=100_000)
        self.counters = dict.fromkeys(
            ("frames", "crc_errors", "framing_errors", "late", "missed", "out_of_range",
             "reconnects", "stale", "commands", "write_errors", "write_timeouts", "not_ok_samples",
             "device_watchdog_trips", "device_overcurrent", "device_bad_frames"), 0,
        )  # fmt: skip
        self.parser = pr.FrameParser()
        self._cv = threading.Condition()
        self._wlock = threading.Lock()
        self._ser = None
        self._closing = False
        self._halt = threading.Event()  # set by close(): cuts a back-off wait short
        self._seq = 0
        self.cmd_seq = 0  # seq of the last COMMAND command() sent
        self.tel_seq = 0  # seq of the telemetry the last sample() returned
        self._rx: _Rx | None = None
        self._taken = 0
        self._deadline = clock() + self.ts_s + self.grace_s
        self._session: dict = {}
        self._t_s, self._arrival, self._last_ok, self._extra = 0.0, None, False, 0
        self._pings: dict[int, float] = {}
        self._connected_once = False
        self._thread = threading.Thread(target=self._run, name="smaweb-rig", daemon=True)

    # ----- the PlantInterface, called by the engine thread
    def open(self, timeout_s: float = 0.0) -> bool:
        """Start the link (its reader thread); True if connected within ``timeout_s``."""
        if not self._thread.is_alive() and not self._closing:
            self._thread.start()
        if timeout_s > 0:
            return self.wait_state("connected", timeout_s)
        return self.state == "connected"

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def truth(self) -> None:
        return None

    def retune(self, p: Params) -> None:
        """A real wire cannot be retuned."""

    def link(self) -> LinkStatus:
        with self._cv:
            st = self.stats()
            counters = {k: v for k, v in st.items() if k not in ("state", "reason", "url")}
            return LinkStatus(LinkState[self.state.upper()], self.reason, self.url,
                              self.tel_seq, self.cmd_seq, counters, tuple(self.events))  # fmt: skip

    def sample(self) -> Sample:
        """The latest telemetry as a Sample (device time); ok=False if none new or rejected."""
        with self._cv:
            rx = self._rx
            if rx is not None and rx.n != self._taken and rx.ok and self.state == "connected":
                self._taken, self.tel_seq, self._last_ok, self._extra = rx.n, rx.seq, True, 0
                return Sample(rx.t_s, rx.position_m, rx.current_a, True)
            self.counters["not_ok_samples"] += 1
            self._last_ok = False
            if rx is not None:
                self._taken = rx.n
            self._extra += 1  # no device time this period: extrapolate by whole periods
            pos, cur = (rx.position_m, rx.current_a) if rx else (math.nan, 0.0)
            return Sample(self._t_s + self._extra * self.ts_s, pos, cur, False)

    def command(self, u: float) -> None:
        """Send u = i^2 (A^2, capped to [0, u_max]; 0 after a bad sample), await the next."""
        if not (math.isfinite(u) and self._last_ok):
            u = 0.0
        seq = self._send(min(max(u, 0.0), self.u_max))
        if seq is not None:
            self.cmd_seq = seq  # the controller's command, not a safety zero sent since
        self._wait_next()

    def reset(self) -> None:
        """The physics of a rig cannot be reset: the current goes to zero."""
        self._send(0.0)

    def close(self) -> None:
        """u = 0 to the device, then stop the reader thread and close the port."""
        self._send(0.0)
        self._closing = True
        self._halt.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._set_state("closed", "closed by the host")

    # ----- accessors for the dashboard
    def stats(self) -> dict:
        """Link state, its reason and every counter, as plain values (a copy)."""
        with self._cv:
            out = {"state": self.state, "reason": self.reason, "url": self.url}
            out.update(self.counters)
            out.update(frames=self.parser.frames, crc_errors=self.parser.crc_errors,
                       framing_errors=self.parser.framing_errors)  # fmt: skip
        return out

    def wait_state(self, state: str, timeout: float) -> bool:
        """Block until the link is in ``state`` (e.g. "connected") or ``timeout`` s passed."""
        end = self.clock() + timeout
        with self._cv:
            while self.state != state:
                left = end - self.clock()
                if left <= 0:
                    return False
                self._cv.wait(left)
        return True

    def ping(self, timeout: float = 0.1) -> float | None:
        """Round trip of one HEARTBEAT, s; None if no echo within ``timeout``."""
        token = random.getrandbits(32)
        n = len(self.rtt_s)
        with self._cv:
            self._pings[token] = self.clock()
        if not self._write(pr.encode(pr.Heartbeat(token))):
            return None
        end = self.clock() + timeout
        with self._cv:
            while len(self.rtt_s) == n and self.clock() < end:
                self._cv.wait(end - self.clock())
            self._pings.pop(token, None)
            return self.rtt_s[-1] if len(self.rtt_s) > n else None

    # ----- writing
    def _write(self, frame: bytes, count: str | None = None) -> bool:
        with self._wlock:
            return self._write_locked(frame, count)

    def _write_locked(self, frame: bytes, count: str | None) -> bool:
        ser = self._ser
        if ser is None or self.state not in ("connected", "fault"):
            return False
        try:
            ser.write(frame)
        except serial.SerialTimeoutException:
            # pyserial raises this after a complete os.write too if the thread was kept from
            # running past the timeout: the frame may well have gone out
            self.counters["write_timeouts"] += 1
        except (serial.SerialException, OSError):
            self.counters["write_errors"] += 1
            return False
        if count:
            self.counters[count] += 1
        return True

    def _send(self, u: float) -> int | None:
        """One COMMAND of u (A^2); its seq if it went to the port. The seq is taken and the
        frame written under one lock, so commands reach the device in seq order."""
        ua = pr.current_to_ua(u)
        with self._wlock:
            self._seq = (self._seq + 1) & 0xFFFF
            frame = pr.encode(pr.CurrentCommand(self._seq, pr.ENABLE if ua else 0, ua))
            return self._seq if self._write_locked(frame, "commands") else None

    def _wait_next(self) -> None:
        """Until a telemetry newer than the last sample arrives, the link drops, or the period's
        deadline passes (then it counts as late, and u = 0 goes out at once)."""
        with self._cv:
            up = self.state in ("connected", "fault")
            while self._rx is None or self._rx.n == self._taken:
                now = self.clock()
                if up and self.state not in ("connected", "fault"):  # lost: no need to wait
                    self._deadline = now + self.ts_s
                    return
                if now >= self._deadline:
                    break
                self._cv.wait(self._deadline - now)
            else:
                return
            self._deadline = max(self._deadline + self.ts_s, now + 0.5 * self.ts_s)
            if not up:
                return  # no link: this only paces the loop
            self.counters["late"] += 1
            self._set_state("fault", "telemetry late")
        self._send(0.0)

    # ----- the reader thread
    def _set_state(self, state: str, reason: str) -> None:
        with self._cv:
            if (state, reason) != (self.state, self.reason):
                self.events.append({"wall": time.time(), "state": state, "reason": reason})
            self.state, self.reason = state, reason
            self._cv.notify_all()

    def _run(self) -> None:
        backoff = BACKOFF_S[0]
        while not self._closing:
            try:
                ser = open_port(self.url, self.baudrate)
            except Exception as e:  # noqa: BLE001 - any driver's refusal is shown, then retried
                self._set_state("reconnecting", f"cannot open: {e}")
                self._halt.wait(backoff)
                backoff = min(2 * backoff, BACKOFF_S[1])
                continue
            try:
                self._ser = ser
                if self._handshake(ser):
                    backoff = BACKOFF_S[0]
                    self._read_loop(ser)
            except _Mismatch:
                backoff = BACKOFF_S[1]  # the state says why; try again now and then (reflashed?)
            except (serial.SerialException, OSError, _Lost) as e:
                if not self._closing:
                    self._set_state("reconnecting", f"link lost: {e}")
            except Exception as e:  # noqa: BLE001 - the reader must not die silently
                log.exception("rig reader failed")
                self._set_state("reconnecting", f"reader failed: {type(e).__name__}: {e}")
            finally:
                with self._wlock:
                    self._ser = None
                ser.close()
            if not self._closing:
                self._halt.wait(backoff)
                backoff = min(2 * backoff, BACKOFF_S[1])

    def _read(self, ser) -> list[pr.Message]:
        data = ser.read(ser.in_waiting or 1)
        return self.parser.feed(data) if data else []

    def _handshake(self, ser) -> bool:
        self._set_state("handshake", "HELLO sent")
        ser.reset_input_buffer()
        self.parser.buffer.clear()
        for _ in range(3):
            nonce = random.getrandbits(32)
            ser.write(b"\x00" + pr.encode(pr.Hello(pr.VERSION, nonce)))
            end = self.clock() + HANDSHAKE_S
            while self.clock() < end and not self._closing:
                for m in self._read(ser):
                    if isinstance(m, pr.HelloAck) and m.nonce == nonce:
                        return self._accept(m)
        self._set_state("fault", "no HELLO_ACK from the device")
        return False

    def _accept(self, ack: pr.HelloAck) -> bool:
        if ack.version != pr.VERSION:
            self._set_state("fault", f"device speaks version {ack.version}, host {pr.VERSION}")
            raise _Mismatch("version mismatch")
        if abs(ack.period_us * 1e-6 - self.ts_s) > 1e-6:
            self._set_state("fault", f"device period {ack.period_us} us != Ts {self.ts_s} s")
            raise _Mismatch("period mismatch")
        with self._cv:
            self.device = ack
            self.step_m = 2 * math.pi * self.params.plant.pulley_radius_m / 2**ack.encoder_bits
            self._session = {"seq": None, "t_us": None, "status": 0}
            if self._connected_once:
                self.counters["reconnects"] += 1
            self._connected_once = True
            self._deadline = self.clock() + self.ts_s + self.grace_s
        self._set_state("connected", f"device v{ack.version}, {ack.period_us} us, its limit "
                        f"{ack.current_limit_ua * 1e-6:.3f} A")  # fmt: skip
        return True

    def _read_loop(self, ser) -> None:
        last = self.clock()
        while not self._closing:
            msgs = self._read(ser)
            now = self.clock()
            for m in msgs:
                if isinstance(m, pr.DeviceTelemetry):
                    last = now
                    self._on_telemetry(m, now)
                elif isinstance(m, pr.HeartbeatEcho):
                    self._on_echo(m, now)
            if now - last > SILENCE_S:
                raise _Lost(f"no telemetry for {SILENCE_S} s")

    def _on_echo(self, m: pr.HeartbeatEcho, now: float) -> None:
        with self._cv:
            sent = self._pings.pop(m.token, None)
            if sent is not None:
                self.rtt_s.append(now - sent)
                self._cv.notify_all()

    def _dt(self, tel: pr.DeviceTelemetry, now: float) -> float:
        """Device-clock time since the previous telemetry, s (the first of a session: wall)."""
        s = self._session
        if s["t_us"] is None:
            return 0.0 if self._arrival is None else max(now - self._arrival, self.ts_s)
        return ((tel.t_us - s["t_us"]) & 0xFFFFFFFF) * 1e-6

    def _on_telemetry(self, tel: pr.DeviceTelemetry, now: float) -> None:
        with self._cv:
            s, c = self._session, self.counters
            gap = None if s["seq"] is None else (tel.seq - s["seq"]) & 0xFFFF
            if gap is not None and (gap == 0 or gap > 0x8000):
                c["stale"] += 1  # a repeat or an older one overtaken: nothing new in it
                return
            c["missed"] += gap - 1 if gap else 0
            s["seq"] = tel.seq
            dt = self._dt(tel, now)
            pos, cur = tel.counts * self.step_m, tel.current_ua * 1e-6
            time_ok = s["t_us"] is None or 0.0 < dt <= 1.0  # the device clock moves forward
            if time_ok:
                s["t_us"] = tel.t_us
                self._t_s += dt
            ok = time_ok and abs(pos) <= self.position_limit_m and cur <= self.current_limit_a
            rising = tel.status & ~s["status"]
            c["device_watchdog_trips"] += bool(rising & pr.ST_WATCHDOG)
            c["device_overcurrent"] += bool(rising & pr.ST_OVERCURRENT)
            c["device_bad_frames"] = tel.bad_frames
            s["status"] = tel.status
            c["out_of_range"] += not ok
            n = (self._rx.n if self._rx else 0) + 1
            self._rx = _Rx(n, self._t_s, pos, cur, ok, tel.seq, tel.status)
            self._arrival = now
            self._deadline = now + self.ts_s + self.grace_s
            if not ok:
                self._set_state("fault", f"telemetry out of range: {pos:.4g} m, {cur:.4g} A")
            elif self.state == "fault":
                self._set_state("connected", "telemetry good again")
            self._cv.notify_all()
        if not ok:
            self._send(0.0)
