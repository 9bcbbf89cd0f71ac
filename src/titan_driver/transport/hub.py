"""CAN hubs for machines without vcan0: every process of a station joins one, the hub relays each frame.

Two kinds, both ordinary python-can interfaces on the clients' side (so a logger or a garbage sender in a
test joins with ``can.Bus(interface=..., channel=...)`` like any other bus):

* ``unix`` (the default; :mod:`titan_driver.transport.unixbus`): a ``SOCK_SEQPACKET`` unix socket, one
  select loop relaying 16-byte frames. ``--bus unix:/path/hub.sock``. ``python -m
  titan_driver.transport.hub --unix PATH``.
* ``remote`` (PyPI ``python-can-remote``): websockets on 127.0.0.1, its own server relaying through a
  python-can ``virtual`` bus with two threads per client. ``--bus remote:127.0.0.1:PORT``. ``python -m
  titan_driver.transport.hub --port PORT``.

Why ``unix`` by default (``python -m benchmarks bus_rtt``, figures in the README): on this 2-core
machine the remote hub cost ~120 us of CPU per frame relayed and each client ~40 us per frame (websocket
masking byte by byte in Python), which at 500 Hz (about 10 frames a cycle) is most of a core and
lengthens every cycle's round trip; the unix hub costs a fraction of that. Both die loudly: a client's
``recv``/``send`` raises when the hub is gone, which :class:`~titan_driver.transport.network.BusNetwork`
turns into a dead bus (the driver's watchdogs FAULT; the loop never hangs); a client that dies just
leaves. Neither listens on a network interface other than loopback (remote) or none at all (unix).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import socket
import stat
import struct
import subprocess
import sys
import threading
import time
from typing import Any

from titan_driver.errors import BusError
from titan_driver.heap import freeze_startup_heap
from titan_driver.stop import StopFlag, die_with_parent
from titan_driver.transport.trace import recorder
from titan_driver.transport.unixbus import FRAME, MAX_MESSAGE, first_id

HOST = "127.0.0.1"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


STATS_QUERY = b"?"
"""A message of this one byte (no frame is shorter than 16) asks the unix hub for its counts, which it sends
back to the asker alone as ``STATS_REPLY`` + JSON: ``relayed``, ``dropped`` and ``dropped_to`` (the messages it
dropped for each client, by the client's pid: a client that is behind loses frames, as a full SocketCAN receive
queue does; a test that counts what reached a process reads what the bus itself lost there)."""
STATS_REPLY = b"STATS"


def _peer_pid(conn: socket.socket) -> int:
    """The pid of the process at the other end of a unix socket (SO_PEERCRED); 0 where unknown."""
    try:
        creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    except (OSError, AttributeError):
        return 0
    return int(struct.unpack("3i", creds)[0])


def hub_stats(path: str, timeout: float = 5.0) -> dict[str, Any]:
    """Ask the unix hub at ``path`` for its counts (see :data:`STATS_QUERY`); ``dropped_to`` keyed by pid (int)."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET) as s:
        s.settimeout(timeout)
        s.connect(path)
        s.send(STATS_QUERY)
        while True:  # the bus's traffic reaches this client too until the reply comes
            data = s.recv(65536)  # a reply may be longer than a message of frames
            if not data:
                raise BusError(f"the CAN hub on {path} closed the connection before it sent its counts")
            if data.startswith(STATS_REPLY):
                stats = json.loads(data[len(STATS_REPLY) :])
                stats["dropped_to"] = {int(k): v for k, v in stats["dropped_to"].items()}
                return stats


def serve_unix(path: str, stop: threading.Event | StopFlag | None = None) -> dict[str, int]:
    """Relay messages (one or more frames each) between the clients of a SOCK_SEQPACKET socket at ``path``
    until ``stop`` is set; ``relayed`` and ``dropped`` count messages per receiving client. A
    :data:`STATS_QUERY` is answered, never relayed."""
    import selectors

    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    listener.bind(path)
    os.chmod(path, 0o600)
    listener.listen(16)
    sel = selectors.DefaultSelector()
    sel.register(listener, selectors.EVENT_READ)
    clients: list[socket.socket] = []
    counts = {"relayed": 0, "dropped": 0}
    pids: dict[socket.socket, int] = {}
    dropped_to: dict[int, int] = {}
    dontwait = socket.MSG_DONTWAIT
    trace = recorder()  # None unless TITAN_BUS_TRACE is set
    clock = time.monotonic
    try:
        while stop is None or not stop.is_set():
            for key, _ in sel.select(0.2):
                sock = key.fileobj
                if sock is listener:
                    conn, _ = listener.accept()
                    clients.append(conn)
                    pids[conn] = _peer_pid(conn)
                    sel.register(conn, selectors.EVENT_READ)
                    continue
                try:
                    data = sock.recv(MAX_MESSAGE)  # type: ignore[union-attr]
                except OSError:
                    data = b""
                if not data:
                    sel.unregister(sock)
                    clients.remove(sock)  # type: ignore[arg-type]
                    pids.pop(sock, None)  # type: ignore[call-overload]
                    sock.close()  # type: ignore[union-attr]
                    continue
                if data == STATS_QUERY:
                    reply = json.dumps({**counts, "dropped_to": dropped_to}).encode()
                    with contextlib.suppress(OSError):
                        sock.send(STATS_REPLY + reply, dontwait)  # type: ignore[union-attr]
                    continue
                taken = clock() if trace is not None else 0.0
                for other in clients:
                    if other is not sock:
                        try:
                            other.send(data, dontwait)
                            counts["relayed"] += 1
                        except (BlockingIOError, OSError):
                            counts["dropped"] += 1  # that client is behind (or dying): its frame is lost
                            pid = pids.get(other, 0)
                            dropped_to[pid] = dropped_to.get(pid, 0) + 1
                if trace is not None:
                    trace.add("relay", first_id(data), len(data) // FRAME.size, clock(), at=taken)
    finally:
        for c in clients:
            c.close()
        listener.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
    return counts


def serve(port: int, channel: str | None = None, stop: threading.Event | StopFlag | None = None) -> None:
    """Run the remote (websocket) hub until ``stop`` is set (or forever)."""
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


def _listening(where: str | int) -> bool:
    try:
        if isinstance(where, int):
            socket.create_connection((HOST, where), timeout=0.2).close()
        else:
            probe = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            try:
                probe.connect(where)
            finally:
                probe.close()
    except OSError:
        return False
    return True


def wait_listening(where: str | int, timeout: float = 10.0, proc: subprocess.Popen[bytes] | None = None) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise BusError(f"the CAN hub on {where} exited with status {proc.returncode}")
        if _listening(where):
            return
        time.sleep(0.05)
    raise BusError(f"the CAN hub on {where} did not start within {timeout:g} s")


def default_hub_path() -> str:
    import tempfile
    import uuid

    return os.path.join(tempfile.gettempdir(), f"titan-can-{os.getpid()}-{uuid.uuid4().hex[:6]}.sock")


class HubProcess(subprocess.Popen[bytes]):
    """A hub's process. Once it is seen to have exited (``wait``, or a ``poll`` that finds it gone), the unix
    hub's socket file is removed: the hub removes it itself on SIGTERM, but a hub killed with SIGKILL (a
    stop that timed out, a test of a dead hub) cannot, and each such socket used to stay in /tmp for good."""

    socket_path: str | None = None

    def wait(self, timeout: float | None = None) -> int:
        status = super().wait(timeout)
        self._remove_socket()
        return status

    def poll(self) -> int | None:
        status = super().poll()
        if status is not None:
            self._remove_socket()
        return status

    def _remove_socket(self) -> None:
        path, self.socket_path = self.socket_path, None
        if path is not None:
            with contextlib.suppress(OSError):
                if stat.S_ISSOCK(os.lstat(path).st_mode):  # the hub's own path (unique per hub): nothing else
                    os.unlink(path)


def spawn_hub(kind: str = "unix", fifo_priority: int | None = None, **popen: object) -> tuple[HubProcess, str]:
    """Start a hub process (it dies with its parent); returns it and the ``--bus`` argument to join it.

    ``kind``: ``unix`` (default) or ``remote`` (python-can-remote on 127.0.0.1). A unix hub's socket file
    goes when the hub has exited and its :class:`HubProcess` has seen it (``wait`` or ``poll``).
    """
    if kind == "remote":
        where: str | int = free_port()
        argv = ["--port", str(where)]
        bus = f"remote:{HOST}:{where}"
    elif kind == "unix":
        where = default_hub_path()
        argv = ["--unix", where]
        bus = f"unix:{where}"
    else:
        raise BusError(f"unknown CAN hub kind {kind!r}: unix or remote")
    if fifo_priority:
        argv += ["--fifo-priority", str(fifo_priority)]
    proc = HubProcess(  # type: ignore[call-overload]
        [sys.executable, "-m", "titan_driver.transport.hub", *argv], stdin=subprocess.DEVNULL, **popen
    )
    if kind == "unix":
        proc.socket_path = str(where)
    try:
        wait_listening(where, proc=proc)
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    return proc, bus


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m titan_driver.transport.hub", description=__doc__)
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--unix", metavar="PATH", help="the unix-socket hub at PATH (interface unix)")
    where.add_argument("--port", type=int, help="the python-can-remote hub on 127.0.0.1:PORT (interface remote)")
    parser.add_argument("--fifo-priority", type=int, metavar="N", help="SCHED_FIFO priority where permitted")
    args = parser.parse_args(argv)
    die_with_parent()
    if args.fifo_priority:
        with contextlib.suppress(PermissionError, OSError):
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.fifo_priority))
    stop = StopFlag().on_signals((signal.SIGTERM, signal.SIGINT, signal.SIGHUP))
    freeze_startup_heap()  # no full collection pass over the imports while it relays the loop's frames
    if args.unix:
        serve_unix(args.unix, stop=stop)
    else:
        serve(args.port, stop=stop)
    return 0


if __name__ == "__main__":
    sys.exit(main())
