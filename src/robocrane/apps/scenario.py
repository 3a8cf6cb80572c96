"""Scenario files: a scripted run of the controller on the simulated crane, in TOML.

A scenario is what a regression test or an engineer's what-if needs to be
re-run exactly::

    model = "nist-large"            # a model file or a shipped name
    duration_s = 6.0
    payload_mass_kg = 150.0
    payload_com_m = [0.0, 0.0, 0.4]
    seed = 0
    start_xyzrpy = [0.0, 0.0, 3.0, 0.0, 0.0, 0.0]   # optional (home when absent)
    hw = "sim"                      # hardware profile (hw/NAME.toml or a path)
    solver = "gi"                   # solver profile

    [[events]]                      # the timeline of robocrane.simulate
    t_s = 0.0
    button = "servo"                # or: button = 6 (a joystick button)

    [[events]]
    t_s = 0.5
    input = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0]

    [[events]]
    t_s = 0.5
    frame = "tool:pipe-flange"

    [expect]                        # optional pass/fail checks of the run
    no_faults = true
    tensions_within_limits = true
    final_mode = "rate"

Each event has ``t_s`` and exactly one of ``button``, ``frame``, ``input``,
``dropout = true``, ``wrench``, ``fault = [kind, index(, counts)]``,
``clear_fault = [kind, index]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robocrane.config import Table, read_toml
from robocrane.control.solvers import DEFAULT_SOLVER
from robocrane.errors import ConfigError
from robocrane.poses import pose_from_xyzrpy


class ScenarioError(ConfigError):
    """A scenario file is malformed; the message names the file and the field."""


EVENT_FIELDS = ("button", "frame", "input", "dropout", "wrench", "fault", "clear_fault")


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (see the module docstring)."""

    model: str
    duration_s: float
    payload_mass_kg: float
    payload_com_m: tuple[float, float, float]
    seed: int
    start_xyzrpy: tuple[float, ...] | None
    hw: str | None
    solver: str
    events: list[tuple[float, str, Any]]
    expect: dict[str, Any] = field(default_factory=dict)
    source: str = ""


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    p = Path(path)
    root = Table(read_toml(p, ScenarioError), str(p), "", ScenarioError)
    model = root.string("model")
    if not (p.parent / model).exists() and "/" in model:
        raise root.fail("model", f"model file {model!r} not found")
    if "/" in model and not Path(model).is_absolute():
        model = str((p.parent / model).resolve()) if (p.parent / model).exists() else model
    duration = root.number("duration_s", positive=True, maximum=3600.0)
    mass = root.number("payload_mass_kg", 0.0, nonnegative=True)
    com = root.array("payload_com_m", (3,), (0.0, 0.0, 0.0))
    seed = root.integer("seed", 0, minimum=0)
    start = root.array("start_xyzrpy", (6,)) if root.has("start_xyzrpy") else None
    hw = root.string("hw") if root.has("hw") else None
    solver = root.string("solver", DEFAULT_SOLVER)
    root.string("description", "")
    events: list[tuple[float, str, Any]] = []
    for t in root.tables("events"):
        ts = t.number("t_s", nonnegative=True)
        given = [k for k in EVENT_FIELDS if t.has(k)]
        if len(given) != 1:
            raise t.fail("", f"an event needs exactly one of {', '.join(EVENT_FIELDS)}")
        kind = given[0]
        if kind == "button":
            v = t.raw("button")
            if isinstance(v, bool) or not isinstance(v, int | str):
                raise t.fail("button", "must be a command name or a button number")
            events.append((ts, "button", v))
        elif kind == "frame":
            events.append((ts, "frame", t.string("frame")))
        elif kind == "input":
            events.append((ts, "input", t.array("input", (6,)).tolist()))
        elif kind == "dropout":
            if not t.boolean("dropout"):
                raise t.fail("dropout", "write dropout = true (or leave the event out)")
            events.append((ts, "input", None))
        elif kind == "wrench":
            events.append((ts, "wrench", t.array("wrench", (6,)).tolist()))
        else:
            v = t.raw(kind)
            if not isinstance(v, list) or len(v) not in (2, 3):
                raise t.fail(kind, "must be [kind, index] or [kind, index, counts]")
            events.append((ts, kind.replace("_", "-"), v))
        t.finish()
    expect: dict[str, Any] = {}
    if root.has("expect"):
        et = root.table("expect")
        for key in ("no_faults", "tensions_within_limits"):
            if et.has(key):
                expect[key] = et.boolean(key)
        if et.has("final_mode"):
            expect["final_mode"] = et.string("final_mode")
        if et.has("min_margin_n"):
            expect["min_margin_n"] = et.number("min_margin_n")
        et.finish()
    root.finish()
    return Scenario(model, duration, mass, (float(com[0]), float(com[1]), float(com[2])), seed,
                    None if start is None else tuple(float(x) for x in start), hw, solver,
                    events, expect, str(p))


def run_scenario(sc: Scenario) -> tuple[Any, dict[str, Any], list[str]]:
    """Run it; returns ``(trace, summary, failed expectations)``."""
    from robocrane.apps.simulate import simulate
    from robocrane.model import load_crane

    crane = load_crane(sc.model)
    start = None if sc.start_xyzrpy is None else pose_from_xyzrpy(*sc.start_xyzrpy)
    tr = simulate(crane, sc.events, duration_s=sc.duration_s, payload_mass=sc.payload_mass_kg,
                  seed=sc.seed, payload_com=sc.payload_com_m, hw=sc.hw, solver=sc.solver,
                  start_pose=start)
    s = tr.summary()
    s["final_mode"] = str(tr.mode[-1])
    s["tensions_within_limits"] = bool(tr.tensions.min() >= crane.cables.t_min_n
                                       and tr.tensions.max() <= crane.cables.t_max_n)
    s["events"] = [f"{t:.3f} s: {e}" for t, e in tr.events]
    failed = []
    ex = sc.expect
    if ex.get("no_faults") and s["faults"]:
        failed.append(f"expected no faults, got {s['faults']}")
    if ex.get("tensions_within_limits") and not s["tensions_within_limits"]:
        failed.append("a tension left [t_min, t_max]")
    if "final_mode" in ex and s["final_mode"] != ex["final_mode"]:
        failed.append(f"expected final mode {ex['final_mode']!r}, got {s['final_mode']!r}")
    if "min_margin_n" in ex and s["min_margin_n"] < ex["min_margin_n"]:
        failed.append(f"smallest margin {s['min_margin_n']:.1f} N below {ex['min_margin_n']} N")
    return tr, s, failed


def save_trace(tr: Any, path: Path) -> None:
    """Write the trace's arrays to an ``.npz`` (reload with ``numpy.load``)."""
    np.savez_compressed(path, t=tr.t, pose=tr.pose, pose_estimate=tr.pose_estimate,
                        pose_cmd=tr.pose_cmd, lengths_cmd=tr.lengths_cmd,
                        lengths_meas=tr.lengths_meas, tensions=tr.tensions, force_z=tr.force_z,
                        mode=tr.mode, step_fraction=tr.status.step_fraction,
                        min_margin_n=tr.status.min_margin_n, timings_s=tr.status.timings_s)
