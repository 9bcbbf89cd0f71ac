"""The real driver on zenoh, one process per role: telemetry, who may command, liveliness, and kill tests.

``titan driver --sim`` with the shipped watchdogs: the simulator, the telemetry side and (without vcan0)
the CAN hub are its children. Real zenoh sessions on tcp/127.0.0.1:<free port> with scouting off, and the
control endpoint on a unix socket in the test's temporary directory. The driver's state is read from its
``--report`` file, the arm's from the simulator's.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from tests.station_fixture import (
    RunningStation,
    alive,
    fifo_permitted,
    free_port,
    put_until,
    station_process,
    wait_for,
)
from titan_driver.apps.driver_service import DriverService
from titan_driver.apps.station import TELEMETRY_BELOW, TELEMETRY_JOINTS_BELOW, Station, helper_priority
from titan_driver.apps.telemetry import ServiceSettings, link
from titan_driver.config import load_config
from titan_driver.control.loop import RealtimeSettings
from titan_driver.wire import ArmKeys, FreezeCommand, ReleaseCommand
from titan_driver.wire.commands import command_payload
from titan_driver.wire.endpoints import open_control_client, open_session
from titan_driver.wire.payloads import stamp_seconds

KEYS = ArmKeys("arm0")


@pytest.fixture
def station(tmp_path: Path) -> Iterator[RunningStation]:
    with station_process(tmp_path, start_mode="hold") as st:
        yield st


def collect(session: zenoh.Session, key: str) -> list[tuple[float, dict]]:
    got: list[tuple[float, dict]] = []
    session.declare_subscriber(key, lambda s: got.append((time.time(), json.loads(s.payload.to_bytes()))))
    return got


def test_each_role_is_its_own_process(station) -> None:
    pids = station.pids()
    assert set(pids) == {"driver", "sim", "telemetry", "hub"} or set(pids) == {"driver", "sim", "telemetry"}
    assert pids["driver"] == station.proc.pid
    assert len(set(pids.values())) == len(pids), f"two roles share a process: {pids}"
    assert all(alive(p) for p in pids.values())


def test_telemetry_rate_stamps_and_ros_shaped_fields(station) -> None:
    monitor = open_session(connect=[station.endpoint])
    try:
        joints = collect(monitor, KEYS.joints)
        wrench = collect(monitor, KEYS.wrench)
        status = collect(monitor, KEYS.status)
        time.sleep(2.5)
    finally:
        monitor.close()
    window = [t for t, _ in joints if t > joints[0][0] + 0.5] if joints else []
    assert len(window) >= 2
    rate = (len(window) - 1) / (window[-1] - window[0])
    assert 35.0 <= rate <= 60.0, f"joints at {rate:.1f} Hz, configured 50 Hz"
    sample = joints[-1][1]
    assert sample["name"][1] == "shoulder_pitch" and len(sample["position"]) == 6
    assert {"stamp", "frame_id"} <= sample["header"].keys()
    # stamped with the cycle's SYNC time: consecutive samples are whole 20 ms cycles apart (+- pacing jitter)
    stamps = [stamp_seconds(p["header"]) for _, p in joints[-20:]]
    gaps = sorted(b - a for a, b in itertools.pairwise(stamps))
    assert 0.019 < gaps[len(gaps) // 2] < 0.021, f"stamps not one 50 Hz cycle apart: {gaps}"
    assert abs(sample["position"][1] - station.report()["joints"]["position"][1]) < 0.01
    assert abs(sample["position"][1] - station.sim_report()["q"][1]) < 0.01, "telemetry must show the arm's joints"
    w = wrench[-1][1]
    assert w["header"]["frame_id"] == "tool" and set(w["wrench"]["force"]) == {"x", "y", "z"}
    assert status and status[-1][1]["mode"] == "hold"


def test_remote_command_moves_nothing_and_is_recorded(station) -> None:
    remote = open_session(connect=[station.endpoint])
    try:
        events = collect(remote, KEYS.events)
        time.sleep(0.5)
        kind, body = command_payload(FreezeCommand())
        remote.put(KEYS.cmd(kind), body)
        rejected = wait_for(
            lambda: [e for _, e in events if e.get("kind") == "command_rejected"], what="a command_rejected event"
        )
    finally:
        remote.close()
    assert rejected[0]["source"] == "remote"
    time.sleep(0.5)
    assert station.report()["mode"] == "hold", "a remote freeze must not reach the driver"


def test_local_console_freezes_and_releases(station) -> None:
    put_until(station.socket, FreezeCommand(), lambda: station.report().get("mode") == "frozen", what="the freeze")
    put_until(station.socket, ReleaseCommand(), lambda: station.report().get("mode") == "hold", what="the release")


# --- kill one process of the station: the others end in a safe, reported state -------------------


def test_console_gone_freezes_the_arm(tmp_path: Path) -> None:
    with station_process(tmp_path, start_mode="cartesian") as st:
        console = subprocess.Popen(
            [sys.executable, "-c", CONSOLE_TOKEN, str(st.socket)], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE
        )
        try:
            assert console.stdout is not None and console.stdout.readline().strip() == b"up"
            monitor = open_session(connect=[st.endpoint])
            try:
                status = collect(monitor, KEYS.status)
                wait_for(lambda: status and status[-1][1]["console_present"], what="the console's token")
            finally:
                monitor.close()
            assert st.report()["mode"] == "cartesian"
            console.kill()
            wait_for(lambda: st.report().get("mode") == "frozen", timeout=20, what="the freeze")
        finally:
            console.kill()
            console.wait()
        assert '"kind": "freeze", "reason": "console lost"' in st.log


CONSOLE_TOKEN = """
import sys, time
from titan_driver.wire import ArmKeys
from titan_driver.wire.endpoints import open_control_client
s = open_control_client(sys.argv[1])
token = s.liveliness().declare_token(ArmKeys("arm0").console_alive)
print("up", flush=True)
time.sleep(600)
"""


def test_sim_gone_faults_the_driver(station) -> None:
    sim = station.pids()["sim"]
    os.kill(sim, signal.SIGKILL)
    report = wait_for(lambda: (r := station.report()).get("mode") == "fault" and r, timeout=20, what="FAULT")
    assert "no heartbeat" in report["fault"]
    assert station.proc.poll() is None, "the driver must stay up, reporting the fault"


def test_telemetry_side_gone_the_loop_keeps_holding_the_arm_and_says_so(tmp_path: Path) -> None:
    with station_process(tmp_path, start_mode="cartesian") as st:
        os.kill(st.pids()["telemetry"], signal.SIGKILL)
        report = wait_for(lambda: (r := st.report()).get("telemetry_side", {}).get("lost") and r, what="the loss")
        assert report["mode"] == "frozen"
        cycles = report["loop"]["cycles"]
        command = report["joints"]["command"]
        time.sleep(1.0)
        later = st.report()
        assert later["loop"]["cycles"] >= cycles + 25, "the loop must keep cycling (holding the arm)"
        assert later["mode"] == "frozen" and later["joints"]["command"] == command
        assert "telemetry side" in st.log and "keeps holding the arm" in st.log


def test_driver_gone_the_servo_processors_hold_on_their_command_timeout(tmp_path: Path) -> None:
    """The sim outlives a driver killed without warning (its own process, not a child here) and holds."""
    from titan_driver.transport.hub import spawn_hub

    hub, bus = spawn_hub()
    sim = subprocess.Popen(
        [sys.executable, "-m", "titan_driver.apps.cli.main", "sim", "--bus", bus,
         "--report", str(tmp_path / "sim.json")],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    driver = subprocess.Popen(
        [sys.executable, "-m", "titan_driver.apps.cli.main", "driver", "--bus", bus, "--no-zenoh", "--events",
         "--report", str(tmp_path / "driver.json")],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        wait_for(lambda: json.loads((tmp_path / "driver.json").read_text()).get("mode") == "hold"
                 if (tmp_path / "driver.json").exists() else False, timeout=60, what="hold")  # fmt: skip
        sim_report = tmp_path / "sim.json"
        wait_for(lambda: all(m != 0 for m in json.loads(sim_report.read_text())["modes"]), what="servo loops closed")
        driver.kill()
        driver.wait()
        time.sleep(1.0)  # ten times the servo command timeout, and four sim reports
        before = json.loads(sim_report.read_text())
        time.sleep(0.6)
        after = json.loads(sim_report.read_text())
        assert all(m == 0 for m in before["modes"] + after["modes"]), "the servo processors must hold (HOLD=0)"
        assert max(abs(a - b) for a, b in zip(before["q"], after["q"], strict=True)) < 1e-3, "the held arm moved"
    finally:
        for p in (driver, sim, hub):
            p.kill()
            p.wait()


def test_liveliness_is_lost_when_the_driver_process_dies(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "titan_driver.apps.cli.main", "driver", "--sim", "--listen", endpoint,
         "--control-socket", str(tmp_path / "titan.sock"), "--report", str(tmp_path / "driver.json")],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    watcher = open_session(connect=[endpoint])
    try:
        changes: list[tuple[float, str]] = []
        watcher.liveliness().declare_subscriber(
            KEYS.alive, lambda s: changes.append((time.monotonic(), str(s.kind))), history=True
        )
        wait_for(lambda: any("PUT" in k for _, k in changes), timeout=60, what="the driver's alive token")
        children = wait_for(
            lambda: (
                json.loads((tmp_path / "driver.json").read_text()).get("pids")
                if (tmp_path / "driver.json").exists()
                else None
            ),
            what="the pids",
        )
        proc.kill()
        killed = time.monotonic()
        gone = wait_for(lambda: [t for t, k in changes if "DELETE" in k], timeout=30, what="the token to vanish")
        assert gone[0] - killed < 15.0
        # the driver's death takes its children along (PR_SET_PDEATHSIG): sim, telemetry side, hub
        others = [p for name, p in children.items() if p and name != "driver"]
        wait_for(lambda: not any(alive(p) for p in others), timeout=3, what="the children to stop")
    finally:
        proc.kill()
        proc.wait()
        watcher.close()


def test_control_client_helper_still_connects(station) -> None:
    """open_control_client is what the console uses; it reaches the telemetry side's control session."""
    client = open_control_client(station.socket)
    try:
        replies = list(client.get(KEYS.config))
        assert replies and replies[0].ok is not None
        assert json.loads(replies[0].ok.payload.to_bytes())["arm"]["name"] == "arm0"
    finally:
        client.close()


def test_reports_go_to_the_side_in_parts_and_the_loop_never_writes_one_while_the_side_lives() -> None:
    """A status past one atomic pipe write (4.4 kB at 1 kHz) was written as JSON by the loop itself: a missed
    period each time. Now: parts through the pipe; a report that finds the pipe full is dropped and counted
    (the next follows in 0.25 s); only once the side is gone does the caller write its own."""
    config = load_config()
    station = Station.create(config, in_process_sim=True, lockstep=True, zenoh=False)
    read_end, write_end = os.pipe()
    os.set_blocking(write_end, False)
    try:
        service = DriverService(config, station.driver, ServiceSettings.from_config(config))
        service._out = write_end
        status = {"mode": "hold", "bins": [[i, 3 * i] for i in range(1500)]}
        assert len(link.report_frames(status, 1)) > 1
        assert service.send_report(status, [])
        reader, assembler = link.Reader(), link.ReportAssembler()
        got = [assembler.feed(k, b) for k, b in reader.feed(os.read(read_end, 1 << 16))]
        assert got[-1] == status and service.reports_dropped == 0
        with pytest.raises(BlockingIOError):
            while True:  # the side is behind: its pipe is full
                os.write(write_end, b"x" * 4096)
        assert service.send_report(status, []), "the loop would write this report itself"
        assert service.reports_dropped == 1 and service.side_lost is None
        os.close(read_end)
        read_end = -1
        assert not service.send_report(status, []), "the side is gone: the caller must write its own report"
        assert service.side_lost is not None and "pipe is closed" in service.side_lost
        assert not service.send_report(status, [])
    finally:
        for fd in (read_end, write_end):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        station.close()


def test_a_picked_cycle_sends_its_joints_before_its_computation_and_its_snapshot_with_the_same_stamp() -> None:
    """The side publishes a cycle's joints while the loop computes it (half a millisecond earlier at 500 Hz): the
    ``Q`` message leaves from the feedback hook, before the control computation, only for the cycles the
    decimation picks, with the measured joints; the cycle's ``S`` follows at its end with the same stamp."""
    config = load_config()
    station = Station.create(config, in_process_sim=True, lockstep=True, zenoh=False, rate=500.0)
    read_end, write_end = os.pipe()
    os.set_blocking(write_end, False)
    os.set_blocking(read_end, False)

    def pending() -> list[tuple[int, bytes]]:
        try:
            return link.Reader().feed(os.read(read_end, 1 << 16))
        except BlockingIOError:
            return []

    try:
        driver = station.driver
        service = DriverService(config, driver, ServiceSettings.from_config(config))
        service._out = write_end
        every = service._every
        assert every == 10  # 500 Hz, telemetry at 50 Hz
        ahead: dict[int, tuple[float, ...]] = {}  # cycle -> the Q in the pipe when its computation began
        compute = driver._compute_and_send
        n = 0

        def computing() -> None:
            for kind, body in pending():  # (events of this cycle may be there too)
                if kind == link.JOINTS:
                    ahead[n] = (*link.JOINTS_BODY.unpack(body), *driver.q.tolist())
            compute()

        driver._compute_and_send = computing  # type: ignore[method-assign]
        snapshots: dict[int, tuple[float, ...]] = {}
        for n in range(3 * every):
            driver.cycle()
            service.on_cycle(driver)
            for kind, body in pending():
                if kind == link.SNAPSHOT:
                    snapshots[n] = link.CYCLE.unpack(body)
        picked = [n for n in range(3 * every) if (n + 1) % every == 0]
        assert sorted(ahead) == picked, "joints ahead of the computation, and only for the picked cycles"
        assert sorted(snapshots) == picked
        for n in picked:
            joints, cycle = ahead[n], snapshots[n]
            assert joints[0] == cycle[0], "the snapshot carries the stamp of its joints"
            assert list(joints[1:7]) == list(cycle[2:8]) == list(joints[19:25]), "the measured q of that cycle"
            assert abs(cycle[0] - time.time()) < 5.0
    finally:
        for fd in (read_end, write_end):
            with contextlib.suppress(OSError):
                os.close(fd)
        station.close()


def test_command_fd_is_readable_exactly_while_an_operator_command_waits_for_the_loop(tmp_path: Path) -> None:
    """A lockstep test paces its loop to a console by waiting on this pipe (tests/hil, hand controllers)."""
    import select

    sock = tmp_path / "titan-arm0.sock"
    station = Station.create(
        load_config(), in_process_sim=True, lockstep=True, listen=[f"tcp/127.0.0.1:{free_port()}"],
        control_socket=str(sock),
    )  # fmt: skip
    try:
        fd = station.service.command_fd
        assert fd >= 0 and not select.select([fd], [], [], 0.5)[0]  # nothing sent, nothing waiting
        put_until(sock, FreezeCommand(), lambda: select.select([fd], [], [], 0.0)[0], 20, "the loop's pipe")
        station.service.on_cycle(station.driver)  # the loop takes it at the end of a cycle
        assert not select.select([fd], [], [], 0.0)[0]
    finally:
        station.close()
    assert station.service.command_fd == -1


def _children() -> set[int]:
    """This process's child pids (Linux /proc)."""
    pids: set[int] = set()
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        pids.update(int(p) for p in (task / "children").read_text().split())
    return pids


def _sim_process_station(tmp_path: Path, **options: Any) -> Station:
    """A lockstep station whose simulator is its own process, as ``titan driver --sim`` makes it."""
    return Station.create(
        load_config(), sim_process=True, lockstep=True, listen=[f"tcp/127.0.0.1:{free_port()}"],
        control_socket=str(tmp_path / "titan-arm0.sock"), **options,
    )  # fmt: skip


def test_the_driver_listens_before_the_simulator_and_the_telemetry_side_start(tmp_path: Path) -> None:
    """A device that powers on once the driver says it listens is heard from its boot-up on (the HIL tests start
    the simulator then, while the telemetry side is still starting: a minute of the emulated VM's time)."""
    seen: dict[str, object] = {}

    def on_open(spec: object) -> None:
        seen["spec"], seen["children"] = spec, _children()

    station = _sim_process_station(tmp_path, on_open=on_open)
    try:
        pids = station.pids
        assert seen["spec"] == station.bus_spec
        assert pids["sim"] and pids["telemetry"] and pids["sim"] in _children() and pids["telemetry"] in _children()
        assert pids["sim"] not in seen["children"] and pids["telemetry"] not in seen["children"]
        for _ in range(200):  # and it hears the simulator's boot-ups: every node operational, the JR3 ready
            station.driver.cycle()
            if station.driver.mode.value == "hold":
                break
        assert station.driver.mode.value == "hold", station.driver.status()["mode"]
        assert sum(1 for e in station.driver.events if e.kind == "node_boot") == 3
    finally:
        station.close()


def test_the_driver_command_says_it_listens_before_it_says_it_is_on() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "titan_driver.apps.cli.main", "driver", "--sim", "--lockstep", "--no-zenoh",
         "--duration", "0.2"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    lines = out.stderr.splitlines()
    listening = [i for i, line in enumerate(lines) if line.startswith("titan driver: listening on ")]
    on = [i for i, line in enumerate(lines) if line.startswith("titan driver: on ")]
    assert out.returncode == 0 and listening and on and listening[0] < on[0], out.stderr


def _half_a_second_at_500_hz(tmp_path: Path) -> subprocess.CompletedProcess[str]:
    """``titan driver --sim`` in real time for 0.5 s, as a user starts it; its start-up lines are in ``stderr``."""
    out = subprocess.run(
        [sys.executable, "-m", "titan_driver.apps.cli.main", "driver", "--sim", "--rate", "500", "--duration", "0.5",
         "--listen", f"tcp/127.0.0.1:{free_port()}", "--control-socket", str(tmp_path / "titan-arm0.sock")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    return out


def test_the_telemetry_side_runs_on_the_simulators_cpus_not_beside_the_loop(tmp_path: Path) -> None:
    """At every rate the side goes to the CPUs the loop does not use: it publishes a cycle's joints while the loop
    computes that cycle (beside the loop it waited for the whole cycle and the loop's sleep first)."""
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("one CPU: every process of the station shares it")
    out = _half_a_second_at_500_hz(tmp_path)
    placement = [line for line in out.stderr.splitlines() if "real time: placement:" in line]
    assert placement, out.stderr
    if "not pinned" in placement[0]:
        pytest.skip(f"the loop could not be pinned here: {placement[0]}")
    side = [part for part in placement[0].split("; ") if "telemetry side" in part]
    assert side and "with the loop" not in side[0] and "on CPUs" in side[0], placement[0]
    if fifo_permitted():  # and the side says at which levels it runs there, as the loop does
        loop = RealtimeSettings().fifo_priority
        joints, work = helper_priority(loop, TELEMETRY_JOINTS_BELOW), helper_priority(loop, TELEMETRY_BELOW)
        expected = (
            f"titan driver: real time: telemetry side: SCHED_FIFO priority {joints} while waiting and for the joints, "
            f"{work} for the rest; gc: "
        )
        assert any(line.startswith(expected) for line in out.stderr.splitlines()), out.stderr


def test_the_simulator_and_the_telemetry_side_freeze_their_start_up_heap(tmp_path: Path) -> None:
    """A full collection pass over the imports' objects held the SYNC answers and the telemetry 15-35 ms."""
    out = _half_a_second_at_500_hz(tmp_path)
    frozen = {}
    for line in out.stderr.splitlines():
        for who, start in (("sim", "titan sim: on "), ("side", "titan driver: real time: telemetry side: ")):
            if line.startswith(start) and (found := re.search(r"gc: (\d+) objects of start-up frozen", line)):
                frozen[who] = int(found.group(1))
    assert set(frozen) == {"sim", "side"}, out.stderr
    assert min(frozen.values()) > 10_000, frozen  # numpy's, python-can's and zenoh's objects: never scanned again


def test_a_lockstep_driver_takes_no_sched_fifo_for_its_station() -> None:
    """A lockstep loop never sleeps (it runs as fast as the simulator answers): under SCHED_FIFO the loop, hub and
    simulator would take every CPU from the rest of the machine."""
    out = subprocess.run(
        [sys.executable, "-m", "titan_driver.apps.cli.main", "driver", "--sim", "--lockstep", "--no-zenoh",
         "--duration", "0.2"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "titan driver: real time: scheduler: left as is (SCHED_OTHER)" in out.stderr
    assert "titan driver: real time: lockstep: no SCHED_FIFO" in out.stderr
    assert "SCHED_FIFO priority" not in out.stderr


def test_the_telemetry_side_waits_just_above_the_simulator_and_both_below_the_hub_and_the_loop(tmp_path: Path) -> None:
    """The side waits for the loop's joints above the simulator (they go out while the loop computes), below the
    hub and the loop; its other work runs below the simulator (``Priorities``, tests/apps/telemetry/test_side.py):
    with all of the side above, its report writing held the replies and the loop missed 271 periods in 30 s at
    1 kHz."""
    station = _sim_process_station(tmp_path, realtime_priority=50)
    try:
        pids = station.pids
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and os.sched_getscheduler(pids["sim"]) != os.SCHED_FIFO:
            time.sleep(0.1)
        if os.sched_getscheduler(pids["telemetry"]) != os.SCHED_FIFO:
            pytest.skip("SCHED_FIFO is not permitted here: the processes run SCHED_OTHER")
        side, sim, hub = (
            os.sched_getparam(p).sched_priority if p else 0 for p in map(pids.get, ("telemetry", "sim", "hub"))
        )
        assert 50 > side > sim > 0, (side, sim)
        assert hub == 0 or hub > side, (hub, side)
    finally:
        station.close()
