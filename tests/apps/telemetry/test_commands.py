import pytest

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
        RateCommand("joint", (0.2, 0.0, 0.0, 0.0, 0.0, 0.0)),
        ModeCommand("position"),
        FmaThresholdCommand(2, 88.96),
        FreezeCommand("test"),
        ReleaseCommand(),
    ],
)
def test_payload_round_trips(command):
    kind, data = command_payload(command)
    back = parse_command(kind, data, received=12.5)
    assert type(back) is type(command)
    assert back.received == 12.5
    for name in ("space", "rate", "seq", "mode", "dof", "threshold", "reason"):
        if hasattr(command, name):
            assert getattr(back, name) == getattr(command, name)


def test_rate_beyond_limit_names_field_and_limit():
    with pytest.raises(CommandRejected, match=r'"rate\[2\]" \(z\) = 0.3 m/s exceeds the limit 0.25 m/s'):
        parse_command("rate", b'{"space":"cartesian","rate":[0,0,0.3,0,0,0]}')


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


def test_fma_threshold_above_jr3_rating_rejected():
    with pytest.raises(CommandRejected, match=r"roll = 500 N m exceeds the JR3 rating 451.9 N m"):
        parse_command("fma", b'{"dof":"roll","threshold":500}')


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
