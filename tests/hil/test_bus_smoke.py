"""Smoke test of the HIL set-up: two processes and the can-utils talk over real SocketCAN vcan0."""

from __future__ import annotations

import os
import shutil
import statistics
import sys
import time

import can
import pytest

pytestmark = pytest.mark.hil

FRAMES = 200
PING_ID = 0x5F0
STOP_ID = 0x5F1
REPLY_OFFSET = 0x200
# Generous: Python inside the software-emulated VM is about ten times slower than on the host.
READY_TIMEOUT_S = 90.0
REPLY_TIMEOUT_S = 5.0

# The echo process: sends each request back with its ID + REPLY_OFFSET (a valid ID for every request
# here: standard IDs stay below 0x800) and the same flags and data,
# so a reply proves the other process handled it (a socket never receives its own frames here).
ECHO = f"""
import signal, sys, can
bus = can.Bus(interface="socketcan", channel=sys.argv[1])
echoed = 0
def stopped(signum, frame):
    print("echo stopped by signal", signum, "after echoing", echoed, "frames", flush=True)
    sys.exit(3)
signal.signal(signal.SIGTERM, stopped)
print("echo ready on", sys.argv[1], flush=True)
while True:
    msg = bus.recv(timeout=1.0)
    if msg is None or msg.is_error_frame or msg.is_remote_frame:
        continue
    if msg.arbitration_id == {STOP_ID} and not msg.is_extended_id:
        break
    if echoed == 0:
        print("echo: first frame", msg, flush=True)
    bus.send(can.Message(arbitration_id=msg.arbitration_id + {REPLY_OFFSET},
                         is_extended_id=msg.is_extended_id, data=msg.data, dlc=msg.dlc))
    echoed += 1
print("echoed", echoed, flush=True)
bus.shutdown()
"""


def _request(i: int) -> can.Message:
    """Frame i: standard and extended IDs in turn, every length 0-8, a payload that depends on i."""
    extended = i % 2 == 1
    arbitration_id = (0x18DA0000 if extended else 0x100) + i
    data = bytes((i * 37 + k * 11) & 0xFF for k in range(i % 9))
    return can.Message(arbitration_id=arbitration_id, is_extended_id=extended, data=data)


def _recv_matching(bus: can.BusABC, want_id: int, timeout: float) -> can.Message | None:
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(timeout=left)
        if msg is not None and msg.arbitration_id == want_id:
            return msg
    return None


def _wait_for_echo(bus: can.BusABC) -> None:
    """Ping until the echo process answers: it is up once a reply comes back."""
    deadline = time.monotonic() + READY_TIMEOUT_S
    pings = 0
    while time.monotonic() < deadline:
        pings += 1
        bus.send(can.Message(arbitration_id=PING_ID, is_extended_id=False, data=b"\x01"))
        if _recv_matching(bus, PING_ID + REPLY_OFFSET, timeout=0.5) is not None:
            while bus.recv(timeout=0.2) is not None:  # late replies to earlier pings
                pass
            return
    pytest.fail(f"the echo process answered none of {pings} pings within {READY_TIMEOUT_S:.0f} s")


def test_two_processes_round_trip_200_frames(spawn, can_channel):
    echo = spawn([sys.executable, "-c", ECHO, can_channel], name="echo")
    with can.Bus(interface="socketcan", channel=can_channel) as bus:
        _wait_for_echo(bus)
        replies: list[can.Message] = []
        round_trips: list[float] = []
        for i in range(FRAMES):
            sent = _request(i)
            t0 = time.perf_counter()
            bus.send(sent)
            reply = bus.recv(timeout=REPLY_TIMEOUT_S)
            round_trips.append(time.perf_counter() - t0)
            assert reply is not None, f"no reply to frame {i} within {REPLY_TIMEOUT_S} s"
            replies.append(reply)
        bus.send(can.Message(arbitration_id=STOP_ID, is_extended_id=False))

    # In order and intact: reply i answers request i, bit for bit.
    assert [r.arbitration_id for r in replies] == [_request(i).arbitration_id + REPLY_OFFSET for i in range(FRAMES)]
    assert [r.is_extended_id for r in replies] == [i % 2 == 1 for i in range(FRAMES)]
    assert [bytes(r.data) for r in replies] == [bytes(_request(i).data) for i in range(FRAMES)]
    assert [r.dlc for r in replies] == [i % 9 for i in range(FRAMES)]
    assert echo.wait(timeout=30) == 0
    pings = int(echo.read_log().split()[-1]) - FRAMES  # its last line: "echoed <count>"
    assert pings >= 1, echo.read_log()
    median_ms = statistics.median(round_trips) * 1e3
    print(f"HIL smoke: {FRAMES} frames round-tripped over {can_channel}, median {median_ms:.2f} ms")
    assert median_ms < REPLY_TIMEOUT_S * 1e3


def _can_utils() -> tuple[str, str]:
    cansend, candump = shutil.which("cansend"), shutil.which("candump")
    if cansend is None or candump is None:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail("can-utils (cansend, candump) missing on CI: install the Debian package can-utils")
        pytest.skip("can-utils (cansend, candump) not installed: apt-get install can-utils")
    return cansend, candump


def test_cansend_frame_reaches_python_can(spawn, can_channel):
    cansend, _ = _can_utils()
    with can.Bus(interface="socketcan", channel=can_channel) as bus:
        sender = spawn([cansend, can_channel, "12345678#DEADBEEF0102"], name="cansend")
        assert sender.wait(timeout=30) == 0, sender.read_log()
        msg = _recv_matching(bus, 0x12345678, timeout=REPLY_TIMEOUT_S)
    assert msg is not None, "python-can did not receive the frame cansend sent"
    assert msg.is_extended_id
    assert bytes(msg.data) == bytes.fromhex("DEADBEEF0102")


def test_candump_sees_python_can_frame(spawn, can_channel):
    _, candump = _can_utils()
    # -L: one "(time) channel id#data" line per frame; -n 1: exit after the first (flushes its output).
    dumper = spawn([candump, "-L", "-n", "1", f"{can_channel},321:7FF"], name="candump")
    frame = can.Message(arbitration_id=0x321, is_extended_id=False, data=bytes([1, 2, 3, 4, 0xA5]))
    deadline = time.monotonic() + READY_TIMEOUT_S
    with can.Bus(interface="socketcan", channel=can_channel) as bus:
        while dumper.returncode is None and time.monotonic() < deadline:
            bus.send(frame)  # repeated until candump, which may still be starting, has seen one
            time.sleep(0.2)
    assert dumper.wait(timeout=5) == 0, dumper.read_log()
    fields = dumper.read_log().split()
    assert fields[1:] == [can_channel, "321#01020304A5"]
