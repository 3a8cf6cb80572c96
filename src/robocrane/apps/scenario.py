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
from typing import Any

from robocrane import _io
from robocrane.apps.expectations import Context, Expectation, parse_expectations
from robocrane.config import Table, read_toml
from robocrane.control.solvers import DEFAULT_SOLVER
from robocrane.errors import ConfigError, RobocraneError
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
    expect: list[Expectation] = field(default_factory=list)
    source: str = ""
    description: str = ""
    xfail: str | None = None
    """Why the scenario is expected to fail today (None: it must pass)."""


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
    description = root.string("description", "")
    xfail = root.string("xfail") if root.has("xfail") else None
    if xfail is not None and not xfail.strip():
        raise root.fail("xfail", "give the reason the scenario fails today")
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
    expect: list[Expectation] = []
    if root.has("expect"):
        et = root.table("expect")
        expect = parse_expectations(et)
        et.finish()
    root.finish()
    return Scenario(model, duration, mass, (float(com[0]), float(com[1]), float(com[2])), seed,
                    None if start is None else tuple(float(x) for x in start), hw, solver,
                    events, expect, str(p), description, xfail)


def run_scenario(sc: Scenario, *, update_golden: bool = False, record: str | Path | None = None,
                 record_force: bool = False) -> tuple[Any, dict[str, Any], list[str]]:
    """Run it; returns ``(trace, summary, failed expectations)``.

    Each failure is one line ``FILE: FIELD: what`` (the dotted field of ``[expect]``).
    ``update_golden`` rewrites the golden trace instead of comparing with it (the
    summary's ``notes`` say so); ``record`` writes a session log of the run.

    Raises:
        ScenarioError: the model, profile or timeline is unusable (before running).
    """
    from robocrane.apps.simulate import simulate
    from robocrane.control.settings import settings_from_profile
    from robocrane.hwprofile import load_hw_profile
    from robocrane.model import load_crane

    crane = load_crane(sc.model)
    start = None if sc.start_xyzrpy is None else pose_from_xyzrpy(*sc.start_xyzrpy)
    try:
        tr = simulate(crane, sc.events, duration_s=sc.duration_s,
                      payload_mass=sc.payload_mass_kg, seed=sc.seed,
                      payload_com=sc.payload_com_m, hw=sc.hw, solver=sc.solver,
                      start_pose=start, record=record, record_force=record_force)
    except ConfigError:
        raise
    except RobocraneError as exc:  # a timeline the simulator refuses: name the file
        raise ScenarioError(sc.source, "events", str(exc)) from None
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


def save_trace(tr: Any, path: Path) -> None:
    """Write the trace's arrays to an ``.npz`` atomically (reload with ``numpy.load``)."""
    _io.save_npz(path, t=tr.t, pose=tr.pose, pose_estimate=tr.pose_estimate,
                        pose_cmd=tr.pose_cmd, lengths_cmd=tr.lengths_cmd,
                        lengths_meas=tr.lengths_meas, tensions=tr.tensions, force_z=tr.force_z,
                        mode=tr.mode, step_fraction=tr.status.step_fraction,
                        min_margin_n=tr.status.min_margin_n, timings_s=tr.status.timings_s)
