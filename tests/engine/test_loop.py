"""The real-time engine without a browser: fake clock, command timing, faults, telemetry."""

from __future__ import annotations

import threading
import time
import urllib.request

import numpy as np
import pytest

from smaweb.engine import params, sma
from smaweb.engine.loop import Command, Engine, EngineError
from smaweb.engine.plant import SimulatedPlant
from smaweb.engine.telemetry import NAMES, RingBuffer, capacity_for


class FakeClock:
    """time_fn/sleep_fn pair: time moves only when the engine sleeps (or a test says so)."""

    def __init__(self):
        self.t = 100.0

    def time(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt


def fake_engine(p=None, plant=None, clock=None):
    p = p or params.load()
    clock = clock or FakeClock()
    return Engine(p, plant, time_fn=clock.time, sleep_fn=clock.sleep), clock


TIMES = ("wall",)  # the wall clock differs between runs; everything else must not


def same(a: dict, b: dict) -> bool:
    return all(np.array_equal(a[k], b[k], equal_nan=True) for k in NAMES if k not in TIMES)


def test_same_seed_same_telemetry_different_seed_differs():
    runs = []
    for seed in (7, 7, 8):
        eng, _ = fake_engine(params.load(sets=[f"loop.seed={seed}"]))
        eng.submit(Command("set", {"plant.load_kg": 0.3}))
        eng.run_for(1.0)
        eng.submit("reset_filter")
        eng.run_for(1.0)
        runs.append(eng.snapshot())
    # 2 s at the default 5 ms (params.Loop.ts_s): 400 rows
    assert runs[0]["t"].size == 400
    assert same(runs[0], runs[1])
    # the seed drives only the encoder noise (plant.Encoder), so y differs, r does not
    assert not np.array_equal(runs[0]["y"], runs[2]["y"])
    assert np.array_equal(runs[0]["r"], runs[2]["r"])


def test_absolute_deadlines_at_1ms_and_speed():
    eng, _ = fake_engine(params.load(sets=["loop.ts_s=0.001", "loop.speed=2"]))
    eng.run_for(0.5)
    s = eng.snapshot()
    # 0.5 s / 1 ms = 500 periods; at x2 each lasts 0.5 ms of wall time, on the grid k * 0.5 ms
    assert s["t"].size == 500
    np.testing.assert_allclose(s["sched"], np.arange(500) * 0.0005, atol=1e-9)
    np.testing.assert_allclose(np.diff(s["t"]), 0.001, atol=1e-12)  # one Ts of plant per step
    assert eng.status()["overruns"] == 0  # the fake clock never moves during a step


class SlowPlant(SimulatedPlant):
    """Takes 1.5 periods of fake time in every 10th command: an overrun."""

    clock: FakeClock

    def command(self, u: float) -> None:
        super().command(u)
        if round(self.t_s / self.ts_s) % 10 == 0:
            self.clock.t += 1.5 * self.ts_s


def test_overruns_are_counted_and_missed_deadlines_skipped():
    p = params.load()
    plant = SlowPlant(p)
    eng, clock = fake_engine(p, plant)
    plant.clock = clock
    eng.run_for(1.0)  # 200 periods
    st = eng.status()
    # every 10th of the 200 steps ends 1.5 periods late: 20 overruns, each skipping 1 deadline
    assert st["overruns"] == 20
    assert st["skipped"] == 20
    s = eng.snapshot()
    assert np.all(np.diff(s["sched"]) > 0.0049)  # deadlines stay on the 5 ms grid


class SubmittingPlant(SimulatedPlant):
    """During step ``at`` (inside ``command``) it submits a change, as a GUI callback might."""

    engine: Engine
    at = 100
    seen: tuple = ()

    def command(self, u: float) -> None:
        if round(self.t_s / self.ts_s) == self.at:
            before = self.engine.closed_loop.params
            fut = self.engine.submit(Command("set", {"controller.compensation": False}))
            self.seen = (before, self.engine.closed_loop.params, fut.done())
        super().command(u)


def test_command_submitted_mid_step_applies_at_the_next_step():
    p = params.load()
    plant = SubmittingPlant(p)
    eng, _ = fake_engine(p, plant)
    plant.engine = eng
    eng.run_for(1.0)
    before, after, done = plant.seen
    assert after is before and not done  # nothing changed inside the step
    ctl = eng.snapshot()["controller"]
    # rows 0..100 ran with AM-SFC (the default, code 2), row 101 on with FB (code 1: the active
    # model's states without the cancellation, control.py): the step boundary
    assert np.all(ctl[:101] == 2) and np.all(ctl[101:] == 1)


class RecordingPlant(SimulatedPlant):
    """Notes which parameter object the loop holds at sample() and at command() of each step."""

    engine: Engine

    def __init__(self, p):
        super().__init__(p)
        self.mismatch = 0
        self.steps = 0
        self._at_sample = None

    def sample(self):
        self._at_sample = self.engine.closed_loop.params
        return super().sample()

    def command(self, u: float) -> None:
        self.mismatch += self.engine.closed_loop.params is not self._at_sample
        self.steps += 1
        super().command(u)


def test_concurrent_commands_never_land_inside_a_step():
    p = params.load()
    plant = RecordingPlant(p)
    eng = Engine(p, plant)  # the real clock and the real thread
    plant.engine = eng
    eng.start()
    futs = []

    def hammer():
        for i in range(300):
            futs.append(eng.submit(Command("set", {"controller.k1": 8000.0 + i})))

    threads = [threading.Thread(target=hammer) for _ in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for f in futs:
        f.result(timeout=10)
    eng.stop()
    assert plant.steps > 0
    assert plant.mismatch == 0  # the params never changed between sample and command
    assert eng.status()["commands"] == 600  # 2 threads x 300 commands, all applied


def test_refused_command_keeps_previous_params():
    eng, _ = fake_engine()
    fut = eng.submit(Command("set", {"controller.k3": 10.0}))  # k2 k3 = 5000 < k1 = 8000
    eng.run_for(0.01)
    with pytest.raises(params.ParamError, match="Hurwitz"):
        fut.result(timeout=0)
    assert eng.params.controller.k3 == 160.0  # the paper's gain (params.Controller)
    with pytest.raises(EngineError):
        Command("explode")


def test_stop_latches_zero_and_release():
    eng, _ = fake_engine()
    # (22) at 1/20 Hz rises from t = 20 s to 30 s: the controller heats there
    eng.run_for(29.0)
    assert eng.snapshot(1.0)["u"].max() > 0
    eng.submit("estop", True)
    eng.run_for(1.0)
    assert np.all(eng.snapshot(1.0)["u"] == 0.0)
    assert np.all(eng.snapshot(1.0)["stop"] == 1.0)
    eng.submit("estop", False)
    eng.run_for(3.0)
    assert eng.snapshot(3.0)["u"].max() > 0


def test_pause_single_step_resume():
    eng, clock = fake_engine()
    eng.run_for(0.1)  # 20 steps
    eng.submit("pause")
    eng.run_for(0.1)
    assert eng.steps == 20
    eng.submit("step", 3)
    eng.run_for(0.1)
    assert eng.steps == 23
    eng.submit("resume")
    eng.run_for(0.1)
    assert eng.steps == 43


class FailingPlant(SimulatedPlant):
    """Raises in sample() while ``broken``; records every u it is commanded."""

    def __init__(self, p):
        super().__init__(p)
        self.broken = False
        self.commanded: list[float] = []

    def sample(self):
        if self.broken:
            raise RuntimeError("encoder on fire")
        return super().sample()

    def command(self, u: float) -> None:
        self.commanded.append(u)
        super().command(u)


def test_exception_in_step_zeroes_u_and_reset_recovers():
    p = params.load()
    plant = FailingPlant(p)
    eng, _ = fake_engine(p, plant)
    eng.run_for(1.0)
    assert plant.commanded[-1] > 0  # tracking: the wire is being heated
    plant.broken = True
    eng.run_for(0.5)
    st = eng.status()
    assert "encoder on fire" in st["error"]["message"]
    assert "Traceback" in st["error"]["traceback"]
    assert plant.commanded[-1] == 0.0  # u = 0 after the fault
    assert eng.steps == 200  # stepping stopped at the fault (1 s / 5 ms)
    plant.broken = False
    eng.submit("reset")
    eng.run_for(0.5)
    assert eng.status()["error"] is None and eng.steps == 100  # 0.5 s / 5 ms after the reset


def test_exception_in_thread_keeps_engine_and_server_answering():
    from smaweb import server

    p = params.load()
    plant = FailingPlant(p)
    eng = Engine(p, plant)
    dash = server.Dashboard(eng, "127.0.0.1", 0)
    try:
        eng.start()
        dash.start()
        plant.broken = True
        while eng.status()["error"] is None:
            time.sleep(0.01)
        dash.frame()  # the publisher's work with the error in place must not raise
        dash.scene_frame()
        assert eng.running
        assert plant.commanded[-1] == 0.0
        with urllib.request.urlopen(dash.url, timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read()[:2000].lower()
        assert "encoder on fire" in dash.run.error_md.content  # shown in the Run panel
        plant.broken = False
        eng.submit("reset").result(timeout=5)
        assert eng.status()["error"] is None
    finally:
        eng.stop()
        dash.close()


def test_telemetry_ring_buffer_wraps_and_copies():
    # 10 min at 5 ms = 120000 rows (issue 3: "at least 10 minutes at 5 ms")
    assert capacity_for(0.005) >= 120_000
    assert capacity_for(0.001) >= 600_000
    tel = RingBuffer(5, ("a", "b"))
    for i in range(7):
        tel.append((i, -i))
    s = tel.snapshot()
    assert s["a"].tolist() == [2, 3, 4, 5, 6]  # the 5 newest of 7, oldest first
    s["a"][0] = 99
    assert tel.snapshot()["a"][0] == 2  # a copy, not a view
    assert tel.snapshot(2)["b"].tolist() == [-5, -6]
    tel.clear()
    assert tel.snapshot()["a"].size == 0


def test_the_status_gives_the_learnings_gain_while_it_learns():
    """controller.learn: the gain now (engine/learning.py halves it after an overshoot), beside
    the gain set; nan while learning is off."""
    eng, _ = fake_engine()
    eng.run_for(0.1)
    assert np.isnan(eng.status()["learn_gain"])
    eng.submit(Command("set", {"controller.learn": True, "controller.learn_gain": 0.4}))
    eng.run_for(0.1)
    st = eng.status()
    assert st["learn_gain"] == 0.4 and st["learn_gain_set"] == 0.4  # nothing overshot yet
    eng.closed_loop.learning.gain = 0.1  # as after two halvings
    eng.run_for(0.1)
    assert eng.status()["learn_gain"] == 0.1


def test_on_the_simulated_plant_a_stress_aware_model_is_told_the_load():
    """nominal.follow_plant_load: at the start and whenever the plant's load changes, a
    stress-aware model takes it (as an operator tells the model the mass hung); a model load set
    by hand holds until the load changes again; stress-blind, or with follow_plant_load off, the
    model keeps its own load. The controller runs the told model (its wire's M_L g / I)."""
    aware = "nominal.stress_aware=true"
    eng, _ = fake_engine(params.load(sets=["plant.load_kg=0.8", aware]))
    assert eng.params.nominal.load_kg == 0.8
    assert eng.closed_loop.wire == sma.nominal_wire(eng.params.nominal)
    eng.submit(Command("set", {"plant.load_kg": 0.3}))
    eng.run_for(0.01)
    assert eng.params.nominal.load_kg == 0.3
    assert eng.closed_loop.wire.g_I == pytest.approx(0.3 * params.G / 0.3)  # I = J/r^2 + 0.3
    eng.submit(Command("set", {"nominal.load_kg": 0.6}))
    eng.run_for(0.01)
    assert eng.params.nominal.load_kg == 0.6
    eng, _ = fake_engine(params.load(sets=["plant.load_kg=0.8"]))  # switched on while it runs
    assert eng.params.nominal.load_kg == 0.5
    eng.submit(Command("set", {"nominal.stress_aware": True}))
    eng.run_for(0.01)
    assert eng.params.nominal.load_kg == 0.8
    for off in (["nominal.stress_aware=false"], [aware, "nominal.follow_plant_load=false"]):
        eng, _ = fake_engine(params.load(sets=["plant.load_kg=0.8", *off]))
        assert eng.params.nominal.load_kg == 0.5
        eng.submit(Command("set", {"plant.load_kg": 0.3}))
        eng.run_for(0.01)
        assert eng.params.nominal.load_kg == 0.5
