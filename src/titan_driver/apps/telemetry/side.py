"""The telemetry side of the driver: its own process, so zenoh and JSON never compete with the control loop.

Started by the driver (:class:`~titan_driver.apps.driver_service.DriverService`) as
``python -m titan_driver.apps.telemetry.side IN_FD OUT_FD``: it reads the start-up message (configuration,
settings), opens the public and control sessions, declares liveliness and the config queryable, answers
``R``, then publishes each cycle the decimation picks: its joints as soon as the loop has read the feedback
(``Q``, while the loop still computes), the rest when the cycle's snapshot follows at its end (``S``: wrench,
pose, fma; status at the status rate, counted in cycles received). Accepted commands go back to the loop on
OUT_FD. It runs on the simulator's CPU, just above the simulator while it waits and for the joints, below it
for the rest (:class:`Priorities`).

The ``--report`` file (a few ms of JSON) is written right after a cycle has been published, when the next
one is a telemetry period away, never while a cycle waits: written on arrival, it delayed one joints sample
in twenty by up to 10 ms.

It exits when the loop's pipe closes (the driver stopped or died) or on SIGTERM; it also asks the kernel
for SIGTERM when its parent dies.
"""

from __future__ import annotations

import collections
import logging
import math
import os
import pickle
import select
import signal
import sys
import threading
from typing import Any

from titan_driver.apps.telemetry import link
from titan_driver.apps.telemetry.service import TelemetryService
from titan_driver.arm import TitanKinematics, from_arm_config
from titan_driver.arm.pose import rotation_to_rpy
from titan_driver.heap import freeze_startup_heap
from titan_driver.stop import StopFlag, die_with_parent
from titan_driver.wire import payloads
from titan_driver.wire.snapshot import StationSnapshot

log = logging.getLogger(__name__)


def rotation_to_quaternion(r: Any) -> list[float]:
    """Rotation matrix -> quaternion (x, y, z, w), Shepperd's method."""
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        w, x, y, z = (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        w, x, y, z = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        w, x, y, z = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s
    return [float(x), float(y), float(z), float(w)]


class TelemetrySide:
    """Turns the loop's cycle messages into snapshots and publishes them; sends commands back."""

    def __init__(self, start: dict[str, Any], out_fd: int) -> None:
        config = start["config"]
        geometry, limits = from_arm_config(config.arm)
        self.kinematics = TitanKinematics(geometry, limits)
        self.lower = [float(v) for v in limits.lower]
        self.upper = [float(v) for v in limits.upper]
        self.modes = list(start["modes"])
        self.out_fd = out_fd
        self._out_lock = threading.Lock()
        resolved = start["resolved"]
        self.service = TelemetryService(
            start["settings"], config_provider=lambda: resolved, on_command=self._forward, publisher_thread=False
        )
        self._status_every = max(1, round(float(config.telemetry.telemetry_rate) / float(config.telemetry.status_rate)))
        self._received = 0
        self._text: tuple[Any, ...] = ("starting", True, (), "unknown", (), ("none",) * 6, False, (), True)
        self.limits: dict[str, Any] = dict(start.get("limits") or {})
        self._last_q: list[float] | None = None
        self._last_stamp = 0.0
        self.latest: StationSnapshot | None = None
        self.report_path: str | None = start.get("report")
        self._wrench: collections.deque[dict[str, Any]] = collections.deque(maxlen=link.WRENCH_KEPT)
        self._reports = link.ReportAssembler()
        self._report: dict[str, Any] | None = None
        self._ahead: tuple[float, list[float], list[float], list[float]] | None = None
        """The joints of the cycle whose ``Q`` came last, published already; its ``S`` carries the same stamp."""

    def _forward(self, command: object) -> None:
        """A zenoh thread: an accepted command goes to the loop (applied at its next cycle boundary)."""
        data = link.frame_object(link.COMMAND, command)
        with self._out_lock:
            try:
                link.write_all(self.out_fd, data)
            except OSError as exc:
                log.warning("command not delivered to the loop: %s", exc)

    def on_message(self, kind: int, body: bytes) -> None:
        pub = self.service.publisher
        if pub is None:
            return
        if kind == link.JOINTS:
            # A cycle's measured joints, sent by the loop as soon as it read the feedback: out at once, while
            # the loop still computes (the topic whose stamp -> receipt the issue measures, the one a console
            # draws from). The cycle's whole snapshot follows with the same stamp.
            v = link.JOINTS_BODY.unpack(body)
            joints = self._joints(v[0], v[1:7], v[7:13], v[13:19])
            pub.put_encoded("joints", payloads.encode(payloads.joint_state_payload(*joints)))
            self._ahead = joints
            return
        if kind == link.SNAPSHOT:
            values = link.CYCLE.unpack(body)
            ahead, self._ahead = self._ahead, None
            if ahead is not None and ahead[0] == values[0]:
                joints = ahead  # published already
            else:  # none went ahead (dropped on a full pipe, or an older loop): the joints first, then the rest
                joints = self.joint_state(values)
                pub.put_encoded("joints", payloads.encode(payloads.joint_state_payload(*joints)))
            snap = self.snapshot(values, joints)
            self.latest = snap
            pub.publish_fast(snap, skip=("joints",))
            self._received += 1
            if self._received % self._status_every == 1 or self._status_every == 1:
                pub.publish_status(snap)
            self.write_report()
        elif kind == link.REJECTED:
            command, reason = pickle.loads(body)
            self.service.reject(command, reason)
        elif kind == link.WRENCH:
            self._wrench.extend(link.wrench_readings(body))
        elif kind in (link.REPORT_PART, link.REPORT):
            status = self._reports.feed(kind, body)
            if status is not None and self.report_path:
                self._report = status  # written after the next published cycle (write_report)
        elif kind == link.TEXT:
            self._text = pickle.loads(body)
        elif kind == link.EVENT:
            stamp, event_kind, driver_time, info = pickle.loads(body)
            fields = dict(info)
            if driver_time is not None:
                fields["driver_time"] = driver_time
            self.service.event(event_kind, stamp=stamp, **fields)
        pub.flush_events()

    def write_report(self) -> None:
        """The latest status from the loop into the ``--report`` file, if one came since the last write."""
        status, self._report = self._report, None
        if status is not None and self.report_path:
            link.write_report_file(self.report_path, {**status, "recent_wrench": list(self._wrench)})

    def joint_state(self, v: tuple[Any, ...]) -> tuple[float, list[float], list[float], list[float]]:
        """The cycle's stamp, joint positions, velocities and efforts of a :data:`link.CYCLE` message."""
        return self._joints(v[0], v[2:8], v[8:14], v[14:20])

    def _joints(
        self, stamp: float, positions: Any, velocities: Any, efforts: Any
    ) -> tuple[float, list[float], list[float], list[float]]:
        """(stamp, q, qd, effort) as published: the velocity measured, else differenced from the last cycle."""
        q = list(positions)
        measured_qd = self._text[6]
        if measured_qd:
            velocity = list(velocities)
        elif self._last_q is not None and stamp > self._last_stamp:
            dt = stamp - self._last_stamp
            velocity = [(a - b) / dt for a, b in zip(q, self._last_q, strict=True)]
        else:
            velocity = [0.0] * 6
        self._last_q, self._last_stamp = q, stamp
        return stamp, q, velocity, list(efforts)

    def snapshot(
        self, v: tuple[Any, ...], joints: tuple[float, list[float], list[float], list[float]] | None = None
    ) -> StationSnapshot:
        """The whole snapshot of a cycle; ``joints``: its :meth:`joint_state`, if already made."""
        stamp, q, velocity, effort = self.joint_state(v) if joints is None else joints
        force, torque = list(v[26:29]), list(v[29:32])
        threshold, value, tripped = list(v[32:38]), list(v[38:44]), v[44]
        rate, misses, worst, load, have_wrench = v[45], v[46], v[47], v[48], v[49]
        mode, frozen, nodes, jr3_state, faults, actions, _, rejected, valves_held = self._text
        pose = self.kinematics.forward(q)
        return StationSnapshot(
            stamp=stamp,
            joint_position=q,
            joint_velocity=velocity,
            joint_effort=effort,
            joint_lower=self.lower,
            joint_upper=self.upper,
            position=[float(c) for c in pose.position],
            orientation=rotation_to_quaternion(pose.rotation),
            rpy=[float(a) for a in rotation_to_rpy(pose.rotation)],
            force=force if have_wrench else [0.0, 0.0, 0.0],
            torque=torque if have_wrench else [0.0, 0.0, 0.0],
            raw_force=list(v[50:53]) if have_wrench else [0.0, 0.0, 0.0],
            raw_torque=list(v[53:56]) if have_wrench else [0.0, 0.0, 0.0],
            fma_threshold=threshold,
            fma_value=value,
            fma_tripped=[bool(tripped >> i & 1) for i in range(6)],
            fma_action=list(actions),
            mode=mode,
            modes=self.modes,
            frozen=frozen,
            nodes=dict(nodes),
            jr3_state=jr3_state,
            faults=list(faults),
            loop_rate_hz=rate,
            deadline_misses=misses,
            worst_cycle_s=worst,
            bus_load=load,
            console_present=self.service.console_present,
            frames_rejected=dict(rejected) if rejected else StationSnapshot().frames_rejected,
            valves_held=valves_held,
            operator_limits=self.limits,
        )


class Priorities:
    """The side's two SCHED_FIFO levels, on the simulator's CPU: ``joints`` (just above the simulator) while it
    waits and while it publishes a cycle's joints, ``work`` (below the simulator) for everything else.

    A cycle's joints then go out as soon as the loop has them, however busy the simulator's physics is, and
    the rest (the snapshot's other topics, status, events, the ``--report`` JSON of 1-10 ms) never holds the
    simulator's answer to a SYNC. Zenoh's threads are started at the ``joints`` level (they only move bytes).
    One system call per switch, two per published cycle; nothing switches where SCHED_FIFO was not granted.
    """

    def __init__(self, work: int | None, joints: int | None, setter: Any = None) -> None:
        self.work_level, self.joints_level = work, joints or work
        self._set = setter if setter is not None else _set_fifo
        self.enabled = False
        self._current: int | None = None

    def start(self) -> str:
        """Take the joints level (the waiting one) for this thread and those it starts; say what it got."""
        from titan_driver.control.loop import fifo

        got = fifo(self.joints_level)
        self.enabled = got.startswith("SCHED_FIFO") and self.work_level is not None
        self._current = self.joints_level if self.enabled else None
        if self.enabled and self.work_level != self.joints_level:
            return f"{got} while waiting and for the joints, {self.work_level} for the rest"
        return got

    def for_joints(self) -> None:
        self._switch(self.joints_level)

    def for_work(self) -> None:
        self._switch(self.work_level)

    def _switch(self, level: int | None) -> None:
        if self.enabled and level != self._current and level is not None:
            try:
                self._set(level)
            except OSError as exc:  # e.g. the RT limit changed under us: stay where we are, say so once
                log.warning("telemetry side: SCHED_FIFO %s refused (%s): priorities left as they are", level, exc)
                self.enabled = False
                return
            self._current = level


def _set_fifo(level: int) -> None:
    """SCHED_FIFO ``level`` for the calling thread (Linux: pid 0 of sched_setscheduler is the thread)."""
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(level))


def _read_start(fd: int) -> dict[str, Any]:
    reader = link.Reader()
    while True:
        data = os.read(fd, 65536)
        if not data:
            raise SystemExit("telemetry side: the loop closed the pipe before the start-up message")
        for kind, body in reader.feed(data):
            if kind == link.CONFIG:
                start: dict[str, Any] = pickle.loads(body)
                start["_reader"] = reader
                return start


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    in_fd, out_fd = int(argv[0]), int(argv[1])
    logging.basicConfig(level=logging.WARNING, format="telemetry side: %(levelname)s %(name)s: %(message)s")
    die_with_parent()
    # a signal handler must not take a lock; the flag's pipe wakes the select below
    stop = StopFlag().on_signals((signal.SIGTERM, signal.SIGHUP, signal.SIGINT))
    start = _read_start(in_fd)
    reader: link.Reader = start.pop("_reader")
    priorities = Priorities(start.get("fifo_priority"), start.get("joints_priority"))
    scheduling = priorities.start()
    side = TelemetrySide(start, out_fd)
    try:
        side.service.start()
    except Exception as exc:
        sys.stderr.write(f"telemetry side: cannot start the zenoh service: {exc}\n")
        return 1
    # a full pass over the imports' objects took 19-24 ms and held every message behind it (titan_driver.heap)
    heap = freeze_startup_heap()
    # beside the driver's own start-up report (the side shares its stderr)
    sys.stderr.write(f"titan driver: real time: telemetry side: {scheduling}; {heap}\n")
    try:
        os.write(out_fd, b"R")
        while not stop.is_set():
            ready = select.select([in_fd, stop], [], [], 0.05)[0]
            if in_fd in ready:
                data = os.read(in_fd, 65536)
                if not data:
                    break  # the loop is gone
                for kind, body in reader.feed(data):
                    if kind == link.JOINTS:
                        priorities.for_joints()
                    else:
                        priorities.for_work()
                    try:
                        side.on_message(kind, body)
                    except Exception:  # one bad message must not end telemetry
                        log.exception("telemetry message %r failed", chr(kind))
            elif side.service.publisher is not None:  # no cycle for 50 ms: the loop publishes none now
                priorities.for_work()
                side.service.publisher.flush_events()
                side.write_report()
            priorities.for_joints()  # wait above the simulator: the next joints go out as they arrive
    finally:
        side.service.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
