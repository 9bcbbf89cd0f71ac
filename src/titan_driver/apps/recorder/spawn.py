"""Starting ``titan record`` as a child process of the driver (``--record DIR``) and stopping it cleanly.

The child dies with its parent (PR_SET_PDEATHSIG, ``--with-parent``) and closes its files on that SIGTERM as
on any other. It is started before anything talks on the bus, and the parent waits until it has joined
(``--ready``), so the CAN log holds every frame of the session, both directions.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from titan_driver.errors import TitanError

TITAN = [sys.executable, "-m", "titan_driver.apps.cli.main"]
JOIN_TIMEOUT = 30.0
"""s the recorder gets to start and join the bus (an import on a loaded machine takes seconds)."""


@dataclass
class RecorderChild:
    process: subprocess.Popen[bytes]

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGTERM: the recorder closes its files (MCAP footer written); SIGKILL only if it hangs."""
        if self.process.poll() is None:
            os.kill(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode


def recorder_argv(
    *,
    config_files: list[str],
    directory: Path | None,
    bus: str | None,
    connect: list[str],
    with_parent: bool = True,
    ready: Path | None = None,
) -> list[str]:
    argv = [*TITAN, "record", *[a for path in config_files for a in ("--config", path)]]
    argv += ["--dir", str(directory)] if directory is not None else ["--black-box-only"]
    argv += ["--bus", bus] if bus else ["--no-can"]
    for endpoint in connect:
        argv += ["--connect", endpoint]
    if with_parent:
        argv.append("--with-parent")
    if ready is not None:
        argv += ["--ready", str(ready)]
    return argv


def spawn_recorder(
    *, config_files: list[str], directory: Path | None, bus: str | None, connect: list[str], wait: bool = True
) -> RecorderChild:
    """``bus`` None: the bus is private to this process (python-can's in-process virtual bus): telemetry only.

    ``wait``: return once the recorder has joined the bus (a :class:`TitanError` if it exits or takes longer
    than :data:`JOIN_TIMEOUT`).
    """
    if bus is None:
        sys.stderr.write(
            "titan driver: python-can's virtual bus is private to this process: the recorder gets telemetry "
            "only, no raw CAN (use a bus other processes can join: vcan0, or --bus unix)\n"
        )
    ready = Path(tempfile.mkdtemp(prefix="titan-record-")) / "ready" if wait else None
    argv = recorder_argv(config_files=config_files, directory=directory, bus=bus, connect=connect, ready=ready)
    child = RecorderChild(subprocess.Popen(argv, stdin=subprocess.DEVNULL))
    if ready is not None:
        deadline = time.monotonic() + JOIN_TIMEOUT
        while not ready.exists():
            if child.process.poll() is not None or time.monotonic() > deadline:
                child.stop()
                raise TitanError(f"the recorder (titan record) did not start: exit status {child.process.returncode}")
            time.sleep(0.05)
        ready.unlink()
        ready.parent.rmdir()
    return child
