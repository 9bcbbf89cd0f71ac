"""The cross-process CAN bus of machines without vcan0: the unix-socket hub and its python-can interface.

Real processes: the hub runs as ``python -m titan_driver.transport.hub``; the clients are python-can buses.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from titan_driver.transport.hub import spawn_hub
from titan_driver.transport.network import BusNetwork


@pytest.fixture(params=["unix", "remote"])
def hub(request):
    proc, bus = spawn_hub(request.param)
    interface, channel = bus.split(":", 1)
    yield interface, channel, proc
    proc.kill()
    proc.wait()


def recv_id(bus: can.BusABC, can_id: int, timeout: float = 2.0) -> can.Message:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = bus.recv(0.1)
        if msg is not None and msg.arbitration_id == can_id:
            return msg
    raise AssertionError(f"no frame 0x{can_id:X} within {timeout} s")


def test_every_other_client_gets_each_frame_with_its_fields(hub) -> None:
    interface, channel, _ = hub
    a, b, c = (can.Bus(interface=interface, channel=channel) for _ in range(3))
    try:
        time.sleep(0.1)
        a.send(can.Message(arbitration_id=0x181, data=bytes(range(7)), is_extended_id=False))
        for other in (b, c):
            got = recv_id(other, 0x181)
            assert bytes(got.data) == bytes(range(7)) and got.dlc == 7 and not got.is_extended_id
        a.send(can.Message(arbitration_id=0x1ABCDE0, data=b"\x01", is_extended_id=True))
        assert recv_id(b, 0x1ABCDE0).is_extended_id
        assert a.recv(0.2) is None, "a sender does not get its own frame back"
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_a_poll_reads_past_frames_its_filters_drop() -> None:
    """A driver polls with timeout 0 once per cycle: frames of IDs it does not listen to must not end that
    poll (in python-can's ``BusABC.recv`` one filtered-out frame does), or a babbler's garbage fills its
    queue and the hub drops the real feedback (found by tests/apps/test_flood_realtime.py)."""
    proc, bus = spawn_hub("unix")
    channel = bus.split(":", 1)[1]
    sender, receiver = (can.Bus(interface="unix", channel=channel) for _ in range(2))
    try:
        net = BusNetwork(receiver)
        got: list[int] = []
        net.subscribe(0x181, lambda m: got.append(m.arbitration_id))
        net.apply_kernel_filters()
        time.sleep(0.1)
        for i in range(50):
            sender.send(can.Message(arbitration_id=0x123, data=bytes([i]), is_extended_id=False))
        sender.send(can.Message(arbitration_id=0x181, data=bytes(7), is_extended_id=False))
        time.sleep(0.3)  # every frame is in the receiver's queue
        assert net.poll(0.0) == 1 and got == [0x181], "one poll must serve the whole queue"
        assert net.frames_received == 1, "the filtered frames never reach the receive path"
    finally:
        sender.shutdown()
        receiver.shutdown()
        proc.kill()
        proc.wait()


# python-can-remote's bus, shut down on a dead socket, raises once more from its __del__ (its own bug)
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_dead_hub_makes_a_silent_bus_not_an_exception_or_a_hang(hub) -> None:
    interface, channel, proc = hub
    net = BusNetwork(can.Bus(interface=interface, channel=channel))
    proc.kill()
    proc.wait()
    t0 = time.monotonic()
    assert net.poll(0.3) == 0
    net.send(0x080)  # the SYNC of a driver on a dead bus: dropped, no exception
    assert net.dead is not None, "the network must say its bus is gone"
    assert time.monotonic() - t0 < 1.0
    assert net.poll_until(lambda: False, 0.1) is False
    net.shutdown()


def test_a_client_that_dies_leaves_the_others_talking(hub) -> None:
    interface, channel, _ = hub
    a, b = can.Bus(interface=interface, channel=channel), can.Bus(interface=interface, channel=channel)
    garbage = subprocess.Popen(
        [sys.executable, "-c", GARBAGE, interface, channel], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE
    )
    try:
        assert garbage.stdout is not None and garbage.stdout.readline().strip() == b"sent"
        assert recv_id(b, 0x7FF).dlc == 8
        garbage.kill()
        garbage.wait()
        a.send(can.Message(arbitration_id=0x123, data=b"ok", is_extended_id=False))
        assert bytes(recv_id(b, 0x123).data) == b"ok"
    finally:
        a.shutdown()
        b.shutdown()
        garbage.kill()
        garbage.wait()


GARBAGE = """
import sys, time, can
bus = can.Bus(interface=sys.argv[1], channel=sys.argv[2])
time.sleep(0.2)
for i in range(50):
    bus.send(can.Message(arbitration_id=0x7FF, data=bytes([0xFF] * 8), is_extended_id=False))
print("sent", flush=True)
time.sleep(60)
"""


def test_lockstep_across_processes_on_the_hub(tmp_path: Path) -> None:
    """``titan driver --sim --lockstep``: simulator and driver in two processes, one period per SYNC."""
    report = tmp_path / "driver.json"
    subprocess.run(
        [sys.executable, "-m", "titan_driver.apps.cli.main", "driver", "--sim", "--lockstep", "--no-zenoh",
         "--duration", "3", "--report", str(report)],
        check=True, stdin=subprocess.DEVNULL, capture_output=True, timeout=120,
    )  # fmt: skip
    status = json.loads(report.read_text())
    assert status["loop"]["cycles"] == 150, "3 s of driver time at 50 Hz in lockstep is exactly 150 cycles"
    assert status["mode"] == "hold", f"the lockstep station came up: {status['mode']} {status['fault']}"
    assert status["bus_spec"].startswith(("unix:", "socketcan:"))
    assert status["loop_timing"]["missed_replies"] == 0


def test_a_batch_of_frames_is_one_hub_message_and_surfaces_frame_by_frame_in_order() -> None:
    """The replies to one SYNC leave the simulator as one message: one relay by the hub, one wake-up of the
    driver. A receiver still reads them one by one, in order, with its filters applied; a sender without
    ``send_many`` (any other python-can bus) sends them one by one."""
    from titan_driver.transport.unixbus import FRAME, UnixBus

    proc, where = spawn_hub("unix")
    path = where.split(":", 1)[1]
    sender, receiver = UnixBus(path), UnixBus(path)
    raw = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    raw.connect(path)
    try:
        time.sleep(0.1)
        net = BusNetwork(sender)
        with net.batch():
            for node in (1, 2, 3):
                net.send(0x180 + node, bytes([node] * 7))
            with net.batch():  # nested: joins the outer batch
                net.send(0x080)
            assert net.frames_sent == 0, "nothing leaves before the batch ends"
        assert net.frames_sent == 4
        message = raw.recv(4096)
        assert len(message) == 4 * FRAME.size, "one message of four frames"
        receiver.set_filters([{"can_id": 0x180, "can_mask": 0x7F0, "extended": False}])
        got = [receiver.recv(1.0) for _ in range(3)]
        assert [m.arbitration_id for m in got] == [0x181, 0x182, 0x183]
        assert [bytes(m.data) for m in got] == [bytes([n] * 7) for n in (1, 2, 3)]
        assert receiver.recv(0.1) is None, "the filtered-out SYNC never surfaces"
        raw.send(b"\x00" * 5)  # not whole frames: counted and dropped, the bus goes on
        net.send(0x181, b"\x01")
        assert receiver.recv(1.0).arbitration_id == 0x181
        assert receiver.malformed == 1
    finally:
        raw.close()
        sender.shutdown()
        receiver.shutdown()
        proc.kill()
        proc.wait()


def test_a_batch_on_a_bus_without_send_many_arrives_in_order_and_is_counted() -> None:
    a = can.Bus(interface="virtual", channel="titan-batch-test")
    b = can.Bus(interface="virtual", channel="titan-batch-test")
    try:
        net = BusNetwork(a)
        with net.batch():
            net.send(0x181, b"\x01")
            net.send(0x182, b"\x02")
        assert [b.recv(1.0).arbitration_id for _ in range(2)] == [0x181, 0x182]
        assert net.frames_sent == 2 and net.bits_sent > 0
    finally:
        a.shutdown()
        b.shutdown()


SLOW_CLIENT = """
import socket, sys, time
s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
s.connect(sys.argv[1])
print("up", flush=True)
sys.stdin.readline()  # never reads the bus: its receive queue fills and the hub drops what does not fit
"""


def test_the_hub_counts_the_frames_it_dropped_for_a_client_that_is_behind_by_its_pid() -> None:
    """A client that never reads loses frames at the hub, like a full SocketCAN receive queue; the hub's
    counts (asked with a one-byte query) say how many, for that client's process: what a flood test needs to
    tell frames the driver dropped from frames that never reached it."""
    from titan_driver.transport.hub import hub_stats

    proc, bus = spawn_hub("unix")
    path = bus.split(":", 1)[1]
    slow = subprocess.Popen([sys.executable, "-c", SLOW_CLIENT, path], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        assert slow.stdout is not None and slow.stdout.readline().strip() == b"up"
        with can.Bus(interface="unix", channel=path) as sender, can.Bus(interface="unix", channel=path) as reader:
            got = 0
            for i in range(2000):  # one at a time, each read by the reader before the next
                sender.send(can.Message(arbitration_id=0x123, data=i.to_bytes(2, "little"), is_extended_id=False))
                got += reader.recv(2.0) is not None
            stats = hub_stats(path)
        dropped = stats["dropped_to"]
        assert got == 2000  # a client that reads lost nothing
        assert 0 < dropped[slow.pid] < 2000  # the slow one got what its queue holds, the rest was dropped
        assert set(dropped) == {slow.pid}
        assert stats["relayed"] + stats["dropped"] == 2 * 2000  # each frame to the two other clients
    finally:
        slow.kill()
        slow.wait()
        proc.kill()
        proc.wait()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_a_stopped_hub_leaves_no_socket_file_even_when_killed(sig: int) -> None:
    """The hub removes its socket on SIGTERM; a hub killed with SIGKILL cannot, so whoever started it removes
    it once it has seen the hub exit: stations stopped the hard way used to leave one in /tmp each time."""
    proc, bus = spawn_hub("unix")
    path = Path(bus.split(":", 1)[1])
    assert path.is_socket()
    proc.send_signal(sig)
    proc.wait(timeout=5)
    assert not path.exists(), f"the socket of a hub stopped by {signal.Signals(sig).name} is still there"


def test_a_hub_found_dead_by_poll_leaves_no_socket_file() -> None:
    proc, bus = spawn_hub("unix")
    path = Path(bus.split(":", 1)[1])
    os.kill(proc.pid, signal.SIGKILL)
    deadline = time.monotonic() + 5
    while proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.returncode == -signal.SIGKILL
    assert not path.exists()
