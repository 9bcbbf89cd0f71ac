"""Hand-controller mapping: deadband, full-scale rate, sign, dominant axis, speed, dead-man, buttons, config."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from console.input.mapping import GAMEPAD, RELEASE_CONFIRM, SPACEMOUSE, HandState, mapping_from_config
from titan_driver.errors import ConfigError

INCH = 0.0254


def test_spacemouse_full_z_deflection_gives_the_full_scale_rate_only_with_the_deadman() -> None:
    s = HandState(SPACEMOUSE)
    s.on_axis("REL_Z", -350)  # pushed up (SpaceMouse Z points down)
    assert s.command() == (0.0,) * 6  # dead-man not held
    s.on_button("BTN_0", True)
    rate = s.command()
    assert rate[2] == pytest.approx(2 * INCH)
    assert rate[:2] == (0.0, 0.0) and rate[3:] == (0.0, 0.0, 0.0)
    assert s.command(0.25)[2] == pytest.approx(0.5 * INCH)  # the console's speed setting scales it
    s.on_button("BTN_0", False)
    assert s.command() == (0.0,) * 6  # released: zero at once


def test_deadband_then_linear_from_zero_and_clipped_at_full_scale() -> None:
    s = HandState(SPACEMOUSE)
    s.on_button("BTN_0", True)
    s.on_axis("REL_X", 0.1 * 350)  # at the deadband (10 %): nothing
    assert s.command()[0] == 0.0
    s.on_axis("REL_X", 0.55 * 350)  # half-way between the deadband and full scale
    assert s.command()[0] == pytest.approx(0.5 * 2 * INCH)
    s.on_axis("REL_X", 2 * 350)  # beyond full scale
    assert s.command()[0] == pytest.approx(2 * INCH)
    s.on_axis("REL_RZ", 350)
    assert s.command()[5] == pytest.approx(-math.radians(10.0))  # sign -1 in the profile


def test_dominant_axis_keeps_only_the_largest_deflection() -> None:
    s = HandState(GAMEPAD)
    s.on_button("BTN_TR", True)
    s.on_axis("ABS_Y", -20000)
    s.on_axis("ABS_X", 30000)
    rate = s.command()
    assert rate[0] == 0.0 and rate[1] < 0.0  # ABS_X (Y DOF) dominates
    assert sum(1 for r in rate if r) == 1


def test_freeze_on_press_and_release_only_after_confirmation() -> None:
    s = HandState(GAMEPAD)
    s.on_button("BTN_SOUTH", True)
    s.on_button("BTN_SOUTH", True)  # a repeat is not a new press
    assert s.take_actions() == ["freeze"]
    s.on_button("BTN_START", True, now=10.0)
    s.on_button("BTN_START", False, now=10.1)
    assert s.take_actions() == ["confirm_release"]
    s.on_button("BTN_START", True, now=10.0 + RELEASE_CONFIRM + 0.1)  # too late: asks again
    s.on_button("BTN_START", False, now=12.3)
    s.on_button("BTN_START", True, now=12.5)
    assert s.take_actions() == ["confirm_release", "release"]


def test_reset_after_unplug_forgets_deflection_and_deadman() -> None:
    s = HandState(SPACEMOUSE)
    s.on_button("BTN_0", True)
    s.on_axis("REL_Z", -350)
    s.reset()
    assert s.command() == (0.0,) * 6


def test_mapping_from_config_reads_units_and_rejects_bad_entries() -> None:
    axis = {"code": "ABS_Z", "dof": "Z", "sign": -1, "deadband": 0.2, "full_scale": 1000, "rate": "3 cm/s"}
    m = mapping_from_config("mine", {"axes": [axis], "deadman": "BTN_A"})
    assert m.axes[0].rate == pytest.approx(0.03) and m.axes[0].sign == -1.0
    with pytest.raises(ConfigError, match=r"axis 0 \(Z\): rate: .*velocity"):
        mapping_from_config("bad", {"axes": [{"code": "ABS_Z", "dof": "Z", "rate": "3 deg/s"}]})
    with pytest.raises(ConfigError, match="dof must be one of"):
        mapping_from_config("bad", {"axes": [{"code": "ABS_Z", "dof": "W", "rate": "1 m/s"}]})
    with pytest.raises(ConfigError, match="deadband must be a fraction"):
        mapping_from_config("bad", {"axes": [{"code": "ABS_Z", "dof": "Z", "rate": "1 m/s", "deadband": 1.5}]})
    with pytest.raises(ConfigError, match="evdev axis name"):
        mapping_from_config("bad", {"axes": [{"code": "BTN_0", "dof": "Z", "rate": "1 m/s"}]})


def test_a_path_that_is_not_an_input_device_is_one_clear_error(tmp_path: Path) -> None:
    pytest.importorskip("evdev", reason="evdev (Linux) not installed")
    from console.input.device import open_input

    plain = tmp_path / "not-a-device"
    plain.write_text("x")
    with pytest.raises(ConfigError, match="not an input device"):
        open_input(str(plain))
    with pytest.raises(ConfigError, match="not an input device"):
        open_input("/dev/null")  # a character device, but not evdev
    with pytest.raises(ConfigError, match="No such file"):
        open_input(str(tmp_path / "missing"))
