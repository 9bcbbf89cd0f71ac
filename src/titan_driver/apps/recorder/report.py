"""``titan report``: what happened in a recording, in numbers and in PNGs.

Summary: duration, modes (with their times), FMA trips (time, DOF, value, threshold), faults, deadline
misses, peak forces and moments per axis. Plots: force/moment per axis with the FMA thresholds and each
trip, tool pose, joints against their limits, loop timing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from titan_driver.apps.recorder.plots import Axes, figure
from titan_driver.apps.recorder.reading import Recording

AXES = ("x", "y", "z")
DOFS = ("x", "y", "z", "roll", "pitch", "yaw")
FAULT_EVENTS = ("heartbeat_lost", "servo_fault", "emcy", "jr3_stale", "jr3_saturated", "node_boot", "loop_stalled")


def _t(stamp: dict[str, Any] | None) -> float | None:
    if not isinstance(stamp, dict):
        return None
    return stamp.get("sec", 0) + stamp.get("nanosec", 0) * 1e-9


@dataclass
class Report:
    file: str
    complete: bool
    duration_s: float
    messages: dict[str, int]
    modes: list[dict[str, Any]] = field(default_factory=list)
    fma_trips: list[dict[str, Any]] = field(default_factory=list)
    faults: list[dict[str, Any]] = field(default_factory=list)
    deadline_misses: int | None = None
    worst_cycle_s: float | None = None
    peak_force_n: dict[str, float | None] = field(default_factory=dict)
    peak_moment_nm: dict[str, float | None] = field(default_factory=dict)
    incidents: list[dict[str, Any]] = field(default_factory=list)
    warning: str = ""

    def as_json(self) -> dict[str, Any]:
        return dict(self.__dict__)

    def text(self) -> str:
        lines = [f"{self.file}: {self.duration_s:.3f} s{'' if self.complete else ' (truncated, recovered)'}"]
        lines.append("messages: " + ", ".join(f"{k.rsplit('/', 1)[-1]} {v}" for k, v in self.messages.items()))
        lines.append("modes: " + (", ".join(f"{m['mode']} at {m['t_s']:.3f} s" for m in self.modes) or "none seen"))
        lines.append(f"FMA trips: {len(self.fma_trips)}")
        for trip in self.fma_trips:
            lines.append(
                f"  {trip['t_s']:.3f} s  {trip['dof']}  value {trip['value']:.2f}  threshold {trip['threshold']:.2f}"
                f"  ({trip['unit']}, action {trip.get('action', '?')})"
            )
        lines.append(f"faults: {len(self.faults)}")
        for f in self.faults:
            lines.append(f"  {f['t_s']:.3f} s  {f['kind']}  {f.get('reason', '')}".rstrip())
        worst = "-" if self.worst_cycle_s is None else f"{self.worst_cycle_s * 1e3:.2f} ms"
        lines.append(f"deadline misses: {self.deadline_misses if self.deadline_misses is not None else '-'}"
                     f"  worst cycle {worst}")  # fmt: skip
        lines.append("peak |force| (N): " + "  ".join(f"{a} {_f(v)}" for a, v in self.peak_force_n.items()))
        lines.append("peak |moment| (N m): " + "  ".join(f"{a} {_f(v)}" for a, v in self.peak_moment_nm.items()))
        if self.incidents:
            lines.append("incidents: " + ", ".join(i.get("file", "?") for i in self.incidents))
        return "\n".join(lines)


def _f(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


class Series:
    """Telemetry of a recording as arrays against time from the start (s), by the driver's stamps."""

    def __init__(self, rec: Recording) -> None:
        self.rec = rec
        self.t0 = rec.start_ns * 1e-9
        stamps = [m.publish_ns for m in rec.messages if m.topic in ("joints", "wrench", "status")]
        if stamps:
            self.t0 = min(stamps) * 1e-9

    def rel(self, ns: int) -> float:
        return ns * 1e-9 - self.t0

    def topic(self, name: str) -> tuple[np.ndarray, list[dict[str, Any]]]:
        msgs = self.rec.of(name)
        return np.array([self.rel(m.publish_ns) for m in msgs]), [m.payload() for m in msgs]


def _num(v: Any) -> float:
    return float("nan") if v is None else float(v)


def build_report(rec: Recording) -> Report:
    s = Series(rec)
    out = Report(rec.path.name, rec.complete, rec.duration, {k: v for k, v in rec.topics.items()}, warning=rec.warning)
    t_status, status = s.topic("status")
    last_mode = None
    for t, st in zip(t_status, status, strict=True):
        if st.get("mode") != last_mode:
            last_mode = st.get("mode")
            out.modes.append({"mode": last_mode, "t_s": round(float(t), 3)})
    changes = [(round(s.rel(m.publish_ns), 3), m.payload()) for m in rec.of("events")]
    changes = [(t, ev) for t, ev in changes if ev.get("kind") == "mode"]
    if changes:  # exact, where status (5-10 Hz) may miss a short mode such as a fault that recovered
        first = changes[0][1].get("old")
        out.modes = ([{"mode": first, "t_s": 0.0}] if first else []) + [
            {"mode": ev.get("new"), "t_s": t, "reason": ev.get("reason", "")} for t, ev in changes
        ]
    misses = [st.get("loop", {}).get("deadline_misses") for st in status]
    misses = [m for m in misses if m is not None]
    if misses:
        out.deadline_misses = int(max(misses) - min(misses)) if len(misses) > 1 else int(misses[0])
    worst = [st.get("loop", {}).get("worst_cycle_s") for st in status]
    worst = [w for w in worst if w is not None]
    out.worst_cycle_s = max(worst) if worst else None
    mode = None
    for m in rec.of("events"):
        ev = m.payload()
        t = round(s.rel(m.publish_ns), 3)
        kind = ev.get("kind")
        if kind == "mode":
            mode = ev.get("new")
        if kind == "node_boot" and mode in (None, "starting"):
            continue  # the start-up boot-up is not a fault
        if kind == "fma_trip":
            dof = str(ev.get("dof", "?"))
            out.fma_trips.append({
                "t_s": t, "dof": dof, "value": _num(ev.get("value")), "threshold": _num(ev.get("threshold")),
                "unit": "N" if dof.lower() in AXES else "N m", "action": ev.get("action"),
            })  # fmt: skip
        elif (kind == "mode" and ev.get("new") == "fault") or kind in FAULT_EVENTS:
            out.faults.append({"t_s": t, "kind": kind, "reason": str(ev.get("reason", ev.get("node", "")))})
        elif kind == "incident":
            out.incidents.append({"t_s": t, "file": ev.get("file"), "cause": ev.get("cause")})
    _, wrench = s.topic("wrench")
    for key, part, target in (("force", "force", out.peak_force_n), ("torque", "torque", out.peak_moment_nm)):
        for axis in AXES:
            vals = [abs(_num(w["wrench"][part][axis])) for w in wrench]
            vals = [v for v in vals if np.isfinite(v)]
            target[axis if key == "force" else {"x": "roll", "y": "pitch", "z": "yaw"}[axis]] = (
                round(max(vals), 4) if vals else None
            )
    return out


def plot_report(rec: Recording, report: Report, folder: Path) -> list[Path]:
    s = Series(rec)
    written: list[Path] = []
    marks = [(trip["t_s"], f"trip {trip['dof']}") for trip in report.fma_trips]
    marks += [(f["t_s"], f["kind"]) for f in report.faults]
    t_w, wrench = s.topic("wrench")
    t_f, fma = s.topic("fma")
    if len(t_w):
        panels = []
        for i, dof in enumerate(DOFS):
            part, axis = ("force", dof) if i < 3 else ("torque", AXES[i - 3])
            y = np.array([_num(w["wrench"][part][axis]) for w in wrench])
            panel = Axes(f"{dof} ({'N' if i < 3 else 'N m'})", [(t_w, y, f"{part} {axis}")], marks=marks)
            if fma:
                thr = np.array([_num(f["dofs"][i]["threshold"]) for f in fma])
                if np.any(thr > 0):  # the FMA judges its own value (task frame), drawn with its threshold
                    value = np.array([_num(f["dofs"][i]["value"]) for f in fma])
                    panel.curves += [(t_f, value, "FMA value"), (t_f, thr, "FMA threshold"), (t_f, -thr, "")]
            panels.append(panel)
        written.append(
            figure(folder / "wrench.png", panels, f"{rec.path.name}: force and moment (tool frame)", columns=2)
        )
    t_p, pose = s.topic("pose")
    if len(t_p):
        pos = [Axes(f"{a} (m)", [(t_p, np.array([_num(p["pose"]["position"][a]) for p in pose]), a)]) for a in AXES]
        rpy = [
            Axes(f"{a} (rad)", [(t_p, np.array([_num(p["rpy"][a]) for p in pose]), a)])
            for a in ("roll", "pitch", "yaw")
        ]
        written.append(figure(folder / "pose.png", pos + rpy, f"{rec.path.name}: tool pose (base frame)", columns=2))
    t_j, joints = s.topic("joints")
    _, status = s.topic("status")
    if len(t_j):
        names = joints[0].get("name") or [f"joint {i + 1}" for i in range(len(joints[0]["position"]))]
        limits = next((st.get("joint_limits") for st in status if st.get("joint_limits")), None)
        panels = []
        for i, name in enumerate(names):
            y = np.array([_num(j["position"][i]) for j in joints])
            panel = Axes(f"{name} (rad)", [(t_j, y, name)], marks=marks)
            if limits:
                panel.hlines = [(_num(limits["lower"][i]), "limit"), (_num(limits["upper"][i]), "")]
            panels.append(panel)
        written.append(figure(folder / "joints.png", panels, f"{rec.path.name}: joint angles and limits", columns=2))
    t_s, status = s.topic("status")
    if len(t_s):
        miss = np.array([_num(st.get("loop", {}).get("deadline_misses")) for st in status])
        worst = np.array([_num(st.get("loop", {}).get("worst_cycle_s")) * 1e3 for st in status])
        rate = np.array([_num(st.get("loop", {}).get("rate_hz")) for st in status])
        panels = [
            Axes("rate (Hz)", [(t_s, rate, "loop rate")]),
            Axes("misses", [(t_s, miss, "deadline misses (cumulative)")]),
            Axes("worst (ms)", [(t_s, worst, "worst cycle so far")]),
        ]
        written.append(figure(folder / "loop.png", panels, f"{rec.path.name}: loop timing"))
    return written
