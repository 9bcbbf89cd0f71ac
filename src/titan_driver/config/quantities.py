"""Pydantic field types that accept a value with a unit and store it in SI."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BeforeValidator

from titan_driver import units


def _si(kind: units.Kind) -> BeforeValidator:
    def convert(value: Any) -> float:
        return units.to_si(value, kind)

    return BeforeValidator(convert)


Length = Annotated[float, _si(units.LENGTH)]
Angle = Annotated[float, _si(units.ANGLE)]
Force = Annotated[float, _si(units.FORCE)]
Moment = Annotated[float, _si(units.MOMENT)]
Stiffness = Annotated[float, _si(units.STIFFNESS)]
Damping = Annotated[float, _si(units.DAMPING)]
Mass = Annotated[float, _si(units.MASS)]
Inertia = Annotated[float, _si(units.INERTIA)]
Duration = Annotated[float, _si(units.TIME)]
Frequency = Annotated[float, _si(units.FREQUENCY)]
Velocity = Annotated[float, _si(units.VELOCITY)]
AngularVelocity = Annotated[float, _si(units.ANGULAR_VELOCITY)]
Pressure = Annotated[float, _si(units.PRESSURE)]
BitRate = Annotated[float, _si(units.BITRATE)]


def _wrench_component(value: Any, index: int) -> float:
    return units.to_si(value, units.FORCE if index < 3 else units.MOMENT)


def _six(kind_for: Any) -> BeforeValidator:
    """A list of six values: X, Y, Z, roll, pitch, yaw; the kind may depend on the index."""

    def convert(value: Any) -> list[float]:
        if not isinstance(value, list | tuple) or len(value) != 6:
            raise ValueError(f"expected a list of 6 values for X, Y, Z, roll, pitch, yaw, got {value!r}")
        return [kind_for(v, i) for i, v in enumerate(value)]

    return BeforeValidator(convert)


def _per_dof(linear: units.Kind, angular: units.Kind) -> Any:
    return _six(lambda v, i: units.to_si(v, linear if i < 3 else angular))


Wrench6 = Annotated[list[float], _six(_wrench_component)]
Stiffness6 = Annotated[list[float], _per_dof(units.STIFFNESS, units.Kind("rotational stiffness", "N m/rad", "N*m"))]
Damping6 = Annotated[list[float], _per_dof(units.DAMPING, units.Kind("rotational damping", "N m s/rad", "N*m*s"))]
Mass6 = Annotated[list[float], _per_dof(units.MASS, units.INERTIA)]
Rate6 = Annotated[list[float], _per_dof(units.VELOCITY, units.ANGULAR_VELOCITY)]


def _vector3(kind: units.Kind) -> BeforeValidator:
    def convert(value: Any) -> list[float]:
        if not isinstance(value, list | tuple) or len(value) != 3:
            raise ValueError(f"expected a list of 3 values (x, y, z), got {value!r}")
        return [units.to_si(v, kind) for v in value]

    return BeforeValidator(convert)


Position3 = Annotated[list[float], _vector3(units.LENGTH)]
Vector3 = Annotated[list[float], _vector3(units.DIMENSIONLESS)]
Force3 = Annotated[list[float], _vector3(units.FORCE)]
Moment3 = Annotated[list[float], _vector3(units.MOMENT)]
