"""Dispatch of received frames by CAN ID, one receive path for all nodes.

As in canopen's ``Network.subscribe``: devices register a handler per CAN ID; a handler's exception
is caught, counted and logged, never raised into the receive path ("exceptions in callbacks should
not affect CAN processing"). Frames nobody subscribed to are counted as unknown IDs and dropped.

The driver's loop calls :meth:`BusNetwork.poll` itself, so that handlers run in the loop's thread,
in order, which keeps lockstep runs deterministic.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from copy import deepcopy

import can
from can.interfaces.virtual import VirtualBus

from titan_driver.errors import ProtocolError
from titan_driver.transport.drops import DropCounter, DropReason
from titan_driver.transport.health import BusHealth

log = logging.getLogger(__name__)

Handler = Callable[[can.Message], None]


def frame_bits_worst(dlc: int) -> int:
    """Worst-case bits of a classic CAN frame with an 11-bit ID and ``dlc`` data bytes, with stuffing.

    47 bits of framing plus 8 per data byte, and one stuff bit per 4 bits of the 34 + 8 n stuffable ones.
    8 bytes: 111 + 24 = 135 bits; 0 bytes (SYNC): 47 + 8 = 55 bits.
    """
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


class _FrameBitsTable(dict[int, int]):
    """:func:`frame_bits_worst` by data length: a classic frame's from the table, anything else computed.

    Indexed (``_FRAME_BITS[n]``) once per frame sent or received: a dict lookup runs in C, where a
    function of the length cost a Python call per frame."""

    def __missing__(self, n: int) -> int:
        return frame_bits_worst(n)


_FRAME_BITS = _FrameBitsTable((n, frame_bits_worst(n)) for n in range(9))


def send_many_virtual(bus: VirtualBus, frames: list[can.Message]) -> bool:
    """Put ``frames`` into every other queue of ``bus``'s virtual channel at once; False if it cannot.

    ``VirtualBus.send`` puts one frame at a time, so a receiving thread woken by the first frame of a
    SYNC's replies could act before the rest were there: a lockstep driver then ran a cycle on part of an
    answer, the rest came a cycle late, and the same bus traffic gave different commands (the recorder's
    bit-exact replay diverged about once in ten runs on a busy host). Here each queue takes the whole batch
    under its own lock, as a frame of ``send`` would, with the same copies, stamps and flags. Bounded queues
    (``rx_queue_size``) go frame by frame instead (False: the caller sends them one by one).
    """
    if bus.receive_own_messages or any(q.maxsize > 0 for q in bus.channel):
        return False
    bus._check_if_open()
    timestamp = time.time()
    for target in list(bus.channel):
        if target is bus.queue:
            continue
        copies = []
        for msg in frames:
            copy = deepcopy(msg)
            copy.timestamp = msg.timestamp if bus.preserve_timestamps else timestamp
            copy.channel = bus.channel_id
            copy.is_rx = True
            copies.append(copy)
        with target.mutex:  # queue.Queue.put, for many items (the lock its get waits on)
            target.queue.extend(copies)
            target.unfinished_tasks += len(copies)
            target.not_empty.notify()
    return True


class BusNetwork:
    """The driver's (or the simulator's) view of one bus: send, and dispatch what arrives."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self._handlers: dict[int, list[Handler]] = {}
        self.drops = DropCounter()
        self.health = BusHealth()
        self.frames_received = 0
        self.frames_sent = 0
        self.bits_received = 0
        self.bits_sent = 0
        self._batch: list[can.Message] | None = None
        self.dead: str | None = None
        """Why the bus is gone (its hub died, the interface was removed); None while it works.

        A dead bus neither raises into the loop nor blocks it: sends are dropped and receives return
        nothing, so the driver's watchdogs see silent nodes and FAULT (issue 10)."""

    # subscriptions -------------------------------------------------------------------------
    def subscribe(self, can_id: int, handler: Handler) -> None:
        self._handlers.setdefault(can_id, []).append(handler)

    def unsubscribe(self, can_id: int, handler: Handler | None = None) -> None:
        if handler is None:
            self._handlers.pop(can_id, None)
            return
        handlers = self._handlers.get(can_id, [])
        if handler in handlers:
            handlers.remove(handler)
        if not handlers:
            self._handlers.pop(can_id, None)

    def apply_kernel_filters(self) -> None:
        """Let only subscribed IDs (and error frames) through: kernel filters on socketcan."""
        filters = [{"can_id": cid, "can_mask": 0x7FF, "extended": False} for cid in sorted(self._handlers)]
        self.bus.set_filters(filters or None)

    # sending --------------------------------------------------------------------------------
    def send(self, can_id: int, data: bytes = b"") -> None:
        msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=False)
        if self.dead is not None:
            return
        if self._batch is not None:
            self._batch.append(msg)
            return
        try:
            self.bus.send(msg)
        except can.CanOperationError as exc:  # e.g. the transmit buffer is full: the frame is lost
            log.warning("frame 0x%03X not sent: %s", can_id, exc)
            return
        except Exception as exc:
            self._died(exc)
            return
        self.frames_sent += 1
        self.bits_sent += _FRAME_BITS[len(data)]

    def batch(self) -> _Batch:
        """``with network.batch():`` the frames sent inside go out together when it ends, in order.

        For the frames of one instant (a cycle's commands, a SYNC's replies). On a bus with ``send_many``
        (the unix hub) they are one message: one system call, one wake-up of each receiver. On python-can's
        ``virtual`` bus they reach each receiver's queue at once (:func:`send_many_virtual`). On any other
        bus they go out one by one, as without the batch.
        """
        return _Batch(self)

    def defer_sends(self) -> None:
        """From now on every frame sent waits for :meth:`send_deferred` (which sends them as one batch).

        For a lockstep device, whose time moves only on SYNC: what it sends in reply to anything else (a boot-up,
        an NMT state change, an acknowledge) goes out with the next SYNC's replies. Otherwise a driver waiting for
        this SYNC's answer could take such a frame, sent while it was not looking, for the answer, and run its
        cycle a SYNC ahead of the device (the recorder's bit-exact replay then diverged).
        """
        if self._batch is None:
            self._batch = []

    def send_deferred(self) -> None:
        """Send what :meth:`defer_sends` has held, in order, as one batch; deferring goes on."""
        if self._batch:
            frames, self._batch = self._batch, []
            self._flush(frames)

    def _flush(self, frames: list[can.Message]) -> None:
        if not frames or self.dead is not None:
            return
        send_many = getattr(self.bus, "send_many", None)
        try:
            if send_many is not None:
                send_many(frames)
            elif not (isinstance(self.bus, VirtualBus) and send_many_virtual(self.bus, frames)):
                for msg in frames:
                    self.bus.send(msg)
        except can.CanOperationError as exc:
            log.warning("%d frames from 0x%03X not sent: %s", len(frames), frames[0].arbitration_id, exc)
            return
        except Exception as exc:
            self._died(exc)
            return
        self.frames_sent += len(frames)
        self.bits_sent += sum([_FRAME_BITS[len(m.data)] for m in frames])

    # receiving ------------------------------------------------------------------------------
    def dispatch(self, msg: can.Message) -> None:
        """Hand one frame to its handlers; count and drop anything wrong with it."""
        if msg.is_error_frame:
            self.health.on_error_frame(msg)
            return
        self.frames_received += 1
        self.bits_received += _FRAME_BITS[msg.dlc]
        can_id = msg.arbitration_id
        if msg.is_extended_id:
            self.drops.drop(can_id, DropReason.EXTENDED_ID)
            return
        if msg.is_remote_frame:
            self.drops.drop(can_id, DropReason.REMOTE_FRAME)
            return
        handlers = self._handlers.get(can_id)
        if not handlers:
            self.drops.drop(can_id, DropReason.UNKNOWN_ID, f"0x{can_id:03X}")
            return
        for handler in handlers:
            try:
                handler(msg)
            except ProtocolError as exc:
                reason = DropReason.WRONG_LENGTH if "bytes" in str(exc) else DropReason.OUT_OF_RANGE
                self.drops.drop(can_id, reason, str(exc))
            except Exception as exc:  # a handler bug must not stop the receive path
                log.exception("handler for 0x%03X failed", can_id)
                self.drops.drop(can_id, DropReason.HANDLER_ERROR, repr(exc))

    def _died(self, exc: BaseException) -> None:
        if self.dead is None:
            self.dead = f"{type(exc).__name__}: {exc}"
            log.error("the CAN bus is gone: %s", self.dead)

    def _recv(self, timeout: float) -> can.Message | None:
        if self.dead is not None:
            if timeout > 0:
                time.sleep(timeout)
            return None
        try:
            return self.bus.recv(timeout)
        except Exception as exc:  # the hub or the interface died: a silent bus from now on
            self._died(exc)
            return None

    def poll(self, timeout: float = 0.0) -> int:
        """Dispatch every frame that arrives within ``timeout`` seconds (0: only those waiting)."""
        deadline = time.monotonic() + timeout
        n = 0
        while True:
            remaining = max(0.0, deadline - time.monotonic())
            msg = self._recv(remaining)
            if msg is None:
                return n
            self.dispatch(msg)
            n += 1

    def poll_until(self, done: Callable[[], bool], timeout: float) -> bool:
        """Dispatch frames until ``done()`` is true or ``timeout`` passes; return ``done()``."""
        clock, recv, dispatch = time.monotonic, self._recv, self.dispatch  # looked up once, not per frame
        deadline = clock() + timeout
        while not done():
            remaining = deadline - clock()
            if remaining <= 0:
                return done()
            msg = recv(remaining)
            if msg is not None:
                dispatch(msg)
        return True

    def shutdown(self) -> None:
        try:
            self.bus.shutdown()
        except Exception as exc:  # a dead hub's socket cannot be closed cleanly
            log.debug("bus shutdown: %s", exc)


class _Batch:
    """The context of :meth:`BusNetwork.batch` (nested batches join the outer one)."""

    __slots__ = ("_network", "_outer")

    def __init__(self, network: BusNetwork) -> None:
        self._network = network
        self._outer = False

    def __enter__(self) -> None:
        net = self._network
        self._outer = net._batch is None
        if self._outer:
            net._batch = []

    def __exit__(self, *exc: object) -> None:
        if self._outer:
            net = self._network
            frames, net._batch = net._batch or [], None
            net._flush(frames)
