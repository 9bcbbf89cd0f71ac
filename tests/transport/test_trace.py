"""The bus trace (TITAN_BUS_TRACE): real hub process, real clients; each message stamped where it went by.

The parts of a cycle are cut from the traces by ``benchmarks.bus_trace`` (tests/benchmarks/test_bus_trace.py).
"""

from __future__ import annotations

import gc
import os
import socket
import time
from pathlib import Path

import can
import pytest

from titan_driver.transport import trace
from titan_driver.transport.hub import spawn_hub


@pytest.fixture
def fresh_recorder(monkeypatch: pytest.MonkeyPatch):
    """The process's recorder made again from the environment (it is made once per process)."""
    trace.recorder.cache_clear()
    yield monkeypatch
    trace.recorder.cache_clear()


@pytest.fixture
def traced_hub(tmp_path: Path, fresh_recorder):
    """A hub process and this process, both tracing into one directory: (hub, channel, directory)."""
    directory = tmp_path / "trace"
    fresh_recorder.setenv(trace.ENV, str(directory))
    hub, bus = spawn_hub(env={**os.environ, trace.ENV: str(directory)})
    yield hub, bus.split(":", 1)[1], directory
    hub.terminate()
    hub.wait(5)


def _frames(n: int, first: int = 0x181) -> list[can.Message]:
    return [can.Message(arbitration_id=first + i, data=bytes([i] * 8), is_extended_id=False) for i in range(n)]


def test_every_message_is_stamped_by_its_sender_the_hub_and_its_receiver(traced_hub) -> None:
    hub, channel, directory = traced_hub
    a = can.Bus(interface="unix", channel=channel)
    b = can.Bus(interface="unix", channel=channel)
    try:
        time.sleep(0.1)  # the hub has taken both clients in
        assert b.recv(0.05) is None  # b waits, and nothing comes
        a.send_many(_frames(3))  # one hub message of three frames
        got = [b.recv(2.0) for _ in range(3)]
        assert [m.arbitration_id for m in got if m is not None] == [0x181, 0x182, 0x183]
    finally:
        a.shutdown()
        b.shutdown()
    hub.terminate()
    hub.wait(5)  # the hub writes its trace as it exits
    mine = trace.recorder()
    assert mine is not None and mine.write() == directory / f"{os.getpid()}.json"
    traces = {t["pid"]: t["events"] for t in trace.load(directory)}
    assert set(traces) == {os.getpid(), hub.pid}
    client = traces[os.getpid()]
    (sent,) = [e for e in client if e[1] == "send"]
    (received,) = [e for e in client if e[1] == "recv"]
    assert sent[2:4] == (0x181, 3) and received[2:4] == (0x181, 3)
    assert any(e[1] == "wait" and e[0] < sent[0] for e in client)  # b waited (before a sent anything)
    (relay,) = [e for e in traces[hub.pid] if e[1] == "relay"]
    assert relay[2:4] == (0x181, 3)
    assert sent[0] <= relay[0] <= relay[4] <= received[0]  # one clock: sent, taken in, handed on, received


def test_without_the_variable_nothing_is_recorded(tmp_path: Path, fresh_recorder) -> None:
    fresh_recorder.delenv(trace.ENV, raising=False)
    hub, bus = spawn_hub()
    channel = bus.split(":", 1)[1]
    a = can.Bus(interface="unix", channel=channel)
    try:
        a.send(_frames(1)[0])
        assert trace.recorder() is None and a._trace is None
    finally:
        a.shutdown()
        hub.terminate()
        hub.wait(5)


def test_a_trace_keeps_at_most_its_limit(tmp_path: Path, fresh_recorder) -> None:
    fresh_recorder.setattr(trace, "MAX_EVENTS", 5)
    t = trace.BusTrace(tmp_path)
    for _ in range(8):
        t.add("send", 0x80, 1)
    assert len(t.events) == 5
    assert t.write() is not None and t.write() is None  # written once


def test_garbage_shorter_than_a_frame_is_traced_and_relayed_and_kills_nobody(traced_hub) -> None:
    hub, channel, directory = traced_hub
    b = can.Bus(interface="unix", channel=channel)
    raw = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    try:
        raw.connect(channel)
        time.sleep(0.1)
        raw.send(b"\x01\x02")  # two bytes: no frame at all
        raw.send(bytes(16))  # then a whole frame (ID 0)
        got = b.recv(2.0)
        assert got is not None and got.arbitration_id == 0 and b.malformed == 1
        assert hub.poll() is None, "the hub lives on"
    finally:
        raw.close()
        b.shutdown()
    hub.terminate()
    hub.wait(5)  # the hub writes its trace as it exits
    relays = [e for t in trace.load(directory) if t["pid"] == hub.pid for e in t["events"] if e[1] == "relay"]
    assert [r[2:4] for r in relays] == [(0, 0), (0, 1)]


def test_tracing_makes_no_object_the_collector_tracks(tmp_path: Path) -> None:
    # A traced message that made a tracked object (a tuple per event) brought young-generation passes of the
    # collector into the very path the trace measures: ten times as many in the simulator.
    t = trace.BusTrace(tmp_path)
    gc.disable()
    try:
        gc.collect(0)
        before = gc.get_count()[0]
        for i in range(1000):
            t.add("recv", 0x181, 6, at=float(i))
        made = gc.get_count()[0] - before
    finally:
        gc.enable()
    assert made < 10, f"{made} tracked objects for 1000 events"
    assert t.events[-1] == (999.0, "recv", 0x181, 6, 0.0)
