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

The expectations (final pose, tracking over a window, the tool point during a
tool-frame rotation, the contact force, an expected fault and its latency, a
golden trace) are :mod:`robocrane.apps.expectations`. ``xfail = "reason"`` marks a
scenario expected to fail today (the pytest plugin reports it XFAIL, or XPASS
when it passes). Regression suites name their files ``*.scenario.toml``
(:mod:`robocrane.apps.pytest_plugin` collects them); ``robocrane simulate`` runs
any scenario file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from robocrane import _io
from robocrane.apps.expectations import Context, Expectation, Golden, parse_expectations
from robocrane.config import _MISSING, Table, read_toml
from robocrane.control.modes import describe_commands, valid_command
from robocrane.control.solvers import DEFAULT_SOLVER
from robocrane.errors import ConfigError, RobocraneError
from robocrane.paths import is_shipped_name
from robocrane.plausible import SCENARIO as SCENARIO_RANGES
from robocrane.poses import pose_from_xyzrpy
from robocrane.resources import Kind, shipped_file

MAX_BUTTON = 32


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
    expect: list[Expectation] = field(default_factory=list)
    source: str = ""
    description: str = ""
    xfail: str | None = None
    """Why the scenario is expected to fail today (None: it must pass)."""
    event_fields: tuple[str, ...] = ()
    """The dotted field of each event (``events[3].button``), for messages."""


def _event(t: Table, kind: str) -> Any:
    """The value of one event's ``kind`` field, checked as far as the file alone can say
    (the model's tool names are checked when it runs)."""
    if kind == "button":
        v = t.raw("button")
        if isinstance(v, bool) or not isinstance(v, int | str):
            raise t.fail("button", f"must be a command name or a button number, got {v!r}")
        if isinstance(v, str) and not valid_command(v):
            raise t.fail("button", f"unknown command {v!r} (commands: {describe_commands()})")
        if isinstance(v, int) and not 1 <= v <= MAX_BUTTON:
            raise t.fail("button", f"button numbers are 1..{MAX_BUTTON}, got {v}")
        return v
    if kind == "frame":
        name = t.string("frame")
        if not valid_command(f"frame:{name}"):
            raise t.fail("frame", f"unknown frame {name!r} (base, platform, tool[:NAME], "
                         "base-aligned[:NAME])")
        return name
    if kind in ("input", "wrench"):
        return t.array(kind, (6,)).tolist()
    if kind == "dropout":
        if not t.boolean("dropout"):
            raise t.fail("dropout", "write dropout = true (or leave the event out)")
        return None
    v = t.raw(kind)  # fault, clear_fault: [kind, index(, counts)]
    if (not isinstance(v, list) or len(v) not in (2, 3) or not isinstance(v[0], str)
            or any(isinstance(x, bool) or not isinstance(x, int) for x in v[1:])):
        raise t.fail(kind, f"must be [kind, index] or [kind, index, counts], got {v!r}")
    from robocrane.sim.faults import Fault

    try:  # (clearing needs no counts)
        Fault(cast(Any, v[0]), v[1], (v[2] if len(v) > 2 else 0) if kind == "fault" else 1)
    except RobocraneError as exc:
        raise t.fail(kind, str(exc)) from None
    t.check_range(kind, v[1:])
    return v


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file.

    The model, hardware profile, solver profile and golden trace it names resolve
    inside the file's directory, the shipped data or an allowed root
    (:mod:`robocrane.paths`); every number is checked against its plausible range
    (:data:`robocrane.plausible.SCENARIO`).
    """
    p = Path(path)
    root = Table(read_toml(p, ScenarioError), str(p), "", ScenarioError, SCENARIO_RANGES)
    model = _named(root, "model", "models")
    duration = root.number("duration_s", positive=True, maximum=3600.0)
    mass = root.number("payload_mass_kg", 0.0, nonnegative=True)
    com = root.array("payload_com_m", (3,), (0.0, 0.0, 0.0))
    seed = root.integer("seed", 0, minimum=0)
    start = root.array("start_xyzrpy", (6,)) if root.has("start_xyzrpy") else None
    hw = _named(root, "hw", "hw") if root.has("hw") else None
    solver = _named(root, "solver", "solvers", DEFAULT_SOLVER)
    description = root.string("description", "")
    xfail = root.string("xfail") if root.has("xfail") else None
    if xfail is not None and not xfail.strip():
        raise root.fail("xfail", "give the reason the scenario fails today")
    events: list[tuple[float, str, Any]] = []
    fields: list[str] = []
    for t in root.tables("events"):
        ts = t.number("t_s", nonnegative=True)
        given = [k for k in EVENT_FIELDS if t.has(k)]
        if len(given) != 1:
            raise t.fail("", f"an event needs exactly one of {', '.join(EVENT_FIELDS)}")
        kind = given[0]
        value = _event(t, kind)
        if kind == "dropout":
            events.append((ts, "input", None))
        elif kind in ("fault", "clear_fault"):
            events.append((ts, kind.replace("_", "-"), value))
        else:
            events.append((ts, kind, value))
        fields.append(t.field(kind))
        t.finish()
    expect: list[Expectation] = []
    if root.has("expect"):
        et = root.table("expect")
        expect = parse_expectations(et)
        et.finish()
        for e in expect:
            if isinstance(e, Golden):
                _confine_golden(root, e)
    root.finish()
    return Scenario(model, duration, mass, (float(com[0]), float(com[1]), float(com[2])), seed,
                    None if start is None else tuple(float(x) for x in start), hw, solver,
                    events, expect, str(p), description, xfail, tuple(fields))


def _named(root: Table, key: str, kind: Kind, default: Any = _MISSING) -> str:
    """A model, profile or solver the scenario names: a shipped name stays a name, a path
    resolves where :mod:`robocrane.paths` allows."""
    raw = root.data.get(key, default)
    resolved = root.path_value(key, kind, default)
    if isinstance(raw, str) and is_shipped_name(raw) and shipped_file(kind, raw) is not None \
            and Path(resolved) == shipped_file(kind, raw):
        return raw
    return resolved


def _confine_golden(root: Table, golden: Golden) -> None:
    """The golden trace is read and (with --update-golden) written: it stays where the
    scenario may name files."""
    from robocrane.paths import PathRefused, resolve_named

    try:
        resolve_named(golden.file, Path(root.file).parent)
    except PathRefused as exc:
        raise ScenarioError(root.file, f"{golden.where}.file", str(exc)) from None


def run_scenario(sc: Scenario, *, update_golden: bool = False, record: str | Path | None = None,
                 record_force: bool = False) -> tuple[Any, dict[str, Any], list[str]]:
    """Run it; returns ``(trace, summary, failed expectations)``.

    Each failure is one line ``FILE: FIELD: what`` (the dotted field of ``[expect]``).
    ``update_golden`` rewrites the golden trace instead of comparing with it (the
    summary's ``notes`` say so); ``record`` writes a session log of the run.

    Raises:
        ScenarioError: the model, profile or timeline is unusable (before running).
    """
    from robocrane.apps.simulate import TimelineError, simulate
    from robocrane.control.settings import settings_from_profile
    from robocrane.hwprofile import load_hw_profile
    from robocrane.model import load_crane
    from robocrane.sim.plant import StartPoseError
    from robocrane.workspace import pose_problem

    crane = load_crane(sc.model)
    start = None if sc.start_xyzrpy is None else pose_from_xyzrpy(*sc.start_xyzrpy)
    rated = crane.payload.max_mass_kg
    if sc.payload_mass_kg > rated:
        raise ScenarioError(sc.source, "payload_mass_kg", f"{sc.payload_mass_kg:g} kg is above "
                            f"the model's rating ({rated:g} kg, payload.max_mass_kg)")
    if start is not None:
        problem = pose_problem(crane, start)
        if problem is not None:
            raise ScenarioError(sc.source, "start_xyzrpy", problem)
    _check_start_holds(sc, crane, crane.home if start is None else start)
    try:
        tr = simulate(crane, sc.events, duration_s=sc.duration_s,
                      payload_mass=sc.payload_mass_kg, seed=sc.seed,
                      payload_com=sc.payload_com_m, hw=sc.hw, solver=sc.solver,
                      start_pose=start, record=record, record_force=record_force)
    except ConfigError:
        raise
    except TimelineError as exc:  # an event the simulator refuses: name its field
        field = (sc.event_fields[exc.index] if exc.index < len(sc.event_fields)
                 else f"events[{exc.index}]")
        raise ScenarioError(sc.source, field, exc.problem) from None
    except StartPoseError as exc:
        raise ScenarioError(sc.source, "start_xyzrpy" if start is not None else "model",
                            str(exc)) from None
    except RobocraneError as exc:  # anything else the run refuses: name the file
        raise ScenarioError(sc.source, "", str(exc)) from None
    s = tr.summary()
    s["final_mode"] = str(tr.mode[-1])
    s["tensions_within_limits"] = bool(tr.tensions.min() >= crane.cables.t_min_n
                                       and tr.tensions.max() <= crane.cables.t_max_n)
    s["events"] = [f"{t:.3f} s: {e}" for t, e in tr.events]
    profile = load_hw_profile() if sc.hw is None else load_hw_profile(sc.hw)
    ctx = Context(tr, crane, sc, settings_from_profile(profile, crane), update_golden)
    failed = []
    for e in sc.expect:
        failed += [f"{sc.source}: {line}" for line in e.check(ctx)]
    s["notes"] = ctx.notes
    if tr.log is not None:
        s["log"] = tr.log
    return tr, s, failed


def _check_start_holds(sc: Scenario, crane: Any, pose: Any) -> None:
    """The cables must hold the start pose with the payload; the message blames the
    payload when the pose alone would hang."""
    loaded = crane.tensions(pose, sc.payload_mass_kg, sc.payload_com_m)
    if not np.any(loaded < 0.0):
        return
    i = int(np.argmin(loaded))
    what = f"cable {i + 1} would need {loaded[i]:.1f} N (a push)"
    if sc.payload_mass_kg > 0.0 and not np.any(crane.tensions(pose, 0.0) < 0.0):
        where = "start_xyzrpy" if sc.start_xyzrpy is not None else "the home pose"
        raise ScenarioError(sc.source, "payload_com_m", f"with the payload here the cables "
                            f"cannot hold the start pose ({where}): {what}; check "
                            "payload_com_m, payload_mass_kg and the start pose")
    raise ScenarioError(sc.source, "start_xyzrpy" if sc.start_xyzrpy is not None else "model",
                        f"the cables cannot hold the start pose: {what}")


def save_trace(tr: Any, path: Path) -> None:
    """Write the trace's arrays to an ``.npz`` atomically (reload with ``numpy.load``)."""
    _io.save_npz(path, t=tr.t, pose=tr.pose, pose_estimate=tr.pose_estimate,
                        pose_cmd=tr.pose_cmd, lengths_cmd=tr.lengths_cmd,
                        lengths_meas=tr.lengths_meas, tensions=tr.tensions, force_z=tr.force_z,
                        mode=tr.mode, step_fraction=tr.status.step_fraction,
                        min_margin_n=tr.status.min_margin_n, timings_s=tr.status.timings_s)
