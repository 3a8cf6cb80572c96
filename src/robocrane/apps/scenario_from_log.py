"""``robocrane scenario from-log FILE.mcap``: a recorded session as a scenario file.

The session's model, payload, hardware profile, solver, seed and start pose come
from the log's metadata (a hardware session starts where its first pose
estimate was); its timeline from what was recorded: the operator's axes where
they changed, dropouts where the input went stale, joystick button presses, the
panel and script commands, and what was done to the simulated crane. The
expectations describe what happened: the final mode, the final pose (5 mm), no
faults (or a comment naming the ones that latched), the tensions within limits.

A scripted button press lasts :data:`~robocrane.apps.simulate.BUTTON_PRESS_S`, and
the operator's axes are sampled at the cycles they changed, so a converted
session reproduces the recorded one closely but not bit for bit; ``robocrane
replay`` replays the log itself exactly.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from robocrane.apps.log.channels import pose_from_message, xyzrpy
from robocrane.apps.log.reader import read_log
from robocrane.errors import RobocraneError


def _num(x: float) -> str:
    return repr(float(round(x, 9)))


def _arr(v: Any) -> str:
    return "[" + ", ".join(_num(x) for x in v) + "]"


def _shipped(kind: str, name: str, file: str) -> str:
    root = Path(__file__).resolve().parents[3]
    folder = "models" if kind == "model" else "hw"
    if name and (root / folder / f"{name}.toml").exists():
        return name
    return file or name


def scenario_from_log(path: str | Path) -> str:
    """The text of a scenario file reproducing the session log at ``path``."""
    log = read_log(path, topics=("/operator/input", "/operator/command", "/sim/events",
                                 "/controller/status", "/controller/faults",
                                 "/sim/pose_true", "/crane/pose_estimate", "/crane/tensions"))
    s = log.session
    ops = log.messages.get("/operator/input", [])
    if not ops:
        raise RobocraneError(f"{path}: no operator input recorded (/operator/input)")
    dt = float(s.get("dt_s", 0.001))
    poses = log.messages.get("/sim/pose_true") or log.messages.get("/crane/pose_estimate", [])
    if s.get("start_pose") is not None:
        start = xyzrpy(np.asarray(s["start_pose"], dtype=float))
    elif poses:
        start = xyzrpy(pose_from_message(poses[0]["position_m"], poses[0]["quaternion_xyzw"]))
    else:
        start = None
    lines = [f"# Converted from the session log {Path(path).name} by robocrane scenario from-log.",
             f"description = \"session {s.get('kind', '')} of {s.get('started', '')}\"",
             f"model = \"{_shipped('model', s.get('model', ''), s.get('model_file', ''))}\"",
             f"duration_s = {_num(len(ops) * dt)}",
             f"payload_mass_kg = {_num(s.get('payload_mass_kg') or 0.0)}",
             f"payload_com_m = {_arr(s.get('payload_com_m') or (0, 0, 0))}",
             f"seed = {int(s.get('seed') or 0)}"]
    if start is not None:
        lines.append(f"start_xyzrpy = {_arr(start)}")
    hw = _shipped("hw", s.get("hw", ""), s.get("hw_file", ""))
    if hw:
        lines.append(f"hw = \"{hw}\"")
    lines.append(f"solver = \"{s.get('solver') or 'gi'}\"")
    events: list[tuple[float, str]] = []
    prev_axes: list[float] | None = None
    prev_stale = True
    prev_buttons: set[int] = set()
    for m in ops:
        t = float(m["t_s"])
        if m["stale"] and not prev_stale:
            last = m["packet_t_s"] if m["packet_t_s"] is not None else t
            events.append((max(0.0, float(last) + dt), "dropout = true"))
        elif not m["stale"] and (prev_stale or m["axes"] != prev_axes):
            events.append((t, f"input = {_arr(m['axes'])}"))
        if not m["stale"]:
            prev_axes = m["axes"]
        prev_stale = bool(m["stale"])
        pressed = set(m["buttons"])
        for b in sorted(pressed - prev_buttons):
            events.append((t, f"button = {b}"))
        prev_buttons = pressed
    for m in log.messages.get("/operator/command", []):
        name, t = str(m["name"]), float(m["t_s"])
        if m.get("source") == "joystick":
            continue
        events.append((t, f"frame = \"{name[6:]}\"" if name.startswith("frame:")
                       else f"button = \"{name}\""))
    for m in log.messages.get("/sim/events", []):
        kind, v, t = m["kind"], m["value"], float(m["t_s"])
        if kind == "wrench":
            events.append((t, f"wrench = {_arr(v)}"))
        else:
            key = "clear_fault" if kind == "clear-fault" else "fault"
            events.append((t, f"{key} = [\"{v[0]}\", " + ", ".join(str(int(x)) for x in v[1:])
                           + "]"))
    events.sort(key=lambda e: e[0])
    for t, text in events:
        lines += ["", "[[events]]", f"t_s = {_num(t)}", text]
    status = log.messages.get("/controller/status", [])
    faults = sorted({m["fault"] for m in log.messages.get("/controller/faults", [])
                     if m.get("fault")})
    lines += ["", "[expect]"]
    if faults:
        lines.append("# the session latched: " + "; ".join(faults))
    else:
        lines.append("no_faults = true")
    tens = log.messages.get("/crane/tensions", [])
    if tens and tens[0].get("true_n") is not None:
        arr = np.array([m["true_n"] for m in tens], dtype=float)
        geo = log.record("geometry") or {}
        if geo and float(arr.min()) >= geo.get("t_min_n", -math.inf) \
                and float(arr.max()) <= geo.get("t_max_n", math.inf):
            lines.append("tensions_within_limits = true")
    if status:
        lines.append(f"final_mode = \"{status[-1]['mode']}\"")
    if poses:
        end = xyzrpy(pose_from_message(poses[-1]["position_m"], poses[-1]["quaternion_xyzw"]))
        lines += ["", "[expect.final_pose]", f"xyzrpy = {_arr(end)}", "tol_m = 0.005",
                  "tol_rad = 0.01"]
    return "\n".join(lines) + "\n"


__all__ = ["scenario_from_log"]
