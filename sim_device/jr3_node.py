"""The simulated JR3 board's bus side: the jr3-mbed-firmware-can protocol over the sensor model."""

from __future__ import annotations

from collections.abc import Callable

from jr3.protocol import Jr3Frames, Jr3State
from sim_device.jr3_sensor import Jr3Reading, Jr3SensorModel
from titan_driver.protocol.ids import Jr3Op, code_of

Send = Callable[[int, bytes], None]


class SimJr3Node:
    """Answers commands like the firmware does; sends forces and moments on SYNC once started."""

    def __init__(self, node_id: int, sensor: Jr3SensorModel, *, send: Send) -> None:
        self.frames = Jr3Frames(node_id)
        self.node_id = node_id
        self.sensor = sensor
        self.send = send
        self.state = Jr3State.NOT_INITIALISED
        self.mode: str | None = None  # None (stopped), "sync" or "async"
        self.async_period = 0.0
        self._next_async = 0.0
        self.last_counter: int | None = None
        """Frame counter of the last force/moment pair sent (None: none sent yet)."""
        self._prepared: tuple[tuple[object, ...], tuple[Jr3Reading, list[tuple[int, bytes]]]] | None = None
        """(answer key, (reading, frames)) of :meth:`prepare`, for the next SYNC."""
        self.prepared_answers = 0
        """SYNCs answered with the prepared frames."""

    def boot(self) -> None:
        """Initialisation succeeded: the board reports ready and sends its boot-up frame."""
        self.state = Jr3State.READY
        self.mode = None
        self.send(*self.frames.bootup())

    def accepts(self, can_id: int) -> bool:
        return (can_id & 0x07F) == self.node_id and code_of(can_id) not in (
            Jr3Op.ACK,
            Jr3Op.FORCES,
            Jr3Op.MOMENTS,
            Jr3Op.BOOTUP,
        )

    def on_command(self, can_id: int, data: bytes, now: float) -> None:
        op = code_of(can_id)
        ack = True
        if op == Jr3Op.START_SYNC:
            self.sensor.set_cutoff(self.frames.parse_cutoff(data))
            self.mode = "sync"
        elif op == Jr3Op.START_ASYNC:
            cutoff, period = self.frames.parse_async(data)
            self.sensor.set_cutoff(cutoff)
            self.mode = "async" if period > 0 else None
            self.async_period = period
            self._next_async = now + period
        elif op == Jr3Op.STOP:
            self.mode = None
        elif op == Jr3Op.ZERO_OFFSETS:
            self.sensor.zero_offsets()
        elif op == Jr3Op.SET_FILTER:
            self.sensor.set_cutoff(self.frames.parse_cutoff(data))
        elif op == Jr3Op.GET_STATE:
            pass
        elif op == Jr3Op.GET_FORCE_SCALES:
            self.send(*self.frames.ack(self.state, self.sensor.full_scales()[0]))
            ack = False
        elif op == Jr3Op.GET_MOMENT_SCALES:
            self.send(*self.frames.ack(self.state, self.sensor.full_scales()[1]))
            ack = False
        elif op == Jr3Op.RESET:
            self.state = Jr3State.READY
            self.mode = None
        else:
            return  # the firmware prints "unsupported command" and carries on
        if ack:
            self.send(*self.frames.ack(self.state))

    def _data_frames(self, reading: Jr3Reading) -> list[tuple[int, bytes]]:
        c = reading.counts
        return [
            self.frames.data(Jr3Op.FORCES, (c[0], c[1], c[2]), reading.counter),
            self.frames.data(Jr3Op.MOMENTS, (c[3], c[4], c[5]), reading.counter),
        ]

    def _send_data(self, prepared: tuple[Jr3Reading, list[tuple[int, bytes]]] | None = None) -> None:
        if prepared is None:
            reading = self.sensor.peek()
            frames = self._data_frames(reading)
        else:
            reading, frames = prepared
        self.sensor.take(reading)
        self.last_counter = reading.counter
        for frame in frames:
            self.send(*frame)

    def _answers_sync(self) -> bool:
        return self.mode == "sync" and self.state == Jr3State.READY

    def _answer_key(self) -> tuple[object, ...]:
        """What this board's answer to a SYNC depends on: the sensor's state (it moves with ``time`` and
        ``counter``) and whether it streams on SYNC."""
        return (self.sensor.time, self.sensor.counter, self.mode, self.state)

    def prepare(self) -> None:
        """Build the answer to the next SYNC now (see ``SimServoNode.prepare``); :meth:`on_sync` sends it
        if the sensor and the board are as they were."""
        if self._answers_sync():
            reading = self.sensor.peek()
            self._prepared = (self._answer_key(), (reading, self._data_frames(reading)))

    def on_sync(self) -> None:
        self.last_counter = None
        prepared, self._prepared = self._prepared, None
        if self._answers_sync():
            if prepared is not None and prepared[0] == self._answer_key():
                self.prepared_answers += 1
                self._send_data(prepared[1])
            else:
                self._send_data()

    def tick(self, now: float) -> None:
        if self.mode == "async" and self.async_period > 0 and now + 1e-9 >= self._next_async:
            self._send_data()
            self._next_async += self.async_period
