"""``robocrane soak``: the controller's guarantees checked on the simulated crane's ground
truth, over as many random operator timelines as asked, and a fault table.

**Property runs** (:func:`run_property`). Each run takes a crane model, a payload up to
its rating, a random tension-feasible start and a random operator timeline — inputs in
every command frame, joystick buttons, the rate and the force set-point at run time,
force, stiffness, home, go-to moves, input dropouts, stop/reset/servo — and checks on
the plant (its true tensions and pose), every cycle:

* no fault latches (the runs are fault-free: a fault is a false alarm);
* every true tension within ``[t_min, t_max]``;
* the set-points are the commanded pose's cable lengths within 0.5 mm whenever the
  set-point path drives;
* the QP returns whenever it runs, and every commanded pose is exactly feasible
  (sampled);
* the true platform keeps its distances (:func:`true_pose_violations`): every
  attachment point the model's safety distance below the upper plane, and every body
  (platform, payload, cables) the clearance the controller keeps from every obstacle
  — both within :data:`TRUE_POSE_TOL_M` of the commanded pose's tracking.

**Fault drills** (:func:`run_drill`). Each fault class is injected at a random moment
while the platform moves with its rated payload; a drill reports the detection
latency, how far the platform travelled after the detection, the largest true tension
after it, and how many drives were left enabled at the end.

Runs are seeded (a run's seed reproduces it: ``robocrane soak --only SEED``) and spread
over worker processes.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

CRANES = ("nist-large", "nist-mobile")
RUN_S = 12.0
SETPOINT_TOL_M = 0.5e-3
TRUE_POSE_TOL_M = 5e-3
"""How much closer than the controller keeps its commanded pose the true platform may
come to the upper plane or an obstacle [m]: its tracking of that pose (the cables'
stretch and the drives' lag; the stiffness mode's give). Measured over 300 soak runs:
1.4 mm at most (a stiffness mode pushed towards the crate)."""
CLEARANCE_EVERY = 5
"""The true pose's obstacle clearance is evaluated every this many cycles (5 ms: at the
platform's speed limit about a millimetre between two looks)."""
FORCE_RECOVERY_S = 2.0
"""After force mode (the plate may press, the body keep ``force_clearance_m``) the
clearance kept may be the force mode's for this long while the platform backs off [s]."""
"""How far the set-points may be from the commanded pose's cable lengths [m]."""
FAULT_KINDS = ("cable-slack", "encoder-stuck", "encoder-jump", "encoder-drift", "drive-fault",
               "load-cell-nan", "over-tension", "stale-input")
"""The drilled fault classes (the simulator's, plus an overload by an external pull and an
input dropout)."""


# -- property runs ----------------------------------------------------------------------
def kept(crane: Any, pose: Any, payload: float) -> bool:
    """Whether ``pose`` is inside the band of tensions the controller keeps with this
    payload (carried at the platform origin, as :func:`~robocrane.apps.simulate.simulate`
    places it): the margin and the dynamic bound (:func:`robocrane.control.cycle.
    tension_band`), below the upper plane by its safety distance and clear of every
    obstacle by the clearance the controller keeps."""
    from robocrane.control.clearance import ClearanceModel
    from robocrane.control.cycle import carried_band
    from robocrane.control.settings import ControllerSettings

    rep = crane.feasibility(pose, payload)
    if not rep.feasible:
        return False
    if crane.obstacles:
        grad, dist = np.zeros((1, 6)), np.zeros(1)
        if ClearanceModel(crane).close_pairs(pose, grad, dist) and \
                dist[0] < ControllerSettings().clearance_m:
            return False
    lo, hi = carried_band(crane, pose, payload)
    return bool(np.all(rep.tensions >= lo) and np.all(rep.tensions <= hi))


def true_pose_violations(crane: Any, tr: Any) -> tuple[float, float, list[str]]:
    """The true pose's distances against what the controller keeps: the smallest margin
    to the upper plane's safety distance, the smallest margin to the obstacle clearance
    (``inf`` when no body came within the clearance model's horizon) [m], and a line
    per kind of breach beyond :data:`TRUE_POSE_TOL_M` (the first cycle of each).

    The clearance kept is ``clearance_m``, or ``force_clearance_m`` in force mode and for
    :data:`FORCE_RECOVERY_S` after it (the default settings, as :func:`run_property`
    runs the controller)."""
    from robocrane.control.clearance import ClearanceModel
    from robocrane.control.settings import ControllerSettings

    v: list[str] = []
    n_plane, d_plane = crane.upper_plane()
    pts = np.einsum("kij,pj->kpi", tr.pose[:, :3, :3], crane.platform_points) \
        + tr.pose[:, None, :3, 3]
    below = pts @ np.asarray(n_plane) - d_plane  # (cycles, 6)
    plane_margin = below.min(axis=1) - crane.safety.min_plane_distance_m
    if plane_margin.min() < -TRUE_POSE_TOL_M:
        k = int(np.flatnonzero(plane_margin < -TRUE_POSE_TOL_M)[0])
        v.append(f"true attachment point {int(np.argmin(below[k])) + 1} only "
                 f"{below[k].min():.3f} m below the upper plane at {tr.t[k]:.3f} s "
                 f"({tr.mode[k]})")
    clear_margin = math.inf
    if crane.obstacles:
        s = ControllerSettings()
        model = ClearanceModel(crane)
        grad, dist = np.zeros((1, 6)), np.zeros(1)
        force_at = np.where(tr.mode == "force", tr.t, -np.inf)
        last_force = np.maximum.accumulate(force_at)
        breached = False
        for k in range(0, len(tr.t), CLEARANCE_EVERY):
            names: list[str] = []
            if not model.close_pairs(tr.pose[k], grad, dist, names):
                continue
            kept_m = (s.force_clearance_m if tr.t[k] - last_force[k] <= FORCE_RECOVERY_S
                      else s.clearance_m)
            margin = float(dist[0] - kept_m)
            clear_margin = min(clear_margin, margin)
            if margin < -TRUE_POSE_TOL_M and not breached:
                breached = True
                v.append(f"true {names[0]} {dist[0] * 1000:.1f} mm apart at {tr.t[k]:.3f} s "
                         f"({tr.mode[k]}; the controller keeps {kept_m * 1000:.0f} mm)")
    return float(plane_margin.min()), clear_margin, v


def random_start(rng: np.random.Generator, crane: Any, payload: float) -> Any:
    """A random start pose the controller keeps (:func:`kept`); home when none is found."""
    from robocrane.poses import pose_from_xyzrpy

    h = float(crane.home[2, 3])
    b = float(np.linalg.norm(crane.base_points[0, :2]))
    for _ in range(500):
        x = rng.uniform(-1, 1, 6) * np.array([0.35 * b, 0.35 * b, 0.4 * h, 0.2, 0.2, 0.4])
        start = pose_from_xyzrpy(*(np.array([0, 0, h, 0, 0, 0]) + x))
        if kept(crane, start, payload):
            return start
    return crane.home


def random_timeline(rng: np.random.Generator, crane: Any, duration_s: float,
                    payload: float) -> list[tuple[float, str, Any]]:
    """A random operator timeline exercising every command and frame."""
    from robocrane.poses import pose_from_xyzrpy, xyzrpy_from_pose

    tools = sorted(crane.tools)
    frames = ["base", "platform"] + [f"{f}:{t}" for f in ("tool", "base-aligned")
                                     for t in tools]
    tl: list[tuple[float, str, Any]] = [(0.0, "button", "servo"),
                                        (0.0, "button", f"rate:{rng.uniform(0.3, 1.0):.3f}")]
    t = 0.05
    while t < duration_s - 0.6:
        u = rng.random()
        if u < 0.45:
            axes = rng.uniform(-1, 1, 6) * (rng.random(6) < 0.5)
            tl.append((t, "input", [round(float(a), 4) for a in axes]))
            if rng.random() < 0.25:  # a long push: towards the limits of the workspace
                t += float(rng.uniform(1.0, 3.0))
        elif u < 0.53:
            tl.append((t, "input", [0.0] * 6))
        elif u < 0.63:
            tl.append((t, "frame", str(rng.choice(frames))))
        elif u < 0.73:
            tl.append((t, "button", int(rng.choice((1, 2, 3, 5, 6, 7)))))
        elif u < 0.77:
            tl.append((t, "button", f"rate:{rng.uniform(0.0, 1.0):.3f}"))
        elif u < 0.80:
            tl.append((t, "button", f"force-setpoint:{rng.uniform(50.0, 400.0):.1f}"))
        elif u < 0.86:
            tl.append((t, "button", "stiffness"))
        elif u < 0.89:
            tl.append((t, "button", "home"))
        elif u < 0.92:
            for _ in range(20):  # a feasible go-to target near home
                x = rng.uniform(-1, 1, 6) * np.array([0.3, 0.3, 0.3, 0.1, 0.1, 0.2])
                goal = crane.home @ pose_from_xyzrpy(*x)
                if kept(crane, goal, payload):
                    xyz = ",".join(f"{v:.4f}" for v in xyzrpy_from_pose(goal))
                    tl.append((t, "button", f"goto:{xyz}"))
                    break
        elif u < 0.95:
            tl.append((t, "input", None))  # a dropout: the input goes stale
        elif u < 0.97:  # (a stop is not interrupted: servo again once it is at rest)
            tl.append((t, "button", "servo-off"))
            tl.append((t + 2.0, "button", "servo"))
            t += 2.0
        else:
            tl += [(t, "button", "stop"), (t + 2.0, "button", "reset"),
                   (t + 2.1, "button", "servo")]
            t += 2.1
        t += float(rng.uniform(0.03, 0.3))
    return tl


@dataclass
class PropertyResult:
    """One property run's figures (``violations`` empty when every invariant held)."""

    seed: int
    crane: str
    payload_kg: float
    cycles: int
    min_tension_ratio: float
    """The smallest true tension over ``t_min``."""
    max_tension_ratio: float
    """The largest true tension over ``t_max``."""
    setpoint_error_m: float
    commands: int
    plane_margin_m: float = math.inf
    """The true attachment points' smallest distance beyond the upper plane's safety
    distance [m]."""
    clearance_margin_m: float = math.inf
    """The true bodies' smallest distance beyond the obstacle clearance kept [m] (inf:
    none came near an obstacle)."""
    modes: list[str] = field(default_factory=list)
    violations: list[str] = field(default_factory=list)
    wall_s: float = 0.0


def run_property(seed: int, duration_s: float = RUN_S) -> PropertyResult:
    """One seeded property run (module docstring)."""
    import robocrane
    from robocrane.apps.simulate import simulate

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    name = CRANES[seed % len(CRANES)]
    crane = robocrane.load_crane(name)
    payload = float(rng.uniform(0.0, crane.payload.max_mass_kg))
    start = random_start(rng, crane, payload)
    tl = random_timeline(rng, crane, duration_s, payload)
    tr = simulate(crane, tl, duration_s=duration_s, payload_mass=payload, start_pose=start,
                  seed=int(rng.integers(1 << 30)))
    c = crane.cables
    v: list[str] = []
    faults = sorted({f for f in tr.status.fault if f})
    if faults:
        k = next(i for i, f in enumerate(tr.status.fault) if f)
        v.append(f"fault at {tr.t[k]:.3f} s: {faults[0]}")
    lo, hi = float(tr.tensions.min()), float(tr.tensions.max())
    if lo < c.t_min_n:
        k = int(np.argmin(tr.tensions.min(axis=1)))
        v.append(f"true tension {lo:.1f} N below t_min at {tr.t[k]:.3f} s ({tr.mode[k]})")
    if hi > c.t_max_n:
        k = int(np.argmax(tr.tensions.max(axis=1)))
        v.append(f"true tension {hi:.1f} N above t_max at {tr.t[k]:.3f} s ({tr.mode[k]})")
    driven = np.isin(tr.mode, ["rate", "force", "home", "goto"])
    err = 0.0
    if driven.any():
        e = np.abs(tr.lengths_cmd[driven] - crane.cable_lengths(tr.pose_cmd[driven]))
        err = float(e.max())
        if err > SETPOINT_TOL_M:
            v.append(f"set-points {err * 1000:.2f} mm off the commanded pose's lengths")
        if not tr.status.qp_ok[driven].all():
            k = int(np.flatnonzero(driven & ~tr.status.qp_ok)[0])
            v.append(f"QP failed at {tr.t[k]:.3f} s")
        for k in np.flatnonzero(driven)[::97]:
            rep = crane.feasibility(tr.pose_cmd[k], payload)
            if not rep.feasible:
                v.append(f"commanded pose infeasible at {tr.t[k]:.3f} s: {rep.problems()}")
                break
    plane_margin, clearance_margin, breaches = true_pose_violations(crane, tr)
    v += breaches
    return PropertyResult(seed, name, payload, len(tr.t), lo / c.t_min_n, hi / c.t_max_n,
                          err, len(tl), plane_margin, clearance_margin,
                          sorted(set(tr.mode.tolist())), v, time.perf_counter() - t0)


# -- fault drills -------------------------------------------------------------------------
@dataclass
class DrillResult:
    """One fault drill's figures."""

    seed: int
    crane: str
    kind: str
    injected_s: float
    detected: bool
    latency_s: float
    """From the injection (an over-tension: from the first true tension above ``t_max``,
    zero when it was caught before one)."""
    reason: str
    travel_after_m: float
    max_tension_after_n: float
    t_max_n: float
    drives_enabled_at_end: int
    wall_s: float = 0.0


def run_drill(seed: int, kind: str, duration_s: float = 3.0) -> DrillResult:
    """One seeded fault drill: the crane moving with its rated payload, ``kind`` injected
    at a random moment, then held for the rest of the run."""
    import robocrane
    from robocrane.apps.simulate import simulate

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    name = CRANES[seed % len(CRANES)]
    crane = robocrane.load_crane(name)
    payload = crane.payload.max_mass_kg
    axes = rng.uniform(-1, 1, 6) * np.array([1, 1, 0.5, 0.3, 0.3, 0.5])
    t_inj = float(rng.uniform(0.8, 1.4))
    cable = int(rng.integers(6))
    tl: list[tuple[float, str, Any]] = [(0.0, "button", "servo"), (0.0, "button", "rate:0.8"),
                                        (0.2, "input", axes.tolist())]
    if kind == "over-tension":  # a pull the model does not know of: 1.5 weights downwards
        w = crane.total_mass(payload) * float(np.linalg.norm(crane.gravity)) * 1.5
        tl.append((t_inj, "wrench", [0.0, 0.0, w, 0.0, 0.0, 0.0]))
    elif kind == "stale-input":
        tl.append((t_inj, "input", None))
    elif kind == "load-cell-nan":
        tl.append((t_inj, "fault", ["sensor-nan", 1 + cable]))  # (hw/sim.toml: cells on 1..6)
    elif kind == "encoder-jump":
        tl.append((t_inj, "fault", [kind, cable, 5000]))
    elif kind == "encoder-drift":
        tl.append((t_inj, "fault", [kind, cable, 20]))
    else:
        tl.append((t_inj, "fault", [kind, cable]))
    enabled: list[int] = []

    def hook(ctl: Any) -> None:
        step = ctl.step

        def stepping() -> Any:
            st = step()
            enabled[:] = [int(np.sum(ctl.drive_status.enabled))]
            return st

        ctl.step = stepping

    tr = simulate(crane, tl, duration_s=duration_s, payload_mass=payload,
                  seed=int(rng.integers(1 << 30)), on_controller=hook)
    after = tr.t >= t_inj - 1e-9
    if kind == "stale-input":
        hit = np.flatnonzero(after & tr.status.stale_input.astype(bool))
        reason = "stale input"
    else:
        hit = np.flatnonzero(after & np.array([bool(f) for f in tr.status.fault]))
        reason = tr.status.fault[hit[0]] if len(hit) else ""
    detected = bool(len(hit))
    k = int(hit[0]) if detected else len(tr.t) - 1
    t_ref = t_inj
    if kind == "over-tension":  # (the pull grows: from the first true tension above t_max)
        over = np.flatnonzero(after & (tr.tensions.max(axis=1) > crane.cables.t_max_n))
        t_ref = float(tr.t[over[0]]) if len(over) and over[0] < k else float(tr.t[k])
    travel = float(np.linalg.norm(tr.pose[k:, :3, 3] - tr.pose[k, :3, 3], axis=1).max())
    return DrillResult(seed, name, kind, t_inj, detected, float(tr.t[k] - t_ref), reason,
                       travel, float(tr.tensions[k:].max()), crane.cables.t_max_n,
                       enabled[0] if enabled else -1, time.perf_counter() - t0)


# -- running many ---------------------------------------------------------------------------
def _property_job(args: tuple[int, float]) -> PropertyResult:
    return run_property(*args)


def _drill_job(args: tuple[int, str, float]) -> DrillResult:
    return run_drill(*args)


def _map(job: Any, todo: list[Any], jobs: int | None, progress: Any) -> list[Any]:
    """``job`` over ``todo`` in order, on ``jobs`` spawned processes (in this one when 1),
    ``progress()`` after each."""
    jobs = jobs or os.cpu_count() or 1
    out = []
    if jobs == 1:
        results: Any = map(job, todo)
    else:
        import multiprocessing

        pool = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"))
        results = pool.map(job, todo)
    try:
        for r in results:
            out.append(r)
            if progress:
                progress()
    finally:
        if jobs != 1:
            pool.shutdown(cancel_futures=True)
    return out


def soak(n: int, *, seed: int = 0, duration_s: float = RUN_S, jobs: int | None = None,
         progress: Any = None) -> list[PropertyResult]:
    """``n`` property runs with seeds ``seed .. seed + n − 1`` over ``jobs`` processes."""
    return _map(_property_job, [(seed + i, duration_s) for i in range(n)], jobs, progress)


def drills(n: int, *, seed: int = 0, kinds: tuple[str, ...] = FAULT_KINDS,
           jobs: int | None = None, progress: Any = None) -> list[DrillResult]:
    """``n`` drills of every fault class."""
    return _map(_drill_job, [(seed + i, kind, 3.0) for kind in kinds for i in range(n)],
                jobs, progress)


def property_table(results: list[PropertyResult]) -> str:
    """The property runs as a table (per crane, then the failing runs)."""
    lines = [f"{'crane':<12} {'runs':>5} {'cycles':>9} {'failed':>6} {'min t/t_min':>11} "
             f"{'max t/t_max':>11} {'set-point err':>13} {'plane margin':>12} "
             f"{'clearance margin':>16}"]
    for name in sorted({r.crane for r in results}):
        rs = [r for r in results if r.crane == name]
        clear = min(r.clearance_margin_m for r in rs)
        lines.append(f"{name:<12} {len(rs):>5} {sum(r.cycles for r in rs):>9} "
                     f"{sum(bool(r.violations) for r in rs):>6} "
                     f"{min(r.min_tension_ratio for r in rs):>11.2f} "
                     f"{max(r.max_tension_ratio for r in rs):>11.2f} "
                     f"{max(r.setpoint_error_m for r in rs) * 1000:>10.3f} mm "
                     f"{min(r.plane_margin_m for r in rs) * 1000:>9.1f} mm "
                     + (f"{clear * 1000:>13.1f} mm" if math.isfinite(clear)
                        else f"{'(none near)':>16}"))
    bad = [r for r in results if r.violations]
    for r in bad[:20]:
        lines.append(f"  seed {r.seed} ({r.crane}, {r.payload_kg:.0f} kg): "
                     + "; ".join(r.violations))
    if len(bad) > 20:
        lines.append(f"  … and {len(bad) - 20} more")
    return "\n".join(lines)


def drill_table(results: list[DrillResult]) -> str:
    """The fault drills per class: detection, latency (median, max), travel after the
    detection, the largest true tension after it, drives left enabled."""
    head = (f"{'fault':<14} {'drills':>6} {'detected':>8} {'latency ms med':>14} {'max':>6} "
            f"{'travel mm max':>13} {'max t / t_max':>13} {'enabled':>7}")
    lines = [head]
    for kind in dict.fromkeys(r.kind for r in results):
        rs = [r for r in results if r.kind == kind]
        lat = np.array([r.latency_s for r in rs if r.detected]) * 1000
        lines.append(
            f"{kind:<14} {len(rs):>6} {sum(r.detected for r in rs):>8} "
            f"{(np.median(lat) if len(lat) else math.nan):>14.1f} "
            f"{(lat.max() if len(lat) else math.nan):>6.1f} "
            f"{max(r.travel_after_m for r in rs) * 1000:>13.1f} "
            f"{max(r.max_tension_after_n / r.t_max_n for r in rs):>13.2f} "
            f"{max(r.drives_enabled_at_end for r in rs):>7}")
    return "\n".join(lines)


def as_dicts(results: list[Any]) -> list[dict[str, Any]]:
    return [asdict(r) for r in results]


__all__ = ["FAULT_KINDS", "DrillResult", "PropertyResult", "drill_table", "drills",
           "property_table", "random_timeline", "run_drill", "run_property", "soak"]
