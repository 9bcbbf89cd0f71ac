"""The host's end of the JR3 board: start-up sequence, paired force/moment data, staleness, re-init.

Start-up (DESIGN.md section 4): ping (get state), start (synchronous, with the configured filter
cutoff), read the force and moment full scales, wait about 0.1 s, zero the offsets. It is a state
machine stepped by the driver's loop, so that it works the same on wall time and in lockstep (where
time only passes with SYNCs). A boot-up frame (0 bytes, as the firmware sends it) starts it again.

The published jr3-mbed-firmware-can protocol has no CRC and no room for one (force and moment frames
are full: 3 x int16 + a 16-bit frame counter), so the data get the checks that fit:

* pairing: forces and moments are used only as a pair with the same frame counter;
* sequence: the pair's counter must be 1..3 ahead of the last accepted pair (``ReceiveGate`` with a
  16-bit modulo; it re-arms on 3 consecutive pairs after a boot-up or a loss);
* the filter: the firmware's first-order low-pass (cutoff fc) moves its output by at most
  ``(1 - exp(-2 pi fc dt))`` of the distance to its input per ``dt``, and the input spans at most
  twice the full scale: a larger change between two pairs is IMPLAUSIBLE whatever the physics;
* physics of one sample: a change of more than ``JUMP_FRACTION`` of an axis' full scale from the last
  accepted pair (the filter alone allows far more at 50 Hz) is held back until the next pair
  confirms it (the next is no closer to the old reading than to the jumped one); a lone spike is
  dropped as IMPLAUSIBLE, so a single bogus sample, e.g. 4000 N on Z, never reaches the controller,
  while a genuine step arrives one sample late;
* full scales: those in the board's acknowledge must match the configured ones (0.5 %), else
  ``fault_reason`` is set and the handshake waits (asking again) for an acknowledge that matches; one that
  completes clears the fault (the one before was garbage), a board whose scales differ never becomes ready;
* re-zeroing (start-up after a boot-up, or the operator's) only when the driver's ``zero_allowed()``
  says so (not in contact): otherwise the start-up ends without zeroing ("jr3_ready" with zeroed False).

What remains unprotected: anyone on the bus can send well-formed frames with the next frame counter
(a forger who copies the counter and stays within 2 % of full scale per sample, or moves in steps
that it confirms itself, is not detected); a corrupted frame that the CAN CRC misses and that changes
an axis by less than 2 % of full scale is used; commands to the board (zero, filter, reset) and its
acknowledges are unprotected too, so a forged "zero offsets" command on the bus re-zeroes the sensor.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can

from jr3.protocol import (
    FULL_SCALE_COUNTS,
    MOMENT_SCALE_DIVISOR,
    Jr3Frames,
    Jr3State,
    counts_to_forces,
    counts_to_moments,
)
from titan_driver.clock import Clock
from titan_driver.protocol.e2e import ReceiveGate, Verdict
from titan_driver.protocol.ids import Jr3Op
from titan_driver.transport.drops import DropReason
from titan_driver.transport.network import BusNetwork

SATURATION_FRACTION = 0.95
"""Counts at or beyond this fraction of full scale count as saturated: the board subtracts its zero offset (a
few % of full scale at power-on) from the transducer's clipped counts, so a saturated axis reads full scale
minus the offset, and never full scale itself."""
_SATURATED = SATURATION_FRACTION * FULL_SCALE_COUNTS
_PAYLOAD = struct.Struct("<6h")
JUMP_FRACTION = 0.02
"""A change of more than 2 % of an axis' full scale (356 N on Z, 89 N on X and Y, 9 N m) between two
samples needs the next sample's confirmation. Contact forces in the thesis tasks are tens of newtons
and change by a few newtons per sample; only impacts step further, and those persist."""
FULL_SCALE_TOLERANCE = 0.005
"""The board's integer full scales may differ from the configured ones by rounding: 0.5 % (or 1 unit)."""
GATE_WINDOW = 3
ARM_PAIRS = 3
LOSS_PERIODS = 10


class Jr3Phase(enum.Enum):
    PING = "ping"
    START = "start"
    FORCE_SCALES = "force full scales"
    MOMENT_SCALES = "moment full scales"
    SETTLE = "settle"
    ZERO = "zero offsets"
    RUNNING = "running"


_RUNNING = Jr3Phase.RUNNING
# Enum members read through their class cost a metaclass lookup each (~1 us here): module names for the per-pair path.
_NEXT, _REPEAT, _CONFLICT, _OUT_OF_SEQUENCE = Verdict.NEXT, Verdict.REPEAT, Verdict.CONFLICT, Verdict.OUT_OF_SEQUENCE


_NEXT_COMMAND = {
    Jr3Phase.PING: Jr3Op.GET_STATE,
    Jr3Phase.FORCE_SCALES: Jr3Op.GET_FORCE_SCALES,
    Jr3Phase.MOMENT_SCALES: Jr3Op.GET_MOMENT_SCALES,
    Jr3Phase.ZERO: Jr3Op.ZERO_OFFSETS,
}


@dataclass(frozen=True)
class Wrench:
    """Force (N) and moment (N m) in the sensor (tool) frame, with the sensor's frame counter."""

    force: tuple[float, float, float]
    torque: tuple[float, float, float]
    counter: int
    stamp: float
    saturated: tuple[bool, bool, bool, bool, bool, bool]

    @property
    def any_saturated(self) -> bool:
        return any(self.saturated)


class Jr3Client:
    """Talks to JR3 node ``node_id``; ``step()`` once per cycle; ``wrench`` is the latest paired reading."""

    def __init__(
        self,
        network: BusNetwork,
        *,
        node_id: int,
        clock: Clock,
        filter_cutoff: float,
        zero_delay: float,
        stale_timeout: float,
        reply_timeout: float = 0.5,
        force_full_scales: Sequence[float] | None = None,
        moment_full_scales: Sequence[float] | None = None,
        period: float = 0.02,
        zero_allowed: Callable[[], bool] | None = None,
        on_event: Callable[[str, dict[str, object]], None] | None = None,
    ) -> None:
        self.network = network
        self.frames = Jr3Frames(node_id)
        self.clock = clock
        self.filter_cutoff = filter_cutoff
        self.zero_delay = zero_delay
        self.stale_timeout = stale_timeout
        self.reply_timeout = reply_timeout
        self._on_event = on_event or (lambda kind, info: None)
        self.phase = Jr3Phase.PING
        self.sensor_state: Jr3State | None = None
        self.force_full_scales: tuple[int, int, int] | None = None
        self.moment_full_scales: tuple[int, int, int] | None = None
        self.wrench: Wrench | None = None
        self.initialisations = 0
        self.retries = 0
        self.unpaired = 0
        self._waiting_since: float | None = None
        self._settle_until = 0.0
        self._forces: tuple[tuple[int, int, int], int] | None = None
        self._moments: tuple[tuple[int, int, int], int] | None = None
        # The configured full scales in the board's units (N; 0.1 N m), to check its acknowledge.
        self.expected_force_scales = tuple(force_full_scales) if force_full_scales is not None else None
        self.expected_moment_scales = (
            tuple(m * MOMENT_SCALE_DIVISOR for m in moment_full_scales) if moment_full_scales is not None else None
        )
        self.period = period
        self.zero_allowed: Callable[[], bool] = zero_allowed or (lambda: True)
        self.fault_reason: str | None = None
        self.rejected_in_a_row = 0
        self.rejected = {DropReason.COUNTER: 0, DropReason.IMPLAUSIBLE: 0, DropReason.SUSPICIOUS: 0}
        self.spikes = 0
        self.reboots = 0
        self._gate = ReceiveGate(
            window=GATE_WINDOW, arm_frames=ARM_PAIRS, loss_after=LOSS_PERIODS * period, modulo=0x10000
        )
        self._pending: tuple[int, tuple[int, ...], float, tuple[int, ...]] | None = None
        self._jump_counts = JUMP_FRACTION * FULL_SCALE_COUNTS
        self._limit_key: tuple[float, float] | None = None
        self._limit = 0.0
        for op, handler in (
            (Jr3Op.ACK, self._on_ack),
            (Jr3Op.FORCES, self._on_forces),
            (Jr3Op.MOMENTS, self._on_moments),
            (Jr3Op.BOOTUP, self._on_bootup),
        ):
            network.subscribe(self.frames.id(op), handler)

    # state machine --------------------------------------------------------------------------
    @property
    def ready(self) -> bool:
        return self.phase is _RUNNING

    def restart(self) -> None:
        self.phase = Jr3Phase.PING
        self._waiting_since = None
        self.wrench = None
        self._forces = self._moments = None
        self._gate.reset()
        self._pending = None

    def step(self) -> None:
        """Advance the start-up sequence: send the next command, or resend one that got no reply."""
        if self.phase is _RUNNING:  # every cycle once running: no clock read for it
            return
        now = self.clock.now()
        if self.phase == Jr3Phase.SETTLE:
            if now < self._settle_until:
                return
            if not self.zero_allowed():  # keep the offsets: the tool may be in contact
                self._waiting_since = None
                self._started({"zeroed": False})
                return
            self.phase = Jr3Phase.ZERO
        if self._waiting_since is not None:
            if now - self._waiting_since < self.reply_timeout:
                return
            self.retries += 1
        self._send_for_phase()
        self._waiting_since = now

    def _send_for_phase(self) -> None:
        if self.phase == Jr3Phase.START:
            self.network.send(*self.frames.start_sync(self.filter_cutoff))
        else:
            self.network.send(*self.frames.simple(_NEXT_COMMAND[self.phase]))

    def zero_offsets(self) -> bool:
        """Take the present reading as zero (the operator's 'zero sensor'); False when not allowed now."""
        if not self.zero_allowed():
            return False
        self.network.send(*self.frames.simple(Jr3Op.ZERO_OFFSETS))
        return True

    def set_filter(self, cutoff_hz: float) -> None:
        self.filter_cutoff = cutoff_hz
        self.network.send(*self.frames.set_filter(cutoff_hz))

    # handlers -------------------------------------------------------------------------------
    def _on_ack(self, msg: can.Message) -> None:
        ack = self.frames.parse_ack(bytes(msg.data))
        self.sensor_state = ack.state
        if self._waiting_since is None:
            return  # an acknowledge we did not ask for (e.g. of the operator's zero)
        if ack.state != Jr3State.READY:
            return  # keep asking until the board says it is ready
        phase = self.phase
        if phase == Jr3Phase.FORCE_SCALES and ack.full_scales is None:
            return
        if phase == Jr3Phase.MOMENT_SCALES and ack.full_scales is None:
            return
        self._waiting_since = None
        if phase == Jr3Phase.PING:
            self.phase = Jr3Phase.START
        elif phase == Jr3Phase.START:
            self.phase = Jr3Phase.FORCE_SCALES
        elif phase == Jr3Phase.FORCE_SCALES:
            if not self._scales_match("force", ack.full_scales, self.expected_force_scales, "N", 1):
                return
            self.force_full_scales = ack.full_scales
            self.phase = Jr3Phase.MOMENT_SCALES
        elif phase == Jr3Phase.MOMENT_SCALES:
            if not self._scales_match("moment", ack.full_scales, self.expected_moment_scales, "N m", 0.1):
                return
            self.moment_full_scales = ack.full_scales
            self.phase = Jr3Phase.SETTLE
            self._settle_until = self.clock.now() + self.zero_delay
        elif phase == Jr3Phase.ZERO:
            self._started({})
        self.step()  # send the next command at once (lockstep: no SYNC needed between them)

    def _started(self, extra: dict[str, object]) -> None:
        """The start-up handshake is complete, both full scales matched in it.

        A full-scale fault latched by an earlier acknowledge (garbage or a forgery on the unprotected acknowledge
        ID, seen in a flood) is cleared: the board itself has just answered with the configured scales. A board
        whose scales really differ never gets here. The driver keeps the arm FROZEN until the operator releases.
        """
        self.phase = Jr3Phase.RUNNING
        self.initialisations += 1
        node = self.frames.node_id
        if self.fault_reason is not None:
            self._on_event("jr3_fault_cleared", {"node": node, "reason": self.fault_reason})
            self.fault_reason = None
        self._on_event("jr3_ready", {"node": node, "initialisations": self.initialisations, **extra})

    def _scales_match(
        self,
        kind: str,
        board: tuple[int, int, int] | None,
        expected: tuple[float, ...] | None,
        unit: str,
        unit_scale: float,
    ) -> bool:
        """Compare the acknowledged full scales with the configured ones; a mismatch latches a fault."""
        if expected is None or board is None:
            return True
        if all(abs(b - e) <= max(1.0, FULL_SCALE_TOLERANCE * e) for b, e in zip(board, expected, strict=True)):
            return True
        shown_board = ", ".join(f"{b * unit_scale:g}" for b in board)
        shown_expected = ", ".join(f"{e * unit_scale:.6g}" for e in expected)
        reason = f"JR3 {kind} full scales {shown_board} {unit} differ from the configured {shown_expected} {unit}"
        if self.fault_reason != reason:
            self.fault_reason = reason
            self._on_event("jr3_fault", {"node": self.frames.node_id, "reason": reason})
        return False

    def _on_forces(self, msg: can.Message) -> None:
        half = self.frames.parse_data(msg.data)  # unpacked at once: no copy of the bytes needed
        if self._forces is not None:
            self._unpaired(msg.arbitration_id, self._forces[1])
        self._forces = half
        self._pair(msg)

    def _on_moments(self, msg: can.Message) -> None:
        half = self.frames.parse_data(msg.data)
        if self._moments is not None:
            self._unpaired(msg.arbitration_id, self._moments[1])
        self._moments = half
        self._pair(msg)

    def _unpaired(self, can_id: int, counter: int) -> None:
        """A half replaced before its partner came: counted and dropped (every frame is accounted for)."""
        self.unpaired += 1
        self.network.drops.drop(can_id, DropReason.COUNTER, f"JR3: half of frame {counter} never paired")

    def _pair(self, msg: can.Message) -> None:
        if self._forces is None or self._moments is None:
            return
        (f, fc), (m, mc) = self._forces, self._moments
        if fc != mc:
            # Keep the newer half and wait for its partner; the older is dropped when replaced.
            return
        self._forces = self._moments = None
        if not self.ready or self.force_full_scales is None or self.moment_full_scales is None:
            self.network.drops.drop(msg.arbitration_id, DropReason.STALE_NODE, "JR3 data before start-up finished")
            return
        counts = (*f, *m)
        now = self.clock.now()  # the pair's time of arrival: the gate's and the wrench's stamp
        if self._admit(msg.arbitration_id, fc, counts, now):
            self._use(f, m, fc, now)

    def _reject(self, can_id: int, reason: DropReason, detail: str) -> None:
        self.rejected_in_a_row += 1
        self.rejected[reason] += 1
        self.network.drops.drop(can_id, reason, f"JR3: {detail}")

    def _filter_allows(self, previous: Sequence[float], counts: Sequence[float], frames: int, elapsed: float) -> bool:
        """At most (1 - exp(-2 pi fc dt)) x the input's span (2 x full scale) per dt, plus noise."""
        if self.filter_cutoff <= 0:
            return True
        dt = max(elapsed, frames * self.period)
        key = (dt, self.filter_cutoff)
        if key != self._limit_key:  # one exp per new interval, not per pair
            self._limit = (1.0 - math.exp(-2.0 * math.pi * self.filter_cutoff * dt)) * 2 * FULL_SCALE_COUNTS + 8
            self._limit_key = key
        limit = self._limit
        for p, c in zip(previous, counts):  # noqa: B905, SIM110 (six axes each; a loop is faster than all())
            if abs(c - p) > limit:
                return False
        return True

    def _admit(self, can_id: int, counter: int, counts: tuple[int, ...], now: float) -> bool:
        gate = self._gate
        payload = _PAYLOAD.pack(*counts)  # what the gate compares to tell a repeat from a conflict
        verdict = gate.classify(counter, payload, now)
        if verdict is _REPEAT:
            self._reject(can_id, DropReason.COUNTER, f"frame counter {counter} repeated")
            return False
        if verdict is _CONFLICT:
            self._reject(can_id, DropReason.SUSPICIOUS, f"frame counter {counter} again with other data")
            return False
        if verdict is not _NEXT:
            if gate.offer(counter, payload, counts, now, self._filter_allows):
                self.rejected_in_a_row = 0
                return True
            if gate.competing:
                self._reject(can_id, DropReason.SUSPICIOUS, "a second consistent sequence beside the accepted one")
            elif verdict is _OUT_OF_SEQUENCE:
                self._reject(can_id, DropReason.COUNTER, f"frame counter {counter} out of sequence")
            return False
        last = gate.last_values
        if not self._filter_allows(last, counts, gate.elapsed_frames(counter), now - gate.last_stamp):
            self._reject(can_id, DropReason.IMPLAUSIBLE, "changed faster than the firmware's filter allows")
            return False
        jump = self._jump_counts
        pending, self._pending = self._pending, None
        if pending is not None:
            p_counter, p_counts, _p_stamp, axes = pending
            # Confirmed when, on every axis that jumped, this pair is no closer to the old reading.
            if all(abs(counts[i] - p_counts[i]) <= abs(counts[i] - last[i]) for i in axes):
                gate.commit(counter, payload, counts, now)
                self.rejected_in_a_row = 0
                return True
            self.spikes += 1
            self._reject(can_id, DropReason.IMPLAUSIBLE, f"a lone spike (frame {p_counter}) dropped")
        axes: tuple[int, ...] = ()
        for i in range(6):  # a plain loop: a generator costs more than the six tests
            if abs(counts[i] - last[i]) > jump:
                axes = (*axes, i)
        if axes:
            self._pending = (counter, counts, now, axes)  # used once the next pair confirms it
            return False
        gate.commit(counter, payload, counts, now)
        self.rejected_in_a_row = 0
        return True

    def _use(self, f: tuple[int, int, int], m: tuple[int, int, int], counter: int, now: float) -> None:
        assert self.force_full_scales is not None and self.moment_full_scales is not None
        limit = _SATURATED
        f0, f1, f2 = f
        m0, m1, m2 = m
        saturated = (
            abs(f0) >= limit,
            abs(f1) >= limit,
            abs(f2) >= limit,
            abs(m0) >= limit,
            abs(m1) >= limit,
            abs(m2) >= limit,
        )
        self.wrench = Wrench(
            counts_to_forces(f, self.force_full_scales),
            counts_to_moments(m, self.moment_full_scales),
            counter,
            now,
            saturated,
        )
        if any(saturated):
            self._on_event("jr3_saturated", {"axes": [i for i, s in enumerate(saturated) if s]})

    def _on_bootup(self, msg: can.Message) -> None:
        if len(msg.data) != 0:
            self.network.drops.drop(
                msg.arbitration_id, DropReason.SUSPICIOUS, f"JR3 boot-up with {len(msg.data)} bytes (it has none)"
            )
            return
        self.reboots += 1
        self._on_event("jr3_reboot", {"node": self.frames.node_id, "reboots": self.reboots})
        self.restart()
        self.step()

    # health ---------------------------------------------------------------------------------
    def stale(self) -> bool:
        return self.wrench is None or self.clock.now() - self.wrench.stamp > self.stale_timeout
