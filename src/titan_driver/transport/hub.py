"""A CAN hub on loopback for machines without vcan0: python-can's ``remote`` interface (``python-can-remote``).

Each process of a station (simulator, driver, a logger, a garbage sender) joins the hub as a client with
``--bus remote:127.0.0.1:PORT``; the hub relays every frame to every other client through a python-can
``virtual`` bus inside its own process. It listens on 127.0.0.1 only: nothing leaves the machine.

Why this one (measured by ``python -m benchmarks bus_rtt``; README): it is an ordinary python-can
interface (so ``can.Bus(interface="remote", channel="127.0.0.1:PORT")`` works in every program and tool),
its hub dies loudly (a client's ``recv``/``send`` raises, which :class:`~titan_driver.transport.network.BusNetwork`
turns into a dead bus, so the driver's watchdogs FAULT instead of hanging), and a client that dies just
leaves. Run: ``python -m titan_driver.transport.hub --port PORT`` (or let ``titan demo`` / ``titan driver
--sim`` start it).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time

from titan_driver.errors import BusError

HOST = "127.0.0.1"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def die_with_parent(sig: int = signal.SIGTERM) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent dies (Linux PR_SET_PDEATHSIG).

    True if set. Children of a station call it first thing, so that a killed parent never leaves them behind.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        if libc.prctl(pr_set_pdeathsig, sig, 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    # the parent may have died before prctl: then we are already orphaned
    return os.getppid() != 1


def serve(port: int, channel: str | None = None, stop: threading.Event | None = None) -> None:
    """Run the hub until ``stop`` is set (or forever)."""
    from can_remote import RemoteServer

    logging.getLogger("can_remote").setLevel(logging.WARNING)
    server = RemoteServer(host=HOST, port=port, interface="virtual", channel=channel or f"titan-hub-{port}")
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.2}, daemon=True)
    thread.start()
    try:
        while stop is None or not stop.is_set():
            time.sleep(0.2) if stop is None else stop.wait(0.2)
    finally:
        server.shutdown()
        server.server_close()


def wait_listening(port: int, timeout: float = 10.0, proc: subprocess.Popen[bytes] | None = None) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise BusError(f"the CAN hub on {HOST}:{port} exited with status {proc.returncode}")
        with contextlib.suppress(OSError), socket.create_connection((HOST, port), timeout=0.2):
            return
        time.sleep(0.05)
    raise BusError(f"the CAN hub on {HOST}:{port} did not start within {timeout:g} s")


def spawn_hub(port: int | None = None, **popen: object) -> tuple[subprocess.Popen[bytes], str]:
    """Start a hub process (dies with its parent); returns it and the ``--bus`` argument to join it."""
    port = port or free_port()
    proc = subprocess.Popen(  # type: ignore[call-overload]
        [sys.executable, "-m", "titan_driver.transport.hub", "--port", str(port)],
        stdin=subprocess.DEVNULL,
        **popen,
    )
    try:
        wait_listening(port, proc=proc)
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    return proc, f"remote:{HOST}:{port}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m titan_driver.transport.hub", description=__doc__)
    parser.add_argument("--port", type=int, required=True, help="TCP port on 127.0.0.1")
    args = parser.parse_args(argv)
    die_with_parent()
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.set())
    serve(args.port, stop=stop)
    return 0


if __name__ == "__main__":
    sys.exit(main())
