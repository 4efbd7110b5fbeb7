"""The real-time engine: one thread runs ``ClosedLoop.step`` every ``loop.ts_s`` on a clock.

Public API (the dashboard, ``smaweb run`` and the rig all go through it)::

    eng = Engine(params, plant=None, *, time_fn=time.perf_counter, sleep_fn=time.sleep,
                 capacity=None, thread_setup=None)
    eng.start()                      # the engine thread (daemon), returns once it has started
    fut = eng.submit(Command(Kind.SET, {"controller.k1": 9000.0}))   # or submit("pause")
    fut.result(timeout=1.0)          # the Params now applied; raises ParamError/EngineError
    eng.snapshot(seconds=30.0)       # dict field -> np.ndarray copies, see telemetry.FIELDS
    eng.status()                     # dict: steps, t_s, overruns, late_p99_s, scheduling, ...
    eng.stop()                       # ends the thread and commands u = 0
    eng.halt()                       # from a listener: no step after this one
    eng.run_for(10.0)                # headless: 10 s of loop time in the caller's thread
    eng.add_listener(fn)             # fn(row) after every step, in the engine thread
    eng.params, eng.running, eng.error, eng.paused, eng.steps, eng.overruns   # read-only
    eng.telemetry                    # the ring buffer (telemetry.RingBuffer); snapshot() copies

``eng.closed_loop`` (the ``ClosedLoop``) and ``eng.plant`` belong to the engine thread while it
runs: change them only through commands.

``plant`` is anything with the ``PlantInterface`` (``SimulatedPlant`` by default, the serial
rig). A simulated plant (one with a ``truth()``) allows pause, single-step and speeds other than
x1, which make no sense on real hardware; a paced plant (a rig: its ``command`` waits for the
device's next sample) sets the rate itself, so the loop does not sleep for it.

Commands (``Command(kind, value)``, ``kind`` a :class:`Kind` or its name, each value there)
queue up and are applied by the engine thread only between two steps, never during one.

``controller.u_max`` and ``controller.cutoff_c`` are hardware limits: a ``set`` may lower them,
never raise them above the values the engine was started with (:data:`LIMITS`).

Timing: step k is due at the absolute time ``t0 + k Ts / speed`` (no drift). Each step records
its scheduled time, lateness (start minus deadline) and compute time in the telemetry; a step
that ends after the next deadline counts as an overrun and the deadlines it missed are skipped.
``time_fn`` and ``sleep_fn`` are injected, so a fake clock makes a run exactly repeatable.

Scheduling: ``thread_setup`` (a callable returning a one-line description) runs once in the
engine thread as it starts, before the first step; ``host/realtime.py`` makes the one that asks the
OS for SCHED_FIFO and locked memory (this module makes no OS calls). Its text is
``status()["scheduling"]`` ("SCHED_FIFO 50, memory locked", "normal: not permitted (...)"); an
exception in it leaves the thread as it was and is reported there too, the loop runs all the same.

Faults: an exception inside a step commands the plant with u = 0, is logged with its traceback,
is kept in ``status()["error"]`` and stops stepping; the thread lives on and ``reset`` recovers.

Listeners (``add_listener(fn)``) get each telemetry row (a tuple in ``telemetry.FIELDS`` order,
``telemetry.INDEX`` by name) in the engine thread, right after the step; they must be quick
(a queue put, not a plot). ``status()`` is what the engine thread last published (counters,
STOP, fault, error) plus percentiles over the telemetry: other threads never read the closed
loop itself.
"""

from __future__ import annotations

import enum
import logging
import math
import queue
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import control, guard
from . import params as params_mod
from .closedloop import ClosedLoop
from .params import Params
from .plant import PlantInterface, SimulatedPlant, told_the_load
from .telemetry import NO_LINK, NO_TRUTH, NO_TWIN, Link, RingBuffer, Timing, capacity_for
from .twin import Twin

log = logging.getLogger("smaweb.engine")
NAN = float("nan")
SETUP_WAIT_S = 30.0  # start() waits this long for thread_setup (mlockall took > 2 s under load)
# beside a rig the twin's step delays the answer to the next sample: dropped when it takes more
# than half a period three times in a row (one slow step is a machine's hiccup, three a trend)
TWIN_BUDGET, TWIN_SLOW = 0.5, 3


class EngineError(RuntimeError):
    """A command the engine refuses (wrong kind, simulation-only on a rig, ...)."""


class Kind(enum.Enum):
    SET = "set"  # {key: value}: new parameters via params.with_values (refused: ParamError)
    ESTOP = "estop"  # True latches u = 0 (STOP), False releases it
    PAUSE = "pause"  # simulation only: hold
    RESUME = "resume"  # simulation only: go on
    STEP = "step"  # simulation only, while paused: run n single steps (default 1)
    SPEED = "speed"  # simulation only: x0.25 .. x10 real time (the same as loop.speed)
    RESET = "reset"  # plant, nominal model, filter, controller, error and telemetry
    RESET_FILTER = "reset_filter"  # the Kalman filter alone


SIM_ONLY = frozenset((Kind.PAUSE, Kind.RESUME, Kind.STEP, Kind.SPEED))
LIMITS = ("controller.u_max", "controller.cutoff_c")  # hardware limits: fixed at start


@dataclass(frozen=True)
class Command:
    kind: Kind
    value: Any = None

    def __post_init__(self):
        if not isinstance(self.kind, Kind):
            try:
                object.__setattr__(self, "kind", Kind(self.kind))
            except ValueError:
                names = ", ".join(k.value for k in Kind)
                raise EngineError(
                    f"command {self.kind!r}: unknown, expected one of {names}"
                ) from None


@dataclass(frozen=True)
class Published:
    """What the engine thread last made known to the other threads (``status()``)."""

    steps: int = 0
    overruns: int = 0
    skipped: int = 0
    commands: int = 0
    refused: int = 0
    paused: bool = False
    stop: bool = False
    fault: bool = False
    error: dict | None = None
    learn_gain: float = NAN  # the learning's gain now (controller.learn; nan: off)


# the changes after which a stress-aware model on the simulated plant is told its load again
TELLS_THE_LOAD = {"plant.load_kg", "nominal.stress_aware", "nominal.follow_plant_load"}


class Engine:
    """The closed loop on a clock, with a command queue and telemetry. See the module doc."""

    def __init__(
        self,
        p: Params,
        plant: PlantInterface | None = None,
        *,
        time_fn: Callable[[], float] = time.perf_counter,
        sleep_fn: Callable[[float], None] = time.sleep,
        capacity: int | None = None,
        thread_setup: Callable[[], str] | None = None,
    ):
        self.plant = plant if plant is not None else SimulatedPlant(p)
        self.simulated = self.plant.truth() is not None
        p = self._told(p)
        self.time_fn, self.sleep_fn = time_fn, sleep_fn
        self._p = p
        # the current cap and the cut-off can be lowered while it runs, never raised
        self.limits = {k: getattr(p.controller, k.split(".")[1]) for k in LIMITS}
        self.closed_loop = ClosedLoop(p, self.plant)
        self.twin: Twin | None = None  # engine/twin.py: the plant under the partner controller
        self.twin_error: str | None = None  # why the twin stopped, if it failed
        self._twin(p)
        self._ready_at: float | None = None  # a paced plant: when its last wait for data ended
        self._busy = 0.0  # the last step's work from its deadline to its command
        self._twin_slow = 0  # twin steps in a row over TWIN_BUDGET beside a paced plant
        self.telemetry = RingBuffer(capacity or capacity_for(p.loop.ts_s))
        self._queue: queue.SimpleQueue[tuple[Command, Future]] = queue.SimpleQueue()
        self._listeners: list[Callable[[tuple], None]] = []
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None
        self._wall0: float | None = None
        self._t0, self._k, self._reanchor = 0.0, 0, True  # the deadline grid: t0 + k period
        self.paused = False
        self._pending_steps = 0
        self.error: dict[str, Any] | None = None
        self.steps = self.overruns = self.skipped = self.commands = self.refused = 0
        self._published = Published()
        self.thread_setup = thread_setup
        self.scheduling = "normal: not asked (no thread_setup)"
        self._handlers = {
            Kind.SET: lambda v: self._set(dict(v)),
            Kind.SPEED: lambda v: self._set({"loop.speed": v}),
            Kind.ESTOP: self._estop,
            Kind.PAUSE: lambda v: self._pause(True),
            Kind.RESUME: lambda v: self._pause(False),
            Kind.STEP: self._single_step,
            Kind.RESET: lambda v: self._reset(),
            Kind.RESET_FILTER: lambda v: self.closed_loop.reset_filter(),
        }

    # -- public API ------------------------------------------------------------------------
    @property
    def params(self) -> Params:
        """The parameters in force (a frozen object: safe to read from any thread)."""
        return self._p

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        if self.running:
            raise EngineError("the engine thread is already running")
        self._halt.clear()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._thread_main, name="smaweb-engine", daemon=True)
        self._thread.start()
        if not self._ready.wait(SETUP_WAIT_S):  # thread_setup done: status() says what it got
            self.scheduling = f"normal: thread setup not done after {SETUP_WAIT_S:g} s"

    def stop(self, timeout: float = 2.0) -> None:
        """End the thread (if any) and leave the actuator off (u = 0)."""
        self._halt.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        self._zero()

    def halt(self) -> None:
        """End the thread after the step in progress (a listener may call it); ``stop()``
        still joins it and commands u = 0."""
        self._halt.set()

    def submit(self, cmd: Command | Kind | str, value: Any = None) -> Future:
        """Queue a command for the next gap between steps; the Future resolves when applied."""
        if not isinstance(cmd, Command):
            cmd = Command(cmd, value)
        fut: Future = Future()
        self._queue.put((cmd, fut))
        return fut

    def run_for(self, duration_s: float) -> dict[str, Any]:
        """Run ``duration_s`` of loop time (``duration_s / ts`` periods) in this thread."""
        if self.running:
            raise EngineError("run_for: the engine thread is running; stop() it first")
        self._halt.clear()
        self._run(max(0, round(duration_s / self._p.loop.ts_s)))
        return self.status()

    def snapshot(self, seconds: float | None = None, fields=None) -> dict[str, np.ndarray]:
        """Copies of the newest ``seconds`` of telemetry (all held if None), oldest first."""
        last = None if seconds is None else max(1, round(seconds / self._p.loop.ts_s))
        return self.telemetry.snapshot(last, fields)

    def add_listener(self, fn: Callable[[tuple], None]) -> None:
        """Call ``fn(row)`` in the engine thread after every step (keep it quick)."""
        self._listeners.append(fn)

    def status(self, window_s: float = 10.0) -> dict[str, Any]:
        """What the engine thread published last, and lateness/compute percentiles over the
        last ``window_s`` of steps (from the telemetry)."""
        s = self.snapshot(window_s, ("t", "sched", "late", "compute", "wait", "twin_compute"))
        n = s["t"].size
        pct = (lambda a, q: float(np.percentile(a, q))) if n else (lambda a, q: NAN)
        span = float(s["sched"][-1] - s["sched"][0]) if n > 1 else 0.0
        pub, p = self._published, self._p
        return {
            "running": self.running,
            "simulated": self.simulated,
            "paused": pub.paused,
            "stop": pub.stop,
            "speed": p.loop.speed,
            "ts_s": p.loop.ts_s,
            "steps": pub.steps,
            "t_s": float(s["t"][-1]) if n else 0.0,
            "overruns": pub.overruns,
            "skipped": pub.skipped,
            "commands": pub.commands,
            "refused": pub.refused,
            "rate_hz": (n - 1) / span if span > 0 else NAN,
            "late_p50_s": pct(s["late"], 50),
            "late_p99_s": pct(s["late"], 99),
            "compute_p50_s": pct(s["compute"], 50),
            "compute_p99_s": pct(s["compute"], 99),
            "wait_p50_s": pct(s["wait"], 50),
            "wait_p99_s": pct(s["wait"], 99),
            "twin_p50_s": pct(s["twin_compute"], 50),
            "fault": pub.fault,
            "error": pub.error,
            "learn_gain": pub.learn_gain,
            "learn_gain_set": p.controller.learn_gain,
            "guard_limits": guard.limits_of(p.controller),
            "scheduling": self.scheduling,
            "twin": self._twin_kind(),
            "twin_error": self.twin_error,
        }

    def _twin_kind(self) -> str | None:
        """What the twin is: None (none), "copy" (of this simulated plant) or "simulated plant"
        (beside a rig)."""
        twin = self.twin
        if twin is None:
            return None
        return "simulated plant" if twin.on_rig else "copy"

    # -- the thread ------------------------------------------------------------------------
    def period_s(self) -> float:
        """The wall-clock period of a step: loop.ts_s, divided by the speed in simulation."""
        return self._p.loop.ts_s / (self._p.loop.speed if self.simulated else 1.0)

    def _thread_main(self) -> None:
        if self.thread_setup is not None:
            try:
                self.scheduling = str(self.thread_setup())
            except Exception as e:  # noqa: BLE001 - the loop runs anyway, as it was
                self.scheduling = f"normal: thread setup failed ({type(e).__name__}: {e})"
        self._ready.set()
        self._run()

    def _run(self, ticks: int | None = None) -> None:
        if self._wall0 is None:
            self._wall0 = self.time_fn()
        self._reanchor = True
        done = 0
        while not self._halt.is_set() and (ticks is None or done < ticks):
            deadline = self._t0 + self._k * self.period_s()
            now = self.time_fn()
            if self.plant.paced:  # the device sets the rate: command() waited for its sample
                deadline = now if self._ready_at is None else self._ready_at
                self._reanchor = False
            elif self._reanchor:
                self._t0, self._k, deadline, self._reanchor = now, 0, now, False
            elif deadline > now:
                self.sleep_fn(deadline - now)
                now = self.time_fn()
            self._tick(deadline, now)
            done += 1

    def _tick(self, deadline: float, now: float) -> None:
        self._drain()  # commands only here: between two steps
        stepped = False
        if self.error is None and (not self.paused or self._pending_steps > 0):
            if self.paused:
                self._pending_steps -= 1
            stepped = self._step(deadline, now)
        period = self.period_s()
        if self.plant.paced:
            # an overrun: the step's own work, from the sample being there, took more than a
            # period (its wait for the device's next sample is not work)
            self.overruns += stepped and self._busy > period
        elif not self._reanchor:
            self._k += 1
            end = self.time_fn()
            if end > self._t0 + self._k * period:  # ran past the next deadline
                self.overruns += stepped
                k_next = math.floor((end - self._t0) / period) + 1
                self.skipped += k_next - self._k
                self._k = k_next
        self._publish()

    def _publish(self) -> None:
        self._published = Published(
            self.steps,
            self.overruns,
            self.skipped,
            self.commands,
            self.refused,
            self.paused,
            self.closed_loop.stop,
            self.closed_loop.law.fault,
            self.error,
            self.closed_loop.learning.gain if self.closed_loop.learning.n > 0 else NAN,
        )

    def _step(self, deadline: float, start: float) -> bool:
        try:
            wall = time.time()
            rec, _ = self.closed_loop.step()
            end = self.time_fn()
            wait = self.plant.waited_s  # a rig's command() waits for the next sample
            self._ready_at = end
            self._busy = end - wait - deadline  # from the deadline (the sample) to the command
            truth = self.plant.truth() or NO_TRUTH
            twin, twin_s = self._twin_step(rec.stop)
            timing = Timing(
                wall, deadline - self._wall0, start - deadline, end - start - wait, wait, twin_s
            )
            row = rec + timing + truth + self._link() + twin
            self.telemetry.append(row)
            self.steps += 1
            for fn in self._listeners:
                fn(row)
            return True
        except Exception as e:  # noqa: BLE001 - any fault in a step must leave u = 0
            self._fault(e)
            return False

    def _twin_step(self, stop: bool) -> tuple[tuple, float]:
        """The twin's period, after the live loop's command (it never delays the actuator); a
        fault in it ends the twin, never the live loop. Beside a paced plant (a rig) its step
        delays the answer to the device's next sample: a twin that takes more than
        TWIN_BUDGET of a period TWIN_SLOW times in a row is dropped, and says why."""
        if self.twin is None:
            return NO_TWIN, NAN
        t0 = self.time_fn()
        try:
            rec = self.twin.step(stop)
        except Exception as e:  # noqa: BLE001 - the twin is a simulation beside the loop
            log.exception("the twin failed; the live loop goes on without it")
            self.twin, self.twin_error = None, f"{type(e).__name__}: {e}"
            return NO_TWIN, NAN
        took = self.time_fn() - t0
        slow = self.plant.paced and took > TWIN_BUDGET * self.period_s()
        self._twin_slow = self._twin_slow + 1 if slow else 0
        if self._twin_slow >= TWIN_SLOW:
            self.twin = None
            self.twin_error = (
                f"dropped: its step took more than {TWIN_BUDGET:.0%} of a period "
                f"{TWIN_SLOW} times in a row, delaying the rig's loop"
            )
            log.warning("the twin %s", self.twin_error)
        return rec, took

    def _twin(self, p: Params) -> None:
        """Create or drop the twin as ``loop.twin`` says."""
        if p.loop.twin and self.twin is None:
            self.twin, self.twin_error = Twin(self.closed_loop), None
        elif not p.loop.twin:
            self.twin = None

    def _link(self) -> tuple:
        if self.simulated:
            return NO_LINK
        ls = self.plant.link()
        return Link(int(ls.state), ls.tel_seq, ls.cmd_seq)

    def _fault(self, e: BaseException) -> None:
        tb = traceback.format_exc()
        log.error("exception in a control step, u = 0 until reset:\n%s", tb)
        self.error = {"message": f"{type(e).__name__}: {e}", "traceback": tb, "step": self.steps}
        self._zero()

    def _zero(self) -> None:
        try:
            self.plant.command(0.0)
        except Exception:  # noqa: BLE001 - the plant itself may be what failed
            log.exception("commanding u = 0 failed too")

    # -- commands --------------------------------------------------------------------------
    def _drain(self) -> None:
        while True:
            try:
                cmd, fut = self._queue.get_nowait()
            except queue.Empty:
                return
            try:
                if cmd.kind in SIM_ONLY and not self.simulated:
                    raise EngineError(
                        f"command {cmd.kind.value!r}: only in simulation, not on a rig"
                    )
                self._handlers[cmd.kind](cmd.value)
            except Exception as e:  # noqa: BLE001 - refused; reported through the Future
                self.refused += 1
                self._publish()
                fut.set_exception(e)
            else:
                self.commands += 1
                self._publish()  # status() shows the command's effect once its Future resolves
                fut.set_result(self._p)

    def _estop(self, value) -> None:
        self.closed_loop.stop = bool(value)

    def _pause(self, paused: bool) -> None:
        if paused:
            self.paused = True
        else:
            self.paused, self._pending_steps, self._reanchor = False, 0, True

    def _single_step(self, n) -> None:
        if self.paused:
            self._pending_steps += 1 if n is None else int(n)

    def _told(self, p: Params) -> Params:
        """On the simulated plant a stress-aware model is told its load (``told_the_load``)."""
        return told_the_load(p) if self.simulated else p

    def _set(self, values: dict[str, Any]) -> None:
        new = params_mod.with_values(self._p, values)
        if values.keys() & TELLS_THE_LOAD:  # a new load hung, or a model that takes it
            new = self._told(new)
        old = self._p
        for key, limit in self.limits.items():  # the hardware limits the engine started with
            section, _, name = key.partition(".")
            value = getattr(getattr(new, section), name)
            if value > limit:
                raise EngineError(
                    f"{key} = {value!r}: above the limit {limit!r} this engine "
                    f"started with (raise it at start: --set {key}=...)"
                )
        if new.loop.ts_s != old.loop.ts_s:
            raise EngineError("loop.ts_s cannot change while the engine runs; restart it")
        if new.loop.speed != old.loop.speed:
            if not self.simulated:
                raise EngineError("loop.speed: only in simulation, a rig runs in real time")
            self._reanchor = True
        self.closed_loop.retune(new)
        self.plant.retune(new)
        self._p = new
        switched = control.controller_code(new.controller) != control.controller_code(
            old.controller
        )
        if self.twin is not None and switched and self.simulated:
            self.twin.fork(self.closed_loop)  # the old controller goes on in the twin
        elif self.twin is not None:
            self.twin.retune(new)
        self._twin(new)

    def _reset(self) -> None:
        self.closed_loop.reset()
        if self.twin is not None:
            self.twin.fork(self.closed_loop)
        self.error = None
        self.telemetry.clear()
        self.steps = self.overruns = self.skipped = 0
        self._reanchor = True
