"""The telemetry side: its joints-first path (the same JointState as the whole snapshot's, built without it),
and the ``--report`` file written where no cycle waits for it."""

from __future__ import annotations

import json
import threading
import time

from titan_driver.apps.telemetry import link
from titan_driver.apps.telemetry.service import ServiceSettings
from titan_driver.apps.telemetry.side import TelemetrySide
from titan_driver.config import load_config, resolved_dict
from titan_driver.wire import payloads
from titan_driver.wire.endpoints import open_session


def side_start(config, settings, **extra) -> dict:
    """The start-up message the loop sends its side (``DriverService._spawn``), for a side made in this process."""
    return {
        "config": config,
        "settings": settings,
        "resolved": resolved_dict(config),
        "modes": ["joint", "cartesian"],
        "limits": {},
        **extra,
    }


def cycle_values(stamp: float, q: list[float]) -> tuple:
    """One cycle message as the loop packs it: stamp, cycle, q, qd (unmeasured), effort, q_command, wrench..."""
    values = [stamp, 7, *q, *([0.0] * 6), 10.0, 20.0, 30.0, 1.0, 2.0, 3.0, *q]
    values += [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]  # force (N), torque (N m)
    values += [50.0] * 6 + [0.5] * 6 + [0, 500.0, 0, 0.002, 0.5, True] + [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]
    return link.CYCLE.unpack(link.CYCLE.pack(*values))


def test_joints_sent_first_are_the_joints_of_the_whole_snapshot_with_differenced_velocity() -> None:
    config = load_config()
    side = TelemetrySide(side_start(config, ServiceSettings.from_config(config)), out_fd=-1)
    q0 = [0.0, 1.0, -0.5, 0.2, 0.0, 0.1]
    q1 = [v + 0.002 for v in q0]
    side.joint_state(cycle_values(100.0, q0))
    values = cycle_values(100.02, q1)
    joints = side.joint_state(values)
    first = payloads.encode(payloads.joint_state_payload(*joints))
    side._last_q, side._last_stamp = q0, 100.0  # as before the second cycle: the snapshot differences again
    whole = payloads.encode(payloads.joints_payload(side.snapshot(values)))
    assert first == whole
    decoded = payloads.decode(first)
    assert max(abs(v - 0.1) for v in decoded["velocity"]) < 1e-9  # 2 mrad in 20 ms: 0.1 rad/s
    assert abs(payloads.stamp_seconds(decoded["header"]) - 100.02) < 1e-6
    assert decoded["effort"] == [10.0, 20.0, 30.0, 1.0, 2.0, 3.0]


def test_report_waits_for_the_next_cycle_to_be_published_and_is_then_written(tmp_path, settings) -> None:
    """A report arriving from the loop is not written on arrival (a few ms in which no telemetry goes out)
    but right after the next cycle's topics were put; a subscriber sees that cycle's joints."""
    config = load_config()
    report = tmp_path / "driver.json"
    side = TelemetrySide(side_start(config, settings, report=str(report)), out_fd=-1)
    side.service.start()
    got: list[float] = []
    arrived = threading.Event()

    def on_joints(sample) -> None:
        got.append(payloads.stamp_seconds(payloads.decode(sample.payload.to_bytes())["header"]))
        arrived.set()

    session = open_session(connect=list(settings.listen))
    try:
        session.declare_subscriber("titan/arm0/joints", on_joints)
        time.sleep(1.0)  # the subscription reaches the side's session
        big = {"mode": "cartesian", "cycle": 41, "bins": [[i, i] for i in range(800)]}  # parts: > PIPE_BUF
        readings = [link.pack_wrench(5.0, 3, (1.0, 2.0, -40.0), (0.1, 0.2, 0.3))]
        for kind, body in link.Reader().feed(b"".join(link.wrench_frames(readings) + link.report_frames(big, 1))):
            side.on_message(kind, body)
        assert not report.exists(), "the report was written on arrival, before any cycle went out"
        stamp = time.time()
        values = list(cycle_values(stamp, [0.0] * 6))
        side.on_message(link.SNAPSHOT, link.CYCLE.pack(*values))
        wrench = [{"stamp": 5.0, "counter": 3, "force": [1.0, 2.0, -40.0], "torque": [0.1, 0.2, 0.3]}]
        assert json.loads(report.read_text()) == {**big, "recent_wrench": wrench}
        assert arrived.wait(5.0), "the cycle's joints never reached the subscriber"
        assert abs(got[0] - stamp) < 1e-6
        report.unlink()
        side.on_message(link.SNAPSHOT, link.CYCLE.pack(*values))
        assert not report.exists(), "a report is written once, not again with each cycle"
    finally:
        session.close()
        side.service.close()


def test_joints_sent_ahead_go_out_once_and_their_snapshot_adds_the_rest(settings) -> None:
    """The loop's ``Q`` (the measured joints, before its computation) is published at once; the cycle's ``S`` with
    the same stamp adds the other topics but not the joints again; an ``S`` whose ``Q`` was lost (a full pipe)
    publishes its joints itself."""
    config = load_config()
    side = TelemetrySide(side_start(config, settings), out_fd=-1)
    side.service.start()
    joints: list[tuple[float, list[float]]] = []
    poses: list[float] = []
    session = open_session(connect=list(settings.listen))
    try:

        def on_joints(sample) -> None:
            p = payloads.decode(sample.payload.to_bytes())
            joints.append((payloads.stamp_seconds(p["header"]), p["position"]))

        def on_pose(sample) -> None:
            poses.append(payloads.stamp_seconds(payloads.decode(sample.payload.to_bytes())["header"]))

        session.declare_subscriber("titan/arm0/joints", on_joints)
        session.declare_subscriber("titan/arm0/pose", on_pose)
        time.sleep(1.0)  # the subscriptions reach the side's session
        q = [0.1, 0.9, -0.4, 0.2, 0.0, 0.3]
        stamp = time.time()
        side.on_message(link.JOINTS, link.JOINTS_BODY.pack(stamp, *q, *([0.0] * 6), *([1.0] * 6)))
        deadline = time.monotonic() + 5.0
        while not joints and time.monotonic() < deadline:
            time.sleep(0.01)
        assert joints and abs(joints[0][0] - stamp) < 1e-6 and joints[0][1] == q
        assert not poses, "the rest waits for the cycle's snapshot"

        def arrived(n: int) -> None:  # one cycle after the other, as the loop sends them (the puts drop, not queue)
            deadline = time.monotonic() + 5.0
            while len(poses) < n and time.monotonic() < deadline:
                time.sleep(0.01)

        side.on_message(link.SNAPSHOT, link.CYCLE.pack(*cycle_values(stamp, q)))
        arrived(1)
        lost = stamp + 0.02  # this cycle's Q never came
        side.on_message(link.SNAPSHOT, link.CYCLE.pack(*cycle_values(lost, q)))
        arrived(2)
        time.sleep(0.3)  # anything more would have arrived by now
        assert [round(t - stamp, 6) for t in poses] == [0.0, 0.02]
        assert [round(t - stamp, 6) for t, _ in joints] == [0.0, 0.02], "each cycle's joints exactly once"
    finally:
        session.close()
        side.service.close()


def test_the_side_waits_and_publishes_joints_above_the_simulator_and_works_below_it() -> None:
    """Two SCHED_FIFO levels of one thread: a switch only when the level changes, none where FIFO was refused."""
    from titan_driver.apps.telemetry.side import Priorities

    calls: list[int] = []
    p = Priorities(work=30, joints=41, setter=calls.append)
    p.enabled, p._current = True, 41  # as after start() where SCHED_FIFO 41 was granted
    p.for_joints()
    p.for_work()
    p.for_work()
    p.for_joints()
    assert calls == [30, 41]
    refused = Priorities(work=30, joints=41, setter=calls.append)  # start() found no SCHED_FIFO: never enabled
    refused.for_work()
    refused.for_joints()
    assert calls == [30, 41]

    def refuse(level: int) -> None:
        raise PermissionError(1, "Operation not permitted")

    p = Priorities(work=30, joints=41, setter=refuse)
    p.enabled, p._current = True, 41
    p.for_work()  # logged once, then left alone: the side goes on at the level it has
    assert not p.enabled
