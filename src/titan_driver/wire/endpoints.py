"""Zenoh session configuration and the local-only control endpoint.

Two kinds of session:

* the PUBLIC session: peer mode, listening on ``tcp/127.0.0.1:7447`` by default; anyone who can
  reach it may read telemetry; commands put there are rejected.
* the CONTROL session: listens only on a Unix socket (``unixsock-stream/<dir>/titan-<arm>.sock``),
  the socket file mode 0600 in a directory of mode 0700, so the operating system decides who may
  connect. Commands are taken only here.

Multicast scouting and gossip are off in both, so no session discovers, or is discovered by, anything
it was not told about, and no traffic leaves the endpoints given.

A client that must see telemetry at once whatever else the machine runs (the console, the monitor) opens
its session and declares its subscribers inside :func:`threads_started_at`: zenoh's threads, and the thread
zenoh-python starts for each subscriber's callbacks, then run at a SCHED_FIFO level (:data:`RECEIVE_PRIORITY`).
"""

from __future__ import annotations

import contextlib
import grp
import json
import os
import socket
import stat
from collections.abc import Iterator, Sequence
from pathlib import Path

import zenoh

from titan_driver.errors import ConfigError

DEFAULT_LISTEN = ("tcp/127.0.0.1:7447",)
UNIX_PREFIX = "unixsock-stream/"

RECEIVE_PRIORITY = 1
"""The console's and monitor's zenoh threads: SCHED_FIFO 1, the lowest real-time level. Ahead of every ordinary
process (two CPU-bound ones held a sample 2.5 ms at the median, 5.5 ms at p99, on two CPUs), behind every
real-time one of the station (the loop, the hub, the simulator, the telemetry side), whatever their levels."""


def session_config(listen: Sequence[str] = (), connect: Sequence[str] = ()) -> zenoh.Config:
    """A peer-mode config that listens and connects exactly where told, with all discovery off."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    # a console or monitor started before the driver keeps trying to connect instead of failing
    conf.insert_json5("connect/exit_on_failure", "false")
    conf.insert_json5("connect/timeout_ms", "1")
    conf.insert_json5("connect/retry", '{"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}')
    return conf


def open_session(listen: Sequence[str] = (), connect: Sequence[str] = ()) -> zenoh.Session:
    try:
        return zenoh.open(session_config(listen, connect))
    except zenoh.ZError as exc:
        raise ConfigError(
            f"cannot open a zenoh session (listen {list(listen)}, connect {list(connect)}): {exc}"
        ) from exc


@contextlib.contextmanager
def threads_started_at(priority: int | None) -> Iterator[str]:
    """Threads started inside run at SCHED_FIFO ``priority`` (Linux: they inherit it); says what they got.

    Zenoh starts its own threads with a process's first session, and zenoh-python one thread per subscriber
    for its callbacks when it is declared: open the session and declare the subscribers inside. The calling
    thread gets its own scheduling back on the way out. A refusal is not an error: the threads are ordinary.
    """
    if not priority or not hasattr(os, "sched_setscheduler"):
        yield "SCHED_OTHER"
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        yield f"SCHED_OTHER (SCHED_FIFO {priority} not permitted: {exc.strerror})"
        return
    try:
        yield f"SCHED_FIFO {priority}"
    finally:
        os.sched_setscheduler(0, policy, param)


def runtime_dir() -> Path:
    """``$XDG_RUNTIME_DIR/titan`` or ``/tmp/titan-<uid>``: where control sockets live."""
    base = os.environ.get("XDG_RUNTIME_DIR")
    return Path(base) / "titan" if base else Path(f"/tmp/titan-{os.getuid()}")


def control_socket_path(arm: str, directory: str | os.PathLike[str] | None = None) -> Path:
    return Path(directory or runtime_dir()) / f"titan-{arm}.sock"


def control_locator(path: str | os.PathLike[str]) -> str:
    return f"{UNIX_PREFIX}{os.fspath(path)}"


def _prepare_socket_dir(path: Path, dir_mode: int) -> None:
    directory = path.parent
    directory.mkdir(mode=dir_mode, parents=True, exist_ok=True)
    info = directory.stat()
    if info.st_uid != os.getuid():
        raise ConfigError(f'control socket directory "{directory}" belongs to uid {info.st_uid}, not to us')
    if stat.S_IMODE(info.st_mode) != dir_mode:
        os.chmod(directory, dir_mode)


def _remove_stale_socket(path: Path) -> None:
    """A socket file left by a driver that died is removed; a live one is an error."""
    if not path.exists():
        return
    if not stat.S_ISSOCK(path.stat().st_mode):
        raise ConfigError(f'control socket path "{path}" exists and is not a socket')
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        probe.settimeout(0.5)
        probe.connect(os.fspath(path))
    except OSError:
        path.unlink()
        return
    finally:
        probe.close()
    raise ConfigError(f'another driver is already listening on the control socket "{path}"')


def open_control_listener(
    path: str | os.PathLike[str],
    mode: int = 0o600,
    group: str | None = None,
    dir_mode: int | None = None,
) -> zenoh.Session:
    """The driver's control session: a Unix socket only, mode ``mode`` (default 0600).

    ``group`` and a ``mode`` such as 0660 (with ``dir_mode`` 0750) let a second local user command.
    """
    path = Path(path)
    if dir_mode is None:
        dir_mode = 0o750 if group else 0o700
    _prepare_socket_dir(path, dir_mode)
    _remove_stale_socket(path)
    session = open_session(listen=[control_locator(path)])
    try:
        if group:
            try:
                gid = grp.getgrnam(group).gr_gid
            except KeyError as exc:
                raise ConfigError(f'control socket group "{group}" does not exist') from exc
            os.chown(path.parent, -1, gid)
            os.chown(path, -1, gid)
        os.chmod(path, mode)
    except BaseException:
        session.close()
        raise
    return session


def open_control_client(path: str | os.PathLike[str]) -> zenoh.Session:
    """The console's session: connects to the driver's control socket and listens nowhere."""
    return open_session(connect=[control_locator(path)])


def close_quietly(session: zenoh.Session | None) -> None:
    if session is not None:
        with contextlib.suppress(Exception):
            session.close()
