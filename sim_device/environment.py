"""The contact environment: a stiff plate under a ball-roller tool (the thesis' clamped steel plate).

The plate is a half-space bounded by a plane through ``point`` with outward unit ``normal``. The
contact is unilateral: a spring-damper along the normal that only pushes (never pulls, and the
damper cannot make the force negative while the tool leaves), plus a small viscous-Coulomb
tangential friction ``mu * F_n`` opposing the sliding velocity, smoothed below ``slip_speed`` so
that it is continuous through zero speed (the ball roller is nearly frictionless).

The wrench acts at the tool point; moments about the tool point are zero (point contact).
Plain-float arithmetic: this runs every simulator sub-step and the vectors are length 3.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from titan_driver.errors import ConfigError

LBF_PER_IN = 4.4482216152605 / 0.0254
"""1 lbf/in in N/m."""

DEFAULT_STIFFNESS = 1.96e4 * LBF_PER_IN
"""The thesis' plate: 1.96e4 lbf/in = 3.4324e6 N/m."""


@dataclass(frozen=True)
class PlateParams:
    """A plate at a pose (SI units, base frame)."""

    point: tuple[float, float, float] = (1.2, 0.0, 0.0)
    """A point on the plate surface, m."""
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Outward normal (any length; normalised), pointing from the plate into free space."""
    stiffness: float = DEFAULT_STIFFNESS
    """Normal stiffness k_e, N/m."""
    damping: float = 2000.0
    """Normal damping, N s/m: about 0.1 of critical for a 30 kg effective tool mass on k_e."""
    friction: float = 0.005
    """Tangential friction coefficient mu on the normal force (ball roller)."""
    slip_speed: float = 1e-3
    """Sliding speed below which friction fades linearly to zero, m/s."""
    enabled: bool = True
    """False removes the plate (free space)."""

    unit_normal: tuple[float, float, float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for key in ("point", "normal"):
            value = getattr(self, key)
            if len(value) != 3 or not all(math.isfinite(float(c)) for c in value):
                raise ConfigError(f"plate: {key} must be 3 finite numbers, got {value!r}")
        norm = math.sqrt(sum(float(c) ** 2 for c in self.normal))
        if norm < 1e-9:
            raise ConfigError(f"plate: normal must be non-zero, got {self.normal!r}")
        for key in ("stiffness", "damping", "friction"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"plate: {key} must be >= 0, got {value!r}")
        if not (math.isfinite(self.slip_speed) and self.slip_speed > 0):
            raise ConfigError(f"plate: slip_speed must be > 0, got {self.slip_speed!r}")
        object.__setattr__(self, "unit_normal", tuple(float(c) / norm for c in self.normal))


@dataclass
class Contact:
    """The contact at one instant (base frame, at the tool point)."""

    force: tuple[float, float, float]
    """Force on the tool, N."""
    penetration: float
    """Depth of the tool point below the surface, m (negative: clear of the plate)."""
    normal_force: float
    """Magnitude of the normal component, N (>= 0)."""

    @property
    def wrench(self) -> tuple[float, float, float, float, float, float]:
        """Force and moment on the tool at the tool point: (Fx, Fy, Fz, 0, 0, 0)."""
        return (self.force[0], self.force[1], self.force[2], 0.0, 0.0, 0.0)

    @property
    def in_contact(self) -> bool:
        return self.normal_force > 0.0


class Plate:
    """Unilateral spring-damper plate with a nearly frictionless roller contact."""

    def __init__(self, params: PlateParams | None = None) -> None:
        self.params = params or PlateParams()
        p = self.params
        self._n = p.unit_normal
        self._p0 = tuple(float(c) for c in p.point)
        self._k, self._c, self._mu, self._vs = p.stiffness, p.damping, p.friction, p.slip_speed

    def penetration(self, position: Sequence[float]) -> float:
        """Depth of ``position`` below the surface along the normal, m (negative when clear)."""
        n, p0 = self._n, self._p0
        return (p0[0] - position[0]) * n[0] + (p0[1] - position[1]) * n[1] + (p0[2] - position[2]) * n[2]

    def contact(self, position: Sequence[float], velocity: Sequence[float]) -> Contact:
        """Force on a tool point at ``position`` moving at ``velocity`` (base frame, SI)."""
        depth = self.penetration(position)
        if depth <= 0.0 or not self.params.enabled:
            return Contact((0.0, 0.0, 0.0), depth, 0.0)
        n = self._n
        vn = velocity[0] * n[0] + velocity[1] * n[1] + velocity[2] * n[2]
        fn = self._k * depth - self._c * vn
        if fn <= 0.0:
            return Contact((0.0, 0.0, 0.0), depth, 0.0)
        vt = (velocity[0] - vn * n[0], velocity[1] - vn * n[1], velocity[2] - vn * n[2])
        speed = math.sqrt(vt[0] * vt[0] + vt[1] * vt[1] + vt[2] * vt[2])
        # Friction mu * F_n against the slip, ramped linearly to zero below slip_speed.
        vs = self._vs
        scale = -self._mu * fn / (vs if vs > speed else speed)  # max(speed, vs), without the builtin call
        force = (
            fn * n[0] + scale * vt[0],
            fn * n[1] + scale * vt[1],
            fn * n[2] + scale * vt[2],
        )
        return Contact(force, depth, fn)
