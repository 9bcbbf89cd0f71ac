"""Hand controllers as real kernel input devices (uinput) driving the arm through the console.

A python-evdev ``UInput`` device with the axes and buttons of a SpaceMouse, and one of a gamepad, is read by
the console (``console.input``) like any evdev device; the console sends its rates on the driver's local
control socket. The station runs in lockstep in this process, at most at real time and at the console's pace
(:class:`Recorder`), so rates, stop times and expiry are measured on the driver's clock. Skipped with the reason where
/dev/uinput cannot be had; under CI=true that is a failure (the VM loads uinput).
"""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from console.app import make_app
from console.client import control_client_factory
from console.input.device import HandController
from console.settings import ConsoleSettings
from titan_driver.apps.station import Station
from titan_driver.apps.telemetry import ModeCommand
from titan_driver.config import load_config

pytestmark = pytest.mark.hil

INCH = 0.0254
SPEED = 0.25  # the console's default speed level (speed_levels[2])
EXPECTED_RATE = 2 * INCH * SPEED  # both profiles map full Z deflection to 2 in/s


def _uinput_or_skip() -> Any:
    evdev = pytest.importorskip("evdev", reason="python-evdev not installed")
    why = None
    if not os.path.exists("/dev/uinput"):
        why = "no /dev/uinput (modprobe uinput)"
    elif not os.access("/dev/uinput", os.W_OK):
        why = "/dev/uinput is not writable here"
    if why:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(f"{why} [CI=true: the hand-controller device tests must run]")
        pytest.skip(why)
    return evdev


def _device(evdev: Any, kind: str) -> tuple[Any, dict[str, Any]]:
    e = evdev.ecodes
    if kind == "spacemouse":
        caps = {e.EV_REL: [e.REL_X, e.REL_Y, e.REL_Z, e.REL_RX, e.REL_RY, e.REL_RZ], e.EV_KEY: [e.BTN_0, e.BTN_1]}
        ui = evdev.UInput(caps, name="3Dconnexion SpaceMouse Pro", vendor=0x256F, product=0xC62B, bustype=e.BUS_USB)
        return ui, {"axis": (e.EV_REL, e.REL_Z, -350), "deadman": e.BTN_0, "spec": "auto"}
    stick = evdev.AbsInfo(value=0, min=-32768, max=32767, fuzz=16, flat=128, resolution=0)
    trigger = evdev.AbsInfo(value=0, min=0, max=255, fuzz=0, flat=0, resolution=0)
    caps = {
        e.EV_ABS: [(e.ABS_X, stick), (e.ABS_Y, stick), (e.ABS_RX, stick), (e.ABS_RY, stick),
                   (e.ABS_Z, trigger), (e.ABS_RZ, trigger)],
        e.EV_KEY: [e.BTN_SOUTH, e.BTN_EAST, e.BTN_NORTH, e.BTN_WEST, e.BTN_TL, e.BTN_TR, e.BTN_START, e.BTN_SELECT],
    }  # fmt: skip
    ui = evdev.UInput(caps, name="Microsoft X-Box 360 pad", vendor=0x045E, product=0x028E, bustype=e.BUS_USB)
    return ui, {"axis": (e.EV_ABS, e.ABS_RY, -32767), "deadman": e.BTN_TR, "spec": ui.device.path}


CONSOLE_LEAD_S = 0.1
"""Driver s a cartesian rate may age before the station waits for the console's next one: half the expiry."""
CONSOLE_WAIT_S = 0.1
"""Wall s the station waits for it per cycle, until the rate has expired. Short: the loop's telemetry must keep
flowing, or the console sees its link stale (0.5 s), freezes the arm and rates stop for good (a 2-s wait did)."""


class Recorder:
    """(driver time, measured tool z, commanded Z rate of the virtual trajectory) every control cycle; and the
    lockstep station held to the console's pace.

    The console reads the device and sends its rate at 50 Hz of wall time, in this process's interpreter, and
    the driver's rate expiry (200 ms) counts driver time. A lockstep driver ahead of the wall clock saw the
    console's commands further apart than they were (a gamepad measured 14.7 % slow once); on a loaded host the
    emulated VM starves the console, and its commands come late even at real time. So after each cycle the
    station runs no faster than the wall clock, and once the last rate is :data:`CONSOLE_LEAD_S` old, until it
    has expired, each cycle waits up to :data:`CONSOLE_WAIT_S` for the console's next command to be on the
    loop's command pipe: a console late by up to about 0.5 s keeps its rate; one that stopped sending
    (dead-man released, device unplugged) sees it expire within 0.5 s of wall time.
    """

    def __init__(self, command_fd: int = -1) -> None:
        self.samples: list[tuple[float, float, float]] = []
        self.lock = threading.Lock()
        self.command_fd = command_fd  # the telemetry side -> loop pipe (operator commands only)
        self.console_waits = 0
        self._origin: tuple[float, float] | None = None  # (driver s, wall s) of the last cycle not ahead

    def __call__(self, driver: Any) -> None:
        cartesian = driver.mode.value == "cartesian"
        v = float(driver.cartesian_controller.rate.trajectory.velocity[2]) if cartesian else 0.0
        now = driver.clock.now()
        with self.lock:
            self.samples.append((now, float(driver.tool_pose.position[2]), v))
        if self._origin is None:
            self._origin = (now, time.monotonic())
        ahead = (now - self._origin[0]) - (time.monotonic() - self._origin[1])
        if ahead > 0:
            time.sleep(ahead)
        elif ahead < 0:  # behind: lag is not banked, or the driver would run ahead of the console later
            self._origin = (now, time.monotonic())
        if cartesian and self.command_fd >= 0:
            rate = driver.cartesian_controller.rate
            if CONSOLE_LEAD_S < now - rate.command_time <= rate.expiry:
                self.console_waits += 1
                select.select([self.command_fd], [], [], CONSOLE_WAIT_S)
                self._origin = None  # the wait is not driver time

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        with self.lock:
            s = np.array(self.samples)
        return s[:, 0], s[:, 1], s[:, 2]


def _rate(t: np.ndarray, z: np.ndarray, t0: float, t1: float) -> float:
    sel = (t >= t0) & (t <= t1)
    return float(np.polyfit(t[sel], z[sel], 1)[0])


def _command_stop(t: np.ndarray, v_cmd: np.ndarray, t_event: float) -> float:
    """Driver seconds from ``t_event`` until the commanded Z rate is zero for good."""
    moving = np.flatnonzero((t >= t_event) & (v_cmd != 0.0))
    return float(t[moving[-1]] + (t[1] - t[0]) - t_event) if len(moving) else 0.0


def _tool_stop(t: np.ndarray, z: np.ndarray, t_event: float) -> float:
    """Driver seconds from ``t_event`` until the tool's Z speed stays below 10 % of the mapped rate (the joint
    loops' lag after the command stopped included)."""
    v = np.gradient(z, t)
    moving = np.flatnonzero((t >= t_event) & (np.abs(v) > 0.1 * EXPECTED_RATE))
    return float(t[moving[-1]] - t_event) if len(moving) else 0.0


async def _driver_time_passes(pilot: Any, driver: Any, seconds: float, feed: Any = None) -> None:
    end = driver.clock.now() + seconds
    deadline = time.monotonic() + 300.0 + 60.0 * seconds
    while driver.clock.now() < end:
        assert time.monotonic() < deadline, "the station stopped advancing"
        if feed is not None:
            feed()
        await pilot.pause(0.02)


def _console_state(app: Any, driver: Any) -> str:
    """What the console and the driver were doing: for a failure's message."""
    screen = app.screen
    flags = {name: getattr(screen, name, None) for name in ("link_state", "link_frozen", "operator_frozen")}
    events = getattr(_event_log(screen), "lines", [])
    frozen = driver.cartesian_controller.rate.frozen.tolist()
    return (
        f"console {flags}, driver mode {driver.mode.value}, driver's rate frozen per DOF {frozen}; "
        f"console events (newest first): {' | '.join(list(events)[:12])}"
    )


def _event_log(screen: Any) -> Any:
    from console.widgets.panels import EventLog

    with contextlib.suppress(Exception):
        return screen.query_one(EventLog)
    return None


class ConsoleStarved(Exception):
    """The console froze the arm on a stale link during an attempt (a starved emulated VM): the attempt is void."""


def _console_froze(driver: Any) -> bool:
    """Whether the driver (of this attempt's station) took the console's freeze for a lost link: its freeze on
    stale telemetry."""
    return any(
        e.kind == "command_accepted" and e.info.get("command") == "freeze" and "link lost" in str(e.info.get("reason"))
        for e in list(driver.events)
    )


async def _console_rate_arrives(pilot: Any, app: Any, driver: Any, rec: Recorder, since: float, feed: Any) -> None:
    """Until the driver moves on the console's rate again after driver time ``since``.

    With no rate live the station does not wait for the console (it runs at wall time), and the emulated VM
    on a loaded host has starved the console for longer than the 1.5 s of driver time the test then lets pass
    (the re-pressed dead-man's first rate came after it, once); or past its stale timeout (0.5 s), and the
    console froze the arm, as it must, and sends no rate until an operator's release: ConsoleStarved."""
    deadline = time.monotonic() + 300.0
    while True:
        t, _, v = rec.arrays()
        if np.any((t > since) & (v != 0.0)):
            return
        if getattr(app.screen, "link_frozen", False):
            raise ConsoleStarved(_console_state(app, driver))
        assert time.monotonic() < deadline, (
            f"the console sent no rate after the dead-man was pressed again: {_console_state(app, driver)}"
        )
        feed()
        await pilot.pause(0.02)


ATTEMPTS = 3
"""Attempts of the whole sequence per device. One is void when the console froze the arm on a stale link (its
telemetry 0.5 s old: the emulated VM on a loaded host starved it; seen on CI's host and here with 42 % of the
CPUs taken by the hypervisor); the freeze itself has its own tests (tests/console). Every void attempt is printed."""


@pytest.mark.parametrize("kind", ["spacemouse", "gamepad"])
async def test_hand_controller_moves_z_at_the_mapped_rate_and_deadman_and_unplug_stop_it(kind: str) -> None:
    evdev = _uinput_or_skip()
    for attempt in range(1, ATTEMPTS + 1):
        try:
            await _attempt(evdev, kind)
            return
        except ConsoleStarved as starved:
            print(f"{kind}: attempt {attempt} of {ATTEMPTS} void, the console froze the arm on a stale link: {starved}")
    pytest.fail(f"{kind}: the console froze the arm on a stale link in each of {ATTEMPTS} attempts")


async def _attempt(evdev: Any, kind: str) -> None:
    """The whole sequence on a new station, device and console; ConsoleStarved if the console froze on its link."""
    from tests.station_fixture import free_port, put_until

    cfg = load_config()
    # Not under tmp_path: in the VM that is a 9p share, where a unix socket cannot be created.
    run_dir = Path(tempfile.mkdtemp(prefix="titan-hand-", dir="/dev/shm" if os.path.isdir("/dev/shm") else None))
    sock = run_dir / "titan-arm0.sock"
    station = Station.create(
        cfg, in_process_sim=True, lockstep=True, listen=[f"tcp/127.0.0.1:{free_port()}"], control_socket=str(sock)
    )
    rec = Recorder(station.service.command_fd)  # only waited on, never read
    stop = threading.Event()
    thread = threading.Thread(target=station.run, args=(None, stop, rec), daemon=True)
    thread.start()
    d = station.driver
    ui, spec = _device(evdev, kind)
    try:
        deadline = time.monotonic() + 600  # the software-emulated VM starts a station in minutes
        while d.mode.value != "hold":
            assert time.monotonic() < deadline, "the driver never came up"
            time.sleep(0.05)
        put_until(sock, ModeCommand("cartesian"), lambda: d.mode.value == "cartesian", 600, "cartesian mode")
        messages: list[str] = []
        hand = HandController(spec["spec"])
        assert hand.device is not None, f"the console did not find the {kind}"
        app = make_app(ConsoleSettings(arm="arm0"), control_client_factory("arm0", str(sock)), hand=hand)
        ev_type, axis, full = spec["axis"]

        def deflect() -> None:
            ui.write(ev_type, axis, full)
            ui.syn()

        async with app.run_test(size=(100, 40)) as pilot:
            deadline = time.monotonic() + 600
            while getattr(app.screen, "link_state", None) != "OK":
                assert time.monotonic() < deadline, "the console never saw live telemetry"
                await pilot.pause(0.05)
            orig = hand.on_change  # the main screen's handler (event log, notification)
            hand.on_change = lambda k, text: (messages.append(text), orig(k, text))
            # dead-man held, full Z deflection: the tool rises at the mapped rate
            ui.write(evdev.ecodes.EV_KEY, spec["deadman"], 1)
            deflect()
            t_start = d.clock.now()
            await _driver_time_passes(pilot, d, 3.0, deflect)
            t_release = d.clock.now()
            ui.write(evdev.ecodes.EV_KEY, spec["deadman"], 0)  # released, still deflected
            deflect()
            await _driver_time_passes(pilot, d, 1.5, deflect)
            t, z, v = rec.arrays()
            rate = _rate(t, z, t_start + 1.0, t_release)
            stop_deadman, tool_stop_deadman = _command_stop(t, v, t_release), _tool_stop(t, z, t_release)
            z_after_release = z[-1]
            # again, then unplug while moving
            ui.write(evdev.ecodes.EV_KEY, spec["deadman"], 1)
            deflect()
            await _console_rate_arrives(pilot, app, d, rec, d.clock.now(), deflect)
            await _driver_time_passes(pilot, d, 1.5, deflect)
            t_unplug = d.clock.now()
            ui.close()
            await _driver_time_passes(pilot, d, 1.5)
            t, z, v = rec.arrays()
            stop_unplug, tool_stop_unplug = _command_stop(t, v, t_unplug), _tool_stop(t, z, t_unplug)
            moved_again = float(z[-1] - z_after_release)
            log = " | ".join(messages)
            if _console_froze(d):
                raise ConsoleStarved(_console_state(app, d))
        expiry = cfg.control.rate_expiry
        print(
            f"{kind}: Z rate {rate * 1000:.2f} mm/s vs mapped {EXPECTED_RATE * 1000:.2f} mm/s "
            f"({100 * (rate / EXPECTED_RATE - 1):+.1f} %); commanded rate zero after dead-man release "
            f"{stop_deadman:.3f} s, after unplug {stop_unplug:.3f} s (rate expiry {expiry} s, driver time); tool "
            f"below 10 % of the rate after {tool_stop_deadman:.3f} s / {tool_stop_unplug:.3f} s; the station waited "
            f"for the console {rec.console_waits} times; console: {log}"
        )
        assert rate == pytest.approx(EXPECTED_RATE, rel=0.10)
        assert stop_deadman <= expiry
        assert moved_again > 0.005  # the re-pressed dead-man moved it again before the unplug
        assert stop_unplug <= expiry
        assert any("lost" in m for m in messages), messages
    finally:
        stop.set()
        thread.join(timeout=10)
        station.close()
        with contextlib.suppress(Exception):  # already closed by the unplug
            ui.close()
        shutil.rmtree(run_dir, ignore_errors=True)
