"""``smaweb serve`` from the command line, and the dashboard's pure helpers (no browser)."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from smaweb.panels import charts, controller


def serve(*args: str, **kw) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "smaweb", "serve", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)


def test_port_in_use_exits_2_with_a_clear_message():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        proc = serve("--port", str(port))
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2  # the CLI's status for refused input (issue 3)
    assert f"port {port}" in out and "in use" in out
    assert "Traceback" not in out


def test_other_host_warns_and_prints_the_address():
    proc = serve("--host", "0.0.0.0", "--port", "0")
    lines = []
    try:
        t_end = time.monotonic() + 60
        while time.monotonic() < t_end:
            lines.append(proc.stdout.readline())
            if "dashboard at" in lines[-1]:
                break
    finally:
        proc.terminate()
        proc.wait(15)
    text = "".join(lines)
    assert "WARNING" in text and "drive the actuator" in text
    assert re.search(r"dashboard at http://0\.0\.0\.0:\d+/", text)


def test_decimate_keeps_extremes_in_few_points():
    t = np.arange(12000) * 0.005  # 60 s at 5 ms
    y = np.sin(2 * np.pi * 0.05 * t)
    y[5001] = 7.0  # one spike
    y[100] = np.nan  # one missing sample: its bucket keeps the others' min and max
    x, (d,) = charts.decimate(t, [y])
    assert x.size == d.size == 2 * charts.BUCKETS  # a few hundred points
    assert np.all(np.isfinite(d))
    assert d.max() == 7.0 and np.isclose(d.min(), -1.0, atol=1e-3)  # min/max survive
    assert np.all(np.diff(x) >= 0)


def test_a_series_the_loop_does_not_have_stays_a_gap():
    """NaN (the plant's temperature on a rig) is not drawn as a number: a bucket of NaN alone
    stays NaN, which the page script draws as a gap (it was forward-filled, or 0 when all)."""
    t = np.arange(12000) * 0.005
    y = np.full(t.size, np.nan)
    y[6000:] = 25.0  # known from the middle on
    _, (d,) = charts.decimate(t, [y])
    half = charts.BUCKETS  # the first half of the buckets: no value at all
    assert np.all(np.isnan(d[:half])) and np.all(d[half + 2 :] == 25.0)
    _, (short,) = charts.decimate(t[:10], [y[:10]])  # below the decimation: as it is
    assert np.all(np.isnan(short))


def test_poles_of_the_paper_gains_and_a_refused_set():
    p = controller.poles(8000.0, 500.0, 160.0)
    # s^3 + 160 s^2 + 500 s + 8000 (numpy.roots): a real pole at -157.14, a pair -1.43 +- 6.99j
    assert np.all(p.real < 0)
    assert np.isclose(min(p.real), -157.142, atol=1e-3)
    assert np.isclose(p.real.sum(), -160.0)  # Vieta: the poles sum to -k3
    assert "**stable**" in controller.poles_markdown(8000.0, 500.0, 160.0)
    # k2 k3 = 5000 < k1 = 8000: Routh says a pair in the right half plane
    assert np.any(controller.poles(8000.0, 500.0, 10.0).real > 0)
    assert "UNSTABLE" in controller.poles_markdown(8000.0, 500.0, 10.0)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_the_server_cleanly(sig):
    proc = serve("--port", "0")
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end and "dashboard at" not in proc.stdout.readline():
        pass
    proc.send_signal(sig)  # at once: the handler must not land inside a print or a cleanup call
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out  # the shutdown path: engine stopped (u = 0), server closed
    assert "Traceback" not in out


def test_a_paused_3d_view_sends_no_scene_changes(tmp_path, monkeypatch):
    """The publisher's 3D view changes go out while the Run panel's 3D view is live, none while
    it is paused (the real viser server, no browser: every message still enters its buffer)."""
    import viser.infra._async_message_buffer as mb

    from smaweb.engine import params
    from smaweb.engine.loop import Engine
    from smaweb.server import Dashboard

    scene_msgs = []
    push = mb.AsyncMessageBuffer.push

    def counting_push(self, message):
        if type(message).__name__.startswith(("SceneNode", "SetPosition")):
            scene_msgs.append(message)
        return push(self, message)

    eng = Engine(params.Params())
    d = Dashboard(eng, "127.0.0.1", 0, work_dir=str(tmp_path))
    monkeypatch.setattr(mb.AsyncMessageBuffer, "push", counting_push)
    eng.start()
    try:
        d.run.scene.value = "paused"  # as a browser's choice: the same callback
        d.start()
        time.sleep(1.5)
        assert scene_msgs == []
        d.run.scene.value = "live"
        time.sleep(1.5)  # the first 3D frame always draws (nothing drawn before)
        assert scene_msgs
    finally:
        eng.stop()
        d.close()


def test_a_stream_of_changes_does_not_drive_the_publisher_past_twice_its_rate(tmp_path):
    """A browser's change wakes the publisher for an early frame (server.Dashboard._publish),
    but never two frames closer than half a period: changes queued at ~1 kHz for 2 s, as a
    fast slider drag could, give at most 2 x PUBLISH_HZ frames a second (60), where the wake
    alone would give one per two engine periods (100 a second at 5 ms)."""
    from smaweb.engine import params
    from smaweb.engine.loop import Engine
    from smaweb.server import PUBLISH_HZ, Dashboard

    eng = Engine(params.Params())
    d = Dashboard(eng, "127.0.0.1", 0, work_dir=str(tmp_path))
    eng.start()
    try:
        d.start()
        time.sleep(0.5)
        f0, t0 = d.frames, time.monotonic()
        while time.monotonic() - t0 < 2.0:
            d.control.on_queued()  # what every queued command calls (Control.set, .command)
            time.sleep(0.001)
        rate = (d.frames - f0) / (time.monotonic() - t0)
        assert d.frames > f0 and rate <= 2 * PUBLISH_HZ + 1, rate  # +1: a frame at the edge
    finally:
        eng.stop()
        d.close()


N_TWO_PERIODS = 400  # 2 s at 5 ms: two whole periods of 1 s


def amsfc_against_fb(y_m: float, twin_y_m: float) -> dict:
    """Two whole 1 s periods at r = 6 mm: the live loop's AM-SFC at y_m, the twin's FB at
    twin_y_m, the current never saturated."""
    from smaweb.engine import control

    n = N_TWO_PERIODS + 1
    return {
        "t": np.arange(n) * 0.005,
        "r": np.full(n, 6e-3),
        "y": np.full(n, y_m),
        "ok": np.ones(n),
        "controller": np.full(n, control.AMSFC),
        "twin_y": np.full(n, twin_y_m),
        "twin_ok": np.ones(n),
        "twin_controller": np.full(n, control.FB),
        "saturated": np.zeros(n),
        "r_learn": np.zeros(n),  # controller.learn off
    }


def test_the_readouts_lead_with_what_the_compensation_buys():
    """Issues 19 and 21: the readouts lead with AM-SFC against FB over whole periods, the live
    loop's and the twin's, and what the compensation buys. Here the live loop runs AM-SFC 0.1
    mm off the reference and the twin FB 0.2 mm off, over two whole 1 s periods: 0.50 times,
    the compensation buys 1 - 0.1/0.2 = 50 %."""
    from smaweb import server

    snap = amsfc_against_fb(6.1e-3, 6.2e-3)
    n = N_TWO_PERIODS + 1
    snap |= {"u": np.full(n, 0.1), "T_est": np.full(n, 86.0), "T_true": np.full(n, 85.0)}
    status = {"rate_hz": 200.0, "speed": 1.0, "t_s": 2.0, "twin": "FB"}
    lines = server.readouts(snap, snap, status, 30.0, 1.0).split("  \n")
    assert lines[0] == "**Err_track** (21), last 2 periods (2 s):"
    assert lines[1] == "**AM-SFC 0.100 mm (live)** · FB 0.200 mm (twin)"
    assert lines[2] == (
        "AM-SFC's Err_track is **0.50 times** FB's: the compensation buys **50.0 %**"
    )
    assert "Wire temperature: estimate 86 °C (true 85 °C)" in lines
    assert not any(line.startswith("Learned correction") for line in lines)  # learning off


def test_while_the_reference_is_learned_the_readouts_say_how_far_it_is_moved():
    """controller.learn: the largest correction over the window and the present one, in mm
    (here a correction ramping from 0 to -0.8 mm over the window: hand figures)."""
    from smaweb import server

    snap = amsfc_against_fb(6.1e-3, 6.2e-3)
    n = N_TWO_PERIODS + 1
    snap |= {"u": np.full(n, 0.1), "T_est": np.full(n, 86.0), "T_true": np.full(n, 85.0)}
    snap["r_learn"] = np.linspace(0.0, -0.8e-3, n)
    status = {"rate_hz": 200.0, "speed": 1.0, "t_s": 2.0, "twin": "FB"}
    status |= {"learn_gain": 0.5, "learn_gain_set": 0.5}
    lines = server.readouts(snap, snap, status, 30.0, 1.0).split("  \n")
    assert "Learned correction of r: up to 0.80 mm, now -0.80 mm (last 30 s)" in lines
    # the gain halved after an overshoot (engine/learning.py): the line says so
    status["learn_gain"] = 0.25
    lines = server.readouts(snap, snap, status, 30.0, 1.0).split("  \n")
    assert (
        "Learned correction of r: up to 0.80 mm, now -0.80 mm (last 30 s); "
        "gain 0.25 of 0.50, lowered after a correction overshot"
    ) in lines


def test_where_the_compensation_loses_on_a_saturated_current_the_readouts_say_why():
    """Issue 20: where AM-SFC is worse than FB and the current was saturated most of the time
    (docs/design.md's sweep: every such point), the readouts say that no estimate can be
    cancelled through it. AM-SFC 0.2 mm off, FB 0.1 mm off: the compensation buys
    1 - 0.2/0.1 = -100 %; the current saturated in 60 % of the steps, then in 40 %, below
    server.SATURATED_LOSS_PCT (50 %), where the line is not shown."""
    from smaweb import server

    snap = amsfc_against_fb(6.2e-3, 6.1e-3)
    for share, shown in ((0.6, True), (0.4, False)):
        snap["saturated"] = (np.arange(N_TWO_PERIODS + 1) % 10 < 10 * share).astype(float)
        lines = server.err_lines(snap, 1.0, on_rig=False)
        assert lines[2].endswith("the compensation buys **-100.0 %**"), lines
        why = [x for x in lines if x.startswith("The current was at 0 or at the cap")]
        assert bool(why) == shown, lines
        if shown:
            assert f"{100 * share:.0f} % of these periods" in why[0]
            assert "trails" not in why[0]  # a constant reference: no lag to speak of


def test_where_the_compensation_loses_the_readouts_say_how_late_the_wire_is():
    """Issue 20 (docs/design.md's sweep: at the worst point the position trails the reference
    by a quarter period): the loss line gives the lag of the live position. r = 6 + 2 sin mm at
    1 Hz; the live AM-SFC's y the same sine 0.3 s late, so 0.3 s and 360 x 0.3 = 108 degrees;
    the twin's FB y still at 6 mm: Err_track (2/pi) |2 - 2 e^(-0.6 pi i)| = (2/pi) 4 sin(54°) =
    2.060 mm against (2/pi) 2 = 1.273 mm, so the compensation loses; saturated in 60 % of the
    steps. Early by 0.3 s instead, the line says it leads."""
    from smaweb import server

    snap = amsfc_against_fb(6e-3, 6e-3)
    t = snap["t"]
    snap["r"] = 6e-3 + 2e-3 * np.sin(2 * np.pi * t)
    snap["y"] = 6e-3 + 2e-3 * np.sin(2 * np.pi * (t - 0.3))
    snap["saturated"] = (np.arange(t.size) % 10 < 6).astype(float)
    lines = server.err_lines(snap, 1.0, on_rig=False)
    assert lines[1] == "**AM-SFC 2.060 mm (live)** · FB 1.273 mm (twin)", lines
    why = [x for x in lines if x.startswith("The current was at 0 or at the cap")]
    assert "; the position trails it by 0.3 s, 108° of its period (docs" in why[0], lines
    snap["y"] = 6e-3 + 2e-3 * np.sin(2 * np.pi * (t + 0.2))
    why = [x for x in server.err_lines(snap, 1.0, on_rig=False) if x.startswith("The current")]
    assert "; the position leads it by 0.2 s, 72° of its period (docs" in why[0]
    # a lead of more than a quarter period is a wire far behind (guard.LEAD_DEG): 0.3 s ahead
    # reads as 0.7 s, 252 degrees late
    snap["y"] = 6e-3 + 2e-3 * np.sin(2 * np.pi * (t + 0.3))
    why = [x for x in server.err_lines(snap, 1.0, on_rig=False) if x.startswith("The current")]
    assert "; the position trails it by 0.7 s, 252° of its period (docs" in why[0]


def test_while_the_saturation_guard_holds_the_cancellation_down_the_readouts_say_why():
    """Issue 20 (engine/guard.py): while AM-SFC's cancelled share is below one half the
    readouts say it stood down, with the limits of docs/parameters.md; with the whole
    cancellation, or under FB, nothing."""
    from smaweb import server
    from smaweb.engine import guard, params

    snap = amsfc_against_fb(6.1e-3, 6.2e-3)
    status = {"guard_limits": guard.limits_of(params.Params().controller)}
    snap["cancel"] = np.ones(N_TWO_PERIODS + 1)
    assert server.stood_down_lines(snap, status) == []
    snap["cancel"][-1] = 0.3
    (line,) = server.stood_down_lines(snap, status)
    assert line.startswith("**Compensation stood down**")
    assert "more than 65 % of the last reference period" in line  # guard_off_pct
    assert "by more than 45 deg" in line and "below 50 % or the lag below 30 deg" in line
    snap["controller"][-1] = 1  # FB cancels nothing: no line
    assert server.stood_down_lines(snap, status) == []
