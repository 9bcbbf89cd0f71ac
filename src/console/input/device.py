"""evdev hand controllers: find one (``auto``, a path, or a name), read it without blocking, follow hot-plug.

``evdev`` (PyPI, Linux only) is imported when a device is first wanted, so the console runs without it.
"""

from __future__ import annotations

import contextlib
import os
import stat
import time
from collections.abc import Callable, Sequence
from typing import Any

from console.input.mapping import PROFILES, HandState, InputMapping
from titan_driver.errors import ConfigError

RESCAN_PERIOD = 1.0
"""Seconds between looks for a (re)appearing device."""


def _evdev() -> Any:
    try:
        import evdev
    except ImportError as exc:  # not Linux, or not installed
        raise ConfigError(f"hand controllers need the 'evdev' package (Linux only): {exc}") from exc
    return evdev


def _capability_names(evdev: Any, device: Any) -> set[str]:
    names: set[str] = set()
    for ev_type, codes in device.capabilities().items():
        for code in codes:
            code = code[0] if isinstance(code, tuple) else code
            table = {evdev.ecodes.EV_REL: evdev.ecodes.REL, evdev.ecodes.EV_ABS: evdev.ecodes.ABS}.get(ev_type)
            if table is None and ev_type == evdev.ecodes.EV_KEY:
                table = evdev.ecodes.BTN | evdev.ecodes.KEY  # type: ignore[operator]
            if table is None:
                continue
            name = table.get(code)
            if isinstance(name, list | tuple):
                names.update(name)
            elif name:
                names.add(name)
    return names


def profile_for(evdev: Any, device: Any, profiles: Sequence[InputMapping]) -> InputMapping | None:
    """The first profile whose axes and dead-man the device has (a name match first)."""
    caps = _capability_names(evdev, device)

    def fits(p: InputMapping) -> bool:
        return p.codes <= caps and (p.deadman is None or p.deadman in caps)

    by_name = [p for p in profiles if any(m.lower() in device.name.lower() for m in p.match) and fits(p)]
    return (by_name or [p for p in profiles if fits(p)] or [None])[0]


def open_input(spec: str, profiles: Sequence[InputMapping] = PROFILES) -> tuple[Any, InputMapping] | None:
    """``auto``: the first matching device (None if there is none yet); a path: that device (ConfigError if it
    is not an input device or matches no profile); otherwise a device name (substring, case-insensitive)."""
    evdev = _evdev()
    if spec.startswith("/"):
        try:
            mode = os.stat(spec).st_mode
        except OSError as exc:
            raise ConfigError(f"--input {spec}: {exc.strerror}") from exc
        if not stat.S_ISCHR(mode):
            raise ConfigError(f"--input {spec}: not an input device (not a character device under /dev/input)")
        try:
            device = evdev.InputDevice(spec)
        except OSError as exc:
            raise ConfigError(f"--input {spec}: not an input device ({exc.strerror or exc})") from exc
        profile = profile_for(evdev, device, profiles)
        if profile is None:
            device.close()
            raise ConfigError(f"--input {spec} ({device.name}): has none of the axes and buttons of a known profile")
        return device, profile
    for path in sorted(evdev.list_devices()):
        try:
            device = evdev.InputDevice(path)
        except OSError:
            continue
        if spec != "auto" and spec.lower() not in device.name.lower():
            device.close()
            continue
        profile = profile_for(evdev, device, profiles)
        if profile is not None:
            return device, profile
        device.close()
    return None


class HandController:
    """One hand controller and its state; ``poll()`` often (non-blocking), then ``state.command(speed)``.

    ``on_change(kind, text)`` gets "input_found" / "input_lost" with a message for the operator.
    """

    def __init__(
        self,
        spec: str,
        profiles: Sequence[InputMapping] = PROFILES,
        on_change: Callable[[str, str], None] | None = None,
    ) -> None:
        self.spec = spec
        self.profiles = profiles
        self.on_change = on_change or (lambda kind, text: None)
        self.device: Any = None
        self.state: HandState | None = None
        self._next_scan = 0.0
        self._evdev = _evdev()
        self._try_open(first=True)

    @property
    def description(self) -> str:
        if self.device is None:
            return f"no hand controller ({self.spec}): waiting for one"
        assert self.state is not None
        return f"{self.device.name} ({self.device.path}, {self.state.mapping.name})"

    def _try_open(self, first: bool = False) -> None:
        found = open_input(self.spec, self.profiles) if (first or not self.spec.startswith("/")) else None
        if found is None and not first and self.spec.startswith("/") and os.path.exists(self.spec):
            try:
                found = open_input(self.spec, self.profiles)
            except ConfigError:
                found = None
        if found is not None:
            self.device, mapping = found
            self.state = HandState(mapping)
            self.on_change("input_found", f"hand controller: {self.description}")

    def _lost(self, why: str) -> None:
        name = self.device.name if self.device is not None else self.spec
        with contextlib.suppress(Exception):  # the device is gone; closing may fail any way
            self.device.close()
        self.device = None
        if self.state is not None:
            self.state.reset()
        self.on_change("input_lost", f"hand controller {name} lost ({why}): rates zero")

    def poll(self) -> None:
        """Apply every pending event; follow unplug and re-plug."""
        if self.device is None:
            now = time.monotonic()
            if now >= self._next_scan:
                self._next_scan = now + RESCAN_PERIOD
                self._try_open()
            return
        ec = self._evdev.ecodes
        assert self.state is not None
        try:
            while True:
                event = self.device.read_one()
                if event is None:
                    return
                if event.type in (ec.EV_REL, ec.EV_ABS):
                    table = ec.REL if event.type == ec.EV_REL else ec.ABS
                    name = table.get(event.code)
                    for n in name if isinstance(name, list | tuple) else [name]:
                        self.state.on_axis(n, event.value)
                elif event.type == ec.EV_KEY:
                    name = ec.BTN.get(event.code) or ec.KEY.get(event.code)
                    for n in name if isinstance(name, list | tuple) else [name]:
                        self.state.on_button(n, event.value != 0)
        except OSError as exc:  # ENODEV: unplugged
            self._lost(exc.strerror or str(exc))

    def close(self) -> None:
        if self.device is not None:
            self.device.close()
            self.device = None
