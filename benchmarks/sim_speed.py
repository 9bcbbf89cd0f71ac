"""Simulator speed in lockstep: simulated seconds per wall second, arm in free space and in contact.

The station is driven SYNC by SYNC on a virtual bus with no driver attached, so this measures the
simulator alone (plant with 1 kHz joint loops, hydraulics, contact, JR3, frame encoding).
"""

from __future__ import annotations

import time
import uuid

import can
import numpy as np
import yaml

from sim_device.station import SimulatedStation
from titan_driver.arm import READY_Q, TitanKinematics
from titan_driver.config import load_config


def measure(plate_below: float, seconds: float = 5.0, rate: float = 50.0) -> float:
    import tempfile

    kin = TitanKinematics()
    z = float(kin.forward(READY_Q).position[2] - plate_below)
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
        yaml.safe_dump({"sim": {"plate": {"point": [1.2, 0.0, z]}}}, f)
    config = load_config([f.name])
    bus = can.Bus(interface="virtual", channel=f"bench-{uuid.uuid4().hex[:6]}")
    station = SimulatedStation(config, bus, lockstep=True, rate=rate)
    station.boot()
    for node in station.nodes:  # operational and holding position, as under a driver
        node.on_nmt(bytes([1, node.node_id]), 0.0)
    q = np.array(READY_Q)
    if plate_below < 0:
        pass
    n = int(seconds * rate)
    t0 = time.perf_counter()
    for _ in range(n):
        for node in station.nodes:
            node.mode, node.setpoints = 1, [float(q[i]) for i in node.joint_indices]
            node.last_command_time = station.time
        station.on_sync()
    wall = time.perf_counter() - t0
    bus.shutdown()
    return station.time / wall


def main() -> None:
    free = measure(plate_below=0.19)
    contact = measure(plate_below=-0.0002)  # the plate 0.2 mm above the ready tool point: pressing
    print("sim_speed: lockstep, 50 Hz SYNC, 1 kHz joint loops, 6 hydraulic joints, JR3")
    print(f"  free space : {free:6.1f} simulated s per wall s")
    print(f"  in contact : {contact:6.1f} simulated s per wall s")


if __name__ == "__main__":
    main()
