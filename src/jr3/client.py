"""The host's end of the JR3 board: start-up sequence, paired force/moment data, staleness, re-init.

Start-up (DESIGN.md section 4): ping (get state), start (synchronous, with the configured filter
cutoff), read the force and moment full scales, wait about 0.1 s, zero the offsets. It is a state
machine stepped by the driver's loop, so that it works the same on wall time and in lockstep (where
time only passes with SYNCs). A boot-up frame at any time starts it again.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

import can

from jr3.protocol import (
    FULL_SCALE_COUNTS,
    Jr3Frames,
    Jr3State,
    counts_to_forces,
    counts_to_moments,
)
from titan_driver.clock import Clock
from titan_driver.protocol.ids import Jr3Op
from titan_driver.transport.drops import DropReason
from titan_driver.transport.network import BusNetwork

SATURATION_FRACTION = 0.95
"""Counts at or beyond this fraction of full scale count as saturated: the board subtracts its zero offset (a
few % of full scale at power-on) from the transducer's clipped counts, so a saturated axis reads full scale
minus the offset, and never full scale itself."""


class Jr3Phase(enum.Enum):
    PING = "ping"
    START = "start"
    FORCE_SCALES = "force full scales"
    MOMENT_SCALES = "moment full scales"
    SETTLE = "settle"
    ZERO = "zero offsets"
    RUNNING = "running"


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
        on_event: Callable[[str, dict[str, object]], None] | None = None,
        zero_allowed: Callable[[], bool] | None = None,
    ) -> None:
        self.network = network
        self.frames = Jr3Frames(node_id)
        self.clock = clock
        self.filter_cutoff = filter_cutoff
        self.zero_delay = zero_delay
        self.stale_timeout = stale_timeout
        self.reply_timeout = reply_timeout
        self._on_event = on_event or (lambda kind, info: None)
        self.zero_allowed = zero_allowed or (lambda: True)
        """Whether a (re-)initialisation may zero the offsets; the driver says no in cartesian mode."""
        self.rejected_in_a_row = 0
        self.fault_reason: str | None = None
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
        return self.phase == Jr3Phase.RUNNING

    def restart(self) -> None:
        self.phase = Jr3Phase.PING
        self._waiting_since = None
        self.wrench = None
        self._forces = self._moments = None

    def step(self) -> None:
        """Advance the start-up sequence: send the next command, or resend one that got no reply."""
        now = self.clock.now()
        if self.phase == Jr3Phase.RUNNING:
            return
        if self.phase == Jr3Phase.SETTLE:
            if now < self._settle_until:
                return
            if not self.zero_allowed():  # keep the offsets: the tool may be in contact
                self.phase = Jr3Phase.RUNNING
                self._waiting_since = None
                self.initialisations += 1
                self._on_event(
                    "jr3_ready", {"node": self.frames.node_id, "initialisations": self.initialisations, "zeroed": False}
                )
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

    def zero_offsets(self) -> None:
        """Take the present reading as zero (the operator's 'zero sensor')."""
        self.network.send(*self.frames.simple(Jr3Op.ZERO_OFFSETS))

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
            self.force_full_scales = ack.full_scales
            self.phase = Jr3Phase.MOMENT_SCALES
        elif phase == Jr3Phase.MOMENT_SCALES:
            self.moment_full_scales = ack.full_scales
            self.phase = Jr3Phase.SETTLE
            self._settle_until = self.clock.now() + self.zero_delay
        elif phase == Jr3Phase.ZERO:
            self.phase = Jr3Phase.RUNNING
            self.initialisations += 1
            self._on_event("jr3_ready", {"node": self.frames.node_id, "initialisations": self.initialisations})
        self.step()  # send the next command at once (lockstep: no SYNC needed between them)

    def _on_forces(self, msg: can.Message) -> None:
        self._forces = self.frames.parse_data(bytes(msg.data))
        self._pair(msg)

    def _on_moments(self, msg: can.Message) -> None:
        self._moments = self.frames.parse_data(bytes(msg.data))
        self._pair(msg)

    def _pair(self, msg: can.Message) -> None:
        if self._forces is None or self._moments is None:
            return
        (f, fc), (m, mc) = self._forces, self._moments
        if fc != mc:
            # Keep the newer half and wait for its partner; count the pairing failure.
            self.unpaired += 1
            return
        self._forces = self._moments = None
        if not self.ready or self.force_full_scales is None or self.moment_full_scales is None:
            self.network.drops.drop(msg.arbitration_id, DropReason.STALE_NODE, "JR3 data before start-up finished")
            return
        limit = SATURATION_FRACTION * FULL_SCALE_COUNTS
        saturated = tuple(abs(c) >= limit for c in (*f, *m))
        self.wrench = Wrench(
            counts_to_forces(f, self.force_full_scales),
            counts_to_moments(m, self.moment_full_scales),
            fc,
            self.clock.now(),
            saturated,  # type: ignore[arg-type]
        )
        if any(saturated):
            self._on_event("jr3_saturated", {"axes": [i for i, s in enumerate(saturated) if s]})

    def _on_bootup(self, msg: can.Message) -> None:
        self._on_event("jr3_boot", {"node": self.frames.node_id})
        self.restart()
        self.step()

    # health ---------------------------------------------------------------------------------
    def stale(self) -> bool:
        return self.wrench is None or self.clock.now() - self.wrench.stamp > self.stale_timeout
