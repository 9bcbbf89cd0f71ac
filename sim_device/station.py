"""The simulated station: plant, servo processors and JR3 on one bus, on wall time or in lockstep.

Lockstep (``lockstep=True``): each SYNC first applies the latest commands, advances the physics by
exactly one control period, then answers with the feedback of the new state. So a run gives the same
result however slow the machine is. Real time: the physics follows the wall clock in inner-rate
chunks, and a SYNC is answered with the state at that moment.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from sim_device.environment import PlateParams
from sim_device.jr3_node import SimJr3Node
from sim_device.jr3_sensor import Jr3Params, Jr3SensorModel
from sim_device.plant import ArmPlant, JointCommands, PlantConfig
from sim_device.servo_node import SimServoNode
from sim_device.tool import SimTool
from titan_driver.arm import READY_Q, from_arm_config
from titan_driver.config.models import TitanConfig
from titan_driver.protocol.ids import NMT_ID, SYNC_ID, Function, Jr3Op
from titan_driver.transport.network import BusNetwork
from titan_driver.transport.trace import recorder

FeedbackValues = tuple[list[float], list[float], list[float], list[bool]]
"""What the servo nodes answer a SYNC with: joint positions (rad), velocities (rad/s), efforts (N m) and whether
each joint is at a hard limit."""

log = logging.getLogger(__name__)

JR3_EVERY = 4


def plant_config_from(config: TitanConfig) -> PlantConfig:
    geometry, limits = from_arm_config(config.arm)
    plate = config.sim.plate
    return PlantConfig(
        inner_rate_hz=config.sim.inner_rate,
        geometry=geometry,
        limits=limits,
        plate=PlateParams(tuple(plate.point), tuple(plate.normal), plate.stiffness, plate.damping, plate.friction),
        payload_mass=config.sim.tool.mass,  # the tool loads the joints too
    )


@dataclass
class SimStats:
    sim_time: float = 0.0
    wall_time: float = 0.0
    syncs: int = 0
    answers_prepared: int = 0
    """SYNCs the servo nodes answered with frames built before it (:meth:`SimulatedStation.prepare_answer`)."""
    slip: float = 0.0
    """Real time only: how far the simulation fell behind the wall clock and let go (s)."""

    @property
    def speed(self) -> float:
        """Simulated seconds per wall second."""
        return self.sim_time / self.wall_time if self.wall_time > 0 else float("nan")


class SimulatedStation:
    """Everything on the arm's side of the bus."""

    def __init__(
        self,
        config: TitanConfig,
        bus: can.BusABC,
        *,
        lockstep: bool,
        rate: float | None = None,
        seed: int | None = None,
        q0: np.ndarray | None = None,
    ) -> None:
        self.config = config
        self.network = BusNetwork(bus)
        self.lockstep = lockstep
        self.period = 1.0 / (rate or config.control.rate)
        seed = config.sim.seed if seed is None else seed
        start_q = (
            q0 if q0 is not None else (np.array(config.arm.ready_position) if config.arm.ready_position else READY_Q)
        )
        self.plant = ArmPlant(plant_config_from(config), q0=start_q, seed=seed)
        jr3_params = Jr3Params(
            force_rating=tuple(config.jr3.force_full_scale),
            moment_rating=tuple(config.jr3.moment_full_scale),
            force_resolution=config.jr3.force_resolution,
            moment_resolution=config.jr3.moment_resolution,
        )
        self.sensor = Jr3SensorModel(jr3_params, seed=seed + 1)
        self.tool = SimTool(config.sim.tool.mass, config.sim.tool.center_of_mass)
        send = self.network.send
        lower = [j.lower for j in config.arm.joints]
        upper = [j.upper for j in config.arm.joints]
        # A joint within 1 mrad of a hard limit is reported at it (TPDO3); fixed, so computed once.
        self._limit_low = [lo + 1e-3 for lo in lower]
        self._limit_high = [hi - 1e-3 for hi in upper]
        self.nodes = [
            SimServoNode(
                n.node_id,
                [config.arm.joint_index(j) for j in n.joints],
                send=send,
                heartbeat_period=config.arm.heartbeat_period,
                command_timeout=config.arm.command_timeout,
                lower=lower,
                upper=upper,
                heartbeat_every_sync=lockstep,
                velocity_divisor=config.arm.velocity_divisor,
            )
            for n in config.arm.nodes
        ]
        self.jr3 = SimJr3Node(config.jr3.node_id, self.sensor, send=send)
        self.time = 0.0
        self._commands_key: tuple[tuple[float, ...], ...] | None = None
        self._last_commands = JointCommands.hold()
        self.stats = SimStats()
        self._booted = False
        self._sync_at: float | None = None
        """Monotonic time of the last SYNC answered (real time: the physics chunks keep clear of the next one)."""
        self._values: tuple[float, FeedbackValues] | None = None
        """(sim time, values) of :meth:`_feedback_values`."""
        self._chunk_due: float | None = None
        """Real time: monotonic time at which the next physics chunk is due (None: lockstep, or not running)."""
        self._chunk = realtime_chunk(self.plant.inner_dt, self.period)
        self.after_sync: Callable[[], None] | None = None
        self.history: deque[tuple[float, int | None, list[float]]] = deque(maxlen=1000)
        """(time, JR3 frame counter sent, true wrench at the sensor in the tool frame) of the last SYNCs.

        For tests: the JR3 frame counter ties a host's reading to the true wrench of the same SYNC
        whatever each side's clock says (a driver started before the simulator counts more SYNCs)."""
        self._subscribe()
        # A real servo processor and the JR3 board filter by ID in their CAN controllers.
        self.network.apply_kernel_filters()

    def _subscribe(self) -> None:
        net = self.network
        net.subscribe(NMT_ID, lambda m: [node.on_nmt(bytes(m.data), self.time) for node in self.nodes])
        net.subscribe(SYNC_ID, lambda m: self.on_sync())
        for node in self.nodes:
            net.subscribe(Function.RPDO1 + node.node_id, lambda m, n=node: n.on_command(bytes(m.data), self.time))
            net.subscribe(Function.RPDO3 + node.node_id, lambda m, n=node: n.on_torque(bytes(m.data), self.time))
        for op in Jr3Op:
            if op in (Jr3Op.SYNC, Jr3Op.ACK, Jr3Op.FORCES, Jr3Op.MOMENTS, Jr3Op.BOOTUP):
                continue
            net.subscribe(
                op + self.jr3.node_id,
                lambda m: self.jr3.on_command(m.arbitration_id, bytes(m.data), self.time),
            )

    # power-on --------------------------------------------------------------------------------
    def boot(self) -> None:
        if self.lockstep:  # its time moves only on SYNC: whatever it sends goes out with a SYNC's replies
            self.network.defer_sends()
        for node in self.nodes:
            node.boot(self.time)
        self.jr3.boot()
        self._booted = True

    # physics ---------------------------------------------------------------------------------
    def _commands(self) -> JointCommands:
        """The nodes' modes and setpoints for the plant; built (and validated) again only when one changed."""
        key = tuple((int(node.mode), *node.setpoints) for node in self.nodes)
        if key != self._commands_key:
            mode = np.zeros(6, dtype=int)
            setpoint = np.zeros(6)
            for node in self.nodes:
                for k, i in enumerate(node.joint_indices):
                    mode[i] = int(node.mode)
                    setpoint[i] = node.setpoints[k]
            self._commands_key, self._last_commands = key, JointCommands(mode, setpoint)
        return self._last_commands

    def advance(self, duration: float) -> None:
        """Advance the physics (and the JR3's electronics) by ``duration`` in inner-rate chunks."""
        commands = self._commands()
        chunk = self.plant.inner_dt
        steps = round(duration / chunk)
        steps = steps if steps > 1 else 1  # max(1, steps), without the builtin call
        # The JR3's electronics see the wrench every JR3_EVERY inner steps (250 Hz at 1 kHz), well
        # above its 31 Hz filter; its model integrates the 8 kHz internal sampling exactly over dt. In real
        # time that is after every chunk, so that a SYNC's reply never waits for the sensor model: run only
        # when read instead (every 4 ms or at a SYNC), its 30-50 us inside the reply took the driver's SYNC ->
        # feedback p99 at 1 kHz from 0.27-0.28 ms to 0.54-0.83 ms (two interleaved pairs of 20-s runs).
        done = 0
        while done < steps:
            n = steps - done if steps - done < JR3_EVERY else JR3_EVERY
            self.plant.advance(n * chunk, commands)
            wrench = self.plant.sensor_wrench()
            if self.tool.mass:
                wrench = wrench + self.tool.wrench(self.plant.tool_rotation())
            self.sensor.update(n * chunk, wrench)
            done += n
        self.time += steps * chunk
        for node in self.nodes:
            node.tick(self.time)
        self.jr3.tick(self.time)

    def on_sync(self) -> None:
        # The replies to one SYNC leave together (one hub message; at once on a virtual bus), in lockstep with
        # what the step itself sends (heartbeats) and what was deferred since the last SYNC (boot-ups, NMT
        # state changes, acknowledges): a driver woken by the first of them sees the whole answer, and nothing
        # else from this device.
        with self.network.batch():
            if self.lockstep:
                self.advance(self.period)
            self.stats.syncs += 1
            self._sync_at = time.monotonic()
            values = self._feedback_values()
            if all([node.on_sync(*values) for node in self.nodes]):  # a list: every node answers
                self.stats.answers_prepared += 1
            self.jr3.on_sync()
        self.network.send_deferred()
        due = self._chunk_due
        if due is not None and due - time.monotonic() > self._chunk / 2:
            # No chunk comes soon: the next SYNC may come first (this one came late, after the chunk that
            # prepared its answer), so its answer is prepared now, from the same physics.
            self.prepare_answer()
        self.history.append((round(self.time, 6), self.jr3.last_counter, self.plant.sensor_wrench().tolist()))
        if self.after_sync is not None:
            self.after_sync()

    def _feedback_values(self) -> FeedbackValues:
        """The plant's values the nodes answer a SYNC with; the same lists until the physics moves on.

        Python floats for the frame builders (numpy's call overhead on 6-vectors cost more than the work)."""
        if self._values is None or self._values[0] != self.time:
            ql, wl, el = self.plant.q.tolist(), self.plant.w.tolist(), self.plant.hydraulics.torque_values()
            at_limit = [a <= lo or a >= hi for a, lo, hi in zip(ql, self._limit_low, self._limit_high, strict=True)]
            self._values = (self.time, (ql, wl, el, at_limit))
        return self._values[1]

    def prepare_answer(self) -> None:
        """Build every node's answer to the next SYNC now, from the physics as it stands (real time: after each
        chunk a SYNC may follow, and after a SYNC that came late): the SYNC then only sends it. A node whose state
        changed meanwhile (a command, an NMT transition, more physics) builds its answer at the SYNC instead."""
        values = self._feedback_values()
        for node in self.nodes:
            node.prepare(*values)
        self.jr3.prepare()

    def truth(self) -> dict[str, Any]:
        """The simulator's true state, for tests and experiments (never sent on the bus)."""
        pose = self.plant.tool_pose()
        return {
            "time": round(self.time, 6),
            "syncs": self.stats.syncs,
            "frames_sent": self.network.frames_sent,
            "frames_received": self.network.frames_received,
            "q": self.plant.q.tolist(),
            "tool_position": pose.position.tolist(),
            "contact_wrench_tool": self.plant.sensor_wrench().tolist(),
            "contact_wrench_base": self.plant.contact_wrench_base.tolist(),
            "tool_weight_tool": self.tool.wrench(pose.rotation).tolist(),
            "penetration": self.plant.penetration,
            "modes": [int(n.mode) for n in self.nodes],
            "history": [{"time": t, "jr3_counter": c, "wrench_tool": w} for t, c, w in self.history],
        }

    # running ---------------------------------------------------------------------------------
    def run(self, duration: float | None = None, stop: object = None) -> SimStats:
        """Serve the bus until ``duration`` simulated seconds passed or ``stop.is_set()``.

        In real time the physics advances in chunks (:func:`realtime_chunk`) with the bus served between them; when the
        machine cannot keep up the simulation slips (it never bursts to catch up, which would starve
        the bus and trip the command timeouts) and counts the slip.
        """
        if not self._booted:
            if not self.lockstep and self.config.sim.boot_time > 0:
                time.sleep(self.config.sim.boot_time)
            # Power-on: whatever was sent before the devices were up never reached them. (A SYNC queued
            # while this process was starting would otherwise be answered late, and in lockstep the
            # driver would stay that many periods ahead of the physics.)
            while self.network.bus.recv(0.0) is not None:
                pass
            self.boot()
        wall0 = time.monotonic()
        sim0 = self.time
        chunk = self._chunk
        last_sync: float | None = None
        trace = recorder()  # TITAN_BUS_TRACE: the physics chunks too, beside the bus messages
        try:
            while (duration is None or self.time < duration) and not (stop is not None and stop.is_set()):  # type: ignore[attr-defined]
                if self.lockstep:
                    self.network.poll(0.05)
                else:
                    due = wall0 + (self.time - sim0) + chunk
                    self._chunk_due = due
                    self._sync_at = None
                    self.network.poll(max(0.0, due - time.monotonic()))
                    if self._sync_at is not None:
                        last_sync = self._sync_at
                        shift = phase_shift(due - self._sync_at, chunk)
                        wall0 += shift
                        due += shift
                    chunk_start = time.monotonic()
                    if chunk_start >= due:
                        self.advance(chunk)
                        if last_sync is not None and due + chunk > last_sync + self.period - chunk:
                            self.prepare_answer()  # the next SYNC may come before the next chunk
                        if trace is not None:
                            trace.add("chunk", extra=time.monotonic(), at=chunk_start)
                        behind = time.monotonic() - (wall0 + (self.time - sim0))
                        if behind > 0.05:
                            self.stats.slip += behind
                            wall0 += behind
                self.stats.sim_time = self.time
                self.stats.wall_time = time.monotonic() - wall0
        finally:
            self._chunk_due = None
            self.stats.sim_time = self.time
            self.stats.wall_time = time.monotonic() - wall0
        return self.stats


PHASE_AFTER_SYNC = 0.15e-3
"""s after a SYNC's answer at which the physics grid aims a chunk's start: soon after it, so that the chunks of one
period are done well before the next SYNC (a SYNC that comes during a chunk waits for it: 50-100 us at 1 kHz)."""
PHASE_GAIN = 0.2
"""Fraction of the phase error taken out at each SYNC."""
PHASE_STEP = 20e-6
"""s the grid moves at most per SYNC: a SYNC that comes early or late once barely moves it, and once locked the
moves average out, so the physics keeps to the wall clock (it moves by less than a chunk in all)."""


def phase_shift(to_next_chunk: float, chunk: float) -> float:
    """How far to move the physics grid (s, added to its origin) after a SYNC answered ``to_next_chunk`` s before
    the next chunk is due: a slow phase lock of the chunks to the SYNCs (same clock, same period: it holds)."""
    error = (to_next_chunk - PHASE_AFTER_SYNC + chunk / 2) % chunk - chunk / 2
    step = -PHASE_GAIN * error
    return max(-PHASE_STEP, min(PHASE_STEP, step))


REALTIME_CHUNK = 0.001
"""s of physics a real-time simulator advances at most between two looks at the bus."""


def realtime_chunk(inner_dt: float, control_period: float) -> float:
    """Physics advanced in one go in real time: at most 1 ms and half a control period, whole inner steps.

    A SYNC that arrives while a chunk is computed waits for it; a real servo processor answers within
    microseconds. The chunks are phase-locked to the SYNCs (:func:`phase_shift`) so that this does not happen
    every period: SYNCs and chunks share one clock and, at 1 kHz, one period, so a phase that made every SYNC
    wait stayed so for the whole run. One millisecond of physics costs about 0.1 ms of CPU here, so that is the
    longest a SYNC waits. (With 5 ms chunks at 50 Hz the SYNC -> feedback time had a median of 1.5 ms: the
    telemetry of a cycle, stamped at its SYNC, was late by as much.)
    """
    longest = min(REALTIME_CHUNK, control_period / 2)
    return max(1, int(longest / inner_dt + 1e-9)) * inner_dt
