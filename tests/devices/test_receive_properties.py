"""Property-based tests (hypothesis) of the servo client's receive path, frame by frame as the network dispatches.

Whatever arrives between the genuine node's frames (any IDs, lengths, payloads), the receive path never
raises and the accepted feedback is always one of the genuine node's values; a single bit flip of a genuine
frame is always rejected and counted; a forger that copies the counter and computes a valid CRC is caught
as implausible, or its frame is followed by the genuine one as a conflict.
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterator
from dataclasses import dataclass

import can
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from titan_driver.clock import LockstepClock
from titan_driver.devices.servo import RATE_FLOOR, RATE_MARGIN, ServoProcessorClient
from titan_driver.protocol.nmt import NodeState
from titan_driver.protocol.servo_frames import ServoFrames, ServoMode
from titan_driver.transport.drops import DropReason
from titan_driver.transport.network import BusNetwork

NODE = 2
PERIOD = 0.02
LIMITS = [(-2.35, 2.35), (-1.57, 1.57)]
VMAX = [0.5236, 0.7854]
FRAMES = ServoFrames(NODE, 2)
NODE_IDS = [FRAMES.position_id, FRAMES.velocity_id, FRAMES.status_id, FRAMES.heartbeat_id, FRAMES.emcy_id]
CYCLES = 40


@dataclass
class Receiver:
    network: BusNetwork
    client: ServoProcessorClient
    clock: LockstepClock

    def dispatch(self, can_id: int, data: bytes) -> None:
        self.network.dispatch(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))


@pytest.fixture
def receiver() -> Iterator[Receiver]:
    # The bus is only there to satisfy BusNetwork: frames go straight to dispatch(), as poll() would.
    network = BusNetwork(can.Bus(interface="virtual", channel=f"prop-{uuid.uuid4().hex}"))
    yield Receiver(network, *_client(network))
    network.shutdown()


def _client(network: BusNetwork) -> tuple[ServoProcessorClient, LockstepClock]:
    clock = LockstepClock(PERIOD)
    client = ServoProcessorClient(
        network,
        NODE,
        [2, 3],
        heartbeat_timeout=0.3,
        clock=clock,
        position_limits=LIMITS,
        max_velocities=VMAX,
        period=PERIOD,
    )
    return client, clock


def _fresh(receiver: Receiver) -> Receiver:
    """A new client on the fixture's network (hypothesis runs many examples on one fixture)."""
    for can_id in NODE_IDS:
        receiver.network.unsubscribe(can_id)
    receiver.network.drops.counts.clear()
    client, clock = _client(receiver.network)
    return Receiver(receiver.network, client, clock)


def genuine_positions(cycle: int, phase: float) -> list[float]:
    """A smooth trajectory at 80 % of the joints' speed."""
    return [
        0.5 * math.sin(0.8 * VMAX[0] / 0.5 * cycle * PERIOD + phase),
        0.3 * math.sin(0.8 * VMAX[1] / 0.3 * cycle * PERIOD + 2 * phase),
    ]


def decoded(positions: list[float]) -> tuple[float, ...]:
    return FRAMES.parse_position_feedback(FRAMES.position_feedback(positions, 0)[1])[0]


REPEATED_FORGERY = tuple(p + 0.005 for p in genuine_positions(7, 0.0))
"""rad: 5 mrad off the genuine joints of cycle 7 (phase 0), within one period's motion of them."""
SECOND_FORGERY = (
    tuple(p + 0.004 for p in genuine_positions(4, 0.0)),
    tuple(p + 0.004 for p in genuine_positions(6, 0.0)),
)
"""rad: 4 mrad off the genuine joints of cycles 4 and 6 (phase 0), forged at cycles 5 and 7."""

junk_frame = st.tuples(
    st.one_of(st.sampled_from(NODE_IDS), st.integers(0, 0x7FF)),
    st.binary(min_size=0, max_size=8),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    junk=st.lists(st.lists(junk_frame, max_size=6), min_size=CYCLES, max_size=CYCLES),
    phase=st.floats(0, 2 * math.pi),
)
def test_junk_interleaved_with_genuine_traffic_never_raises_nor_gets_in(
    receiver: Receiver, junk: list[list[tuple[int, bytes]]], phase: float
) -> None:
    r = _fresh(receiver)
    genuine: set[tuple[float, ...]] = set()
    r.dispatch(*FRAMES.heartbeat(NodeState.OPERATIONAL))
    for cycle, extra in enumerate(junk):
        r.clock.tick()
        half = len(extra) // 2
        for can_id, data in extra[:half]:
            r.dispatch(can_id, data)
        positions = genuine_positions(cycle, phase)
        genuine.add(decoded(positions))
        r.dispatch(*FRAMES.position_feedback(positions, cycle % 256))
        if cycle % 10 == 0:
            r.dispatch(*FRAMES.status([1.0, 2.0], ServoMode.POSITION, False, False, 0, cycle // 10))
        if cycle % 5 == 0:
            r.dispatch(*FRAMES.heartbeat(NodeState.OPERATIONAL))
        for can_id, data in extra[half:]:
            r.dispatch(can_id, data)
        if r.client.feedback.position_stamp is not None:
            assert tuple(r.client.feedback.positions) in genuine
    assert r.network.drops.counts[DropReason.HANDLER_ERROR] == 0  # nothing raised inside a handler
    # Every junk frame on a cyclic ID of the node was counted under one of the gate's reasons (or, if it
    # was a heartbeat / EMCY, handled as one): nothing vanishes uncounted.
    cyclic = sum(1 for extra in junk for can_id, _ in extra if can_id in NODE_IDS[:3])
    gate_drops = sum(r.network.drops.counts[reason] for reason in (DropReason.CRC, DropReason.COUNTER))
    gate_drops += r.network.drops.counts[DropReason.IMPLAUSIBLE] + r.network.drops.counts[DropReason.SUSPICIOUS]
    assert gate_drops >= cyclic - 2  # at most a CRC-valid stray or two may only have joined an arming attempt


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    kind=st.sampled_from(["position", "velocity", "status"]),
    values=st.tuples(st.floats(-1.5, 1.5), st.floats(-0.7, 0.7)),
    counter=st.integers(0, 255),
    bit=st.integers(0, 63),
)
def test_a_single_bit_flip_of_a_genuine_frame_is_rejected_and_counted(
    receiver: Receiver, kind: str, values: tuple[float, float], counter: int, bit: int
) -> None:
    r = _fresh(receiver)
    if kind == "position":
        can_id, data = FRAMES.position_feedback(list(values), counter)
    elif kind == "velocity":
        can_id, data = FRAMES.velocity_feedback(list(values), counter)
    else:
        can_id, data = FRAMES.status([v * 1000 for v in values], ServoMode.TORQUE, False, False, 1, counter)
    bit %= 8 * len(data)
    flipped = bytearray(data)
    flipped[bit // 8] ^= 1 << (bit % 8)
    r.dispatch(can_id, bytes(flipped))
    assert r.network.drops.counts[DropReason.CRC] == 1
    assert r.client.rejected[DropReason.CRC] == 1 and r.client.rejected_in_a_row == 1


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    forged=st.lists(
        st.tuples(st.integers(3, CYCLES - 1), st.floats(-2.3, 2.3), st.floats(-1.5, 1.5), st.sampled_from([0, 1])),
        min_size=1,
        max_size=8,
    ),
    phase=st.floats(0, 2 * math.pi),
)
# a forgery taken (within one period's motion), then sent again with the counter it was taken with: the second
# takes nothing new (the held feedback is already the forged value); this once failed the test, not the client
@example(forged=[(8, *REPEATED_FORGERY, 0), (9, *REPEATED_FORGERY, 1)], phase=0.0)
# a second plausible forgery while the gate re-arms after the first one's conflict: taken within one period's
# motion of the last genuine frame, with no second conflict to show (the gate measures the new sequence from the
# frames it sees): the bound holds, the conflict was flagged once
@example(forged=[(5, *SECOND_FORGERY[0], 0), (7, *SECOND_FORGERY[1], 1)], phase=0.0)
def test_forged_frames_with_a_valid_crc_and_a_copied_counter_are_caught(
    receiver: Receiver, forged: list[tuple[int, float, float, int]], phase: float
) -> None:
    """The forger sends, just before the genuine frame, one with the next counter (or the last one again).

    Whatever it sends, a value it gets taken is within one period's motion of the truth. Until one of its frames
    has been taken, each is also caught (implausible, or flagged as a conflict by the genuine frame after it)
    or harmless (the genuine or the held value); once one was, that conflict was flagged and the gate re-arms
    on what it sees, so a later plausible forgery need not show a second one."""
    r = _fresh(receiver)
    plan = {cycle: (p0, p1, back) for cycle, p0, p1, back in forged}
    deceived = False
    for cycle in range(CYCLES):
        r.clock.tick()
        positions = genuine_positions(cycle, phase)
        previous = tuple(r.client.feedback.positions)  # the last accepted
        if cycle in plan:
            p0, p1, back = plan[cycle]
            suspicious, implausible = r.client.suspicious, r.client.rejected[DropReason.IMPLAUSIBLE]
            r.dispatch(*FRAMES.position_feedback([p0, p1], (cycle - back) % 256))
            forged_values = decoded([p0, p1])
            # taken by this frame: a forgery equal to the feedback already held (one taken in an earlier cycle,
            # sent again with its counter) takes nothing new
            took_it = tuple(r.client.feedback.positions) == forged_values != previous
            r.dispatch(*FRAMES.position_feedback(positions, cycle % 256))
            caught = r.client.suspicious > suspicious or r.client.rejected[DropReason.IMPLAUSIBLE] > implausible
            if not deceived:
                assert caught or forged_values in (decoded(positions), previous)
            if took_it:  # only a forgery within one period's motion of the genuine value can be taken ...
                allowed = [v * PERIOD * RATE_MARGIN + RATE_FLOOR for v in VMAX]
                # ... of the last genuine frame, or of the last accepted while that is a genuine one (a gate that
                # re-arms after a conflict measures the new sequence from the frames it sees, not from the feedback
                # it still holds; and forgeries must not walk away from the truth one period at a time)
                last_genuine = decoded(genuine_positions(cycle - 1, phase))
                assert any(
                    all(abs(f - p) <= a + 1e-9 for f, p, a in zip(forged_values, reference, allowed, strict=True))
                    for reference in ((last_genuine,) if deceived else (previous, last_genuine))
                )
                if not deceived:  # ... and the genuine frame then shows the conflict
                    assert r.client.suspicious > suspicious
                deceived = True
        else:
            r.dispatch(*FRAMES.position_feedback(positions, cycle % 256))
