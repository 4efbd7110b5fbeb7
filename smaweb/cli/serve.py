"""``smaweb serve``: the live dashboard in the browser, around the real-time engine."""

from __future__ import annotations

import logging
import signal
import socket
import sys
import threading
from pathlib import Path

from ..engine.loop import Engine
from ..engine.params import Params
from ..plants import make_plant
from ..recording import recorder, replay
from ..recording.format import RecordingError
from ..server import Dashboard

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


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


def read_replays(paths) -> list:
    """The ``--replay`` recordings (at most two); RecordingError names the file and the line."""
    if len(paths) > 2:
        raise RecordingError(f"--replay: at most two recordings, got {len(paths)}")
    return [replay.read(path) for path in paths]


def stop_on_signals() -> threading.Event:
    """Ctrl-C and SIGTERM (kill, systemd, docker stop) set the returned event.

    The handler raises nothing: an exception delivered at an arbitrary bytecode (inside a print,
    between two cleanup calls) could skip the shutdown that puts u = 0. The main loop polls it.
    """
    requested = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: requested.set())
    return requested


def main(args, p: Params) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    logging.getLogger("websockets").setLevel(logging.WARNING)
    host, port = args.host, args.port
    if args.no_token and host not in LOCAL_HOSTS:
        print(f"smaweb: --no-token is only for a loopback host ({', '.join(LOCAL_HOSTS)}), "
              f"not {host}", file=sys.stderr)  # fmt: skip
        return 2
    if host not in LOCAL_HOSTS:
        print(
            f"smaweb: WARNING: serving on {host}: anyone who can reach this address and has "
            "the token printed below can drive the actuator; on an untrusted network, keep "
            "it on 127.0.0.1 and use an SSH tunnel (docs/security.md).",
            file=sys.stderr,
        )
    if port_in_use(host, port):
        print(f"smaweb: port {port} on {host} is in use; choose another with --port",
              file=sys.stderr)  # fmt: skip
        return 2
    try:
        replays = read_replays(args.replay)
    except RecordingError as e:
        print(f"smaweb: --replay: {e}", file=sys.stderr)
        return 2
    sys.setswitchinterval(5e-4)  # the engine thread waits at most 0.5 ms for the GIL
    plant = make_plant(args.rig, p)
    plant.open()
    engine = Engine(p, plant)
    folder = Path(args.record).parent if args.record else Path("recordings")
    session = recorder.Session(engine, args.rig, folder)
    if args.record:
        session.start(args.record)  # before the engine starts: every sample is in the file
    dash = Dashboard(engine, host, port, session=session, work_dir=str(folder),
                     token=not args.no_token)  # fmt: skip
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
        print(f"smaweb: dashboard at {dash.url}  (Ctrl-C to stop)", flush=True)
        while engine.running and not stop_requested.wait(0.2):
            pass
        return 0 if stop_requested.is_set() else 1
    finally:
        engine.stop()
        dash.close()
        plant.close()
        session.stop()
