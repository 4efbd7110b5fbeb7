"""``smaweb serve``: the viser dashboard around the real-time engine.

The only module that imports both viser and the engine. Data goes one way (ARCHITECTURE.md):
a panel callback validates and queues a command (:class:`Control`); the engine thread applies it
between two steps; one publisher thread (:class:`Dashboard`) reads telemetry snapshots at about
30 Hz and assigns decimated chart data, readouts and the 3D view inside ``server.atomic()``.
``server.gui`` is shared, so every browser sees and operates the same state.
"""

from __future__ import annotations

import logging
import math
import signal
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import viser

from .engine import background, metrics, recorder, runner
from .engine import params as params_mod
from .engine.loop import Command, Engine
from .panels import (
    charts,
    controller,
    estimator,
    nominal,
    plant,
    recording,
    reference,
    replay,
    run,
    safety,
    testbed,
)
from .panels import experiments as experiments_panel
from .panels.common import Context
from .panels.worker import Worker

log = logging.getLogger("smaweb.server")
PUBLISH_HZ = 30.0
SLOW_EVERY = 6  # readouts, panel states and control mirroring every 6th frame (5 Hz)
TESTBED_EVERY = 3  # the 3D view at 10 Hz: each change makes every browser re-render the scene
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


class Control:
    """Validates changes against the latest accepted parameters and queues them in order."""

    def __init__(self, engine: Engine):
        self.engine = engine
        self.lock = threading.Lock()
        self.shadow = engine.params  # engine.params plus the changes still in the queue
        self.errors: list[str] = []  # refusals found by the engine thread, shown by the publisher

    def get(self, key: str) -> Any:
        section, _, name = key.partition(".")
        return getattr(getattr(self.shadow, section), name)

    def set(self, values: dict[str, Any]) -> str | None:
        with self.lock:
            try:
                self.shadow = params_mod.with_values(self.shadow, values)
            except params_mod.ParamError as e:
                return str(e)
            fut = self.engine.submit(Command("set", values))
        fut.add_done_callback(self._done)
        return None

    def command(self, kind: str, value: Any = None) -> None:
        self.engine.submit(Command(kind, value)).add_done_callback(self._done)

    def _done(self, fut) -> None:  # runs in the engine thread: keep it short
        if fut.exception() is not None:
            with self.lock:
                self.shadow = self.engine.params
            self.errors.append(str(fut.exception()))


def readouts(snap: dict[str, np.ndarray], status: dict[str, Any], window_s: float,
             publish_hz: float) -> str:  # fmt: skip
    """The markdown beside the charts: Err_track (21) for the active controller and the loop."""
    lines = []
    if snap["t"].size:
        active = snap["compensated"][-1] > 0.5
        mask = (snap["compensated"] > 0.5) == active
        name = "AM-SFC" if active else "SFC"
        span = float(snap["t"][mask][-1] - snap["t"][mask][0]) if mask.sum() > 1 else 0.0
        err = metrics.mean_abs_error(snap["y"][mask], snap["r"][mask]) * 1e3
        sat = metrics.saturation_pct(snap["saturated"] > 0.5)
        lines += [
            f"**Err_track** ({name}, last {span:.1f} s): **{err:.3f} mm**",
            f"Saturation share: {sat:.1f} %",
            f"Position y: {snap['y'][-1] * 1e3:.2f} mm, current i: "
            f"{math.sqrt(max(snap['u'][-1], 0.0)):.3f} A",
        ]
    ms = 1e3
    lines += [
        f"Loop rate: {status['rate_hz']:.0f} Hz (x{status['speed']:g}), t = {status['t_s']:.1f} s",
        f"Lateness p50 / p99: {status['late_p50_s'] * ms:.3f} / {status['late_p99_s'] * ms:.3f} ms",
        f"Overruns: {status['overruns']} (skipped periods {status['skipped']})",
        f"Step compute p50 / p99: {status['compute_p50_s'] * ms:.3f} / "
        f"{status['compute_p99_s'] * ms:.3f} ms",
        f"Publisher: {publish_hz:.0f} Hz, window {window_s:g} s",
    ]
    return "  \n".join(lines)


class Dashboard:
    """The viser server, its panels and the publisher thread for one engine."""

    def __init__(self, engine: Engine, host: str = "127.0.0.1", port: int = 8080, *,
                 session: recorder.Session | None = None, work_dir="recordings"):  # fmt: skip
        self.engine = engine
        self.session = session or recorder.Session(engine, "sim", work_dir)
        scratch = tempfile.mkdtemp(prefix="smaweb-experiments-")  # figures, until downloaded
        self.lab = background.Experiments(lambda: engine.params, scratch)
        self.server = viser.ViserServer(host=host, port=port, label="smaweb", verbose=False)
        self.server.gui.configure_theme(control_width="large", dark_mode=False)
        self.control = Control(engine)
        c = self.control
        self.ctx = Context(self.server, get=c.get, set=c.set, command=c.command)
        self._build()
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames = 0
        self.publish_hz = float("nan")
        self._error_shown: str | None = None

    @property
    def port(self) -> int:
        return self.server.get_port()

    def _build(self) -> None:
        ctx = self.ctx
        self.server.gui.main_panel.dock_left()
        self.server.gui.add_markdown("## smaweb — SMA actuator")
        self.safety = safety.build(ctx)
        self.controller = controller.build(ctx)
        self.reference = reference.build(ctx)
        self.plant = plant.build(ctx)
        self.nominal = nominal.build(ctx)
        self.estimator = estimator.build(ctx)
        self.run = run.build(ctx, self.engine.simulated)
        self.charts = charts.build(ctx)
        self.testbed = testbed.build(ctx)
        self.worker = Worker(ctx.notify)
        self.recording = recording.build(ctx, self.worker, self.session)
        self.replay = replay.build(ctx, self.charts.panel, self.worker, recorder.read,
                                   metrics.reduction_pct)  # fmt: skip
        self.experiments = experiments_panel.build(ctx, self.charts.panel, self.worker,
                                                   self.lab.start, self.lab.cancel,
                                                   background.parse_list)  # fmt: skip

    def start(self) -> None:
        self._thread = threading.Thread(target=self._publish, name="smaweb-publisher", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._halt.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.server.stop()

    def _publish(self) -> None:
        period = 1.0 / PUBLISH_HZ
        t0 = time.perf_counter()
        k, rate_t, rate_n = 0, t0, 0
        while not self._halt.is_set():
            k += 1
            delay = t0 + k * period - time.perf_counter()
            if delay > 0:
                self._halt.wait(delay)
            else:
                k = math.ceil((time.perf_counter() - t0) / period)  # fell behind: skip frames
            try:
                self.frame()
            except Exception:  # noqa: BLE001 - the publisher must outlive a bad frame
                log.exception("publisher frame failed")
            rate_n += 1
            now = time.perf_counter()
            if now - rate_t >= 1.0:
                self.publish_hz, rate_t, rate_n = rate_n / (now - rate_t), now, 0

    def frame(self) -> None:
        """One publisher frame: charts and 3D view; every SLOW_EVERY-th also readouts."""
        window = self.ctx.view.get("window_s", 30.0)
        snap = self.engine.snapshot(window)
        p = self.engine.params
        with self.server.atomic():
            if snap["t"].size >= 2:
                snap["u_max"] = np.full(snap["t"].size, p.controller.u_max)
                self.charts.update(snap)
            if snap["t"].size >= 2 and self.frames % TESTBED_EVERY == 0:
                T = snap["T_true"][-1] if np.isfinite(snap["T_true"][-1]) else snap["T_model"][-1]
                self.testbed.update(float(snap["y"][-1]), float(T), p.plant.load_kg,
                                    p.plant.ambient_c)  # fmt: skip
            if self.frames % SLOW_EVERY == 0:
                self._slow(snap, window)
        self.frames += 1

    def _slow(self, snap, window: float) -> None:
        status = self.engine.status()
        self.charts.show_readouts(readouts(snap, status, window, self.publish_hz))
        stopped = bool(status["stop"])
        cutoff = bool(snap["cutoff"][-1] > 0.5) if snap["t"].size else False
        self.safety.update(stopped, cutoff)
        err = status["error"]["message"] if status["error"] else None
        self.run.update(err, status["paused"])
        self.recording.update(self.session.status())
        if err is not None and err != self._error_shown:
            self.ctx.notify(None, "Engine error: u = 0", err + " — press Reset in Run.")
        self._error_shown = err
        while self.control.errors:
            self.ctx.notify(None, "Refused", self.control.errors.pop(0))
        self.ctx.refresh()
        self.controller.refresh_poles(self.ctx)
        self.plant.refresh_warning(self.ctx)


def port_in_use(host: str, port: int) -> bool:
    """True if ``host:port`` cannot be bound (viser itself would silently try the next port)."""
    if port == 0:
        return False
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
        try:
            s.bind((host, port))
        except OSError:
            return True
    return False


def open_plant(args, p: params_mod.Params):
    """The simulated plant, or the serial rig at ``--rig URL``."""
    return runner.make_plant(getattr(args, "rig", "sim") or "sim", p)


def read_replays(paths) -> list:
    """The ``--replay`` recordings (at most two); RecordingError names the file and the line."""
    if len(paths) > 2:
        raise recorder.RecordingError(f"--replay: at most two recordings, got {len(paths)}")
    return [recorder.read(path) for path in paths]


def stop_on_signals() -> threading.Event:
    """Ctrl-C and SIGTERM (kill, systemd, docker stop) set the returned event.

    The handler raises nothing: an exception delivered at an arbitrary bytecode (inside a print,
    between two cleanup calls) could skip the shutdown that puts u = 0. The main loop polls it.
    """
    requested = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: requested.set())
    return requested


def main(args, p: params_mod.Params) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    logging.getLogger("websockets").setLevel(logging.WARNING)
    host, port = args.host, args.port
    if host not in LOCAL_HOSTS:
        print(f"smaweb: WARNING: serving on {host}: anyone who can reach this address can "
              "drive the actuator.", file=sys.stderr)  # fmt: skip
    if port_in_use(host, port):
        print(f"smaweb: port {port} on {host} is in use; choose another with --port",
              file=sys.stderr)  # fmt: skip
        return 2
    try:
        replays = read_replays(getattr(args, "replay", None) or [])
    except recorder.RecordingError as e:
        print(f"smaweb: --replay: {e}", file=sys.stderr)
        return 2
    sys.setswitchinterval(5e-4)  # the engine thread waits at most 0.5 ms for the GIL
    plant_ = open_plant(args, p)
    paced = getattr(plant_, "paced", False)  # the rig's command() waits for the device clock
    engine = Engine(p, plant_, sleep_fn=(lambda s: None) if paced else time.sleep)
    record = getattr(args, "record", None)
    folder = Path(record).parent if record else Path("recordings")
    session = recorder.Session(engine, getattr(args, "rig", "sim") or "sim", folder)
    if record:
        session.start(record)  # before the engine starts: every sample is in the file
    dash = Dashboard(engine, host, port, session=session, work_dir=str(folder))
    for r in replays:
        dash.replay.add(r)
    if port != 0 and dash.port != port:
        dash.close()
        print(f"smaweb: port {port} on {host} is in use; choose another with --port",
              file=sys.stderr)  # fmt: skip
        return 2
    stop_requested = stop_on_signals()
    try:
        engine.start()
        dash.start()
        shown = f"[{host}]" if ":" in host else host
        print(f"smaweb: dashboard at http://{shown}:{dash.port}/  (Ctrl-C to stop)", flush=True)
        while engine.running and not stop_requested.wait(0.2):
            pass
        return 0 if stop_requested.is_set() else 1
    finally:
        engine.stop()
        dash.close()
        if hasattr(plant_, "close"):
            plant_.close()
        session.stop()
