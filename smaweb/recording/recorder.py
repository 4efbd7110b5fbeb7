"""Recording a run to CSV as it goes, with a JSON sidecar (the format: ``format.py``).

File I/O, kept out of the numerical core: the engine thread only hands each telemetry row to
:meth:`Recorder.put` (a ``SimpleQueue.put``, no I/O in the 5 ms step); a writer thread drains the
queue every ``flush_s`` (0.25 s), formats the rows and writes them with one ``os.write`` on an
unbuffered file, so a SIGKILL loses at most the rows still queued and never leaves half a line.

``time_s`` is continuous over the recording (a reset restarts the loop time, ``loop_time_s``,
not ``time_s``). The sidecar (``.json`` beside the CSV, written complete at the start and
replaced atomically) holds every parameter, the gains, the seed, the software version, the start
time and each parameter change with its ``time_s``.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import queue
import threading
from pathlib import Path

from ..engine.estimator import extended_model, noise_matrices, steady_gain
from ..engine.params import Params, to_dict
from ..engine.plant import Encoder
from ..engine.telemetry import FIELDS, INDEX
from .format import COLUMNS, MEANINGS, UNITS, RecordingError, cell, sidecar_path, software_version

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


class Recorder:
    """One recording: the engine thread calls ``put(row)``; a writer thread writes the CSV."""

    def __init__(self, path, p: Params, *, source: str, params_fn=None,
                 flush_s: float = FLUSH_S):  # fmt: skip
        self.path, self.sidecar = Path(path), sidecar_path(path)
        self.source, self.flush_s = source, flush_s
        self.params_fn = params_fn or (lambda: p)
        self._p0 = self._p = self._p_put = p
        self._pending: Params | None = None
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._halt = threading.Event()
        self.samples, self.time_s = 0, 0.0
        self._offset = 0.0
        self.changes: list[dict] = []
        self.start_time = dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")
        self.end_time: str | None = None
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._write_all((",".join(COLUMNS) + "\n").encode())
        self._write_sidecar()
        self._thread = threading.Thread(target=self._run, name="smaweb-recorder", daemon=True)
        self._thread.start()

    def put(self, row: tuple) -> None:
        """Queue one telemetry row (``telemetry.FIELDS`` order). Engine thread; no I/O."""
        p = self.params_fn()
        if p is not self._p_put:  # new parameters took effect in this row's step
            self._p_put = p
            self._q.put((None, p))
        self._q.put((row, None))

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
                row, p = self._q.get_nowait()
            except queue.Empty:
                break
            if row is None:
                self._pending = p
                continue
            lines.append(self._line(row))
            if self._pending is not None:
                self._note_change(self._pending)
                self._pending = None
        if lines:
            self._write_all("".join(lines).encode())

    def _line(self, row: tuple) -> str:
        t, ts = row[INDEX["t"]], self._p.loop.ts_s
        if self.samples == 0:
            self._offset = -t  # time_s starts at 0
        elif t + self._offset < self.time_s + 0.5 * ts:
            self._offset = self.time_s + ts - t  # the loop time restarted (reset)
        self.time_s = t + self._offset
        self.samples += 1
        cells = [cell(f, v) for f, v in zip(FIELDS, row, strict=True)]
        return f"{self.time_s:.6f}," + ",".join(cells) + "\n"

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
            "columns": {c: {"unit": UNITS[c], "meaning": MEANINGS[c]} for c in COLUMNS},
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
