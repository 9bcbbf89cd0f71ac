"""The driver as a service on zenoh, in two processes: the loop's end here, the zenoh end in the telemetry side.

The control loop's process does not encode, publish or parse anything (issue 10): at the end of a cycle
picked by the decimation, :meth:`DriverService.on_cycle` packs that cycle's numbers into one small
message (stamped with the cycle's SYNC time) and writes it to a non-blocking pipe; the telemetry side
(``python -m titan_driver.apps.telemetry.side``, its own process) builds the payloads and publishes them
at once. Operator commands come back the other way already parsed and validated, and are applied here at
the cycle boundary. Which commands are accepted at all (only those from the local control endpoint) is
decided in the side by :class:`~titan_driver.apps.telemetry.TelemetryService`.

The side gone (killed, crashed): the loop notices at its next cycle (end of file on the command pipe, or
a broken pipe), freezes the arm (it holds position; no console can command it any more), logs it once and
emits ``telemetry_lost``; the driver's ``telemetry_side`` status says so.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import pickle
import select
import subprocess
import sys
import time
from collections.abc import Iterable
from typing import Any

from titan_driver.apps.operator_commands import apply_command
from titan_driver.apps.telemetry import link
from titan_driver.apps.telemetry.service import ServiceSettings
from titan_driver.config import resolved_dict
from titan_driver.config.models import TitanConfig
from titan_driver.control.driver import MODES, ArmDriver, Event, Mode
from titan_driver.errors import TitanError
from titan_driver.wire.commands import (
    CommandLimits,
)

log = logging.getLogger(__name__)

START_TIMEOUT = 120.0
"""s for the telemetry side to open its sessions and say it is ready. A start-up deadline, not a watchdog:
the loop does not run (and nothing is commanded) until the side is up. A fresh interpreter importing zenoh
takes 1-2 s on this machine but 30 s and more in the emulated HIL VM, whose imports come over 9p."""


class DriverService:
    """The loop's end of the telemetry link: snapshots out, validated commands in, both non-blocking."""

    def __init__(
        self, config: TitanConfig, driver: ArmDriver, settings: ServiceSettings, report: str | None = None
    ) -> None:
        self.config = config
        self.driver = driver
        self.settings = settings
        self.report_path = report
        self.fifo_priority: int | None = None
        """SCHED_FIFO priority of the side's work but the joints (below the loop's and the simulator's)."""
        self.joints_priority: int | None = None
        """SCHED_FIFO priority at which the side waits and publishes the joints (above the simulator's)."""
        self._every = max(1, round(driver.rate / config.telemetry.telemetry_rate))
        self._count = 0
        self._ahead: tuple[float, float] | None = None
        """(SYNC time, stamp) of the last cycle whose joints went ahead (:meth:`on_feedback`): its snapshot
        carries the same stamp, by which the side knows the joints are out already."""
        self.proc: subprocess.Popen[bytes] | None = None
        self._out = -1  # loop -> side
        self._in = -1  # side -> loop
        self._reader = link.Reader()
        self._text: tuple[Any, ...] | None = None
        self.snapshots_sent = 0
        self.snapshots_dropped = 0
        self._reports = 0
        self.reports_dropped = 0
        self.commands_applied = 0
        self.commands_rejected = 0
        self.side_lost: str | None = None
        """Why the telemetry side is gone; None while it runs."""
        driver.event_listeners.append(self._forward_event)
        driver.on_feedback = self.on_feedback

    @classmethod
    def start(
        cls,
        config: TitanConfig,
        driver: ArmDriver,
        *,
        listen: list[str] | None = None,
        connect: list[str] | None = None,
        control_socket: str | None = None,
        report: str | None = None,
        fifo_priority: int | None = None,
        joints_priority: int | None = None,
    ) -> DriverService:
        settings = ServiceSettings.from_config(
            config,
            listen=tuple(listen) if listen else None,
            connect=tuple(connect) if connect else None,
            control_socket=control_socket,
        )
        service = cls(config, driver, settings, report)
        service.fifo_priority = fifo_priority
        service.joints_priority = joints_priority
        service._spawn()
        return service

    # life cycle ------------------------------------------------------------------------------
    def _spawn(self) -> None:
        to_side_r, to_side_w = os.pipe()
        from_side_r, from_side_w = os.pipe()
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "titan_driver.apps.telemetry.side", str(to_side_r), str(from_side_w)],
                pass_fds=(to_side_r, from_side_w),
                stdin=subprocess.DEVNULL,
            )
        finally:
            os.close(to_side_r)
            os.close(from_side_w)
        self._out, self._in = to_side_w, from_side_r
        start = {
            "config": self.config,
            "settings": self.settings,
            "resolved": resolved_dict(self.config),
            "modes": MODES,
            "limits": CommandLimits.from_config(self.config).as_dict(),
            "approach": self.config.control.approach,
            "parent": os.getpid(),
            "report": self.report_path,
            "fifo_priority": self.fifo_priority,
            "joints_priority": self.joints_priority,
        }
        link.write_all(self._out, link.frame_object(link.CONFIG, start))
        # The side answers with one byte once its sessions are open (or dies saying why on stderr).
        ready = b""
        deadline = time.monotonic() + START_TIMEOUT
        while not ready and time.monotonic() < deadline:
            if select.select([self._in], [], [], 0.1)[0]:
                ready = os.read(self._in, 1)
                if not ready:
                    break
            if self.proc.poll() is not None:
                break
        if ready != b"R":
            self.close()
            raise TitanError("the telemetry side did not start (its error is above)")
        os.set_blocking(self._out, False)
        os.set_blocking(self._in, False)

    def close(self) -> None:
        for fd in (self._out, self._in):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._out = self._in = -1
        if self.proc is not None:
            try:
                self.proc.wait(timeout=3)  # end of file on its pipe: it closes its sessions and exits
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            self.proc = None

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    @property
    def command_fd(self) -> int:
        """The loop's end of the side -> loop pipe (operator commands only; -1 once closed): readable when a
        command waits for the next cycle, which a lockstep test that paces the loop to a console can select on."""
        return self._in

    # the link ----------------------------------------------------------------------------------
    def _write(self, data: bytes) -> bool:
        if self._out < 0 or self.side_lost is not None:
            return False
        try:
            os.write(self._out, data)
            return True
        except BlockingIOError:
            return False  # the side is behind: this message is dropped, the loop goes on
        except OSError as exc:
            if exc.errno in (errno.EPIPE, errno.EBADF):
                self._lost(f"its pipe is closed ({exc.strerror})")
                return False
            raise

    def _lost(self, why: str) -> None:
        if self.side_lost is not None:
            return
        self.side_lost = why
        pid = self.pid
        sys.stderr.write(
            f"titan driver: telemetry side (pid {pid}) gone: {why}; the loop keeps holding the arm (frozen), "
            "no telemetry and no console commands from now on\n"
        )
        sys.stderr.flush()
        d = self.driver
        d.emit("telemetry_lost", reason=why)
        if d.mode not in (Mode.FAULT, Mode.FROZEN):
            d.freeze("telemetry side lost")

    def _forward_event(self, event: Event) -> None:
        info = event.info
        data = link.frame_object(link.EVENT, (time.time(), event.kind, round(event.stamp, 6), info))
        if len(data) <= link.PIPE_BUF:
            self._write(data)

    def _read_commands(self) -> None:
        try:
            data = os.read(self._in, 65536)
        except BlockingIOError:
            return
        except OSError as exc:
            self._lost(f"its command pipe failed ({exc.strerror})")
            return
        if not data:
            self._lost("end of file on its command pipe (the process exited)")
            return
        for kind, body in self._reader.feed(data):
            if kind == link.COMMAND:
                self._apply(pickle.loads(body))

    # per cycle ---------------------------------------------------------------------------------
    def on_feedback(self, d: ArmDriver) -> None:
        """Once a cycle's feedback is read: if the decimation picks this cycle, its joints go to the side now.

        The side (on another CPU) publishes them while the loop computes: measured here at 500 Hz, the SYNC ->
        joints put median fell from 0.94-1.00 ms (the joints with the rest, after the cycle) to 0.47 ms."""
        if self._picked() and self.side_lost is None:
            stamp = self._cycle_stamp(d)
            self._ahead = (d.sync_sent, stamp)
            self._write(link.frame(link.JOINTS, link.JOINTS_BODY.pack(stamp, *d.q, *d.qd, *d.effort)))

    def _picked(self) -> bool:
        """Whether the decimation picks the cycle under way (the one :meth:`on_cycle` ends next)."""
        return self._count + 1 >= self._every

    @staticmethod
    def _cycle_stamp(d: ArmDriver) -> float:
        """The cycle's stamp: its SYNC went out at d.sync_sent (monotonic), the same instant on the wall clock."""
        return time.time() - (time.monotonic() - d.sync_sent)

    def on_cycle(self, driver: ArmDriver) -> None:
        """At the end of every cycle: apply what came in, and send this cycle if the decimation picks it."""
        if self._in >= 0 and self.side_lost is None:
            self._read_commands()
        if not self._picked():
            self._count += 1
        elif self.side_lost is None:
            self._count = 0
            self._send_cycle(driver)

    def _send_cycle(self, d: ArmDriver) -> None:
        stats = d.stats
        ahead = self._ahead
        # the joints went ahead in this cycle (its SYNC): the same stamp; else (no feedback hook ran) one now
        stamp = ahead[1] if ahead is not None and ahead[0] == d.sync_sent else self._cycle_stamp(d)
        w = d.jr3.wrench
        fma = d.fma_state
        tripped = 0
        for i, t in enumerate(fma.tripped):
            if t:
                tripped |= 1 << i
        body = link.CYCLE.pack(
            stamp,
            stats.cycles,
            *d.q,
            *d.qd,
            *d.effort,
            *d.q_command,
            *d.tool_wrench.tolist(),  # tool weight and tare removed (control.tool_load): what control uses
            *fma.threshold,
            *fma.value,
            tripped,
            stats.rate if not d.lockstep else d.rate,
            stats.deadline_misses,
            stats.worst_cycle,
            d.bus_load,
            w is not None,
            *(w.force if w is not None else (0.0, 0.0, 0.0)),  # the raw JR3 reading
            *(w.torque if w is not None else (0.0, 0.0, 0.0)),
        )
        if self._write(link.frame(link.SNAPSHOT, body)):
            self.snapshots_sent += 1
        else:
            self.snapshots_dropped += 1
        text = self._text_state(d)
        if text != self._text and self._write(link.frame_object(link.TEXT, text)):
            self._text = text

    def _text_state(self, d: ArmDriver) -> tuple[Any, ...]:
        jr3 = d.jr3
        nodes = tuple((f"sp{n.node_id}", n.state.name.lower() if n.state is not None else "missing") for n in d.nodes)
        jr3_ready = jr3.ready
        stale = jr3_ready and jr3.stale()
        faults = [d.fault_reason] if d.fault_reason else []
        if d.network.dead is not None:
            faults.append(f"CAN bus gone: {d.network.dead}")
        return (
            d.mode.value,
            d.mode in (Mode.FROZEN, Mode.FAULT, Mode.STARTING),
            (*nodes, ("jr3", "operational" if jr3_ready else jr3.phase.value)),
            "ok" if jr3_ready and not stale else ("stale" if jr3_ready else jr3.phase.value),
            tuple(faults),
            tuple(str(a) for a in d.fma_state.action),
            d.mode == Mode.CARTESIAN and self.config.control.approach == "torque",
            tuple(d.rejected_counts().items()),
            bool(d.status_valves_held),
        )

    # commands, at the cycle boundary --------------------------------------------------------------
    def _apply(self, command: object) -> None:
        d = self.driver
        try:
            apply_command(d, command)
            self.commands_applied += 1
        except TitanError as exc:
            self.commands_rejected += 1
            # the side says so (command_rejected event, and the commands topic a recorder keeps)
            self._write(link.frame_object(link.REJECTED, (command, str(exc))))

    def send_report(self, status: dict[str, Any], wrench: Iterable[bytes]) -> bool:
        """The driver's status and new JR3 readings (:func:`link.pack_wrench`) for the side to write as the
        ``--report`` JSON.

        True while the side writes the reports (one may be dropped when it is behind: the next follows),
        False once it is gone: the caller then writes its own."""
        if self._out < 0 or self.side_lost is not None:
            return False
        for data in link.wrench_frames(wrench):
            self._write(data)
        self._reports += 1
        for data in link.report_frames(status, self._reports):
            if not self._write(data):
                self.reports_dropped += 1
                break
        return self.side_lost is None

    def status(self) -> dict[str, Any]:
        return {
            "pid": self.pid,
            "lost": self.side_lost,
            "snapshots_sent": self.snapshots_sent,
            "snapshots_dropped": self.snapshots_dropped,
            "reports_dropped": self.reports_dropped,
            "commands_applied": self.commands_applied,
            "commands_rejected": self.commands_rejected,
        }
