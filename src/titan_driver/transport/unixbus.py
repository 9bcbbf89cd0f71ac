"""A python-can interface over a unix socket: CAN between processes of one machine without vcan0.

``can.Bus(interface="unix", channel="/path/hub.sock")`` (``--bus unix:/path/hub.sock``) joins the hub
(:mod:`titan_driver.transport.hub`) that listens on that path; the hub relays each frame to every other
client. The socket is ``SOCK_SEQPACKET``: messages in order, reliable, and a peer's death is seen at
once (end of file). Nothing touches a network interface. Frames travel as Linux's ``struct can_frame``
(16 bytes: 32-bit ID with the EFF/RTR/ERR flags, DLC, 3 pad bytes, 8 data bytes), one to
:data:`MAX_FRAMES` of them per message: :meth:`UnixBus.send_many` puts the frames a node sends at one
instant (a SYNC's replies, a cycle's commands) into one message, so the hub relays them with one system
call and the receiver wakes once for all of them instead of once per frame. They still surface one by one,
in order, from ``recv``.

Dead hub: ``recv`` and ``send`` raise :class:`can.CanOperationError` (end of file) or an ``OSError``;
the driver's :class:`~titan_driver.transport.network.BusNetwork` then treats the bus as gone, so its
watchdogs FAULT instead of the loop hanging. A full hub (it is behind) drops the frame being sent, as a
full transmit queue would.
"""

from __future__ import annotations

import os
import select
import socket
import struct
import time
from collections import deque
from collections.abc import Iterable
from typing import Any

import can

from titan_driver.transport.trace import recorder

FRAME = struct.Struct("<IB3x8s")
CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF
MAX_FRAMES = 64
"""Frames in one hub message at most (1 KiB)."""
MAX_MESSAGE = MAX_FRAMES * FRAME.size


def first_id(data: bytes) -> int:
    """The ID of a message's first frame (0 for a message too short to hold one: it is garbage, not a frame)."""
    return int.from_bytes(data[:4], "little") & CAN_EFF_MASK if len(data) >= 4 else 0


def pack(msg: can.Message) -> bytes:
    can_id = msg.arbitration_id
    if msg.is_extended_id:
        can_id |= CAN_EFF_FLAG
    if msg.is_remote_frame:
        can_id |= CAN_RTR_FLAG
    if msg.is_error_frame:
        can_id |= CAN_ERR_FLAG
    return FRAME.pack(can_id, msg.dlc, bytes(msg.data))


def unpack(data: bytes, channel: str, timestamp: float | None = None) -> can.Message:
    can_id, dlc, payload = FRAME.unpack(data)
    return can.Message(
        timestamp=time.time() if timestamp is None else timestamp,
        arbitration_id=can_id & CAN_EFF_MASK,
        is_extended_id=bool(can_id & CAN_EFF_FLAG),
        is_remote_frame=bool(can_id & CAN_RTR_FLAG),
        is_error_frame=bool(can_id & CAN_ERR_FLAG),
        dlc=dlc,
        data=payload[: min(dlc, 8)],
        channel=channel,
    )


class UnixBus(can.BusABC):
    """One client of the unix-socket CAN hub at ``channel`` (a path)."""

    def __init__(self, channel: Any, **kwargs: Any) -> None:
        path = os.fspath(channel)
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self._sock.connect(path)
        except OSError as exc:
            self._sock.close()
            raise can.CanInitializationError(f"no CAN hub listens on {path}: {exc}") from exc
        self._fd = self._sock.fileno()
        self._pending: deque[can.Message] = deque()
        """Frames of a message received, not yet returned by ``recv``."""
        self.malformed = 0
        """Messages from the hub that were not whole frames: counted and dropped."""
        self._trace = recorder()  # None unless TITAN_BUS_TRACE is set (transport.trace)
        self.channel = path
        self.channel_info = f"unix-socket CAN hub {path}"
        super().__init__(channel=path, **kwargs)

    def fileno(self) -> int:
        return self._fd

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """The next frame that passes the filters (as a kernel filter would: the others never surface).

        Filtering here, not in ``BusABC.recv``: there, with ``timeout=0`` one filtered-out frame ends the
        call with None, so a driver polling with 0 would read one unwanted frame per cycle while the queue
        fills and the hub drops its real feedback (found by the real-time flood, tests/apps/test_flood_realtime.py).
        """
        pending, sock = self._pending, self._sock
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            while pending:  # the rest of the last message first: its frames surface one by one, in order
                msg = pending.popleft()
                if self._matches_filters(msg):
                    return msg, True
            try:
                data = sock.recv(MAX_MESSAGE, socket.MSG_DONTWAIT)
            except BlockingIOError:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None, True
                if self._trace is not None:
                    self._trace.add("wait")
                if not select.select([self._fd], [], [], remaining)[0]:
                    return None, True
                continue
            if not data:
                raise can.CanOperationError(f"the CAN hub {self.channel} closed the connection")
            if self._trace is not None:
                self._trace.add("recv", first_id(data), len(data) // FRAME.size)
            size = FRAME.size
            if len(data) % size:
                self.malformed += 1  # not whole frames (not from a UnixBus): dropped, never half-read
                continue
            now = time.time()
            for offset in range(0, len(data), size):
                pending.append(unpack(data[offset : offset + size], self.channel, now))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._trace is not None:
            self._trace.add("send", msg.arbitration_id, 1)
        try:
            self._sock.send(pack(msg), socket.MSG_DONTWAIT)
        except BlockingIOError as exc:
            raise can.CanOperationError("the CAN hub is not keeping up: frame dropped") from exc

    def send_many(self, msgs: Iterable[can.Message]) -> None:
        """Send frames of one instant as one hub message (:data:`MAX_FRAMES` per message), in order."""
        packed = [pack(m) for m in msgs]
        for start in range(0, len(packed), MAX_FRAMES):
            message = b"".join(packed[start : start + MAX_FRAMES])
            if self._trace is not None:
                self._trace.add("send", first_id(message), len(message) // FRAME.size)
            try:
                self._sock.send(message, socket.MSG_DONTWAIT)
            except BlockingIOError as exc:
                raise can.CanOperationError("the CAN hub is not keeping up: frames dropped") from exc

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()
