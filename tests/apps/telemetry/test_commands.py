import pytest

from titan_driver.config import load_config
from titan_driver.errors import CommandRejected
from titan_driver.wire.commands import (
    CommandLimits,
    FmaThresholdCommand,
    FreezeCommand,
    ModeCommand,
    RateCommand,
    ReleaseCommand,
    command_payload,
    parse_command,
)


@pytest.mark.parametrize(
    "command",
    [
        RateCommand("cartesian", (0.0, 0.0, 0.05, 0.0, 0.0, -0.1), seq=7),
        RateCommand("joint", (0.15, 0.0, 0.0, 0.0, 0.0, 0.0)),
        ModeCommand("position"),
        FmaThresholdCommand(2, 88.96),
        FreezeCommand("test"),
        ReleaseCommand(),
        ReleaseCommand(confirm=True),
    ],
)
def test_payload_round_trips(command):
    kind, data = command_payload(command)
    back = parse_command(kind, data, received=12.5)
    assert type(back) is type(command)
    assert back.received == 12.5
    for name in ("space", "rate", "seq", "mode", "dof", "threshold", "reason", "confirm"):
        if hasattr(command, name):
            assert getattr(back, name) == getattr(command, name)


def test_rate_beyond_limit_names_field_and_limit():
    # the shipped limit: control.rate_limits 2 in/s = 0.0508 m/s
    with pytest.raises(CommandRejected, match=r'"rate\[2\]" \(z\) = 0.06 m/s exceeds the limit 0.0508 m/s'):
        parse_command("rate", b'{"space":"cartesian","rate":[0,0,0.06,0,0,0]}')
    assert parse_command("rate", b'{"space":"cartesian","rate":[0,0,0.05,0,0,0]}').rate[2] == 0.05


def test_limits_come_from_the_configuration():
    cfg = load_config()
    limits = CommandLimits.from_config(cfg)
    default = CommandLimits()  # the parser's defaults are the shipped settings
    assert limits.max_rate == pytest.approx(default.max_rate, rel=1e-12)
    assert limits.fma_max == pytest.approx(default.fma_max, rel=1e-12)
    assert limits.max_joint_rate == pytest.approx(default.max_joint_rate, rel=1e-12)
    cfg.control.rate_limits = [0.01, 0.01, 0.02, 0.1, 0.1, 0.1]
    cfg.control.joint_jog_limit = 0.05
    cfg.control.limits.fma_max = [100.0, 100.0, 120.0, 10.0, 10.0, 10.0]
    limits = CommandLimits.from_config(cfg)
    with pytest.raises(CommandRejected, match=r"\(z\) = 0.03 m/s exceeds the limit 0.02 m/s"):
        parse_command("rate", b'{"rate":[0,0,0.03,0,0,0]}', limits)
    with pytest.raises(CommandRejected, match=r"\(elbow_pitch\) = 0.06 rad/s exceeds the limit 0.05 rad/s"):
        parse_command("rate", b'{"space":"joint","rate":[0,0,0.06,0,0,0]}', limits)
    with pytest.raises(CommandRejected, match=r"z = 121 N exceeds the operator limit 120 N"):
        parse_command("fma", b'{"dof":"z","threshold":121}', limits)
    assert parse_command("fma", b'{"dof":"z","threshold":120}', limits).threshold == 120.0


def test_release_confirm_must_be_a_boolean():
    assert parse_command("release", b"{}").confirm is False
    assert parse_command("release", b'{"confirm":true}').confirm is True
    with pytest.raises(CommandRejected, match=r'"confirm" must be true or false'):
        parse_command("release", b'{"confirm":"yes"}')


def test_joint_rate_limit_is_its_own():
    limits = CommandLimits(max_joint_rate=0.1)
    with pytest.raises(CommandRejected, match=r"shoulder_pitch.*0.1 rad/s"):
        parse_command("rate", b'{"space":"joint","rate":[0,0.2,0,0,0,0]}', limits)


@pytest.mark.parametrize(
    "data, message",
    [
        (b"not json", "not JSON"),
        (b"[1,2]", "JSON object"),
        (b'{"rate":[0,0,0]}', "list of 6"),
        (b'{"rate":[0,0,"x",0,0,0]}', "finite number"),
        (b'{"space":"polar","rate":[0,0,0,0,0,0]}', '"space"'),
    ],
)
def test_malformed_rate_is_rejected_clearly(data, message):
    with pytest.raises(CommandRejected, match=message):
        parse_command("rate", data)


def test_fma_threshold_above_the_operator_limit_rejected():
    # shipped control.limits.fma_max: 50 lbf (222.4 N) on forces, 50 N m on moments; the JR3's Z rating is 17.8 kN
    with pytest.raises(CommandRejected, match=r"roll = 51 N m exceeds the operator limit 50 N m"):
        parse_command("fma", b'{"dof":"roll","threshold":51}')
    with pytest.raises(CommandRejected, match=r"z = 223 N exceeds the operator limit 222.411 N"):
        parse_command("fma", b'{"dof":"z","threshold":223}')
    assert parse_command("fma", b'{"dof":"z","threshold":222}').threshold == 222.0


def test_fma_threshold_must_be_positive_and_dof_known():
    with pytest.raises(CommandRejected, match=r'"threshold" must be > 0 N'):
        parse_command("fma", b'{"dof":"x","threshold":0}')
    with pytest.raises(CommandRejected, match=r'"dof" must be one of x, y, z'):
        parse_command("fma", b'{"dof":"w","threshold":10}')


def test_mode_must_be_known_when_modes_given():
    limits = CommandLimits(modes=("idle", "position"))
    assert parse_command("mode", b'{"mode":"idle"}', limits).mode == "idle"
    with pytest.raises(CommandRejected, match='"warp" is not one of idle, position'):
        parse_command("mode", b'{"mode":"warp"}', limits)
