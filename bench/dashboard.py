"""Benchmark (not a test): the dashboard with three headless Chromium pages for 60 s.

    .venv/bin/python bench/dashboard.py [--seconds 60] [--pages 3]

Starts the real ``smaweb serve`` (simulation, x1) in a subprocess with ``--record`` so that
every step's scheduled time, lateness and compute time can be read back afterwards, connects
the pages, and prints:

- loop overruns (steps that ended after the next deadline; target 0) and skipped periods,
- p50 / p99 lateness of the steps (target p99 <= 1 ms) and p99 compute time,
- publisher rate seen in the page (uPlot ``setData`` calls per second; target >= 25 Hz),
- server CPU share (of one core) and memory growth (RSS) over the run,
- slider-to-plot latency measured in the page: from the ``input`` event of the Offset field to
  the first chart update whose reference shows the new value (target p95 <= 150 ms).
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]  # fmt: skip
TS = 0.005  # loop.ts_s default

HOOK_JS = """() => {
  const b = window.__bench = {frames: [], lat: [], target: null, t0: 0};
  const u = Object.values(window.__viserTestpoints.uplots)
    .find(v => v.chart.root.querySelector('.u-title').textContent === 'Position (mm)');
  const chart = u.chart, orig = chart.setData.bind(chart);
  chart.setData = (data, reset) => {
    orig(data, reset);
    const now = performance.now();
    b.frames.push(now);
    const r = data[1][data[1].length - 1];
    if (b.target !== null && Math.abs(r - b.target) < 0.05) {
      b.lat.push(now - b.t0); b.target = null;
    }
  };
  return true;
}"""
ARM_JS = """([id, target]) => {
  const b = window.__bench;
  const box = document.getElementById(id).parentElement.querySelector('input[inputmode]');
  box.addEventListener('input', () => { b.t0 = performance.now(); b.target = target; },
                       {capture: true, once: true});
}"""
LABEL_JS = """(text) => {
  const l = [...document.querySelectorAll('label')].find(e => e.textContent.trim() === text);
  return l ? l.htmlFor : null;
}"""


def proc_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def proc_rss_mb(pid: int) -> float:
    m = re.search(r"VmRSS:\s+(\d+) kB", Path(f"/proc/{pid}/status").read_text())
    return int(m[1]) / 1024


def start_server(record: Path):
    cmd = [sys.executable, "-m", "smaweb", "serve", "--port", "0", "--record", str(record)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)  # fmt: skip
    for line in proc.stdout:
        m = re.search(r"dashboard at (http://\S+)", line)
        if m:
            return proc, m[1]
    raise SystemExit("smaweb serve did not start")


def set_field(page, label: str, value: float) -> None:
    cid = page.evaluate(LABEL_JS, label)
    box = page.locator(f'[id="{cid}"] ~ div input')
    box.fill(f"{value:g}")
    box.press("Enter")


def slider_latency(page, n: int, gap_s: float) -> list[float]:
    """n changes of the reference offset (amplitude 0, so r = offset); latencies in ms."""
    set_field(page, "Amplitude (mm)", 0.0)
    page.wait_for_timeout(1500)
    cid = page.evaluate(LABEL_JS, "Offset (mm)")
    for k in range(n):
        target = 7.0 if k % 2 == 0 else 5.0
        page.evaluate(ARM_JS, [cid, target])
        set_field(page, "Offset (mm)", target)
        page.wait_for_timeout(int(gap_s * 1000))
    return page.evaluate("window.__bench.lat")


def loop_figures(record: Path, t_from: float, t_to: float) -> dict:
    with record.open() as f:
        rows = list(csv.DictReader(f))

    def col(name: str) -> np.ndarray:  # telemetry field name, or the recorder's with a unit
        key = name if name in rows[0] else f"{name}_s"
        return np.array([float(r[key]) for r in rows])

    sched, late, comp = col("sched"), col("late"), col("compute")
    m = (sched >= t_from) & (sched <= t_to)
    sched, late, comp = sched[m], late[m], comp[m]
    k = np.rint(sched / TS)
    return {
        "steps": int(m.sum()),
        "overruns": int(np.sum(late + comp > TS)),  # ended after the next deadline
        "skipped": int(np.sum(np.diff(k) - 1)),
        "late_p50_ms": 1e3 * np.percentile(late, 50),
        "late_p99_ms": 1e3 * np.percentile(late, 99),
        "late_max_ms": 1e3 * late.max(),
        "compute_p99_ms": 1e3 * np.percentile(comp, 99),
        "rate_hz": (sched.size - 1) / (sched[-1] - sched[0]),
    }


def bare_sleep_lateness(seconds: float = 5.0) -> tuple[float, float]:
    """p50, p99 lateness (ms) of a bare Python sleep loop at Ts: what this machine allows now."""
    late, t0 = [], time.perf_counter()
    for k in range(1, round(seconds / TS) + 1):
        d = t0 + k * TS
        now = time.perf_counter()
        if d > now:
            time.sleep(d - now)
        late.append(time.perf_counter() - d)
    return 1e3 * np.percentile(late, 50), 1e3 * np.percentile(late, 99)


def measure(a) -> dict:
    """Run the server and the pages; return every figure the report prints."""
    from playwright.sync_api import sync_playwright

    tmp = Path(tempfile.mkdtemp(prefix="smaweb-bench-"))
    record = tmp / "record.csv"
    base = bare_sleep_lateness()
    proc, url = start_server(record)
    t_wall0 = time.monotonic()
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            # one context (own window, fresh profile) per page: a tab in the background of a
            # shared window would be throttled, a user's three browsers are not
            pages = [browser.new_context(viewport={"width": 1600, "height": 1000}).new_page()
                     for _ in range(a.pages)]  # fmt: skip
            for pg in pages:
                pg.goto(url)
            for pg in pages:
                pg.wait_for_function(
                    "Object.keys((window.__viserTestpoints||{}).uplots||{}).length"
                )
            pages[0].wait_for_timeout(3000)  # settle: every page drawn, its charts built once
            for pg in pages:
                pg.evaluate(HOOK_JS)
            t_from = time.monotonic() - t_wall0
            cpu0, rss0, w0 = proc_cpu_s(proc.pid), proc_rss_mb(proc.pid), time.monotonic()
            n = max(4, int(a.seconds / 2.0))
            lat = slider_latency(pages[0], n, a.seconds / n)
            cpu1, rss1, w1 = proc_cpu_s(proc.pid), proc_rss_mb(proc.pid), time.monotonic()
            t_to = time.monotonic() - t_wall0
            rates = [page_rate(pg, w1 - w0) for pg in pages]
            browser.close()
    finally:
        proc.send_signal(signal.SIGTERM)  # graceful, like Ctrl-C (server.main)
        proc.wait(15)
    # the record's sched counts from the engine start, a moment after the server started
    return {"loop": loop_figures(record, t_from - 1.0, t_to), "lat_ms": np.array(lat),
            "changes": n, "rates": rates, "cpu_pct": 100 * (cpu1 - cpu0) / (w1 - w0),
            "rss": (rss0, rss1), "seconds": w1 - w0, "bare": base}  # fmt: skip


def page_rate(pg, seconds: float) -> float:
    """Chart updates per second in the page over the last ``seconds``."""
    fr = np.array(pg.evaluate("window.__bench.frames"))
    fr = fr[fr >= fr[-1] - 1e3 * seconds] if fr.size else fr
    return (fr.size - 1) / ((fr[-1] - fr[0]) / 1e3) if fr.size > 1 else 0.0


def report(a, r: dict) -> None:
    loop, lat_ms, (rss0, rss1) = r["loop"], r["lat_ms"], r["rss"]
    print(f"smaweb dashboard benchmark: {a.pages} headless Chromium pages, {r['seconds']:.0f} s, "
          f"simulation at x1, Ts = {TS * 1e3:g} ms, {os.cpu_count()} cores")  # fmt: skip
    print(f"loop: {loop['steps']} steps at {loop['rate_hz']:.1f} Hz; overruns {loop['overruns']}"
          f" (target 0), skipped periods {loop['skipped']}")  # fmt: skip
    print(f"lateness p50 {loop['late_p50_ms']:.3f} ms, p99 {loop['late_p99_ms']:.3f} ms "
          f"(target <= 1 ms), max {loop['late_max_ms']:.1f} ms; "
          f"step compute p99 {loop['compute_p99_ms']:.3f} ms")  # fmt: skip
    print(f"side by side, a bare Python sleep loop at {TS * 1e3:g} ms on this machine just before:"
          f" lateness p50 {r['bare'][0]:.3f} ms, p99 {r['bare'][1]:.3f} ms")  # fmt: skip
    print("publisher rate seen in the pages: "
          + ", ".join(f"{x:.1f}" for x in r["rates"]) + " Hz (target >= 25 Hz)")  # fmt: skip
    print(f"server CPU: {r['cpu_pct']:.1f} % of one core; "
          f"memory RSS {rss0:.1f} -> {rss1:.1f} MB ({rss1 - rss0:+.1f} MB)")  # fmt: skip
    if lat_ms.size:
        print(f"slider-to-plot latency in the page over {lat_ms.size} of {r['changes']} changes:"
              f" p50 {np.percentile(lat_ms, 50):.0f} ms, p95 {np.percentile(lat_ms, 95):.0f} ms"
              f" (target <= 150 ms), max {lat_ms.max():.0f} ms")  # fmt: skip
    else:
        print("slider-to-plot latency: no change was seen in the chart")
    with open("/proc/loadavg") as f:
        print(f"machine load average (1 min) at the end: {f.read().split()[0]}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--pages", type=int, default=3)
    a = ap.parse_args()
    report(a, measure(a))
    return 0


if __name__ == "__main__":
    sys.exit(main())
