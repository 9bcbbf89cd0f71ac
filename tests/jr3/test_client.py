"""The JR3 client against the simulated board (SimJr3Node over Jr3SensorModel) on a virtual bus pumped by hand."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field

import can
import pytest

from jr3.client import Jr3Client, Jr3Phase
from jr3.protocol import Jr3Frames, Jr3State
from sim_device.jr3_node import SimJr3Node
from sim_device.jr3_sensor import Jr3SensorModel
from titan_driver.clock import LockstepClock
from titan_driver.protocol.ids import Jr3Op, code_of
from titan_driver.transport.drops import DropReason
from titan_driver.transport.network import BusNetwork

NODE = 8
PERIOD = 0.002  # 500 Hz lockstep
CUTOFF = 31.25
ZERO_DELAY = 0.1
STALE = 0.1
FORCE_FS = (4448, 4448, 17793)  # 1000, 1000, 4000 lbf in N
MOMENT_FS = (4519, 4519, 4519)  # 4000 in-lbf in 0.1 N m


@dataclass
class Rig:
    network: BusNetwork
    board_bus: can.BusABC
    board: SimJr3Node
    sensor: Jr3SensorModel
    client: Jr3Client
    clock: LockstepClock
    commands: list[tuple[float, int, bytes]] = field(default_factory=list)
    events: list[tuple[str, dict[str, object]]] = field(default_factory=list)

    def pump(self) -> None:
        """Deliver frames both ways until the bus is quiet."""
        for _ in range(100):
            moved = False
            while (msg := self.board_bus.recv(0.0)) is not None:
                moved = True
                if self.board.accepts(msg.arbitration_id):
                    self.commands.append((self.clock.now(), msg.arbitration_id, bytes(msg.data)))
                    self.board.on_command(msg.arbitration_id, bytes(msg.data), self.clock.now())
            if self.network.poll(0.0):
                moved = True
            if not moved:
                return
        raise AssertionError("the bus never went quiet")

    def cycle(self, wrench: tuple[float, ...] = (0.0,) * 6) -> None:
        """One lockstep period: time advances, the sensor integrates, SYNC is answered, the client steps."""
        self.clock.tick()
        self.sensor.update(PERIOD, wrench)
        self.board.on_sync()
        self.pump()
        self.client.step()
        self.pump()

    def ops(self) -> list[int]:
        return [code_of(can_id) for _, can_id, _ in self.commands]


@pytest.fixture
def rig() -> Iterator[Rig]:
    channel = f"test-{uuid.uuid4().hex}"
    network = BusNetwork(can.Bus(interface="virtual", channel=channel))
    board_bus = can.Bus(interface="virtual", channel=channel)
    sensor = Jr3SensorModel(seed=3)

    def send(can_id: int, data: bytes) -> None:
        board_bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    board = SimJr3Node(NODE, sensor, send=send)
    clock = LockstepClock(PERIOD)
    events: list[tuple[str, dict[str, object]]] = []
    client = Jr3Client(
        network,
        node_id=NODE,
        clock=clock,
        filter_cutoff=CUTOFF,
        zero_delay=ZERO_DELAY,
        stale_timeout=STALE,
        on_event=lambda kind, info: events.append((kind, info)),
    )
    yield Rig(network, board_bus, board, sensor, client, clock, events=events)
    network.shutdown()
    board_bus.shutdown()


def start(rig: Rig) -> None:
    rig.board.boot()
    rig.pump()
    for _ in range(200):
        if rig.client.ready:
            return
        rig.cycle()
    raise AssertionError(f"JR3 start-up stuck in {rig.client.phase}")


def test_full_start_up_sequence(rig: Rig) -> None:
    rig.board.boot()
    rig.pump()  # the boot-up frame makes the client ping at once
    assert rig.ops()[:2] == [Jr3Op.GET_STATE, Jr3Op.START_SYNC]
    _, can_id, data = rig.commands[1]
    assert can_id == 0x188
    assert int.from_bytes(data, "little") == round(CUTOFF * 100) == 3125
    assert rig.ops() == [
        Jr3Op.GET_STATE,
        Jr3Op.START_SYNC,
        Jr3Op.GET_FORCE_SCALES,
        Jr3Op.GET_MOMENT_SCALES,
    ]
    assert rig.client.phase == Jr3Phase.SETTLE
    assert rig.client.force_full_scales == FORCE_FS
    assert rig.client.moment_full_scales == MOMENT_FS
    assert rig.sensor.cutoff_hz == CUTOFF
    settle_start = rig.clock.now()
    while not rig.client.ready:
        rig.cycle()
        assert rig.clock.ticks < 200
    zero_at, zero_id, _ = rig.commands[-1]
    assert rig.ops()[-1] == Jr3Op.ZERO_OFFSETS and zero_id == 0x308
    assert zero_at - settle_start == pytest.approx(ZERO_DELAY, abs=PERIOD / 2)  # waited zero_delay, lockstep time
    assert len(rig.commands) == 5
    assert rig.client.phase == Jr3Phase.RUNNING
    assert rig.client.initialisations == 1
    assert ("jr3_ready", {"node": NODE, "initialisations": 1}) in rig.events
    assert rig.client.retries == 0


def test_board_not_initialised_is_asked_again_after_the_reply_timeout(rig: Rig) -> None:
    rig.client.step()  # ping before the board has booted
    rig.pump()
    assert rig.client.sensor_state == Jr3State.NOT_INITIALISED
    assert rig.client.phase == Jr3Phase.PING
    for _ in range(round(0.5 / PERIOD) - 1):
        rig.cycle()
    assert rig.ops() == [Jr3Op.GET_STATE]  # no resend before reply_timeout (0.5 s)
    rig.cycle()
    rig.cycle()
    assert rig.ops() == [Jr3Op.GET_STATE, Jr3Op.GET_STATE]
    assert rig.client.retries == 1


def test_wrench_after_start_up_in_si(rig: Rig) -> None:
    start(rig)
    wrench = (120.0, -40.0, -500.0, 5.0, -2.0, 1.0)
    for _ in range(100):  # 0.2 s: the 31.25 Hz filter settles
        rig.cycle(wrench)
    w = rig.client.wrench
    assert w is not None
    assert w.force == pytest.approx(wrench[:3], abs=15.0)  # resolution 3.3 N, 1 % coupling of 500 N
    assert w.torque == pytest.approx(wrench[3:], abs=1.0)
    assert w.stamp == rig.clock.now()
    assert not w.any_saturated
    assert rig.client.unpaired == 0
    assert not rig.client.stale()


def inject(rig: Rig, op: Jr3Op, counts: tuple[int, int, int], counter: int) -> None:
    can_id, data = Jr3Frames(NODE).data(op, counts, counter)
    rig.board_bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
    rig.pump()


def test_scaling_with_the_real_full_scales(rig: Rig) -> None:
    start(rig)
    inject(rig, Jr3Op.FORCES, (8192, -4096, 1000), 500)
    inject(rig, Jr3Op.MOMENTS, (1638, -16000, 3), 500)
    w = rig.client.wrench
    assert w is not None and w.counter == 500
    assert w.force == (8192 * 4448 / 16384, -4096 * 4448 / 16384, 1000 * 17793 / 16384)
    assert w.force[0] == 2224.0  # half of 1000 lbf
    assert w.torque == pytest.approx((1638 * 4519 / 163840, -16000 * 4519 / 163840, 3 * 4519 / 163840))


def test_halves_pair_only_when_counters_match(rig: Rig) -> None:
    start(rig)
    before = rig.client.wrench
    inject(rig, Jr3Op.FORCES, (100, 0, 0), 700)
    inject(rig, Jr3Op.MOMENTS, (0, 0, 50), 701)  # a different acquisition
    assert rig.client.wrench is before
    assert rig.client.unpaired == 1
    inject(rig, Jr3Op.FORCES, (200, 0, 0), 701)  # its partner
    w = rig.client.wrench
    assert w is not None and w.counter == 701
    assert w.force[0] == pytest.approx(200 * 4448 / 16384)
    assert w.torque[2] == pytest.approx(50 * 4519 / 163840)


def test_saturation_flags(rig: Rig) -> None:
    start(rig)
    # 95 % of full scale (15564.8 counts) and beyond: the board's zero offset keeps a clipped axis below 16384
    inject(rig, Jr3Op.FORCES, (15564, -15565, 0), 900)
    inject(rig, Jr3Op.MOMENTS, (0, 0, 16384), 900)
    w = rig.client.wrench
    assert w is not None
    assert w.saturated == (False, True, False, False, False, True)
    assert w.any_saturated
    assert ("jr3_saturated", {"axes": [1, 5]}) in rig.events


def test_data_before_start_up_finished_is_dropped(rig: Rig) -> None:
    inject(rig, Jr3Op.FORCES, (1, 2, 3), 1)
    inject(rig, Jr3Op.MOMENTS, (4, 5, 6), 1)
    assert rig.client.wrench is None
    assert rig.network.drops.counts[DropReason.STALE_NODE] == 1


def test_stale_after_stale_timeout(rig: Rig) -> None:
    assert rig.client.stale()  # nothing yet
    start(rig)
    rig.cycle()
    assert not rig.client.stale()
    rig.board.mode = None  # the board stops sending (as after 'stop')
    for _ in range(round(STALE / PERIOD) - 1):
        rig.cycle()
    assert not rig.client.stale()  # one period short of stale_timeout
    rig.cycle()
    rig.cycle()
    assert rig.client.stale()


def test_re_initialised_on_a_boot_up_frame(rig: Rig) -> None:
    start(rig)
    rig.cycle()
    assert rig.client.wrench is not None
    n = len(rig.commands)
    rig.board.boot()  # the board reset itself
    rig.pump()
    assert ("jr3_boot", {"node": NODE}) in rig.events
    assert rig.client.wrench is None and not rig.client.ready
    assert rig.ops()[n : n + 4] == [Jr3Op.GET_STATE, Jr3Op.START_SYNC, Jr3Op.GET_FORCE_SCALES, Jr3Op.GET_MOMENT_SCALES]
    while not rig.client.ready:
        rig.cycle()
        assert rig.clock.ticks < 400
    assert rig.client.initialisations == 2
    assert rig.ops()[-1] == Jr3Op.ZERO_OFFSETS


def test_operator_zero_and_filter(rig: Rig) -> None:
    start(rig)
    n = len(rig.commands)
    rig.client.set_filter(7.81)
    rig.client.zero_offsets()
    rig.pump()
    assert rig.ops()[n:] == [Jr3Op.SET_FILTER, Jr3Op.ZERO_OFFSETS]
    assert rig.sensor.cutoff_hz == pytest.approx(7.81)
    assert rig.client.ready  # unsolicited acknowledges do not disturb the running client
