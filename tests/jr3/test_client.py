"""The JR3 client against the simulated board (SimJr3Node over Jr3SensorModel) on a virtual bus pumped by hand:
start-up, pairing, the counter gate, the filter and one-sample plausibility, full scales, boot-up, zero_allowed."""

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
CONFIG_FORCE_FS = (4448.2216, 4448.2216, 17792.887)  # N, as configured (jr3.yaml)
CONFIG_MOMENT_FS = (451.93932, 451.93932, 451.93932)  # N m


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
    zero_ok: list[bool] = field(default_factory=lambda: [True])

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
    zero_ok = [True]
    client = Jr3Client(
        network,
        node_id=NODE,
        clock=clock,
        filter_cutoff=CUTOFF,
        zero_delay=ZERO_DELAY,
        stale_timeout=STALE,
        force_full_scales=CONFIG_FORCE_FS,
        moment_full_scales=CONFIG_MOMENT_FS,
        period=PERIOD,
        zero_allowed=lambda: zero_ok[0],
        on_event=lambda kind, info: events.append((kind, info)),
    )
    yield Rig(network, board_bus, board, sensor, client, clock, events=events, zero_ok=zero_ok)
    network.shutdown()
    board_bus.shutdown()


def start(rig: Rig) -> None:
    rig.board.boot()
    rig.pump()
    for _ in range(200):
        if rig.client.ready and rig.client.wrench is not None:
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


def next_counter(rig: Rig) -> int:
    assert rig.client.wrench is not None
    return (rig.client.wrench.counter + 1) & 0xFFFF


def inject_pair(rig: Rig, forces: tuple[int, int, int], moments: tuple[int, int, int], times: int = 2) -> int:
    """The next pair(s) in sequence, as a board would send them (a step is used once confirmed)."""
    counter = next_counter(rig)
    for k in range(times):
        inject(rig, Jr3Op.FORCES, forces, counter + k)
        inject(rig, Jr3Op.MOMENTS, moments, counter + k)
    return counter + times - 1


def test_scaling_with_the_real_full_scales(rig: Rig) -> None:
    start(rig)
    counter = inject_pair(rig, (8192, -4096, 1000), (1638, -16000, 3), times=3)
    w = rig.client.wrench
    assert w is not None and w.counter == counter
    assert w.force == (8192 * 4448 / 16384, -4096 * 4448 / 16384, 1000 * 17793 / 16384)
    assert w.force[0] == 2224.0  # half of 1000 lbf
    assert w.torque == pytest.approx((1638 * 4519 / 163840, -16000 * 4519 / 163840, 3 * 4519 / 163840))


def test_halves_pair_only_when_counters_match(rig: Rig) -> None:
    start(rig)
    before = rig.client.wrench
    c = next_counter(rig)
    inject(rig, Jr3Op.FORCES, (100, 0, 0), c)
    inject(rig, Jr3Op.MOMENTS, (0, 0, 50), c + 1)  # a different acquisition
    assert rig.client.wrench is before
    inject(rig, Jr3Op.FORCES, (200, 0, 0), c + 1)  # its partner: the forces of frame c are dropped unpaired
    assert rig.client.unpaired == 1
    assert rig.network.drops.recent[-1].detail == f"JR3: half of frame {c} never paired"
    w = rig.client.wrench
    assert w is not None and w.counter == c + 1
    assert w.force[0] == pytest.approx(200 * 4448 / 16384)
    assert w.torque[2] == pytest.approx(50 * 4519 / 163840)


def test_saturation_flags(rig: Rig) -> None:
    start(rig)
    for k in range(4):  # a ramp within the filter's reach, each step confirmed by the next
        inject_pair(rig, (4096 * (k + 1) - 1, -4096 * (k + 1), 0), (0, 0, 4096 * (k + 1)), times=1)
    # 95 % of full scale (15564.8 counts) and beyond: the board's zero offset keeps a clipped axis below 16384
    inject_pair(rig, (15564, -15565, 0), (0, 0, 16384), times=2)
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
    assert ("jr3_reboot", {"node": NODE, "reboots": 1}) in rig.events
    assert rig.client.wrench is None and not rig.client.ready
    assert rig.ops()[n : n + 4] == [Jr3Op.GET_STATE, Jr3Op.START_SYNC, Jr3Op.GET_FORCE_SCALES, Jr3Op.GET_MOMENT_SCALES]
    while not rig.client.ready:
        rig.cycle()
        assert rig.clock.ticks < 400
    assert rig.client.initialisations == 2
    assert rig.ops()[-1] == Jr3Op.ZERO_OFFSETS


def test_a_single_bogus_sample_of_4000_n_never_reaches_the_wrench(rig: Rig) -> None:
    start(rig)
    for _ in range(20):
        rig.cycle()
    before = rig.client.wrench
    assert before is not None and abs(before.force[2]) < 20.0
    bogus = round(4000.0 / 17793 * 16384)  # 4000 N on Z: within the full scale, within the filter's reach
    c = next_counter(rig)
    inject(rig, Jr3Op.FORCES, (0, 0, bogus), c)
    inject(rig, Jr3Op.MOMENTS, (0, 0, 0), c)  # a forger that even knows the next frame counter
    assert rig.client.wrench is before  # held back: not used before the next sample
    rig.cycle()  # the genuine pair with the same counter, near the old reading
    w = rig.client.wrench
    assert w is not None and w.counter == c and abs(w.force[2]) < 20.0
    assert rig.client.spikes == 1 and rig.client.rejected[DropReason.IMPLAUSIBLE] == 1
    assert rig.network.drops.recent[-1].detail == f"JR3: a lone spike (frame {c}) dropped"


def test_a_genuine_step_arrives_one_sample_late(rig: Rig) -> None:
    start(rig)
    for _ in range(20):
        rig.cycle()
    step = (0.0, 0.0, -3000.0, 0.0, 0.0, 0.0)
    rig.cycle(step)  # the filtered output jumps by a third of 3000 N: more than 2 % of Z's full scale
    held = rig.client.wrench
    assert held is not None and abs(held.force[2]) < 20.0
    rig.cycle(step)
    w = rig.client.wrench
    assert w is not None and w.force[2] < -1500.0 and w.counter == held.counter + 2
    assert rig.client.spikes == 0


def test_a_change_beyond_the_filter_is_implausible(rig: Rig) -> None:
    start(rig)
    # 31.25 Hz at 2 ms moves the output by at most 32.5 % of the input span (2 x 16384): 10 650 counts.
    c = next_counter(rig)
    inject(rig, Jr3Op.FORCES, (12000, 0, 0), c)
    inject(rig, Jr3Op.MOMENTS, (0, 0, 0), c)
    assert rig.client.rejected[DropReason.IMPLAUSIBLE] == 1 and rig.client.rejected_in_a_row == 1
    assert rig.network.drops.recent[-1].detail == "JR3: changed faster than the firmware's filter allows"


def test_pairs_out_of_sequence_or_repeated_are_dropped(rig: Rig) -> None:
    start(rig)
    c = rig.client.wrench.counter  # type: ignore[union-attr]
    for counter, reason in ((c + 9, DropReason.COUNTER), (c, DropReason.COUNTER)):
        w = rig.client.wrench
        f, m = (0, 0, 0), (0, 0, 0)
        if counter == c:  # the last accepted pair again, with its own data: a repeat
            assert w is not None
            f = tuple(round(x * 16384 / fs) for x, fs in zip(w.force, FORCE_FS, strict=True))  # type: ignore[assignment]
            m = tuple(round(x * 163840 / fs) for x, fs in zip(w.torque, MOMENT_FS, strict=True))  # type: ignore[assignment]
        inject(rig, Jr3Op.FORCES, f, counter)
        inject(rig, Jr3Op.MOMENTS, m, counter)
        assert rig.network.drops.recent[-1].reason == reason
        assert rig.client.wrench is w
    assert rig.client.rejected_in_a_row == 2
    rig.cycle()
    assert rig.client.rejected_in_a_row == 0


def test_full_scales_that_differ_from_the_configuration_are_a_fault(rig: Rig) -> None:
    other = Jr3Client(
        rig.network,
        node_id=NODE,
        clock=rig.clock,
        filter_cutoff=CUTOFF,
        zero_delay=ZERO_DELAY,
        stale_timeout=STALE,
        force_full_scales=(2224.1108, 2224.1108, 8896.4432),  # a 500 lbf sensor configured
        moment_full_scales=CONFIG_MOMENT_FS,
        period=PERIOD,
        on_event=lambda kind, info: rig.events.append((kind, info)),
    )
    rig.board.boot()
    rig.pump()
    for _ in range(100):
        rig.cycle()
        other.step()
    assert not other.ready and other.phase == Jr3Phase.FORCE_SCALES
    assert other.fault_reason == (
        "JR3 force full scales 4448, 4448, 17793 N differ from the configured 2224.11, 2224.11, 8896.44 N"
    )
    assert ("jr3_fault", {"node": NODE, "reason": other.fault_reason}) in rig.events


def test_the_boards_integer_full_scales_match_the_configured_ones(rig: Rig) -> None:
    start(rig)  # 4448 N against 4448.2216 N, 4519 (0.1 N m) against 451.93932 N m: within 0.5 %
    assert rig.client.fault_reason is None and rig.client.force_full_scales == FORCE_FS


def test_a_boot_up_with_data_is_not_a_boot_up(rig: Rig) -> None:
    start(rig)
    for length in (1, 8):
        rig.board_bus.send(can.Message(arbitration_id=0x708, data=bytes(length), is_extended_id=False))
        rig.pump()
    assert rig.client.ready and rig.client.reboots == 1  # the one of start-up
    assert [d.reason for d in rig.network.drops.recent][-2:] == [DropReason.SUSPICIOUS] * 2
    assert rig.network.drops.recent[-1].detail == "JR3 boot-up with 8 bytes (it has none)"


def test_no_re_zeroing_after_a_reboot_while_zero_is_not_allowed(rig: Rig) -> None:
    start(rig)
    rig.zero_ok[0] = False  # the driver is in contact (cartesian mode)
    n = len(rig.commands)
    rig.board.boot()
    rig.pump()
    for _ in range(200):
        rig.cycle()
    assert rig.client.ready and Jr3Op.ZERO_OFFSETS not in rig.ops()[n:]
    assert ("jr3_ready", {"node": NODE, "initialisations": 2, "zeroed": False}) in rig.events
    assert rig.client.zero_offsets() is False  # nor on the operator's request
    assert Jr3Op.ZERO_OFFSETS not in rig.ops()[n:]
    rig.zero_ok[0] = True
    assert rig.client.zero_offsets() is True
    rig.pump()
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


def test_a_garbled_full_scale_acknowledge_is_a_fault_until_the_board_answers_with_the_configured_scales(
    rig: Rig,
) -> None:
    """Seen in the HIL flood: a random frame on the acknowledge ID taken as the moment full scales latched a fault
    that froze every release although the board then answered the handshake correctly."""
    forged_once: list[bool] = []
    answer = rig.board.on_command

    def garbled_first(can_id: int, data: bytes, now: float) -> None:
        if code_of(can_id) == Jr3Op.GET_MOMENT_SCALES and not forged_once:  # garbage before the board's answer
            forged_once.append(True)
            ack_id, ack = rig.client.frames.ack(Jr3State.READY, (4448, 4448, 17793))
            rig.board_bus.send(can.Message(arbitration_id=ack_id, data=ack, is_extended_id=False))
        answer(can_id, data, now)

    rig.board.on_command = garbled_first  # type: ignore[method-assign]
    start(rig)
    assert forged_once
    reason = "JR3 moment full scales 444.8, 444.8, 1779.3 N m differ from the configured 451.939, 451.939, 451.939 N m"
    kinds = [kind for kind, _ in rig.events]
    assert ("jr3_fault", {"node": NODE, "reason": reason}) in rig.events
    assert ("jr3_fault_cleared", {"node": NODE, "reason": reason}) in rig.events
    assert kinds.index("jr3_fault") < kinds.index("jr3_fault_cleared") < kinds.index("jr3_ready")
    assert rig.client.ready and rig.client.fault_reason is None
    assert rig.client.moment_full_scales == MOMENT_FS  # the board's, not the garbage's
