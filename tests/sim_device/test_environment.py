"""The plate: unilateral normal spring-damper, nearly frictionless roller, configurable pose."""

from __future__ import annotations

import math

import pytest

from sim_device.environment import DEFAULT_STIFFNESS, Plate, PlateParams
from titan_driver.errors import ConfigError


def test_default_stiffness_is_the_thesis_plate():
    assert abs(DEFAULT_STIFFNESS - 3.4324e6) < 1e-4 * 3.4324e6
    assert PlateParams().stiffness == DEFAULT_STIFFNESS


@pytest.mark.parametrize("depth", [1e-6, 2.5e-5, 1e-4, 1e-3])
def test_static_force_is_stiffness_times_penetration(depth):
    plate = Plate(PlateParams(point=(1.0, 0.0, 0.3)))
    c = plate.contact((1.1, 0.2, 0.3 - depth), (0.0, 0.0, 0.0))
    assert c.penetration == pytest.approx(depth)
    assert c.force[2] == pytest.approx(DEFAULT_STIFFNESS * depth, rel=0.01)
    assert c.force[0] == 0.0 and c.force[1] == 0.0
    assert c.wrench[3:] == (0.0, 0.0, 0.0)


def test_only_pushes_never_pulls():
    plate = Plate(PlateParams(point=(0.0, 0.0, 0.0)))
    above = plate.contact((0.0, 0.0, 1e-3), (0.0, 0.0, -0.1))
    assert above.force == (0.0, 0.0, 0.0) and above.penetration == pytest.approx(-1e-3)
    # Inside but leaving fast: the damper would pull; the contact gives zero instead.
    leaving = plate.contact((0.0, 0.0, -1e-6), (0.0, 0.0, 0.5))
    assert leaving.force == (0.0, 0.0, 0.0)
    assert not leaving.in_contact
    # Inside and leaving slowly: still pushing, with less force than the spring alone.
    slow = plate.contact((0.0, 0.0, -1e-4), (0.0, 0.0, 0.01))
    assert 0.0 < slow.force[2] < DEFAULT_STIFFNESS * 1e-4
    assert slow.force[2] == pytest.approx(DEFAULT_STIFFNESS * 1e-4 - 2000.0 * 0.01)


def test_damping_adds_force_when_pressing_in():
    plate = Plate()
    c = plate.contact((1.2, 0.0, -1e-4), (0.0, 0.0, -0.02))
    assert c.force[2] == pytest.approx(DEFAULT_STIFFNESS * 1e-4 + 2000.0 * 0.02)


def test_roller_friction_is_small_and_opposes_sliding():
    plate = Plate()
    c = plate.contact((1.2, 0.0, -1e-4), (0.02, 0.0, 0.0))
    fn = c.normal_force
    assert c.force[0] == pytest.approx(-0.005 * fn)
    # Smoothed through zero speed: half the slip speed gives half the friction.
    half = plate.contact((1.2, 0.0, -1e-4), (0.0005, 0.0, 0.0))
    assert half.force[0] == pytest.approx(-0.5 * 0.005 * fn)
    still = plate.contact((1.2, 0.0, -1e-4), (0.0, 0.0, 0.0))
    assert still.force[0] == 0.0


def test_tilted_plate_pushes_along_its_normal():
    n = (0.0, math.sin(0.3), math.cos(0.3))
    plate = Plate(PlateParams(point=(0.0, 0.0, 0.0), normal=(0.0, 2 * n[1], 2 * n[2]), friction=0.0))
    depth = 2e-5
    pos = (0.0, -depth * n[1], -depth * n[2])
    c = plate.contact(pos, (0.0, 0.0, 0.0))
    assert c.penetration == pytest.approx(depth)
    for k in range(3):
        assert c.force[k] == pytest.approx(DEFAULT_STIFFNESS * depth * n[k], rel=1e-6, abs=1e-9)


def test_disabled_plate_gives_no_force():
    plate = Plate(PlateParams(enabled=False))
    assert plate.contact((1.2, 0.0, -0.01), (0.0, 0.0, 0.0)).force == (0.0, 0.0, 0.0)


def test_bad_plate_parameters_are_named():
    with pytest.raises(ConfigError, match="normal"):
        PlateParams(normal=(0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match="stiffness"):
        PlateParams(stiffness=-1.0)
    with pytest.raises(ConfigError, match="point"):
        PlateParams(point=(0.0, 1.0))  # type: ignore[arg-type]
