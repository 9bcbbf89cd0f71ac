"""Test fixture: a telemetry source that publishes StationSnapshots through the real TelemetryService.

Not a driver: it applies the few commands the tests need (FMA thresholds, freeze, release, mode, the
commanded rate) to its next snapshot, so round trips over zenoh can be observed. Run as a script it
publishes until killed (used to test that liveliness is lost when the publishing process dies).
"""

from __future__ import annotations

import argparse
import math
import socket
import sys
import threading
import time
from dataclasses import replace

from titan_driver.apps.telemetry import (
    FmaThresholdCommand,
    FreezeCommand,
    ModeCommand,
    RateCommand,
    ReleaseCommand,
    ServiceSettings,
    StationSnapshot,
    TelemetryService,
)
from titan_driver.wire.commands import ConsoleLost


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def demo_snapshot(t: float = 0.0, stamp: float = 1_700_000_000.25) -> StationSnapshot:
    """Deterministic station data; ``t`` only moves the force along Z."""
    return StationSnapshot(
        stamp=stamp,
        joint_position=[0.1, 0.5, 1.2, -0.7, 0.0, 0.3],
        joint_velocity=[0.0, 0.01, -0.02, 0.0, 0.0, 0.0],
        joint_effort=[10.0, 250.0, 120.0, 15.0, 2.0, 0.5],
        joint_lower=[-2.356, -0.349, -2.356, -1.571, -1.571, -2.356],
        joint_upper=[2.356, 1.745, 2.356, 1.571, 1.571, 2.356],
        position=[1.2, 0.1, 0.35],
        orientation=[0.0, 0.0, 0.0499792, 0.9987503],
        rpy=[0.0, 0.0, 0.1],
        force=[1.5, -0.8, -40.0 + 5.0 * math.sin(t)],
        torque=[0.2, -0.1, 0.05],
        fma_threshold=[44.48, 44.48, 88.96, 11.3, 11.3, 11.3],
        fma_value=[1.5, -0.8, -40.0 + 5.0 * math.sin(t), 0.2, -0.1, 0.05],
        fma_tripped=[False] * 6,
        fma_action=["none"] * 6,
        mode="position_impedance",
        modes=["idle", "position", "position_impedance", "torque_impedance"],
        frozen=False,
        nodes={"sp1": "operational", "sp2": "operational", "sp3": "operational", "jr3": "operational"},
        jr3_state="ok",
        faults=[],
        loop_rate_hz=500.0,
        deadline_misses=3,
        worst_cycle_s=0.0012,
        bus_load=0.31,
        console_present=True,
        frames_rejected={"crc": 12, "counter": 3, "implausible": 1, "suspicious": 0},
        valves_held=False,
    )


class TelemetrySource:
    """Publishes ``demo_snapshot`` at ``rate_hz`` and applies accepted commands to the next one."""

    def __init__(self, settings: ServiceSettings, rate_hz: float = 100.0, config: dict | None = None) -> None:
        self.service = TelemetryService(settings, config_provider=lambda: config or {"arm": {"name": settings.arm}})
        self.rate_hz = rate_hz
        self.applied: list[object] = []
        self.snapshot = demo_snapshot()
        self.rate: tuple[float, ...] = (0.0,) * 6
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="telemetry-source", daemon=True)

    def start(self) -> TelemetrySource:
        self.service.start()
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.service.close()

    def __enter__(self) -> TelemetrySource:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _apply(self, cmd: object) -> None:
        s = self.snapshot
        if isinstance(cmd, FmaThresholdCommand):
            thr = list(s.fma_threshold)
            thr[cmd.dof] = cmd.threshold
            s = replace(s, fma_threshold=thr)
        elif isinstance(cmd, FreezeCommand | ConsoleLost):
            s = replace(s, frozen=True)
            self.rate = (0.0,) * 6
        elif isinstance(cmd, ReleaseCommand):
            s = replace(s, frozen=False)
        elif isinstance(cmd, ModeCommand):
            s = replace(s, mode=cmd.mode)
        elif isinstance(cmd, RateCommand):
            self.rate = cmd.rate if not s.frozen else (0.0,) * 6
        self.snapshot = s
        self.applied.append(cmd)

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        t0 = time.monotonic()
        while not self._stop.wait(period):
            for cmd in self.service.drain_commands():
                self._apply(cmd)
            now = time.monotonic()
            self.snapshot = replace(self.snapshot, stamp=time.time(), fma_value=list(self.snapshot.fma_value))
            self.snapshot.force[2] = -40.0 + 5.0 * math.sin(now - t0)
            self.service.submit(self.snapshot)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--listen", required=True)
    parser.add_argument("--socket", required=True)
    parser.add_argument("--arm", default="arm0")
    args = parser.parse_args(argv)
    settings = ServiceSettings(arm=args.arm, listen=(args.listen,), control_socket=args.socket)
    with TelemetrySource(settings):
        print("ready", flush=True)
        while True:
            time.sleep(1)


if __name__ == "__main__":
    sys.exit(main())
