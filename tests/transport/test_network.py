"""Dispatch by CAN ID: whatever is wrong with a frame is counted and dropped, never raised."""

from __future__ import annotations

import uuid
from collections.abc import Iterator

import can
import pytest

from titan_driver.errors import ProtocolError
from titan_driver.protocol.servo_frames import ServoFrames
from titan_driver.transport.drops import DropCounter, DropReason
from titan_driver.transport.health import CAN_ERR_BUSOFF, BusState
from titan_driver.transport.network import BusNetwork, frame_bits_worst


@pytest.fixture
def buses() -> Iterator[tuple[BusNetwork, can.BusABC]]:
    """The network under test and a second bus on the same virtual channel to inject frames."""
    channel = f"test-{uuid.uuid4().hex}"
    network = BusNetwork(can.Bus(interface="virtual", channel=channel))
    injector = can.Bus(interface="virtual", channel=channel)
    yield network, injector
    network.shutdown()
    injector.shutdown()


def frame(can_id: int, data: bytes = b"", **kwargs: object) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=kwargs.pop("is_extended_id", False), **kwargs)


def test_subscribed_frames_reach_their_handlers_in_order(buses: tuple[BusNetwork, can.BusABC]) -> None:
    network, injector = buses
    got: list[tuple[str, int, bytes]] = []
    network.subscribe(0x181, lambda m: got.append(("a", m.arbitration_id, bytes(m.data))))
    network.subscribe(0x181, lambda m: got.append(("b", m.arbitration_id, bytes(m.data))))
    network.subscribe(0x701, lambda m: got.append(("hb", m.arbitration_id, bytes(m.data))))
    for can_id, data in ((0x181, b"\x01" * 8), (0x701, b"\x05"), (0x181, b"\x02" * 8)):
        injector.send(frame(can_id, data))
    assert network.poll_until(lambda: len(got) == 5, timeout=2.0)
    assert got == [
        ("a", 0x181, b"\x01" * 8),
        ("b", 0x181, b"\x01" * 8),
        ("hb", 0x701, b"\x05"),
        ("a", 0x181, b"\x02" * 8),
        ("b", 0x181, b"\x02" * 8),
    ]
    assert network.frames_received == 3
    assert network.bits_received == 2 * frame_bits_worst(8) + frame_bits_worst(1)
    assert network.drops.total == 0


def test_poll_returns_the_number_dispatched(buses: tuple[BusNetwork, can.BusABC]) -> None:
    network, injector = buses
    network.subscribe(0x080, lambda m: None)
    for _ in range(4):
        injector.send(frame(0x080))
    assert network.poll(timeout=0.2) == 4
    assert network.poll() == 0


def test_send_counts_frames_and_bits(buses: tuple[BusNetwork, can.BusABC]) -> None:
    network, injector = buses
    network.send(0x080)
    network.send(0x201, bytes(8))
    assert (network.frames_sent, network.bits_sent) == (2, 55 + 135)
    first, second = injector.recv(1.0), injector.recv(1.0)
    assert first is not None and second is not None
    assert (first.arbitration_id, first.dlc, first.is_extended_id) == (0x080, 0, False)
    assert (second.arbitration_id, bytes(second.data)) == (0x201, bytes(8))


def test_unknown_ids_are_counted(buses: tuple[BusNetwork, can.BusABC]) -> None:
    network, _ = buses
    network.dispatch(frame(0x123, b"\x00"))
    network.dispatch(frame(0x124))
    assert network.drops.counts[DropReason.UNKNOWN_ID] == 2
    assert [d.detail for d in network.drops.recent] == ["0x123", "0x124"]


def test_extended_and_remote_frames_are_dropped(buses: tuple[BusNetwork, can.BusABC]) -> None:
    network, _ = buses
    calls: list[can.Message] = []
    network.subscribe(0x181, calls.append)
    network.dispatch(frame(0x181, bytes(8), is_extended_id=True))
    network.dispatch(frame(0x181, is_remote_frame=True, dlc=8))
    assert calls == []
    assert network.drops.counts[DropReason.EXTENDED_ID] == 1
    assert network.drops.counts[DropReason.REMOTE_FRAME] == 1
    assert network.frames_received == 2


def test_wrong_length_is_counted_not_raised(buses: tuple[BusNetwork, can.BusABC]) -> None:
    network, _ = buses
    frames = ServoFrames(1, 2)
    network.subscribe(frames.position_id, lambda m: frames.parse_position_feedback(bytes(m.data)))
    network.dispatch(frame(frames.position_id, b"\x00" * 3))
    (drop,) = network.drops.recent
    assert drop.reason == DropReason.WRONG_LENGTH
    assert drop.detail == 'message "POSITION_SERVO1" needs 7 bytes, got 3'


def test_protocol_error_without_length_is_out_of_range(buses: tuple[BusNetwork, can.BusABC]) -> None:
    network, _ = buses

    def refuse(msg: can.Message) -> None:
        raise ProtocolError("position 9.9 rad is out of range")

    network.subscribe(0x181, refuse)
    network.dispatch(frame(0x181, bytes(8)))
    assert network.drops.counts[DropReason.OUT_OF_RANGE] == 1


def test_handler_bug_is_counted_and_later_handlers_still_run(
    buses: tuple[BusNetwork, can.BusABC], caplog: pytest.LogCaptureFixture
) -> None:
    network, _ = buses
    after: list[int] = []

    def broken(msg: can.Message) -> None:
        raise ZeroDivisionError("oops")

    network.subscribe(0x185, broken)
    network.subscribe(0x185, lambda m: after.append(m.arbitration_id))
    network.dispatch(frame(0x185, b"\x01"))
    network.dispatch(frame(0x185, b"\x02"))
    assert after == [0x185, 0x185]
    assert network.drops.counts[DropReason.HANDLER_ERROR] == 2
    assert network.drops.recent[-1].detail == "ZeroDivisionError('oops')"
    assert "handler for 0x185 failed" in caplog.text


def test_error_frames_go_to_bus_health_not_to_handlers(buses: tuple[BusNetwork, can.BusABC]) -> None:
    network, _ = buses
    network.subscribe(CAN_ERR_BUSOFF, lambda m: pytest.fail("error frame dispatched to a handler"))
    network.dispatch(frame(CAN_ERR_BUSOFF, bytes(8), is_error_frame=True))
    assert network.health.state == BusState.BUS_OFF
    assert network.health.error_frames == 1
    assert network.frames_received == 0 and network.drops.total == 0


def test_unsubscribe(buses: tuple[BusNetwork, can.BusABC]) -> None:
    network, _ = buses
    got: list[str] = []

    def a(m: can.Message) -> None:
        got.append("a")

    def b(m: can.Message) -> None:
        got.append("b")

    network.subscribe(0x100, a)
    network.subscribe(0x100, b)
    network.unsubscribe(0x100, a)
    network.dispatch(frame(0x100))
    network.unsubscribe(0x100, b)
    network.dispatch(frame(0x100))
    network.subscribe(0x100, a)
    network.unsubscribe(0x100)
    network.dispatch(frame(0x100))
    assert got == ["b"]
    assert network.drops.counts[DropReason.UNKNOWN_ID] == 2


def test_kernel_filters_let_only_subscribed_ids_through(buses: tuple[BusNetwork, can.BusABC]) -> None:
    network, injector = buses
    got: list[int] = []
    network.subscribe(0x701, lambda m: got.append(m.arbitration_id))
    network.apply_kernel_filters()
    injector.send(frame(0x123, b"\x00"))
    injector.send(frame(0x701, b"\x05"))
    assert network.poll_until(lambda: bool(got), timeout=2.0)
    network.poll(0.05)
    assert got == [0x701]
    assert network.drops.counts[DropReason.UNKNOWN_ID] == 0


def test_poll_until_times_out(buses: tuple[BusNetwork, can.BusABC]) -> None:
    network, _ = buses
    assert network.poll_until(lambda: False, timeout=0.05) is False


def test_poll_until_on_a_bus_that_fails_in_recv_turns_silent_instead_of_raising() -> None:
    """poll_until on a bus whose recv raises marks the bus dead and waits out its timeout: it never raises."""

    class FailingBus(can.BusABC):
        def __init__(self) -> None:
            super().__init__(channel="failing")
            self.calls = 0

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            pass

        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            self.calls += 1
            raise can.CanOperationError("the interface is gone")

    bus = FailingBus()
    network = BusNetwork(bus)
    assert network.poll_until(lambda: False, timeout=0.05) is False
    assert network.dead is not None and "the interface is gone" in network.dead
    assert bus.calls == 1  # once dead, never asked again
    bus.shutdown()


def test_a_batch_counts_the_worst_case_bits_of_every_frame(buses: tuple[BusNetwork, can.BusABC]) -> None:
    network, _ = buses
    with network.batch():
        network.send(0x080)
        network.send(0x201, bytes(8))
        network.send(0x202, bytes(3))
    assert network.frames_sent == 3
    assert network.bits_sent == frame_bits_worst(0) + frame_bits_worst(8) + frame_bits_worst(3)


def test_drop_counter_keeps_the_last_few() -> None:
    drops = DropCounter(keep=3)
    for i in range(5):
        drops.drop(0x100 + i, DropReason.COUNTER, str(i))
    drops.drop(0x200, DropReason.UNKNOWN_ID)
    drops.drop(0x182, DropReason.CRC)
    assert drops.total == 7
    assert [d.detail for d in drops.recent] == ["4", "", ""]
    assert drops.as_dict() == {"counter out of sequence": 5, "unknown ID": 1, "E2E CRC or length wrong": 1}


def test_a_batch_on_the_virtual_bus_reaches_each_receiver_whole_and_in_order() -> None:
    """A receiver woken by a batch's first frame finds the rest already queued: a lockstep driver never runs a
    cycle on part of a SYNC's answer (frame by frame, the recorder's bit-exact replay diverged on a busy host).
    The switch interval is cut to 1 us so that sending frame by frame would let the receiver in between."""
    import sys
    import threading

    channel = f"test-{uuid.uuid4().hex}"
    sender, woken, other = (can.Bus(interface="virtual", channel=channel) for _ in range(3))
    net = BusNetwork(sender)
    queued_behind_first: list[int] = []

    def wake() -> None:
        first = woken.recv(5.0)
        queued_behind_first.append(woken.queue.qsize() if first is not None else -1)

    interval = sys.getswitchinterval()
    try:
        sys.setswitchinterval(1e-6)
        for _ in range(20):
            waiter = threading.Thread(target=wake)
            waiter.start()
            with net.batch():
                for i in range(30):
                    net.send(0x181 + i % 3, bytes([i]))
            waiter.join(5.0)
            while woken.recv(0.0) is not None:
                pass
        sys.setswitchinterval(interval)
        assert queued_behind_first == [29] * 20
        got = [other.recv(1.0) for _ in range(600)]
        assert [m.data[0] for m in got] == list(range(30)) * 20
        assert all(m.is_rx and m.channel == channel for m in got)
        assert net.frames_sent == 600
    finally:
        sys.setswitchinterval(interval)
        for bus in (woken, other):
            bus.shutdown()
        net.shutdown()


def test_a_batch_to_a_bounded_virtual_queue_goes_frame_by_frame_in_order() -> None:
    channel = f"test-{uuid.uuid4().hex}"
    net = BusNetwork(can.Bus(interface="virtual", channel=channel))
    bounded = can.Bus(interface="virtual", channel=channel, rx_queue_size=100)
    try:
        with net.batch():
            for i in range(5):
                net.send(0x181, bytes([i]))
        assert [bounded.recv(1.0).data[0] for _ in range(5)] == list(range(5))
    finally:
        bounded.shutdown()
        net.shutdown()


def test_deferred_sends_wait_for_send_deferred_and_leave_as_one_batch(buses) -> None:
    network, listener = buses
    network.defer_sends()
    network.send(0x701, b"\x00")
    with network.batch():  # a batch inside the deferral joins it
        network.send(0x181, b"\x01")
    assert listener.recv(0.05) is None and network.frames_sent == 0
    network.send_deferred()
    assert [listener.recv(1.0).arbitration_id for _ in range(2)] == [0x701, 0x181]
    network.send(0x182, b"\x02")  # deferring goes on
    assert listener.recv(0.05) is None
    network.send_deferred()
    assert listener.recv(1.0).arbitration_id == 0x182
