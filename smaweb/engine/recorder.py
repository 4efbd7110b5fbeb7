"""Recording a run to CSV as it goes, with a JSON sidecar; reading a recording back for replay.

File I/O, kept out of the numerical core: the engine thread only hands each telemetry row to
:meth:`Recorder.put` (a ``SimpleQueue.put``, no I/O in the 5 ms step); a writer thread drains the
queue every ``flush_s`` (0.25 s), formats the rows (floats as their shortest exact ``repr``) and
writes them with one ``os.write`` on an unbuffered file, so a SIGKILL loses at most the rows
still queued and never leaves half a line.

The CSV header names each column with its unit (``position_m``, ``u_a2``, ``f3_m_s3``; names
shared with ``smaweb excite``'s recordings). ``time_s`` is continuous over the recording (a reset
restarts the loop time, ``loop_time_s``, not ``time_s``). The sidecar (``.json`` beside the CSV,
written complete at the start and replaced atomically) holds every parameter, the gains, the
seed, the software version, the start time and each parameter change with its ``time_s``.
"""

from __future__ import annotations

import datetime as dt
import io
import json
import os
import queue
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import metrics
from .estimator import extended_model, noise_matrices, steady_gain
from .excite import RecordingError, read_columns, sidecar_path, software_version
from .params import Params, to_dict
from .plant import Encoder
from .telemetry import INDEX

# (column, telemetry field, unit, meaning); the CSV header is the column names
COLUMNS = (
    ("time_s", "t", "s", "time since the recording started, continuous"),
    ("reference_m", "r", "m", "reference r"),
    ("position_m", "y", "m", "measured position y"),
    ("true_position_m", "d_true", "m", "true plant position (nan on a rig)"),
    ("velocity_m_s", "v_meas", "m/s", "measured velocity, backward difference of y"),
    ("true_velocity_m_s", "v_true", "m/s", "true plant velocity (nan on a rig)"),
    ("acceleration_m_s2", "a_meas", "m/s^2", "measured acceleration, 2nd backward difference"),
    ("u_a2", "u", "A^2", "applied u = i^2"),
    ("current_a", "i_meas", "A", "measured current"),
    ("model_position_m", "d_model", "m", "reference-model position"),
    ("model_temperature_c", "T_model", "degC", "reference-model temperature"),
    ("true_temperature_c", "T_true", "degC", "true plant temperature (nan on a rig)"),
    ("model_xi", "xi_model", "1", "reference-model martensite fraction"),
    ("true_xi", "xi_true", "1", "true martensite fraction (nan on a rig)"),
    ("z1_m", "z1", "m", "estimated state: position"),
    ("z2_m_s", "z2", "m/s", "estimated state: velocity"),
    ("z3_m_s2", "z3", "m/s^2", "estimated state: acceleration"),
    ("f1_m_s", "f1", "m/s", "estimated model error f1"),
    ("f2_m_s2", "f2", "m/s^2", "estimated model error f2"),
    ("f3_m_s3", "f3", "m/s^3", "estimated model error f3"),
    ("controller", "compensated", "", "AM-SFC or SFC"),
    ("saturated", "saturated", "bool", "u clipped to 0 or u_max"),
    ("cutoff", "cutoff", "bool", "model-temperature cut-off active"),
    ("fault", "fault", "bool", "controller fault (u = 0)"),
    ("ok", "ok", "bool", "a valid sample arrived"),
    ("stop", "stop", "bool", "STOP latched"),
    ("loop_time_s", "t", "s", "engine loop time (restarts at a reset)"),
    ("sched_s", "sched", "s", "scheduled wall time of the step since the engine started"),
    ("late_s", "late", "s", "start of the step minus its deadline"),
    ("compute_s", "compute", "s", "compute time of the step"),
)  # fmt: skip
FLAGS = ("saturated", "cutoff", "fault", "ok", "stop")
FLUSH_S = 0.25


def gains(p: Params) -> dict:
    """The state-feedback gains (14) and the steady Kalman gain K of (13), rows of Z^a."""
    A, _, C = extended_model(p.loop.ts_s, p.estimator.measurement)
    Q, R = noise_matrices(p.estimator, p.loop.ts_s, Encoder(p, 0).sigma_m)
    K, _ = steady_gain(A, C, Q, R)
    c = p.controller
    return {"k1": c.k1, "k2": c.k2, "k3": c.k3, "kalman_steady": K.tolist()}


def _flat(p: Params) -> dict:
    return {f"{s}.{k}": v for s, kv in to_dict(p).items() for k, v in kv.items()}


def _csv_field(v) -> str:
    """A text field as the csv module quotes it (only when it holds a comma, quote or newline)."""
    s = str(v)
    return '"' + s.replace('"', '""') + '"' if any(ch in s for ch in ',"\r\n') else s


def _line_format(extra: tuple[str, ...]) -> str:
    fmts = []
    for col, _, _, _ in COLUMNS:
        fmts.append("%.6f" if col == "time_s" else "%s" if col == "controller" else
                    "%d" if col in FLAGS else "%r")  # fmt: skip
    return ",".join(fmts + ["%s"] * len(extra)) + "\n"


class Recorder:
    """One recording: the engine thread calls ``put(row)``; a writer thread writes the CSV."""

    def __init__(self, path, p: Params, *, source: str, extra: tuple[str, ...] = (),
                 params_fn=None, flush_s: float = FLUSH_S):  # fmt: skip
        self.path, self.sidecar = Path(path), sidecar_path(path)
        self.extra, self.source, self.flush_s = tuple(extra), source, flush_s
        self.params_fn = params_fn or (lambda: p)
        self._p0 = self._p = self._p_put = p
        self._pending: Params | None = None
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._halt = threading.Event()
        self._fmt = _line_format(self.extra)
        self._idx = [INDEX[f] for _, f, _, _ in COLUMNS]
        self._flag = [c in FLAGS for c, _, _, _ in COLUMNS]
        self._ctl = [c == "controller" for c, _, _, _ in COLUMNS]
        self.samples, self.time_s = 0, 0.0
        self._offset = 0.0
        self.changes: list[dict] = []
        self.start_time = dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")
        self.end_time: str | None = None
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        header = [c for c, _, _, _ in COLUMNS] + list(self.extra)
        self._write_all((",".join(header) + "\n").encode())
        self._write_sidecar()
        self._thread = threading.Thread(target=self._run, name="smaweb-recorder", daemon=True)
        self._thread.start()

    def put(self, row: tuple, extra: tuple = ()) -> None:
        """Queue one telemetry row (``telemetry.FIELDS`` order). Engine thread; no I/O."""
        p = self.params_fn()
        if p is not self._p_put:  # new parameters took effect in this row's step
            self._p_put = p
            self._q.put((None, p))
        self._q.put((row, extra))

    def close(self) -> None:
        """Write what is queued, note the end in the sidecar and close the file."""
        self._halt.set()
        self._thread.join(5.0)
        self._drain()
        os.close(self._fd)
        self.end_time = dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")
        self._write_sidecar()

    # -- the writer thread -----------------------------------------------------------------
    def _run(self) -> None:
        while not self._halt.wait(self.flush_s):
            self._drain()

    def _drain(self) -> None:
        lines = []
        while True:
            try:
                row, extra = self._q.get_nowait()
            except queue.Empty:
                break
            if row is None:
                self._pending = extra
                continue
            lines.append(self._fmt % self._values(row, extra))
            if self._pending is not None:
                self._note_change(self._pending)
                self._pending = None
        if lines:
            self._write_all("".join(lines).encode())

    def _values(self, row: tuple, extra: tuple) -> tuple:
        t, ts = row[INDEX["t"]], self._p.loop.ts_s
        if self.samples == 0:
            self._offset = -t  # time_s starts at 0
        elif t + self._offset < self.time_s + 0.5 * ts:
            self._offset = self.time_s + ts - t  # the loop time restarted (reset)
        self.time_s = t + self._offset
        self.samples += 1
        out = []
        for i, flag, ctl in zip(self._idx, self._flag, self._ctl, strict=True):
            v = row[i]
            out.append(("AM-SFC" if v > 0.5 else "SFC") if ctl else int(v > 0.5) if flag
                       else float(v))  # fmt: skip
        out[0] = self.time_s
        return (*out, *(_csv_field(v) for v in extra))

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view) :]

    def _note_change(self, p: Params) -> None:
        old, new = _flat(self._p), _flat(p)
        values = {k: v for k, v in new.items() if old[k] != v}
        self._p = p
        if values:
            self.changes.append({"time_s": self.time_s, "values": values})
            self._write_sidecar()

    def _write_sidecar(self) -> None:
        p = self._p0
        meta = {
            "kind": "smaweb recording",
            "version": software_version(),
            "start_time": self.start_time,
            "end_time": self.end_time,  # null while recording (or if the process was killed)
            "source": self.source,
            "csv": self.path.name,
            "seed": p.loop.seed,
            "ts_s": p.loop.ts_s,
            "samples": self.samples if self.end_time else None,
            "columns": {c: {"unit": u, "meaning": m} for c, _, u, m in COLUMNS}
            | {c: {"unit": "", "meaning": "from the rig link"} for c in self.extra},
            "gains": gains(p),
            "params": to_dict(p),
            "changes": self.changes,
        }
        tmp = self.sidecar.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(meta, indent=1, allow_nan=False, default=str) + "\n")
        os.replace(tmp, self.sidecar)  # atomic: a kill never leaves half a sidecar


class Session:
    """Recordings of one engine started and stopped from any thread (the Record button).

    ``directory`` holds the recordings named from the dashboard: a plain file name, no path.
    """

    def __init__(self, engine, source: str, directory="recordings"):
        self.engine, self.source, self.directory = engine, source, Path(directory)
        self.current: Recorder | None = None
        self.last: Path | None = None
        self._lock = threading.Lock()
        engine.add_listener(self._row)

    def _row(self, row: tuple) -> None:  # engine thread
        rec = self.current
        if rec is not None:
            rec.put(row)

    def start(self, path) -> Path:
        """Record to ``path`` (``--record``); RecordingError if already recording."""
        with self._lock:
            if self.current is not None:
                raise RecordingError(f"already recording to {self.current.path}")
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            rec = Recorder(path, self.engine.params, source=self.source,
                           params_fn=lambda: self.engine.params)  # fmt: skip
            self.current, self.last = rec, rec.path
            return rec.path

    def start_named(self, name: str) -> Path:
        """Record to ``directory/name`` (``.csv`` added); empty: a name from the date and time."""
        name = name.strip() or dt.datetime.now().strftime("smaweb-%Y%m%d-%H%M%S")
        if Path(name).name != name or name.startswith("."):
            raise RecordingError(f"file name {name!r}: a plain name, without a directory")
        return self.start(self.directory / (name if name.endswith(".csv") else name + ".csv"))

    def stop(self) -> Path | None:
        with self._lock:
            rec, self.current = self.current, None
        if rec is not None:
            rec.close()
        return rec.path if rec else None

    def status(self) -> dict:
        rec = self.current
        return {"recording": rec is not None, "path": str(self.last) if self.last else None,
                "samples": rec.samples if rec else None,
                "seconds": rec.time_s if rec else None}  # fmt: skip

    def files(self) -> list[tuple[str, bytes]]:
        """The newest recording's CSV (as written so far) and its sidecar, as (name, bytes)."""
        if self.last is None:
            raise RecordingError("nothing recorded yet: press Record first")
        out = [(self.last.name, self.last.read_bytes())]
        side = sidecar_path(self.last)
        if side.exists():
            out.append((side.name, side.read_bytes()))
        return out


# -- reading back ----------------------------------------------------------------------------
REPLAY_NEED = ("time_s", "reference_m", "position_m")
REPLAY_OPTIONAL = ("u_a2", "model_temperature_c", "true_temperature_c", "f3_m_s3", "ok")


@dataclass(frozen=True)
class Replay:
    name: str
    columns: dict[str, np.ndarray]  # REPLAY_NEED and the REPLAY_OPTIONAL present, SI units

    @property
    def n(self) -> int:
        return self.columns["time_s"].size

    def err_track_mm(self, t_from: float = 0.0) -> float:
        """Err_track (21) over the valid samples (ok = 1) with time_s >= t_from, in mm."""
        c = self.columns
        m = c["time_s"] >= t_from
        if "ok" in c:
            m &= c["ok"] > 0.5
        if not m.any():
            return float("nan")
        return 1e3 * metrics.mean_abs_error(c["position_m"][m], c["reference_m"][m])


def read(source, name: str | None = None) -> Replay:
    """A recording from a path, or from ``bytes`` (an upload) named ``name``.

    A malformed or truncated file raises RecordingError naming the line.
    """
    if isinstance(source, bytes):
        try:
            text = source.decode("utf-8")
        except UnicodeDecodeError as e:
            line = source[: e.start].count(b"\n") + 1
            raise RecordingError(f"{name}, line {line}: not UTF-8 text") from None
        return _parse(io.StringIO(text, newline=None), name or "upload")
    try:
        f = open(source, newline="")
    except OSError as e:
        raise RecordingError(f"{source}: cannot open ({e.strerror})") from None
    with f:
        return _parse(f, name or str(source))


def _parse(f, name: str) -> Replay:
    cols = read_columns(f, name, REPLAY_NEED, REPLAY_OPTIONAL)
    t = cols["time_s"]
    if t.size < 2:
        raise RecordingError(f"{name}, line {t.size + 2}: fewer than 2 samples")
    back = np.flatnonzero(~(np.diff(t) > 0))
    if back.size:
        line = int(back[0]) + 3  # header is line 1, sample k is line k + 2
        raise RecordingError(f"{name}, line {line}: time_s does not increase ({t[back[0] + 1]!r})")
    return Replay(name, cols)
