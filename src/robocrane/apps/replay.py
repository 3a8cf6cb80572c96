"""``robocrane replay FILE.mcap``: a recorded session against the current controller.

The recorded operator input (each cycle's reading: axes, buttons, stale flag and
packet age), the commands (at the cycle they were applied) and, for simulated
sessions, what was done to the simulated crane (faults, wrenches) are played
into the controller of today's code on the simulated crane, built from the log's
metadata: the same model, payload, hardware profile, solver, seed, start pose and
controller settings (``overrides`` change settings: ``{"force_setpoint_n": 250}``).
The replay is compared with the recording cycle by cycle — the pose estimate and
(simulated sessions) the true pose, the cable-length set-points and measured
lengths, the tensions (true in simulation, else the model's) — and the largest
differences are reported with where they first exceeded the tolerances.

A servo session recorded on hardware replays on the simulated crane from the
first recorded pose estimate; its differences measure the simulator as much as
the controller, so give it tolerances to match.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robocrane.apps.log.channels import as_logged, pose_from_message
from robocrane.apps.log.reader import SessionLog, read_log
from robocrane.errors import RobocraneError


@dataclass(frozen=True)
class Tolerances:
    """Largest differences a replay may show [m, rad, m, N]."""

    pose_m: float = 1e-6
    rotation_rad: float = 1e-6
    length_m: float = 1e-6
    tension_n: float = 1e-2


class ReplayOperatorInput:
    """Plays the recorded operator readings, one per cycle, on the replay's clock."""

    def __init__(self, script: ReplayScript, clock: Any) -> None:
        self.s = script
        self.clock = clock
        self._key: tuple[int, float] | None = None
        self._last: Any = None

    def read(self) -> Any:
        from robocrane.devices.interfaces import OperatorInput

        now = self.clock.now()
        k = min(max(round(now / self.s.dt_s), 0), len(self.s.axes) - 1)
        age = self.s.age_s[k]
        key = (k, age)
        if key != self._key or self._last is None:
            self._key = key
            t_s = -math.inf if not math.isfinite(age) else now - age
            mask = int(self.s.buttons[k])
            buttons = frozenset(i + 1 for i in range(52) if mask >> i & 1)
            self._last = OperatorInput(t_s, self.s.axes[k], buttons, bool(self.s.stale[k]))
        return self._last


@dataclass
class ReplayScript:
    """What a replay plays: per-cycle operator readings, commands and sim events."""

    dt_s: float
    axes: np.ndarray
    buttons: np.ndarray
    stale: np.ndarray
    age_s: np.ndarray
    commands: dict[int, list[str]] = field(default_factory=dict)
    sim_events: dict[int, list[tuple[str, Any]]] = field(default_factory=dict)

    def operator(self, clock: Any) -> ReplayOperatorInput:
        return ReplayOperatorInput(self, clock)

    def before_step(self, k: int, ctl: Any, sim: Any, rec: Any) -> None:
        """Apply what the recording applied before cycle ``k``'s step."""
        from robocrane.apps.simulate import _apply

        for kind, value in self.sim_events.get(k, ()):
            _apply((0.0, kind, np.asarray(value, dtype=float) if kind == "wrench" else value),
                   ctl, sim, rec)
        for name in self.commands.get(k, ()):
            ok = ctl.command(name)
            if rec is not None:
                rec.command(name, ok, "replay")

    @classmethod
    def from_log(cls, log: SessionLog) -> ReplayScript:
        ops = log.messages.get("/operator/input", [])
        if not ops:
            raise RobocraneError(f"{log.path}: no operator input recorded (/operator/input)")
        dt = float(log.session.get("dt_s", 0.001))
        axes = np.array([m["axes"] for m in ops], dtype=np.float64)
        buttons = np.array([sum(1 << (b - 1) for b in m["buttons"]) for m in ops], np.int64)
        stale = np.array([bool(m["stale"]) for m in ops])
        age = np.array([(m["t_s"] - m["packet_t_s"]) if m["packet_t_s"] is not None
                        else math.inf for m in ops])
        commands: dict[int, list[str]] = {}
        for m in log.messages.get("/operator/command", []):
            commands.setdefault(int(m["cycle"]), []).append(str(m["name"]))
        events: dict[int, list[tuple[str, Any]]] = {}
        for m in log.messages.get("/sim/events", []):
            events.setdefault(int(m["cycle"]), []).append((str(m["kind"]), m["value"]))
        return cls(dt, axes, buttons, stale, age, commands, events)


@dataclass
class ReplayReport:
    """The largest differences between a replay and its recording."""

    file: str
    cycles: int
    max_diff: dict[str, float]
    tolerance: dict[str, float]
    first_exceeded_s: dict[str, float | None]
    settings_changed: dict[str, Any]

    @property
    def passed(self) -> bool:
        return all(self.max_diff[k] <= self.tolerance[k] for k in self.max_diff)

    def as_dict(self) -> dict[str, Any]:
        return {"file": self.file, "cycles": self.cycles, "passed": self.passed,
                "max_diff": self.max_diff, "tolerance": self.tolerance,
                "first_exceeded_s": self.first_exceeded_s,
                "settings_changed": self.settings_changed}


def _recorded_file(log: SessionLog, tmp: Path, file_key: str, record: str,
                   default_name: str) -> str | None:
    """The file a session ran with: the recorded path if it is still there, else the TOML
    the log's metadata keeps, written into ``tmp`` (None: neither)."""
    f = log.session.get(file_key) or ""
    if f and Path(f).exists():
        return str(f)
    rec = log.record(record) or {}
    if rec.get("toml"):
        p = tmp / f"{rec.get('name', default_name)}.toml"
        p.write_text(rec["toml"], encoding="utf-8")
        return str(p)
    return None


def _model_path(log: SessionLog, tmp: Path) -> str:
    return (_recorded_file(log, tmp, "model_file", "model", "model")
            or str(log.session.get("model", "nist-large")))


def _hw_path(log: SessionLog, tmp: Path) -> str | None:
    return _recorded_file(log, tmp, "hw_file", "hardware_profile", "hw") \
        or log.session.get("hw") or None


def replay(path: str | Path, *, overrides: dict[str, Any] | None = None,
           tolerances: Tolerances = Tolerances(), record: str | Path | None = None,
           record_force: bool = False) -> tuple[ReplayReport, Any]:
    """Replay a session log (see the module docstring); returns ``(report, trace)``.

    Raises:
        RobocraneError: the log lacks what a replay needs, or an override is unknown.
    """
    from robocrane.apps.log.meta import settings_from_dict
    from robocrane.apps.simulate import simulate
    from robocrane.model import load_crane

    log = read_log(path, topics=("/operator/input", "/operator/command", "/sim/events",
                                 "/crane/pose_estimate", "/sim/pose_true", "/crane/lengths",
                                 "/crane/tensions", "/controller/status"))
    s = log.session
    script = ReplayScript.from_log(log)
    n = len(script.axes)
    settings_data = log.record("settings")
    if settings_data is None:
        raise RobocraneError(f"{path}: the log has no controller settings (metadata 'settings')")
    settings = settings_from_dict(settings_data, overrides)
    est = log.messages.get("/crane/pose_estimate", [])
    start = s.get("start_pose")
    if start is None and s.get("kind") not in ("simulate", "replay", "demo") and est:
        start = pose_from_message(est[0]["position_m"], est[0]["quaternion_xyzw"]).tolist()
    with tempfile.TemporaryDirectory(prefix="robocrane-replay-") as td:
        tmp = Path(td)
        crane = load_crane(_model_path(log, tmp))
        trace = simulate(
            crane, [], duration_s=n * script.dt_s, payload_mass=float(s.get("payload_mass_kg", 0)),
            seed=int(s.get("seed") or 0), payload_com=s.get("payload_com_m") or (0, 0, 0),
            hw=_hw_path(log, tmp), solver=s.get("solver") or "gi", settings=settings,
            start_pose=None if start is None else np.asarray(start, dtype=float),
            sim_payload_mass=s.get("sim_payload_mass_kg"),
            payload_size=s.get("payload_size_m"), replay=script, record=record,
            record_force=record_force)
    report = compare(log, trace, tolerances)
    report.settings_changed = dict(overrides or {})
    return report, trace


def compare(log: SessionLog, trace: Any, tol: Tolerances) -> ReplayReport:
    """Largest differences of ``trace`` (a replay) from the recording ``log``."""
    n = min(len(trace.t), log.count("/controller/status"))
    t = trace.t[:n]
    diffs: dict[str, np.ndarray] = {}

    def poses(topic: str) -> list[np.ndarray]:
        return [pose_from_message(m["position_m"], m["quaternion_xyzw"])
                for m in log.messages.get(topic, [])[:n]]

    for key, topic, mine in (("pose_estimate", "/crane/pose_estimate", trace.pose_estimate),
                             ("pose_true", "/sim/pose_true", trace.pose)):
        recorded = poses(topic)
        if len(recorded) < n:
            continue
        dp = np.empty(n)
        dr = np.empty(n)
        for k in range(n):
            a = as_logged(mine[k])
            b = recorded[k]
            dp[k] = float(np.abs(a[:3, 3] - b[:3, 3]).max())
            c = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0
            dr[k] = 0.0 if np.array_equal(a[:3, :3], b[:3, :3]) else \
                math.acos(max(-1.0, min(1.0, c)))
        diffs[f"{key}_m"] = dp
        diffs[f"{key}_rad"] = dr
    lengths = log.messages.get("/crane/lengths", [])[:n]
    if len(lengths) == n:
        for key, mine in (("setpoint_m", trace.lengths_cmd), ("measured_m", trace.lengths_meas)):
            arr = np.array([m[key] for m in lengths], dtype=float)
            diffs[f"length_{key.split('_')[0]}_m"] = np.abs(arr - mine[:n]).max(axis=1)
    tens = log.messages.get("/crane/tensions", [])[:n]
    if len(tens) == n and tens and tens[0].get("true_n") is not None:
        arr = np.array([m["true_n"] for m in tens], dtype=float)
        diffs["tension_n"] = np.abs(arr - trace.tensions[:n]).max(axis=1)
    limit = {"pose_estimate_m": tol.pose_m, "pose_true_m": tol.pose_m,
             "pose_estimate_rad": tol.rotation_rad, "pose_true_rad": tol.rotation_rad,
             "length_setpoint_m": tol.length_m, "length_measured_m": tol.length_m,
             "tension_n": tol.tension_n}
    max_diff = {k: float(np.nanmax(v)) if len(v) else 0.0 for k, v in diffs.items()}
    first: dict[str, float | None] = {}
    for name, v in diffs.items():
        over = np.flatnonzero(v > limit[name])
        first[name] = float(t[over[0]]) if len(over) else None
    return ReplayReport(log.path, n, max_diff, {k: limit[k] for k in diffs}, first, {})


__all__ = ["ReplayReport", "ReplayScript", "Tolerances", "compare", "replay"]
