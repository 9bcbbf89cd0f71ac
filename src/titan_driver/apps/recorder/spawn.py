"""Starting ``titan record`` as a child process of the driver (``--record DIR``) and stopping it cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

TITAN = [sys.executable, "-m", "titan_driver.apps.cli.main"]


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


def recorder_argv(*, config_files: list[str], directory: Path | None, bus: str | None, connect: list[str]) -> list[str]:
    argv = [*TITAN, "record", *[a for path in config_files for a in ("--config", path)]]
    argv += ["--dir", str(directory)] if directory is not None else ["--black-box-only"]
    argv += ["--bus", bus] if bus else ["--no-can"]
    for endpoint in connect:
        argv += ["--connect", endpoint]
    return argv


def spawn_recorder(
    *, config_files: list[str], directory: Path | None, bus: str | None, connect: list[str]
) -> RecorderChild:
    """``bus`` None: the bus is private to this process (python-can's in-process virtual bus): telemetry only."""
    if bus is None:
        sys.stderr.write(
            "titan driver: the simulator shares an in-process virtual bus: the recorder gets telemetry only, "
            "no raw CAN (use --bus with a bus other processes can join)\n"
        )
    argv = recorder_argv(config_files=config_files, directory=directory, bus=bus, connect=connect)
    return RecorderChild(subprocess.Popen(argv, stdin=subprocess.DEVNULL))
