"""Telemetry panels. Each is a Static fed with the latest payload dicts by the screen (UI thread)."""

from __future__ import annotations

import collections
import math
from typing import Any

from rich.text import Text
from textual.widgets import Static

from console.display import Units, fill_bar, limit_bar, num, sparkline

SHORT_JOINTS = ("waist", "shoulder", "elbow", "w.pitch", "w.yaw", "w.rot")
DOF_LABELS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
#: (status key, label) of the frames the driver's receive checks rejected.
REJECT_LABELS = (("crc", "crc"), ("counter", "ctr"), ("implausible", "impl"), ("suspicious", "susp"))

Payloads = dict[str, dict[str, Any]]


class Panel(Static):
    """A titled panel that redraws from payloads."""

    TITLE = ""

    def on_mount(self) -> None:
        self.border_title = self.TITLE

    def show(self, data: Payloads, units: Units) -> None:
        self.update(self.render_text(data, units))

    def render_text(self, data: Payloads, units: Units) -> Text:
        raise NotImplementedError


class JointsPanel(Panel):
    TITLE = "Joints  deg  limits  deg/s"

    def render_text(self, data: Payloads, units: Units) -> Text:
        j = data.get("joints")
        limits = data.get("status", {}).get("joint_limits", {})
        lower, upper = limits.get("lower") or [None] * 6, limits.get("upper") or [None] * 6
        text = Text()
        for i, name in enumerate(SHORT_JOINTS):
            if j is None:
                text.append(f"{name:<8} waiting\n", style="dim")
                continue
            pos, vel = j["position"][i], j["velocity"][i]
            deg = None if pos is None else math.degrees(pos)
            bar = limit_bar(pos, lower[i], upper[i], 12)
            near = pos is not None and lower[i] is not None and upper[i] is not None
            near = near and min(pos - lower[i], upper[i] - pos) < 0.05 * (upper[i] - lower[i])
            text.append(f"{name:<8}{num(deg, '{:7.1f}')} ")
            text.append(bar, style="bold red" if near else "cyan")
            text.append(f" {num(None if vel is None else math.degrees(vel), '{:6.1f}', 6)}\n")
        text.rstrip()
        return text


class WrenchPanel(Panel):
    """FMA values against thresholds per DOF, and a sparkline of recent |F|."""

    TITLE = "Wrench vs FMA threshold"

    def on_mount(self) -> None:
        super().on_mount()
        self.history: collections.deque[float] = collections.deque(maxlen=64)

    def record(self, data: Payloads) -> None:
        w = data.get("wrench")
        if w:
            f = w["wrench"]["force"]
            if None not in (f["x"], f["y"], f["z"]):
                self.history.append(math.sqrt(f["x"] ** 2 + f["y"] ** 2 + f["z"] ** 2))

    def render_text(self, data: Payloads, units: Units) -> Text:
        fma = data.get("fma")
        text = Text()
        for i, label in enumerate(DOF_LABELS):
            if fma is None:
                text.append(f"{label} waiting\n", style="dim")
                continue
            d = fma["dofs"][i]
            value = None if d["value"] is None else units.dof(i, d["value"])
            thr = None if d["threshold"] is None else units.dof(i, d["threshold"])
            unit = units.dof_unit(i)
            style = (
                "bold white on red"
                if d["tripped"]
                else ("yellow" if value and thr and abs(value) > 0.8 * thr else "green")
            )
            text.append(f"{label}{num(value, '{:8.1f}', 8)} ")
            text.append(fill_bar(value, thr, 10), style=style)
            text.append(f" {num(thr, '{:6.1f}', 6)} {unit}\n")
        unit = units.force_unit
        hist = [units.force(v) for v in self.history]
        peak = f"{max(hist):.1f}" if hist else "-"
        text.append(f"|F| {sparkline(hist, 22)} max {peak} {unit}", style="magenta")
        return text


class PosePanel(Panel):
    TITLE = "Tool pose (base)"

    def render_text(self, data: Payloads, units: Units) -> Text:
        p = data.get("pose")
        if p is None:
            return Text("waiting for pose", style="dim")
        pos, rpy = p["pose"]["position"], p["rpy"]
        u = units.length_unit
        fmt = "{:7.2f}" if units.imperial else "{:7.3f}"
        line1 = " ".join(f"{k} {num(None if pos[k] is None else units.length(pos[k]), fmt)}" for k in "xyz")
        ang = [None if rpy[k] is None else math.degrees(rpy[k]) for k in ("roll", "pitch", "yaw")]
        line2 = " ".join(f"{k} {num(a, '{:7.1f}')}" for k, a in zip("rpy", ang, strict=True))
        return Text(f"{line1} {u}\n{line2} deg")


class JogPanel(Panel):
    """The hand controller's state: space, speed, last rate sent."""

    TITLE = "Hand controller"

    def render_jog(self, joint_mode: bool, speed: float, last: str, enabled: bool) -> None:
        text = Text()
        text.append("JOINT" if joint_mode else "CARTESIAN", style="bold")
        text.append(f"  speed {speed * 100:3.0f}%")
        if enabled:
            text.append("\n" + (last or "idle"))
        else:
            text.append("\nJOG DISABLED: frozen or no link", style="bold red")
        self.update(text)


class StatusPanel(Panel):
    TITLE = "Driver status"

    def render_text(self, data: Payloads, units: Units) -> Text:
        s = data.get("status")
        if s is None:
            return Text("waiting for status", style="dim")
        text = Text()
        replay = s.get("replay")
        if replay:
            paused = "  PAUSED" if replay.get("paused") else ""
            text.append(
                f"REPLAY {replay.get('file', '?')}  {num(replay.get('time_s'), '{:.1f}', 1)} / "
                f"{num(replay.get('duration_s'), '{:.1f}', 1)} s  x{replay.get('speed', 1.0):g}{paused}\n",
                style="bold magenta",
            )
        text.append(f"mode {s['mode']}  ")
        text.append("FROZEN" if s["frozen"] else "active", style="bold red" if s["frozen"] else "bold green")
        text.append(f"  jr3 {s['jr3']}\n")
        # "1:oper 2:oper 3:oper jr3:oper": three servo nodes and the JR3 fit the panel's 40 columns
        nodes = " ".join(f"{n.removeprefix('sp')}:{st[:4]}" for n, st in s["nodes"].items())
        text.append(f"nodes {nodes}\n")
        loop = s["loop"]
        worst = loop["worst_cycle_s"]
        text.append(
            f"loop {num(loop['rate_hz'], '{:5.0f}', 5)} Hz  miss {loop['deadline_misses']}  "
            f"worst {num(None if worst is None else worst * 1e3, '{:5.2f}', 5)} ms\n"
        )
        bus = s["bus_load"]
        faults = ", ".join(s["faults"]) or "none"
        text.append(f"bus {num(None if bus is None else bus * 100, '{:4.0f}', 4)}%  faults: ")
        text.append(faults, style="bold red" if s["faults"] else "")
        rejected = s.get("rejected")
        if rejected is not None:
            counts = "  ".join(f"{label} {rejected.get(key, 0)}" for key, label in REJECT_LABELS)
            text.append(f"\nrejected {counts}", style="yellow" if any(rejected.values()) else "")
        return text


class EventLog(Static):
    """Newest event first."""

    def on_mount(self) -> None:
        self.border_title = "Events"
        self.lines: collections.deque[str] = collections.deque(maxlen=50)
        self.update(Text("no events yet", style="dim"))

    def add(self, line: str) -> None:
        self.lines.appendleft(line)
        self.update(Text("\n".join(self.lines)))


def format_event(event: dict[str, Any]) -> str:
    """``hh:mm:ss.s kind key=value ...`` in UTC (so snapshots do not depend on the time zone)."""
    stamp = event.get("stamp", {})
    t = stamp.get("sec", 0) + stamp.get("nanosec", 0) * 1e-9
    hms = f"{int(t // 3600 % 24):02d}:{int(t // 60 % 60):02d}:{t % 60:04.1f}"
    rest = " ".join(f"{k}={v}" for k, v in event.items() if k not in ("stamp", "kind"))
    return f"{hms} {event.get('kind', '?')} {rest}".rstrip()
