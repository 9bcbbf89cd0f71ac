"""What the driver knows at one cycle, in SI, as plain floats and lists: the only thing telemetry reads.

The driver fills a fresh :class:`StationSnapshot` (or a :func:`dataclasses.replace` copy) each cycle
and never mutates one after handing it over: the publisher thread reads it without a lock.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from titan_driver.config.models import JOINT_NAMES as JOINT_NAMES  # re-exported for the payloads

#: Cartesian DOFs in the base/task frame: forces along X, Y, Z (N), moments about them (N m).
DOF_NAMES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")

_ZERO6 = (0.0,) * 6
#: The receive checks whose rejections the status topic counts.
REJECT_KINDS = ("crc", "counter", "implausible", "suspicious")


def _six() -> list[float]:
    return list(_ZERO6)


@dataclass
class StationSnapshot:
    """One cycle of the station, SI units (rad, rad/s, N m, m, N, s)."""

    stamp: float = 0.0
    """Wall-clock time of the sample, seconds since the epoch (goes into every header)."""

    # joints (JOINT_NAMES order)
    joint_position: list[float] = field(default_factory=_six)
    joint_velocity: list[float] = field(default_factory=_six)
    joint_effort: list[float] = field(default_factory=_six)
    joint_lower: list[float] = field(default_factory=_six)
    """Lower joint limits (rad); the console draws them as bars."""
    joint_upper: list[float] = field(default_factory=_six)

    # tool pose in the base frame
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    orientation: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 1.0])
    """Quaternion x, y, z, w."""
    rpy: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Roll, pitch, yaw (rad) of the same orientation, for people."""

    # wrench measured by the JR3, in the tool frame: tool weight and tare removed (control.tool_load), and raw
    force: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    torque: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    raw_force: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    raw_torque: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    # FMA supervisor, per Cartesian DOF (DOF_NAMES order)
    fma_threshold: list[float] = field(default_factory=_six)
    fma_value: list[float] = field(default_factory=_six)
    fma_tripped: list[bool] = field(default_factory=lambda: [False] * 6)
    fma_action: list[str] = field(default_factory=lambda: ["none"] * 6)

    # status
    mode: str = "idle"
    modes: list[str] = field(default_factory=list)
    """The modes the driver accepts in a mode command (the console cycles through them)."""
    frozen: bool = True
    nodes: dict[str, str] = field(default_factory=dict)
    """Bus node name -> state (e.g. "operational", "missing")."""
    jr3_state: str = "unknown"
    faults: list[str] = field(default_factory=list)
    loop_rate_hz: float = 0.0
    deadline_misses: int = 0
    worst_cycle_s: float = 0.0
    bus_load: float = 0.0
    """Fraction of the bus bandwidth in use, 0..1."""
    console_present: bool = False
    frames_rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECT_KINDS, 0))
    """Frames rejected since start, by check: CRC, counter, plausibility; and suspicious state frames."""
    valves_held: bool = True
    """The driver sends its hold with the valves closed (enable = 0): FAULT, or FROZEN after a fault or reboot."""
    operator_limits: dict[str, list[float] | float] = field(default_factory=dict)
    """What a command may ask for (``CommandLimits.as_dict``): the console applies the same limits."""
