"""Real zenoh sessions on loopback: rate, fields, who may command, liveliness."""

import json
import os
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh

from titan_driver.apps.telemetry import ConsoleLost, FmaThresholdCommand, RateCommand
from titan_driver.apps.telemetry.service import REMOTE_REJECT_REASON
from titan_driver.wire.commands import command_payload
from titan_driver.wire.endpoints import open_control_client, open_session


class Collector:
    def __init__(self):
        self.lock = threading.Lock()
        self.samples: list[tuple[float, str, dict]] = []

    def __call__(self, sample):
        item = (time.monotonic(), str(sample.key_expr), json.loads(sample.payload.to_bytes()))
        with self.lock:
            self.samples.append(item)

    def of(self, key):
        with self.lock:
            return [s for s in self.samples if s[1] == key]

    def wait_for(self, pred, timeout=3.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                hits = [s for s in self.samples if pred(s)]
            if hits:
                return hits
            time.sleep(0.02)
        return []


def received_rate_hz(samples: list[tuple[float, str, dict]], after: float) -> float:
    """The rate of ``samples`` that arrived after ``after``, from their first to their last arrival.

    A count over the whole wait would also count the session's start-up, when the first samples of a
    topic can lag the others'; the rate over the settled part is the topic's own.
    """
    times = [t for t, _, _ in samples if t >= after]
    assert len(times) >= 10, f"only {len(times)} samples after the first half second"
    return (len(times) - 1) / (times[-1] - times[0])


def remote(settings):
    return open_session(connect=list(settings.listen))


def test_telemetry_rate_and_fields_on_the_public_endpoint(source, settings):
    keys = settings.keys
    col = Collector()
    with remote(settings) as peer:
        sub = peer.declare_subscriber(keys.telemetry_all, col)
        assert col.wait_for(lambda s: s[1] == keys.joints), "no joints received"
        time.sleep(2.5)
        sub.undeclare()
    joints = col.of(keys.joints)
    settled = joints[0][0] + 0.5  # both rates from their arrival times after the session's first half second
    rate = received_rate_hz(joints, settled)
    assert 40.0 <= rate <= 55.0, f"joints at {rate:.1f} Hz, expected 50"
    status = col.of(keys.status)
    status_rate = received_rate_hz(status, settled)
    assert 8.0 <= status_rate <= 11.0, f"status at {status_rate:.1f} Hz, expected 10"
    j = joints[-1][2]
    assert j["name"][0] == "waist_yaw" and len(j["position"]) == 6
    assert abs(j["header"]["stamp"]["sec"] - time.time()) < 5
    w = col.of(keys.wrench)[-1][2]
    assert w["header"]["frame_id"] == "tool"
    assert -45.1 <= w["wrench"]["force"]["z"] <= -34.9
    fma = col.of(keys.fma)[-1][2]
    assert [d["threshold"] for d in fma["dofs"]][:3] == [44.48, 44.48, 88.96]
    assert status[-1][2]["loop"]["rate_hz"] == 500.0


def test_control_socket_is_private(source, settings):
    path = settings.control_path
    assert stat.S_ISSOCK(path.stat().st_mode)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700


def test_remote_command_is_rejected_with_an_event_and_not_delivered(source, settings):
    keys = settings.keys
    col = Collector()
    with remote(settings) as peer:
        peer.declare_subscriber(keys.events, col)
        assert Collector().wait_for(lambda s: True, 0.3) == []  # let the declarations propagate
        kind, data = command_payload(RateCommand("cartesian", (0.0, 0.0, 0.1, 0.0, 0.0, 0.0)))
        for _ in range(5):
            peer.put(keys.cmd(kind), data)
            peer.put(keys.cmd("release"), b"{}")
        events = col.wait_for(lambda s: s[2]["kind"] == "command_rejected")
        time.sleep(0.3)
    assert events, "no command_rejected event"
    ev = events[0][2]
    assert ev["source"] == "remote" and ev["reason"] == REMOTE_REJECT_REASON
    rejected = {s[2]["key"] for s in col.samples if s[2]["kind"] == "command_rejected"}
    assert rejected == {keys.cmd("rate"), keys.cmd("release")}
    # five puts per key in under a second: one event each, the rest suppressed (counted)
    assert len([s for s in col.samples if s[2]["kind"] == "command_rejected"]) == 2
    assert not [c for c in source.applied if isinstance(c, RateCommand)]
    assert source.snapshot.frozen is False


def test_control_command_is_accepted_and_applied(source, settings):
    keys = settings.keys
    col = Collector()
    with open_control_client(settings.control_path) as console:
        console.declare_subscriber(keys.telemetry_all, col)
        assert col.wait_for(lambda s: s[1] == keys.fma), "no telemetry on the control session"
        kind, data = command_payload(FmaThresholdCommand(2, 120.0))
        console.put(keys.cmd(kind), data)
        hit = col.wait_for(lambda s: s[1] == keys.fma and s[2]["dofs"][2]["threshold"] == 120.0)
        bad = command_payload(FmaThresholdCommand(0, 1e6))
        console.put(keys.cmd(bad[0]), bad[1])
        rej = col.wait_for(lambda s: s[1] == keys.events and s[2]["kind"] == "command_rejected")
    assert hit, "threshold edit not seen in the next fma sample"
    assert [c.threshold for c in source.applied if isinstance(c, FmaThresholdCommand)] == [120.0]
    assert "exceeds the operator limit" in rej[0][2]["reason"] and rej[0][2]["source"] == "console"


def test_config_queryable_answers_with_json(source, settings):
    with remote(settings) as peer:
        time.sleep(0.3)
        replies = list(peer.get(settings.keys.config, timeout=2.0))
    assert replies and json.loads(replies[0].ok.payload.to_bytes()) == {"arm": {"name": "arm0"}}


def test_console_token_lost_delivers_console_lost(source, settings):
    keys = settings.keys
    console = open_control_client(settings.control_path)
    token = console.liveliness().declare_token(keys.console_alive)
    end = time.monotonic() + 3
    while not source.service.console_present and time.monotonic() < end:
        time.sleep(0.02)
    assert source.service.console_present
    t0 = time.monotonic()
    token.undeclare()
    console.close()
    while not any(isinstance(c, ConsoleLost) for c in source.applied) and time.monotonic() < t0 + 3:
        time.sleep(0.01)
    assert any(isinstance(c, ConsoleLost) for c in source.applied)
    assert source.snapshot.frozen is True
    assert time.monotonic() - t0 < 1.0


def test_liveliness_lost_when_the_publishing_process_dies(tmp_path: Path):
    from telemetry_source import free_port

    listen = f"tcp/127.0.0.1:{free_port()}"
    sock = tmp_path / "run" / "titan-arm0.sock"
    script = Path(__file__).with_name("telemetry_source.py")
    proc = subprocess.Popen(
        [sys.executable, str(script), "--listen", listen, "--socket", str(sock)],
        stdout=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(script.parent)},
    )
    changes: list[tuple[float, zenoh.SampleKind]] = []
    try:
        assert proc.stdout.readline().strip() == b"ready"
        with open_session(connect=[listen]) as peer:
            peer.liveliness().declare_subscriber(
                "titan/arm0/alive", lambda s: changes.append((time.monotonic(), s.kind)), history=True
            )
            end = time.monotonic() + 5
            while not changes and time.monotonic() < end:
                time.sleep(0.02)
            assert changes and changes[0][1] == zenoh.SampleKind.PUT
            t_kill = time.monotonic()
            proc.kill()
            proc.wait(5)
            while len(changes) < 2 and time.monotonic() < t_kill + 5:
                time.sleep(0.02)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    assert len(changes) == 2 and changes[1][1] == zenoh.SampleKind.DELETE
    assert changes[1][0] - t_kill < 1.0, f"token vanished {changes[1][0] - t_kill:.3f} s after the kill"


def test_public_and_control_sessions_do_not_bridge(source, settings):
    """A remote peer's put never reaches the control side, and it cannot see the console's token."""
    keys = settings.keys
    on_control: list[str] = []
    remote_tokens: list[str] = []
    with open_control_client(settings.control_path) as console, remote(settings) as peer:
        console.declare_subscriber(keys.cmd_all, lambda s: on_control.append(str(s.key_expr)))
        console.liveliness().declare_token(keys.console_alive)
        peer.liveliness().declare_subscriber(
            keys.topic("console/**"), lambda s: remote_tokens.append(str(s.key_expr)), history=True
        )
        time.sleep(0.5)
        for _ in range(3):
            peer.put(keys.cmd("freeze"), b"{}")
        console.put(keys.cmd("mode"), b'{"mode":"idle"}')  # control-side traffic still flows
        end = time.monotonic() + 2
        while not on_control and time.monotonic() < end:
            time.sleep(0.02)
        time.sleep(0.3)
    assert on_control == [keys.cmd("mode")]
    assert remote_tokens == []


def test_settings_from_the_shipped_config():
    from titan_driver.apps.telemetry import ServiceSettings
    from titan_driver.config.loader import load_config

    s = ServiceSettings.from_config(load_config(), connect=("tcp/127.0.0.1:7448",), listen=None)
    assert s.arm == "arm0" and s.listen == ("tcp/127.0.0.1:7447",)
    assert s.connect == ("tcp/127.0.0.1:7448",)
    assert 0 < s.status_rate_hz <= s.telemetry_rate_hz
