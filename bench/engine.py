"""Engine benchmark (issue 2): run `python bench/engine.py`.

Prints, measured side by side in one run (medians, the machine is shared and noisy):
1. the median cost of one control step (plant, estimator, controller), filterpy and steady gain,
   of one period of the compiled batch loop (``engine/compiled.py``, its compile excluded), and
   of one tick of the Engine (the step plus its telemetry row), on a fake clock;
2. `smaweb experiment all` as a multiple of real time on two worker processes, its runs (Table
   1's open-loop runs and the tracking runs) compiled and by the Python step;
3. the same closed loop written the straightforward way (scipy's solve_ivp for the plant and the
   reference model each step, filterpy for the filter), as a ratio to ours;
4. the lateness of a bare sleep loop (``time.sleep`` to absolute deadlines, nothing computed)
   at 2, 1, 0.5 and 0.2 ms: with the Engine tick, what bounds ``loop.ts_s`` below
   (docs/parameters.md);
5. the dashboard publisher's snapshot of a 30 s window at 1 kHz: every telemetry field against
   the fields a frame reads (``server.PUBLISHED``), the copy it makes 30 times a second;
6. the twin (``engine/twin.py``): the Engine tick with it against without it (``loop.twin``),
   interleaved, and its fork at a switch of the controller (a copy of the whole closed loop);
7. the saturation guard (``engine/guard.py``, on by default): the step with it against without.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp

from smaweb.engine import compiled, learning, params, sma, wire
from smaweb.engine.closedloop import ClosedLoop
from smaweb.engine.loop import Engine
from smaweb.engine.params import with_values
from smaweb.engine.plant import SimulatedPlant
from smaweb.host import compile_cache
from smaweb.server import PUBLISHED
from smaweb.studies import pool


def step_cost_us(p, steady: bool, batches: int = 15, per: int = 400) -> float:
    loop = ClosedLoop(p, SimulatedPlant(p), steady=steady)
    for _ in range(2000):  # past the start-up transient
        loop.step()
    costs = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(per):
            loop.step()
        costs.append((time.perf_counter() - t0) / per * 1e6)
    return statistics.median(costs)


def compiled_costs_us(*ps, batches: int = 15, per: int = 4000) -> tuple[float, ...]:
    """One period of ``compiled.tracking_columns`` under each of ``ps``, the noise and reference
    it draws in Python included, their batches interleaved so that a busy spell of the machine
    falls on all; the first call (the compile or the cache's load) is not timed."""
    for p in ps:
        compiled.tracking_columns(p, per)
    costs = [[] for _ in ps]
    for _ in range(batches):
        for p, c in zip(ps, costs, strict=True):
            t0 = time.perf_counter()
            compiled.tracking_columns(p, per)
            c.append((time.perf_counter() - t0) / per * 1e6)
    return tuple(statistics.median(c) for c in costs)


def experiment_all(p, compiled_runs: bool) -> tuple[float, float]:
    """(simulated s, wall s) of Tables 1-3 on 2 workers."""
    t0 = time.perf_counter()
    result, _ = pool.run_experiments(
        ["table1", "table2", "table3"], p, workers=2, compiled=compiled_runs
    )
    wall = time.perf_counter() - t0
    return sum(r["simulated_s"] for r in result.values()), wall


def fake_clock_engine(p) -> Engine:
    """An Engine on a clock that only its own sleeps move, so no real sleeping is timed."""
    clock = [0.0]
    return Engine(
        p, time_fn=lambda: clock[0], sleep_fn=lambda s: clock.__setitem__(0, clock[0] + s)
    )


def engine_tick_us(p, batches: int = 15, per: int = 400) -> float:
    """One Engine tick (step, twin step if any, telemetry row, deadline bookkeeping)."""
    eng = fake_clock_engine(p)
    eng.run_for(10.0)  # past the start-up transient
    costs = []
    for _ in range(batches):
        t0 = time.perf_counter()
        eng.run_for(per * p.loop.ts_s)
        costs.append((time.perf_counter() - t0) / per * 1e6)
    return statistics.median(costs)


def twin_costs_us(p, rounds: int = 5) -> tuple[float, float, float]:
    """Median Engine tick with the twin and without it (rounds interleaved), and the median
    time of the twin's fork (a copy of the live closed loop), which a switch adds."""
    on, off = [], []
    for _ in range(rounds):
        on.append(engine_tick_us(p, batches=5))
        off.append(engine_tick_us(params.with_values(p, {"loop.twin": False}), batches=5))
    eng = fake_clock_engine(p)
    eng.run_for(10.0)
    forks = []
    for _ in range(50):
        t0 = time.perf_counter()
        eng.twin.fork(eng.closed_loop)  # what a switch adds to the engine's command
        forks.append((time.perf_counter() - t0) * 1e6)
    return statistics.median(on), statistics.median(off), statistics.median(forks)


def sleep_lateness_us(period_s: float, seconds: float = 2.0) -> tuple[float, float]:
    """p50 and p99 lateness (wake-up minus deadline) of a loop that only sleeps to absolute
    deadlines ``k * period_s``, as the engine thread does between steps."""
    late = []
    t0 = time.perf_counter()
    for k in range(1, round(seconds / period_s) + 1):
        delay = t0 + k * period_s - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        late.append(time.perf_counter() - (t0 + k * period_s))
    late.sort()
    return 1e6 * late[len(late) // 2], 1e6 * late[int(0.99 * (len(late) - 1))]


def solve_ivp_advance(s: wire.WireState, u: float, dt: float, w) -> wire.WireState:
    """One sample of the plant wire by solve_ivp (Radau: the mechanics are stiff), as one would
    first write it."""
    x1, d, v, xi0, xs0, heating = s
    rate = wire.heat_rate(x1, xi0, 0.0, u, w)
    heating = rate > 0.0 if rate != 0.0 else heating

    def rhs(_t, y):
        T = w.T_amb + y[0]
        xi, dxi = wire.xi_and_slope(T, heating, xi0, w)
        xs = wire.detwinned(xs0, xi0, xi, w)
        return [
            wire.heat_rate(y[0], xi, dxi, u, w),
            y[2],
            wire.acceleration(y[1], y[2], xi, xs, T, w),
        ]

    sol = solve_ivp(rhs, (0.0, dt), [x1, d, v], method="Radau", rtol=1e-6, atol=1e-9)
    x1, d, v = sol.y[:, -1]
    xi = wire.xi_and_slope(w.T_amb + x1, heating, xi0, w)[0]
    return wire.WireState(x1, d, v, xi, wire.detwinned(xs0, xi0, xi, w), heating)


def solve_ivp_model(s: sma.WireState, u: float, dt: float, w: sma.Wire) -> sma.WireState:
    """One sample of the nominal model (1)-(5) by solve_ivp, likewise."""
    T = w.T_amb + s.x1
    rate = sma.heat_rate(s.x1, u, w)
    b = sma.switched(s.branch, rate > 0.0, T, w) if rate != 0.0 else s.branch

    def rhs(_t, y):
        xi = sma.xi_of(w.T_amb + y[0], b, w)
        return [sma.heat_rate(y[0], u, w), y[2], sma.acceleration(y[1], y[2], xi, w)]

    sol = solve_ivp(rhs, (0.0, dt), [s.x1, s.d, s.v], method="Radau", rtol=1e-6, atol=1e-9)
    x1, d, v = sol.y[:, -1]
    return sma.WireState(x1, d, v, b)


class SolveIvpPlant(SimulatedPlant):
    def command(self, u: float) -> None:
        self.u = u
        self.state = solve_ivp_advance(self.state, u, self.ts_s, self.wire)
        self.t_s += self.ts_s


def straightforward_cost_us(p, steps: int = 400) -> float:
    loop = ClosedLoop(p, SolveIvpPlant(p), steady=False)
    model = loop.model
    model.advance = lambda u, dt: setattr(
        model, "state", solve_ivp_model(model.state, u, dt, model.wire)
    )
    for _ in range(50):
        loop.step()
    costs = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(steps // 5):
            loop.step()
        costs.append((time.perf_counter() - t0) / (steps // 5) * 1e6)
    return statistics.median(costs)


def snapshot_ms(fields, seconds: float = 30.0, reps: int = 30) -> float:
    """Median time of one ``Engine.snapshot(seconds, fields)`` at 1 kHz with the window full."""
    p = params.load(None, ["loop.ts_s=0.001"])
    clock = [0.0]
    eng = Engine(p, time_fn=lambda: clock[0], sleep_fn=lambda s: clock.__setitem__(0, clock[0] + s))
    eng.run_for(seconds + 1.0)
    costs = []
    for _ in range(reps):
        t0 = time.perf_counter()
        eng.snapshot(seconds, fields)
        costs.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(costs)


def paired_step_costs_us(p, q, batches: int = 31, per: int = 400) -> tuple[float, float]:
    """The steady-gain step under ``p`` and under ``q``, their batches interleaved so that a
    busy spell of the machine falls on both: (median us of p, of q)."""
    loops = [ClosedLoop(x, SimulatedPlant(x), steady=True) for x in (p, q)]
    for loop in loops:
        for _ in range(2000):  # past the start-up transient
            loop.step()
    costs: tuple[list, list] = ([], [])
    for _ in range(batches):
        for loop, c in zip(loops, costs, strict=True):
            t0 = time.perf_counter()
            for _ in range(per):
                loop.step()
            c.append((time.perf_counter() - t0) / per * 1e6)
    return statistics.median(costs[0]), statistics.median(costs[1])


def period_end_us(slots: int, reps: int = 200) -> float:
    """``learning.end_period`` on ``slots`` slots: the one step of a period that carries it."""
    rng = np.random.default_rng(0)
    corr, prev = np.zeros(slots), rng.normal(0.0, 1e-4, slots)
    costs = []
    for _ in range(reps):
        err = rng.normal(0.0, 1e-4, slots)  # the period's errors (end_period clears them)
        t0 = time.perf_counter()
        learning.end_period(corr, err, prev, 100, 0.5, 0.99, 3e-3)
        costs.append((time.perf_counter() - t0) * 1e6)
    return statistics.median(costs)


def main() -> None:
    compile_cache.use()  # before the first compiled run
    p = params.load()
    ours_kf = step_cost_us(p, steady=False)
    ours_ss = step_cost_us(p, steady=True)
    (fast,) = compiled_costs_us(p)
    tick = engine_tick_us(p)
    naive = straightforward_cost_us(p)
    print(f"engine step (plant + filterpy KalmanFilter + AM-SFC), median: {ours_kf:8.1f} us")
    print(f"engine step (plant + steady-state gain + AM-SFC), median:    {ours_ss:8.1f} us")
    print(f"compiled batch period (plant + steady gain + AM-SFC), median: {fast:7.2f} us")
    print(f"  ratio steady-gain step / compiled period:    {ours_ss / fast:8.1f}x")
    print(f"Engine tick (filterpy step + telemetry row), median:         {tick:8.1f} us")
    print(f"straightforward step (solve_ivp x2 + filterpy), median:      {naive:8.1f} us")
    print(f"  ratio straightforward / ours (filterpy):     {naive / ours_kf:8.1f}x")
    print(f"  ratio straightforward / ours (steady gain):  {naive / ours_ss:8.1f}x")
    learn = with_values(p, {"controller.learn": True})
    plain, ours_learn = paired_step_costs_us(p, learn)
    # three periods of 1/20 Hz, so that two are learned and two period ends run
    fast_learn, fast_3 = compiled_costs_us(learn, p, per=12000)
    print(
        f"with controller.learn: engine step (steady gain) {ours_learn:.1f} us "
        f"({ours_learn / plain:.2f}x without, measured in turn), compiled period over 3 periods "
        f"{fast_learn:.2f} us ({fast_learn / fast_3:.2f}x, interleaved); the period's end, "
        f"once a period, "
        f"{period_end_us(4000):.0f} us at 4000 slots (1/20 Hz), "
        f"{period_end_us(20000):.0f} us at 20000 (1/100 Hz)"
    )
    unguarded = with_values(p, {"controller.saturation_guard": False})
    bare, guarded = paired_step_costs_us(unguarded, p)
    fast_guarded, fast_bare = compiled_costs_us(p, unguarded)
    print(
        f"with controller.saturation_guard (on by default): engine step (steady gain) "
        f"{guarded:.1f} us ({guarded / bare:.2f}x without, measured in turn), compiled period "
        f"{fast_guarded:.2f} us ({fast_guarded / fast_bare:.2f}x, interleaved)"
    )
    for period in (0.002, 0.001, 0.0005, 0.0002):
        p50, p99 = sleep_lateness_us(period)
        print(
            f"bare sleep loop at {1e3 * period:g} ms: lateness p50 {p50:7.1f} us, "
            f"p99 {p99:7.1f} us; p99 + Engine tick = {(p99 + tick) / (1e6 * period):.2f} "
            "periods"
        )
    with_twin, without, fork = twin_costs_us(p)
    print(
        f"Engine tick with the twin {with_twin:.1f} us, without {without:.1f} us: the twin "
        f"costs {with_twin - without:.1f} us ({with_twin / without:.2f}x), "
        f"{100 * with_twin / (1e6 * p.loop.ts_s):.1f} % of the {1e3 * p.loop.ts_s:g} ms "
        f"period; its fork at a switch {fork:.0f} us"
    )
    every, published = snapshot_ms(None), snapshot_ms(PUBLISHED)
    print(
        f"publisher snapshot, 30 s at 1 kHz: every field {every:.2f} ms, the {len(PUBLISHED)} "
        f"fields a frame reads {published:.2f} ms ({every / published:.1f}x less)"
    )
    rounds: dict = {True: [], False: []}
    for _ in range(3):  # interleaved, so a busy spell of the machine falls on both
        for compiled_runs in rounds:
            rounds[compiled_runs].append(experiment_all(p, compiled_runs))
    for label, compiled_runs in (("compiled", True), ("Python step", False)):
        sim = rounds[compiled_runs][0][0]
        wall = statistics.median(w for _, w in rounds[compiled_runs])
        print(
            f"experiment all, runs {label}: {sim:.0f} simulated s in {wall:.2f} s wall on "
            f"2 workers (median of 3): {sim / wall:.0f}x real time"
        )


if __name__ == "__main__":
    main()
