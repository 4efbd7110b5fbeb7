"""The viser dashboard around the real-time engine (``smaweb serve``: ``cli/serve.py``).

The only module that imports both viser and the engine. Data goes one way (docs/design.md): a
panel callback validates and queues a command (:class:`Control`); the engine thread applies it
between two steps; one publisher thread (:class:`Dashboard`) reads telemetry snapshots and the
engine's published status at about 30 Hz and assigns decimated chart data, readouts and the 3D
view inside ``server.atomic()``. ``server.gui`` is shared, so every browser sees the same state.
"""

from __future__ import annotations

import collections
import logging
import math
import tempfile
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .engine import control, metrics
from .engine import params as params_mod
from .engine.loop import Command, Engine
from .host import gate, jobs
from .panels import (
    charts,
    controller,
    estimator,
    nominal,
    page,
    plant,
    recording,
    reference,
    run,
    safety,
    testbed,
    view,
)
from .panels import experiments as experiments_panel
from .panels import replay as replay_panel
from .panels.common import Context, times_words
from .panels.worker import Worker
from .recording import recorder, replay
from .studies import experiments, sweep

log = logging.getLogger("smaweb.server")
PUBLISH_HZ = 30.0
SLOW_EVERY = 6  # readouts, panel states and control mirroring every 6th frame (5 Hz)
TESTBED_EVERY = 3  # the 3D view at 10 Hz: each change makes every browser re-render the scene


class Control:
    """Validates changes against the parameters in force and queues them for the engine.

    The engine holds the one copy of the parameters: a change is checked here against
    ``engine.params`` (so a browser hears at once why a value is refused) and again by the
    engine thread when it applies it (two changes checked against the same parameters may still
    clash). Nothing here takes a lock the engine thread could wait on: refusals found by the
    engine come back through the futures, which the publisher reads.
    """

    def __init__(self, engine: Engine):
        self.engine = engine
        self._pending: collections.deque = collections.deque()  # futures not yet looked at
        self.on_queued: Callable[[], None] = lambda: None  # settable: after each queued command

    def get(self, key: str) -> Any:
        section, _, name = key.partition(".")
        return getattr(getattr(self.engine.params, section), name)

    def set(self, values: dict[str, Any], client=None) -> str | None:
        try:
            params_mod.with_values(self.engine.params, values)
        except params_mod.ParamError as e:
            return str(e)
        self._pending.append((self.engine.submit(Command("set", values)), client))
        self.on_queued()
        return None

    def command(self, kind: str, value: Any = None, client=None) -> None:
        self._pending.append((self.engine.submit(Command(kind, value)), client))
        self.on_queued()

    def refusals(self) -> list[tuple[str, Any]]:
        """(message, client that asked or None) of each command the engine refused since the
        last call (the publisher's)."""
        out, keep = [], collections.deque()
        while self._pending:
            fut, client = self._pending.popleft()
            if not fut.done():
                keep.append((fut, client))
            elif fut.exception() is not None:
                out.append((str(fut.exception()), client))
        self._pending.extend(keep)
        return out


# the telemetry fields a frame reads (charts, readouts, testbed, safety): a snapshot copies only
# these, not every field (at 1 kHz a 30 s window of every field is 8 MB per frame)
PUBLISHED = tuple(
    "t r r_learn y u ok cancel saturated controller cutoff f1 f2 f3 xi_true xi_model T_true "
    "T_model T_est R_meas twin_y twin_controller".split()
)
# the readouts' Err_track (21): over the last ERR_PERIODS whole reference periods, each
# controller's samples pooled over the live loop and the twin (metrics.err_track_by_controller)
ERR_PERIODS = 2
TRACKED = tuple("t r y ok controller saturated twin_y twin_ok twin_controller".split())
# Where the compensation loses, the readouts say why when the current was at 0 or at the cap
# for at least this share of the periods: every point of docs/design.md's sweep where AM-SFC
# is more than 2 % above FB has FB saturated 57 % of the time or more
SATURATED_LOSS_PCT = 50.0


def err_lines(
    snap: dict[str, np.ndarray], period_s: float, on_rig: bool, n: int = ERR_PERIODS
) -> list[str]:
    """The readouts' Err_track lines: the live controller's and the twin's over whole periods,
    and the one as a multiple of the other."""
    t = snap["t"]
    if t.size < 2:
        return []
    t_from, t_to, m = metrics.complete_periods(float(t[0]), float(t[-1]), period_s, n)
    if m == 0:
        return [f"**Err_track** (21): after the first whole period (t = {period_s:g} s)"]
    runs = {
        "live": (snap["y"], snap["ok"], snap["controller"]),
        "twin": (snap["twin_y"], snap["twin_ok"], snap["twin_controller"]),
    }
    # a controller's samples pooled over the two loops, so its figure goes on across a
    # switch; a rig and its simulated twin are two plants, so there each figure is its own
    pooled = metrics.err_track_by_controller(t, snap["r"], runs.values(), t_from, t_to)
    span = t_to - t_from
    shown = []
    for role, key in (("live", "controller"), ("twin", "twin_controller")):
        code = snap[key][-1]
        errs = (
            metrics.err_track_by_controller(t, snap["r"], [runs[role]], t_from, t_to)
            if on_rig
            else pooled
        )
        if not np.isfinite(code) or int(code) not in errs:
            continue
        err, covered = errs[int(code)]
        part = "" if covered >= span - 0.5 else f", {covered:.0f} s of {span:.0f}"
        name = control.NAMES[int(code)]
        shown.append((name, err, f"{name} {err:.3f} mm ({role}{part})"))
    if not shown:
        return []
    periods = "period" if m == 1 else f"{m} periods"
    lines = [
        f"**Err_track** (21), last {periods} ({span:g} s):",
        " · ".join(f"**{text}**" if i == 0 else text for i, (_, _, text) in enumerate(shown)),
    ]
    if len(shown) == 2:
        (a, ea, _), (b, eb, _) = shown
        words = times_words(a, ea, b, eb)
        errs = {a: ea, b: eb}
        if set(errs) == {"FB", "AM-SFC"}:  # the same feedback with and without cancelling f3
            buys = metrics.reduction_pct(errs["FB"], errs["AM-SFC"])
            words += f": the compensation buys **{buys:.1f} %**"
        lines.append(words)
        if set(errs) == {"FB", "AM-SFC"} and buys < 0:
            lines += saturated_loss_lines(snap, (t >= t_from) & (t < t_to), period_s)
        where = "the simulated plant (this is a rig)" if on_rig else "this plant, same noise"
        lines.append(f"twin: {b} on {where}")
    return lines


def saturated_loss_lines(snap: dict[str, np.ndarray], in_periods, period_s: float) -> list[str]:
    """Why the compensation lost over the periods ``in_periods`` marks, when the live current
    was at 0 or at the cap for at least ``SATURATED_LOSS_PCT`` of them (else no line): that
    share and the live position's lag behind the reference (``metrics.lag_s``)."""
    sat = metrics.share_pct(snap["saturated"], in_periods)
    if not sat >= SATURATED_LOSS_PCT:
        return []
    t, valid = snap["t"], in_periods & (snap["ok"] > 0.5)
    lag = metrics.lag_s(t, snap["r"], snap["y"], period_s, valid)
    trails = ""
    if math.isfinite(lag):
        way = "trails" if lag >= 0 else "leads"
        trails = f"; the position {way} it by {abs(lag):.1f} s, {360 * abs(lag) / period_s:.0f}°"
        trails += " of its period"
    return [
        f"The current was at 0 or at the cap {sat:.0f} % of these periods (live): "
        "an estimated error cannot be cancelled through a saturated current. The "
        "reference outruns the wire there: it falls faster than the wire cools, "
        f"or it goes below the cold wire's rest{trails} (docs/design.md, the sweep)"
    ]


def stood_down_lines(snap: dict[str, np.ndarray], status: dict[str, Any]) -> list[str]:
    """While the saturation guard (engine/guard.py) holds AM-SFC's cancellation down: that it
    is off, and why (else no line)."""
    cancel = snap.get("cancel")
    if cancel is None or not (snap["controller"][-1] == control.AMSFC and cancel[-1] < 0.5):
        return []
    off, on, lag_off, lag_on = status.get("guard_limits", (math.nan,) * 4)
    return [
        f"**Compensation stood down** (`controller.saturation_guard`): the current was at 0 or "
        f"at the cap more than {off:g} % of the last reference period and the position trailed "
        f"the reference by more than {lag_off:g} deg; there the cancellation only heats a wire "
        "that is late already, so AM-SFC runs as FB until that share is below "
        f"{on:g} % or the lag below {lag_on:g} deg (docs/design.md, the saturation guard)"
    ]


def _learn_gain_note(status: dict[str, Any]) -> str:
    """While the learning's gain is below the one set: how far, and why (engine/learning.py)."""
    g, g_set = status["learn_gain"], status["learn_gain_set"]
    if not math.isfinite(g) or g >= g_set:
        return ""
    return f"; gain {g:.2f} of {g_set:.2f}, lowered after a correction overshot"


def readouts(
    snap: dict[str, np.ndarray],
    track: dict[str, np.ndarray],
    status: dict[str, Any],
    window_s: float,
    period_s: float,
) -> str:
    """The markdown over the 3D view: Err_track (21) of both controllers, what the
    compensation buys, the wire's temperature (the estimate the cut-off watches), the
    saturation share, the position and current, the loop time."""
    lines = err_lines(track, period_s, status.get("twin") == "simulated plant")
    if snap["t"].size:
        sat = metrics.saturation_pct(snap["saturated"] > 0.5)
        true_T = snap["T_true"][-1]
        lines += [
            f"Wire temperature: estimate {snap['T_est'][-1]:.0f} °C"
            + (f" (true {true_T:.0f} °C)" if math.isfinite(true_T) else ""),
            f"Saturation share: {sat:.1f} % (last {window_s:g} s)",
            f"Position y: {snap['y'][-1] * 1e3:.2f} mm, current i: "
            f"{math.sqrt(max(snap['u'][-1], 0.0)):.3f} A",
        ]
        lines += stood_down_lines(snap, status)
        most = float(np.abs(snap["r_learn"]).max())
        if most > 0.0:  # controller.learn: how far the law's reference is moved
            lines.append(
                f"Learned correction of r: up to {most * 1e3:.2f} mm, now "
                f"{snap['r_learn'][-1] * 1e3:+.2f} mm (last {window_s:g} s)"
                + _learn_gain_note(status)
            )
    lines.append(
        f"t = {status['t_s']:.1f} s, loop rate {status['rate_hz']:.0f} Hz (x{status['speed']:g})"
    )
    return "  \n".join(lines)


def loop_health(status: dict[str, Any], publish_hz: float) -> str:
    """The Run folder's markdown: how the loop keeps time (lateness, overruns, the step's
    compute, on a rig the wait for telemetry apart from it, the twin's step), the scheduling."""
    ms = 1e3
    lines = [
        f"Lateness p50 / p99: {status['late_p50_s'] * ms:.3f} / {status['late_p99_s'] * ms:.3f} ms",
        f"Overruns: {status['overruns']} (skipped periods {status['skipped']})",
        f"Step compute p50 / p99: {status['compute_p50_s'] * ms:.3f} / "
        f"{status['compute_p99_s'] * ms:.3f} ms",
    ]
    if not status["simulated"]:
        lines.append(
            f"Wait for telemetry p50 / p99: {status['wait_p50_s'] * ms:.3f} / "
            f"{status['wait_p99_s'] * ms:.3f} ms"
        )
    if status.get("twin"):
        lines.append(f"Twin step p50: {status['twin_p50_s'] * ms:.3f} ms")
    elif status.get("twin_error"):
        lines.append(f"Twin stopped: {status['twin_error']}")
    lines += [f"Publisher: {publish_hz:.0f} Hz", f"Scheduling: {status.get('scheduling', '?')}"]
    return "  \n".join(lines)


class Dashboard:
    """The viser server, its panels and the publisher thread for one engine."""

    def __init__(
        self,
        engine: Engine,
        host: str = "127.0.0.1",
        port: int = 8080,
        *,
        session: recorder.Session | None = None,
        work_dir="recordings",
        token: bool = True,
    ):
        self.engine = engine
        self.session = session or recorder.Session(engine, "sim", work_dir)
        scratch = tempfile.mkdtemp(prefix="smaweb-experiments-")  # figures, until downloaded
        self.lab = jobs.Experiments(lambda: engine.params, scratch)
        self.gate = gate.Gate(host, gate.Gate.new_token() if token else None)
        self.server = gate.start(self.gate, port, label="smaweb", verbose=False)
        page.theme(self.server.gui)
        self.guard = gate.Guard(self.server, self.gate)
        self.control = Control(engine)
        c = self.control
        self.ctx = Context(
            self.server,
            get=c.get,
            set=c.set,
            command=c.command,
            spec=params_mod.spec,
            anyone=self.guard.anyone,
        )
        self._build()
        self.guard.on_change = self._holder_changed
        self._holder_changed(self.guard.operator)
        self.server.on_client_connect(self._greet)
        self.server.on_client_disconnect(lambda client: self.view.forget(client.client_id))
        self._halt = threading.Event()
        self._wake = threading.Event()  # a browser's change queued: the next frame comes sooner
        self.control.on_queued = self._wake.set
        self._thread: threading.Thread | None = None
        self.frames = 0
        self._scene: tuple[float, float] | None = None  # (y, T) of the last frame, for the 3D view
        self._last_frame = 0.0  # perf_counter at the end of the last frame
        self.publish_hz = float("nan")
        self._error_shown: str | None = None

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        """The address to open: with the token, when there is one."""
        return self.gate.url(self.port)

    def _greet(self, client) -> None:
        client.gui.add_markdown(f"This browser: **#{client.client_id}**")
        self._show_take(client, self.guard.operator)

    def _holder_changed(self, client_id: int | None) -> None:
        who = "nobody" if client_id is None else f"browser **#{client_id}**"
        self.safety.show_holder(f"Control: {who}")
        for client in self.server.get_clients().values():
            self._show_take(client, client_id)

    def _show_take(self, client, holder: int | None) -> None:
        """Take control, as this browser sees it: done where it holds control."""
        mine = holder == client.client_id
        label = "You hold control" if mine else "Take control"
        page.show(client, self.safety.take, label=label, disabled=mine)

    def _build(self) -> None:
        ctx = self.ctx
        page.install(self.server)  # before any chart: it hooks each one as it is created
        self.server.gui.main_panel.dock_left()
        self.server.gui.add_markdown("## smaweb — SMA actuator")
        self.safety = safety.build(ctx)
        self.safety.take.on_click(lambda event: self.guard.take(event.client.client_id))
        self.controller = controller.build(ctx)
        self.reference = reference.build(ctx)
        # the simulation's own folder (load, ambient, mismatch effects): none on a rig, whose
        # plant is the real wire (its twin is the simulation at these parameters' defaults)
        self.plant = plant.build(ctx) if self.engine.simulated else None
        self.nominal = nominal.build(ctx)
        self.estimator = estimator.build(ctx)
        self.run = run.build(ctx, self.engine.simulated)
        self.view = view.build(ctx)
        self.charts = charts.build(ctx, control.NAMES, self.view)
        self.testbed = testbed.build(ctx)
        self.worker = Worker(ctx.notify)
        self.recording = recording.build(ctx, self.worker, self.session)
        self.replay = replay_panel.build(
            ctx, self.charts.panel, self.worker, replay.read, replay.phase_shift_s
        )
        self.experiments = experiments_panel.build(
            ctx,
            self.charts.panel,
            self.worker,
            self.lab.start,
            self.lab.cancel,
            sweep.numbers,
            experiments.hz_label,
        )

    def start(self) -> None:
        self._thread = threading.Thread(target=self._publish, name="smaweb-publisher", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._halt.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.server.stop()

    def _publish(self) -> None:
        """Frames at PUBLISH_HZ; the 3D view half a period after its frame, in a message batch
        of its own: a batch without scene changes a page applies at once, one with them waits
        for the page's next 3D render (viser's client, ``messageQueue.ts``)."""
        half = 0.5 / PUBLISH_HZ
        t0 = time.perf_counter()
        k, rate_t, rate_n = 0, t0, 0
        while not self._halt.is_set():
            k += 1
            delay = t0 + k * half - time.perf_counter()
            if delay > 0 and self._wake.wait(delay):  # a change: a frame once the engine has it
                self._wake.clear()
                # but never two frames closer than half a period: a slider drag's stream of
                # changes must not drive the publisher past 2 x PUBLISH_HZ
                since = time.perf_counter() - self._last_frame
                self._halt.wait(max(2 * self.engine.period_s(), half - since))
                t0, k = time.perf_counter(), 0
            elif delay <= 0:
                k = 2 * math.ceil((time.perf_counter() - t0) / (2 * half))  # behind: skip
            try:
                if k % 2 == 0:
                    self.frame()
                    rate_n += 1
                elif self.frames % TESTBED_EVERY == 1 and self.ctx.view.get("scene_live", True):
                    self.scene_frame()
            except Exception:  # noqa: BLE001 - the publisher must outlive a bad frame
                log.exception("publisher frame failed")
            now = time.perf_counter()
            if now - rate_t >= 1.0:
                self.publish_hz, rate_t, rate_n = rate_n / (now - rate_t), now, 0

    def frame(self) -> None:
        """One publisher frame: charts; every SLOW_EVERY-th also readouts and panel states."""
        window = self.ctx.view.get("window_s", 30.0)
        snap = self.engine.snapshot(window, PUBLISHED)
        with self.server.atomic():
            if snap["t"].size >= 2:
                snap["u_max"] = np.full(snap["t"].size, self.engine.params.controller.u_max)
                self.charts.update(snap)
                T = snap["T_true"][-1] if np.isfinite(snap["T_true"][-1]) else snap["T_model"][-1]
                self._scene = (float(snap["y"][-1]), float(T))
            if self.frames % SLOW_EVERY == 0:
                self._slow(snap, window)
        self.server.flush()  # send now: viser otherwise holds a batch up to 1/60 s
        self.frames += 1
        self._last_frame = time.perf_counter()

    def scene_frame(self) -> None:
        """The 3D view at the last frame's position and temperature."""
        if self._scene is None:
            return
        p = self.engine.params
        with self.server.atomic():
            self.testbed.update(*self._scene, p.plant.load_kg, p.plant.ambient_c)
        self.server.flush()

    def _slow(self, snap, window: float) -> None:
        status = self.engine.status()
        period = 1.0 / self.engine.params.reference.frequency_hz
        history = self.engine.telemetry.capacity * self.engine.params.loop.ts_s
        track = self.engine.snapshot(min((ERR_PERIODS + 0.1) * period, history), TRACKED)
        self.charts.show_readouts(readouts(snap, track, status, window, period))
        self.run.show_loop(loop_health(status, self.publish_hz))
        stopped = bool(status["stop"])
        cutoff = bool(snap["cutoff"][-1] > 0.5) if snap["t"].size else False
        self.safety.update(stopped, cutoff)
        err = status["error"]["message"] if status["error"] else None
        self.run.update(err, status["paused"])
        self.recording.update(self.session.status())
        if err is not None and err != self._error_shown:
            self.ctx.notify(None, "Engine error: u = 0", err + " — press Reset in Run.")
        self._error_shown = err
        for message, client in self.control.refusals():
            self.ctx.tell(client, "Refused", message)
        self.ctx.refresh()
        self.controller.refresh_poles(self.ctx)
        if self.plant is not None:
            self.plant.refresh_warning(self.ctx)
