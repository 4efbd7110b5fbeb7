"""Real-time scheduling (issue 10): what the engine thread asks for, and what it says it got.

The OS calls are real: the granted path runs where this process may ask (root, or
CAP_SYS_NICE with an rtprio limit); the refused path runs the same code through ``setpriv``
with CAP_SYS_NICE dropped (root without it and RLIMIT_RTPRIO 0: the kernel answers EPERM).
Each runs in a subprocess, so that this test process keeps its own scheduling and memory.
"""

from __future__ import annotations

import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time

import pytest

from smaweb import server
from smaweb.engine import params
from smaweb.engine.loop import Engine
from smaweb.host import realtime

NO_NICE = ["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice"]

# in a fresh thread, as the engine thread does: what it got, its policy and the main thread's
PROBE = """
import json, os, threading
from smaweb.host import realtime
out = {}
def engine_like():
    out["said"] = realtime.request(50, cpu=0)
    out["policy"] = os.sched_getscheduler(0)
    out["prio"] = os.sched_getparam(0).sched_priority
    out["cpus"] = sorted(os.sched_getaffinity(0))
t = threading.Thread(target=engine_like)
t.start(); t.join()
out["main_policy"] = os.sched_getscheduler(0)
print(json.dumps(out))
"""


def can_ask_fifo() -> str | None:
    """None if this process may set SCHED_FIFO 50, or the permission it lacks."""
    eff = next(ln for ln in open("/proc/self/status") if ln.startswith("CapEff"))  # noqa: SIM115
    if int(eff.split()[1], 16) >> 23 & 1:  # bit 23: CAP_SYS_NICE (linux/capability.h)
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    if soft >= 50:
        return None
    return f"no CAP_SYS_NICE and RLIMIT_RTPRIO {soft} < 50 (docs/realtime.md)"


def probe(prefix=()) -> dict:
    r = subprocess.run(
        [*prefix, sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_granted_the_thread_alone_runs_fifo_with_memory_locked():
    missing = can_ask_fifo()
    if missing:
        pytest.skip(f"real-time scheduling not permitted here: {missing}")
    got = probe()
    assert got["said"] == "SCHED_FIFO 50, memory locked, pinned to CPU 0"
    assert (got["policy"], got["prio"], got["cpus"]) == (os.SCHED_FIFO, 50, [0])
    assert got["main_policy"] == os.SCHED_OTHER  # the thread alone, not the process
    assert realtime.is_real_time(got["said"])


@pytest.mark.skipif(not shutil.which("setpriv"), reason="setpriv (util-linux) is not installed")
def test_refused_it_runs_normal_and_says_why():
    got = probe(NO_NICE)
    assert got["said"].startswith("normal: not permitted (SCHED_FIFO 50: [Errno 1]"), got
    assert got["said"].endswith(", pinned to CPU 0")  # affinity needs no privilege
    assert got["policy"] == os.SCHED_OTHER
    assert not realtime.is_real_time(got["said"])


def test_not_asked_is_said_too():
    assert realtime.request(0) == "normal: not asked (loop.rt_priority = 0)"  # no OS call made
    assert realtime.others_below(0) == "other threads: normal (not asked)"


def test_the_engine_runs_the_setup_in_its_thread_and_reports_it():
    import threading

    seen = []

    def setup() -> str:
        seen.append(threading.current_thread().name)
        return "SCHED_FIFO 7, memory locked"

    p = params.load()
    eng = Engine(p, thread_setup=setup)
    assert eng.status()["scheduling"].startswith("normal")  # before start: nothing asked yet
    eng.start()
    try:
        assert seen == ["smaweb-engine"]
        assert eng.status()["scheduling"] == "SCHED_FIFO 7, memory locked"
    finally:
        eng.stop()


def test_start_waits_for_a_slow_setup():
    """mlockall on a loaded machine took more than the 2 s start() used to wait, and `smaweb
    run` then said "NOT real time" while its JSON said SCHED_FIFO: start() returns only once
    the setup has answered (up to loop.SETUP_WAIT_S, 30 s)."""

    def setup() -> str:
        time.sleep(2.5)  # longer than the old 2 s wait
        return "SCHED_FIFO 7, memory locked"

    eng = Engine(params.load(), thread_setup=setup)
    eng.start()
    try:
        assert eng.scheduling == "SCHED_FIFO 7, memory locked"
    finally:
        eng.stop()


def test_a_failing_setup_leaves_the_loop_running_and_says_so():
    def setup() -> str:
        raise OSError(1, "Operation not permitted")

    eng = Engine(params.load(), thread_setup=setup)
    eng.start()
    try:
        t_end = time.monotonic() + 30
        while eng.steps < 10 and time.monotonic() < t_end:
            time.sleep(0.01)
        assert eng.steps >= 10  # it steps all the same
        assert eng.status()["scheduling"] == (
            "normal: thread setup failed (PermissionError: [Errno 1] Operation not permitted)"
        )
    finally:
        eng.stop()


def test_the_readouts_name_the_scheduling():
    status = {
        "rate_hz": 200.0,
        "speed": 1.0,
        "t_s": 1.0,
        "late_p50_s": 1e-4,
        "late_p99_s": 2e-4,
        "overruns": 0,
        "skipped": 0,
        "compute_p50_s": 3e-4,
        "compute_p99_s": 4e-4,
        "scheduling": "normal: not permitted (SCHED_FIFO 50: [Errno 1] ...)",
    }
    text = server.loop_health({**status, "simulated": True}, 30.0)
    assert "Scheduling: normal: not permitted (SCHED_FIFO 50: [Errno 1] ...)" in text


def test_rt_others_must_be_below_the_engine_thread():
    with pytest.raises(params.ParamError, match="loop.rt_others = 50 must be below"):
        params.load(sets=["loop.rt_others=50"])  # rt_priority is 50 by default
    params.load(sets=["loop.rt_priority=0"])  # others then left normal: no clash


def run_json(prefix=(), *sets: str) -> tuple[dict, str]:
    cmd = [*prefix, sys.executable, "-m", "smaweb", "run", "--rig", "sim", "--duration", "0.5"]
    cmd += [x for s in sets for x in ("--set", s)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)["run"], r.stderr


def test_run_json_and_stderr_say_the_mode():
    missing = can_ask_fifo()
    run, err = run_json()
    said = run["engine"]["scheduling"]
    assert run["periods"] == 100  # 0.5 s at the default 5 ms
    assert f"smaweb run: engine thread scheduling: {said}" in err
    if missing is None:
        assert said == "SCHED_FIFO 50, memory locked"
        assert "NOT real time" not in err
    run, err = run_json((), "loop.rt_priority=0")
    assert run["engine"]["scheduling"] == "normal: not asked (loop.rt_priority = 0)"
    assert "NOT real time" in err and "docs/realtime.md" in err


@pytest.mark.skipif(not shutil.which("setpriv"), reason="setpriv (util-linux) is not installed")
def test_run_without_the_permission_still_runs_and_says_it_is_not_real_time():
    run, err = run_json(NO_NICE)
    assert run["periods"] == 100 and run["engine"]["error"] is None  # the whole run, no fault
    assert run["engine"]["scheduling"].startswith("normal: not permitted (SCHED_FIFO 50")
    assert "smaweb run: NOT real time" in err


def serve_lines(prefix=()) -> str:
    # -X faulthandler: a server that does not stop is sent SIGABRT, and Python prints where
    # each of its threads was (one run in some twenty did not exit within 30 s of SIGTERM)
    cmd = [*prefix, sys.executable, "-X", "faulthandler", "-m", "smaweb", "serve", "--port", "0"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines, t_end = [], time.monotonic() + 60
    try:
        while time.monotonic() < t_end:
            line = proc.stdout.readline()
            lines.append(line)
            if "dashboard at" in line or not line:
                break
    finally:
        proc.terminate()
        try:
            proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)
            threads = proc.communicate(timeout=30)[0]
            raise AssertionError(
                f"smaweb serve did not stop on SIGTERM; its threads:\n{threads}"
            ) from None
    return "".join(lines)


def test_serve_says_the_mode_in_its_startup_lines():
    out = serve_lines()
    m = re.search(r"smaweb: engine thread scheduling: (.*)", out)
    assert m, out
    if can_ask_fifo() is None:
        assert m[1] == "SCHED_FIFO 50, memory locked; other threads: SCHED_FIFO 10"
    if shutil.which("setpriv"):
        out = serve_lines(NO_NICE)
        assert "scheduling: normal: not permitted (SCHED_FIFO 50: [Errno 1]" in out, out
        assert "smaweb: NOT real time" in out and "dashboard at" in out  # and it serves
