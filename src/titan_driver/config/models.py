"""Typed models of Titan's configuration, one class per section; every dimensional value in SI.

Each field's docstring says what it is for. Values may be written with units in YAML; see
``titan_driver.config.quantities``.
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, field_validator, model_validator

from titan_driver import units
from titan_driver.config.quantities import (
    Angle,
    AngularVelocity,
    BitRate,
    Damping,
    Damping6,
    Duration,
    Force,
    Force3,
    Frequency,
    Length,
    Mass,
    Mass6,
    Moment,
    Moment3,
    Position3,
    Rate6,
    Stiffness,
    Stiffness6,
    Vector3,
    Velocity,
    Wrench6,
)

_MASS_MOMENT = units.Kind("mass moment", "kg m", "kg*m")

JOINT_NAMES = ("waist_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch", "wrist_yaw", "wrist_rotate")
DOF_NAMES = ("X", "Y", "Z", "roll", "pitch", "yaw")


class Section(BaseModel):
    """Base of every section: unknown keys are errors, values are checked on assignment too."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False, use_attribute_docstrings=True)


class BusConfig(Section):
    """The CAN bus, named in python-can's terms."""

    interface: str | None = None
    """python-can interface (socketcan, virtual, ...); None: python-can's own config, else virtual."""
    channel: str | None = None
    """python-can channel (vcan0, can0, a virtual channel name)."""
    bitrate: BitRate = Field(default=1_000_000, gt=0, le=1_000_000)
    """Bit rate in bit/s; CAN 2.0 classic tops out at 1 Mbit/s."""


class GeometryConfig(Section):
    """Titan II link lengths (appendix A: reach 76.3 in)."""

    base_height: Length = Field(0.35, gt=0)
    shoulder_offset: Length = Field(0.15, ge=0)
    upper_arm: Length = Field(0.75, gt=0)
    forearm: Length = Field(0.70, gt=0)
    wrist_link: Length = Field(0.12, ge=0)
    tool_length: Length = Field(0.22, ge=0)


class JointConfig(Section):
    """One joint: its limits and the fastest it may be driven."""

    name: str
    lower: Angle
    """Lower joint limit (rad)."""
    upper: Angle
    """Upper joint limit (rad)."""
    max_velocity: AngularVelocity = Field(gt=0)
    """Largest commanded joint rate (rad/s)."""
    max_torque: Moment = Field(gt=0)
    """Largest commanded joint torque in torque mode (N m)."""

    @model_validator(mode="after")
    def _limits_ordered(self) -> JointConfig:
        if not self.lower < self.upper:
            raise ValueError(
                f"lower: joint {self.name!r}: lower limit {self.lower:.6g} rad must be below upper {self.upper:.6g} rad"
            )
        return self


class ServoNodeConfig(Section):
    """One servo processor on the bus and the joints it drives, in frame order."""

    node_id: int = Field(ge=1, le=127)
    joints: list[str] = Field(min_length=1, max_length=2)  # one E2E-protected frame per direction


class ToolConfig(Section):
    """The tool on the JR3: its weight, which the driver removes from every sample (control.tool_load)."""

    mass: Mass = Field(0.0, ge=0, le=500)
    """Tool mass below the sensor (kg); 0: no tool (the driver then only tares)."""
    center_of_mass: Position3 = [0.0, 0.0, 0.0]
    """Tool centre of mass in the sensor (tool) frame (m); ``titan calibrate tool`` fits it."""
    weight_matrix: list[list[float]] | None = None
    """Optional 6 x 3 map from gravity in the sensor frame to the reading (force rows in kg, moment rows in
    kg m), fitted by ``titan calibrate tool``: it also removes the JR3 cross-coupling the weight excites.
    None: the weight follows from mass and centre of mass."""
    rest_force_limit: Force = Field(25.0, gt=0)
    """Entering cartesian mode is refused while the compensated force at rest exceeds this (N): a wrong
    tool or a drifting sensor; tare (at rest) re-estimates the offsets."""

    @field_validator("center_of_mass")
    @classmethod
    def _near(cls, value: list[float]) -> list[float]:
        if not all(math.isfinite(v) and abs(v) <= 5.0 for v in value):
            raise ValueError(f"centre of mass {value} m must be finite and within 5 m of the sensor")
        return value

    @field_validator("weight_matrix", mode="before")
    @classmethod
    def _matrix(cls, value: object) -> object:
        if value is None:
            return None
        if not isinstance(value, list | tuple) or len(value) != 6:
            raise ValueError("weight_matrix: expected 6 rows (Fx, Fy, Fz, Mx, My, Mz) of 3 values")
        rows = []
        for i, row in enumerate(value):
            if not isinstance(row, list | tuple) or len(row) != 3:
                raise ValueError(f"weight_matrix: row {i} must have 3 values, got {row!r}")
            kind = units.MASS if i < 3 else _MASS_MOMENT
            rows.append([units.to_si(v, kind) for v in row])
        return rows


class ArmConfig(Section):
    """The manipulator: name, geometry, joints, and which servo processor drives which joint."""

    name: str = Field("arm0", pattern=r"^[A-Za-z0-9_\-]+$")
    """The arm's name, used in zenoh keys ``titan/<name>/...``."""
    geometry: GeometryConfig = GeometryConfig()
    joints: list[JointConfig]
    nodes: list[ServoNodeConfig]
    heartbeat_period: Duration = Field(0.1, gt=0)
    """How often each servo processor sends its heartbeat (s)."""
    heartbeat_timeout: Duration = Field(0.3, gt=0)
    """The driver declares a node lost after this long without a heartbeat (s)."""
    command_timeout: Duration = Field(0.1, gt=0)
    """A servo processor closes its valves (hold) when commands stop for longer than this (s)."""
    velocity_divisor: int = Field(1, ge=0, le=240)
    """Torque based: the nodes send velocity feedback every N-th SYNC (CANopen transmission type N); 0: never,
    the driver differences positions (what 500 Hz needs to stay within the bus budget: ``titan bus-budget``)."""
    ready_position: list[Angle] | None = None
    """Joint angles of the ready pose (rad); None: the kinematics' default ready pose."""
    tool: ToolConfig = ToolConfig()
    """The tool the driver compensates the JR3 for."""

    @model_validator(mode="after")
    def _consistent(self) -> ArmConfig:
        names = [j.name for j in self.joints]
        if tuple(names) != JOINT_NAMES:
            raise ValueError(f"joints: must be {list(JOINT_NAMES)} in this order, got {names}")
        assigned = [name for node in self.nodes for name in node.joints]
        unknown = sorted(set(assigned) - set(names))
        if unknown:
            raise ValueError(f"nodes: unknown joints {unknown}; known: {names}")
        twice = sorted({n for n in assigned if assigned.count(n) > 1})
        if twice:
            raise ValueError(f"nodes: joints {twice} are mapped to more than one node")
        missing = [n for n in names if n not in assigned]
        if missing:
            raise ValueError(f"nodes: joints {missing} are mapped to no servo node")
        ids = [n.node_id for n in self.nodes]
        if len(set(ids)) != len(ids):
            raise ValueError(f"nodes: servo node IDs must be unique, got {ids}")
        if self.heartbeat_timeout <= self.heartbeat_period:
            raise ValueError(
                f"heartbeat_timeout: {self.heartbeat_timeout} s must exceed heartbeat_period "
                f"({self.heartbeat_period} s)"
            )
        if self.ready_position is not None and len(self.ready_position) != 6:
            raise ValueError(f"ready_position: needs 6 joint angles, got {len(self.ready_position)}")
        return self

    def joint_index(self, name: str) -> int:
        return JOINT_NAMES.index(name)


class Jr3Config(Section):
    """The JR3 sensor on its jr3-mbed-firmware-can board."""

    node_id: int = Field(8, ge=1, le=127)
    force_full_scale: Force3 = [4448.2216, 4448.2216, 17792.887]
    """Full scales of Fx, Fy, Fz (N): the ratings 1000, 1000, 4000 lbf."""
    moment_full_scale: Moment3 = [451.93932, 451.93932, 451.93932]
    """Full scales of Mx, My, Mz (N m): the rating 4000 in-lbf."""
    force_resolution: Force = Field(3.2805634, gt=0)
    """Rated force resolution (N): 11.8 oz."""
    moment_resolution: Moment = Field(0.16947724, gt=0)
    """Rated moment resolution (N m): 1.5 in-lbf."""
    filter_cutoff: Frequency = Field(31.25, ge=0, le=655.35)
    """Cutoff of the firmware's low-pass filter, sent with 'start' (Hz; 0.01 Hz steps; 0 = off)."""
    stale_timeout: Duration = Field(0.1, gt=0)
    """Wrench data older than this is stale (s)."""
    zero_delay: Duration = Field(0.1, ge=0)
    """Wait between start and zero-offsets in the start-up sequence (s)."""
    mounting: Literal["tool"] = "tool"
    """The sensor's frame: the tool frame at the tool point."""


class ImpedanceConfig(Section):
    """Target impedance per Cartesian DOF (X, Y, Z, roll, pitch, yaw), diagonal in the task frame."""

    mass: Mass6
    damping: Damping6
    stiffness: Stiffness6

    @field_validator("mass", "damping", "stiffness")
    @classmethod
    def _non_negative(cls, value: list[float]) -> list[float]:
        for dof, v in zip(DOF_NAMES, value, strict=True):
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"DOF {dof}: {v} must be finite and >= 0")
        return value


class FmaConfig(Section):
    """Force/moment accommodation thresholds per DOF; 0 leaves a DOF unsupervised."""

    thresholds: Wrench6
    actions: list[Literal["accommodate", "freeze"]] = Field(min_length=6, max_length=6)

    @field_validator("thresholds")
    @classmethod
    def _non_negative(cls, value: list[float]) -> list[float]:
        for dof, v in zip(DOF_NAMES, value, strict=True):
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"DOF {dof}: threshold {v} must be finite and >= 0")
        return value


class JointLoopModel(Section):
    """The servo processors' joint loop seen along one Cartesian DOF (k_m x_c = (m_c s^2 + b_m s + k_m) x)."""

    km: Stiffness = Field(gt=0)
    bm: Damping = Field(ge=0)
    mc: float = Field(gt=0)
    """Effective mass (kg)."""


class StabilityConfig(Section):
    """What the stability guard checks the impedance against (eqs. 3.24 and 3.30)."""

    joint_loop: JointLoopModel
    environment_stiffness: Stiffness = Field(gt=0)
    delay: Duration | None = None
    """Loop delay T_d (s); None: one control period."""
    torque_loop_mass: float = Field(gt=0)
    """m of the torque-based loop model f_c = m x'' (kg)."""
    phase_margin_deg: float = Field(30.0, ge=0, lt=180)
    """Required phase margin (deg)."""


class OperatorLimits(Section):
    """What an operator command may ask for (console and control socket alike); beyond it: rejected.

    The FMA limits keep supervision meaningful: the thesis ran 10 and 20 lbf; 50 lbf (222 N) leaves room for
    its experiments at 2.5 times that while staying at 1.2 % of the JR3's Z rating (17.8 kN), which an
    unbounded threshold would in effect switch off. The moment limits are the force limit at the tool's
    lever (222 N x 0.22 m, about 50 N m).
    """

    fma_max: Wrench6 = [222.41108, 222.41108, 222.41108, 50.0, 50.0, 50.0]
    """Largest FMA threshold per DOF (N for X, Y, Z; N m for roll, pitch, yaw)."""
    max_move_speed_fraction: float = Field(1.0, gt=0, le=1)
    """Largest fraction of each joint's max_velocity a joint move may ask for."""
    release_confirm_distance: Angle = Field(0.034906585, gt=0)
    """A release needs the operator's confirmation when a joint is farther than this from its command (rad);
    a node that comes back from a fault this far from its command is itself a fault."""

    @field_validator("fma_max")
    @classmethod
    def _positive(cls, value: list[float]) -> list[float]:
        for dof, v in zip(DOF_NAMES, value, strict=True):
            if not math.isfinite(v) or v <= 0:
                raise ValueError(f"DOF {dof}: FMA threshold limit {v} must be finite and > 0")
        return value


class ControlConfig(Section):
    """The control loop, impedance, FMA, the operator's rate limits and the stability guard."""

    rate: Frequency = Field(50.0, ge=1, le=2000)
    """Control loop rate (Hz): 50 in the thesis; the driver holds 500 and more."""
    approach: Literal["position", "torque"] = "position"
    impedance: ImpedanceConfig
    torque_impedance: ImpedanceConfig | None = None
    """Impedance for the torque-based approach; None: the same as ``impedance``."""
    fma: FmaConfig
    stability: StabilityConfig
    rate_limits: Rate6
    """Largest hand-controller rate per DOF (m/s, rad/s)."""
    joint_jog_limit: AngularVelocity = Field(0.2, gt=0)
    """Largest joint jog rate (rad/s)."""
    rate_expiry: Duration = Field(0.2, gt=0)
    """A rate command older than this counts as zero (s)."""
    limits: OperatorLimits = OperatorLimits()
    """Operator limits on FMA thresholds, joint moves and releases."""
    rejected_frames_freeze: int = Field(5, ge=1)
    """Freeze when a servo node or the JR3 had more than this many cyclic frames rejected in a row."""
    parameter_ramp_time: Duration = Field(0.5, ge=0)
    """Run-time changes of impedance, thresholds and targets ramp over this time (s)."""
    deadline_slack: float = Field(0.1, ge=0, le=1)
    """A cycle counts as a deadline miss when it ends later than (1 + slack) periods after it began."""

    @model_validator(mode="after")
    def _fma_within_limits(self) -> ControlConfig:
        for i, (dof, v, top) in enumerate(zip(DOF_NAMES, self.fma.thresholds, self.limits.fma_max, strict=True)):
            if v > top:
                unit = "N" if i < 3 else "N m"
                raise ValueError(
                    f"fma: DOF {dof}: threshold {v:g} {unit} is above the operator limit {top:g} {unit} "
                    "(control.limits.fma_max)"
                )
        return self


class TelemetryConfig(Section):
    """zenoh: where the driver listens and how often it publishes."""

    listen: list[str] = ["tcp/127.0.0.1:7447"]
    connect: list[str] = []
    telemetry_rate: Frequency = Field(50.0, gt=0, le=1000)
    status_rate: Frequency = Field(5.0, ge=5, le=10)
    stale_timeout: Duration = Field(0.5, gt=0)
    """The console freezes when telemetry is older than this (s)."""


def _data_size(value: object) -> int:
    """Bytes from an int or a string such as "500 MB" or "2 GiB" (SI and binary prefixes)."""
    if isinstance(value, bool):
        raise ValueError(f"expected a size in bytes (e.g. '500 MB' or '2 GiB'), got {value!r}")
    if isinstance(value, int | float):
        number, unit = float(value), "B"
    elif isinstance(value, str):
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([KMGT]i?B|B)?\s*", value)
        if m is None:
            raise ValueError(f"cannot read {value!r} as a size: expected e.g. '500 MB', '2 GiB' or a number of bytes")
        number, unit = float(m.group(1)), m.group(2) or "B"
    else:
        raise ValueError(f"expected a size in bytes (e.g. '500 MB' or '2 GiB'), got {value!r}")
    scale = {"B": 1, "KB": 10**3, "MB": 10**6, "GB": 10**9, "TB": 10**12}
    scale |= {"KiB": 2**10, "MiB": 2**20, "GiB": 2**30, "TiB": 2**40}
    if not math.isfinite(number):
        raise ValueError(f"{value!r} is not a finite size")
    return round(number * scale[unit])


DataSize = Annotated[int, BeforeValidator(_data_size)]


class RecordConfig(Section):
    """The flight recorder (``titan record``, ``--record DIR``): where, how files rotate, how much disk."""

    directory: str = "recordings"
    """Where sessions are written (relative paths: from the working directory); ``--record DIR`` overrides."""
    rotate_size: DataSize = Field(100_000_000, ge=1_000_000)
    """A new segment (a .log + .mcap pair) once the current one holds this many bytes."""
    rotate_duration: Duration = Field(600.0, ge=1.0)
    """A new segment after this long (s)."""
    budget: DataSize = Field(2_000_000_000, ge=2_000_000)
    """Disk budget of the directory's sessions; past it the oldest segments are deleted."""
    flush_interval: Duration = Field(0.05, gt=0, le=0.1)
    """Files are flushed at least this often (s): at most this much is lost after a kill -9."""
    black_box_window: Duration = Field(30.0, ge=1.0, le=600.0)
    """How much the black box keeps in memory before an incident (s)."""
    black_box_after: Duration = Field(10.0, ge=0.0, le=120.0)
    """How long after the incident it keeps writing (s)."""
    incident_directory: str = "recordings/incidents"
    incident_budget: DataSize = Field(500_000_000, ge=1_000_000)
    """Disk budget of the incident files; past it the oldest go, the newest are kept."""
    incident_triggers: list[str] = ["fma_trip", "fault", "freeze", "node_boot", "jr3_saturated", "jr3_reboot"]
    """Event kinds that write an incident ("fault" = the mode becoming fault)."""

    @model_validator(mode="after")
    def _budget_holds_a_segment(self) -> RecordConfig:
        if self.budget < 2 * self.rotate_size:
            raise ValueError(
                f"record.budget ({self.budget} B) must hold at least two segments of record.rotate_size "
                f"({self.rotate_size} B)"
            )
        return self


class PlateConfig(Section):
    """The contact environment: a clamped 1/2-inch steel plate (thesis 4.4.1)."""

    point: Position3
    """A point on the plate's surface, base frame (m)."""
    normal: Vector3 = [0.0, 0.0, 1.0]
    """Outward normal of the surface, base frame (unit vector)."""
    stiffness: Stiffness = Field(3432485.97, gt=0)
    """Normal stiffness (N/m): 1.96e4 lbf/in by default."""
    damping: Damping = Field(2000.0, ge=0)
    friction: float = Field(0.005, ge=0, le=1)
    """Ball-roller friction coefficient on the normal force."""

    @field_validator("normal")
    @classmethod
    def _unit(cls, value: list[float]) -> list[float]:
        norm = math.sqrt(sum(v * v for v in value))
        if norm < 1e-9:
            raise ValueError("normal must not be the zero vector")
        return [v / norm for v in value]


class SimToolConfig(Section):
    """The simulated tool: its weight loads the simulated JR3 (and the arm) in every orientation."""

    mass: Mass = Field(0.0, ge=0, le=500)
    """Tool mass (kg); 0: no tool."""
    center_of_mass: Position3 = [0.0, 0.0, 0.0]
    """Centre of mass in the sensor (tool) frame (m)."""

    @field_validator("center_of_mass")
    @classmethod
    def _near(cls, value: list[float]) -> list[float]:
        if not all(math.isfinite(v) and abs(v) <= 5.0 for v in value):
            raise ValueError(f"centre of mass {value} m must be finite and within 5 m of the sensor")
        return value


class SimConfig(Section):
    """The simulated device."""

    inner_rate: Frequency = Field(1000.0, ge=500, le=20000)
    """Rate of the servo processors' joint loops (Hz)."""
    seed: int = 0
    plate: PlateConfig
    jr3_noise: Force = Field(1.0, ge=0)
    """Standard deviation of the JR3's white force noise (N); moment noise scales with the resolutions."""
    jr3_offset: Force = Field(5.0, ge=0)
    """Size of the JR3's power-on offset that zero-offsets removes (N)."""
    boot_time: Duration = Field(0.05, ge=0)
    """Time from power-on to the boot-up frames (s)."""
    tool: SimToolConfig = SimToolConfig()
    """The tool mounted on the simulated JR3 (its true weight)."""


class ExperimentConfig(Section):
    """The thesis's contact experiment (4.4): approach along Z, contact, constant force while sliding on X."""

    desired_force: Force = 88.964432
    """F_d (N): 20 lbf."""
    approach_speed: Velocity = Field(0.0127, gt=0)
    """Free-motion speed toward the plate (m/s): 0.5 in/s."""
    free_motion_time: Duration = Field(15.0, gt=0)
    slide_speed: Velocity = Field(0.0127, ge=0)
    slide_time: Duration = Field(8.0, ge=0)
    alpha: float = Field(0.02, gt=0, lt=1)
    """I_r / I_e: the target stiffness over the environment's."""


class TitanConfig(Section):
    """The whole configuration: one section per file in ``config/``."""

    bus: BusConfig = BusConfig()
    arm: ArmConfig
    jr3: Jr3Config = Jr3Config()
    control: ControlConfig
    telemetry: TelemetryConfig = TelemetryConfig()
    sim: SimConfig
    experiment: ExperimentConfig = ExperimentConfig()
    record: RecordConfig = RecordConfig()

    @model_validator(mode="after")
    def _node_ids_distinct(self) -> TitanConfig:
        servo_ids = [n.node_id for n in self.arm.nodes]
        if self.jr3.node_id in servo_ids:
            raise ValueError(
                f"jr3.node_id: JR3 node ID {self.jr3.node_id} is also a servo node ID (arm.nodes: {servo_ids})"
            )
        return self
