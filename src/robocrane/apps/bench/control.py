"""Control benchmarks (``robocrane bench control``).

* the full cycle (sense, FK, mode logic, QP, exact check, profiles, output) on
  the simulated crane's interfaces: median and p99 per stage and in total,
  beside the same cycle with a naive per-cycle ``qpsolvers.solve_qp(...,
  solver="osqp")`` rebuild (the baseline, measured in the same run);
* the same cycle just above the work table (the platform pressed down onto the
  clearance margin, then sliding along it), where the obstacle distances are
  tracked: median and p99 of the total and of the qp stage (which includes the
  clearance), with the share of cycles whose QP had clearance rows;
* the solver comparison over QPs recorded from a simulated run (deterministic:
  seeded simulation, same script): per backend the solve time, the largest
  constraint violation and the objective's gap to the best backend.

Only the controller's own time is counted: the simulator's physics between
cycles is excluded (each stage is timed inside :meth:`Controller.step`).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from robocrane.apps.bench import percentile_row
from robocrane.control.controller import STAGES, Controller
from robocrane.control.core.qp import STATUS_NAMES
from robocrane.control.solvers import (
    BACKENDS,
    DEFAULT_SOLVER,
    INF,
    STATUS_OK,
    RebuildSolver,
    make_solver,
)

SCRIPT = [
    (0.0, "button", "servo"),
    (0.05, "input", [0.6, 0.2, 0.0, 0.0, 0.0, 0.3]),
    (1.0, "frame", "platform"),
    (1.0, "input", [0.0, 0.5, 0.3, 0.2, 0.0, 0.0]),
    (2.0, "frame", "tool:pipe-flange"),
    (2.0, "input", [0.0, 0.0, 0.0, 0.0, 0.4, 0.0]),
    (2.8, "input", [0.0] * 6),
]


NEAR_START = (0.6, -0.3, 4.77, 0.0, 0.0, 0.0)
"""Start of the near-obstacle case: about 8 cm above the work table (x, y, z, rpy)."""
NEAR_SCRIPT = [
    (0.0, "button", "servo"),
    (0.05, "input", [0.2, -0.1, 1.0, 0.0, 0.0, 0.2]),  # down onto the clearance margin
    (1.5, "input", [0.5, 0.3, 0.3, 0.0, 0.0, -0.3]),  # sliding along it, turning
    (2.3, "input", [-0.5, 0.3, 0.2, 0.2, 0.0, 0.0]),
]


def _run_near(seconds: float) -> tuple[Any, float]:
    """The near-obstacle case; returns the trace and the share of cycles with rows."""
    from robocrane.apps.simulate import simulate
    from robocrane.poses import pose_from_xyzrpy

    rows: list[int] = []

    def hook(ctl: Controller) -> None:
        track = ctl.clearance.track

        def counted(*args: Any) -> int:
            n = track(*args)
            rows.append(n)
            return n

        ctl.clearance.track = counted  # type: ignore[method-assign,assignment]

    tr = simulate("nist-large", NEAR_SCRIPT, duration_s=seconds, payload_mass=200.0,
                  start_pose=pose_from_xyzrpy(*NEAR_START), on_controller=hook)
    return tr, float(np.mean(np.array(rows) > 0)) if rows else 0.0


def _run(seconds: float, solver: Any, record: bool = False) -> tuple[Any, list[Any]]:
    """The open-space case; returns the trace and the recorded QPs (when ``record``)."""
    from robocrane.apps.simulate import simulate

    log: list[Any] = []

    def hook(ctl: Controller) -> None:
        if record:
            ctl.qp_log = log

    tr = simulate("nist-large", SCRIPT, duration_s=seconds, payload_mass=200.0, solver=solver,
                  on_controller=hook)
    return tr, log


def violation(c: np.ndarray, lower: np.ndarray, upper: np.ndarray, x: np.ndarray) -> float:
    """Largest bound or row violation of ``x`` (stacked bounds, variables first)."""
    n = len(x)
    v = np.concatenate([x, c @ x])
    lo = np.where(lower > -INF, lower - v, 0.0)
    hi = np.where(upper < INF, v - upper, 0.0)
    return float(max(lo.max(), hi.max(), 0.0)) if n else 0.0


def compare_solvers(qps: list[Any]) -> list[dict[str, Any]]:
    """Solve the recorded sequence with each persistent backend (warm, in order)."""
    objs: dict[str, np.ndarray] = {}
    rows = []
    results = {}
    for name in BACKENDS:
        solver = make_solver(name)
        h, g, c, lo, up = qps[0]
        solver.setup(h, g, c, lo, up)
        times = np.empty(len(qps))
        viol = np.empty(len(qps))
        obj = np.empty(len(qps))
        fails = 0
        for k, (h, g, c, lo, up) in enumerate(qps):
            t0 = time.perf_counter()
            st = solver.solve(h, g, c, lo, up)
            times[k] = time.perf_counter() - t0
            if st != STATUS_OK:
                fails += 1
                viol[k] = np.nan
                obj[k] = np.nan
                continue
            x = solver.x
            viol[k] = violation(c, lo, up, x)
            obj[k] = 0.5 * x @ h @ x + g @ x
        objs[name] = obj
        results[name] = (times, viol, fails)
    best = np.nanmin(np.vstack(list(objs.values())), axis=0)
    for name in BACKENDS:
        times, viol, fails = results[name]
        gap = np.nanmax(np.abs(objs[name] - best) / (1.0 + np.abs(best)))
        row = percentile_row(f"QP solve, {name} (persistent, warm)", times, "us")
        row["note"] = (f"{len(qps)} recorded QPs; max violation {np.nanmax(viol):.1e}; "
                       f"max objective gap {gap:.1e}; failures {fails}")
        row["max_violation"] = float(np.nanmax(viol))
        row["max_objective_gap"] = float(gap)
        row["failures"] = fails
        rows.append(row)
    return rows


def run(quick: bool = False, seconds: float | None = None) -> list[dict[str, Any]]:
    """The rows of ``robocrane bench control``; ``seconds``: simulated time per run
    (default 3 s, 1.5 s with ``quick``)."""
    if seconds is None:
        seconds = 1.5 if quick else 3.0
    # the timed run records nothing: copying the five QP arrays every cycle (for the solver
    # comparison) is not part of the cycle; the seeded simulation repeats the same QPs in
    # a second, recording run
    tr, _ = _run(seconds, DEFAULT_SOLVER)
    _, qps = _run(seconds, DEFAULT_SOLVER, record=True)
    base, _ = _run(seconds, RebuildSolver("osqp"))
    rows = []
    steady = tr.t > 0.1
    timings = tr.status.timings_s[steady]
    btimes = base.status.timings_s[base.t > 0.1]
    for i, stage in enumerate(STAGES):
        if stage == "total":
            row = percentile_row(f"control cycle total ({DEFAULT_SOLVER})", timings[:, i], "us",
                                 btimes[:, i], "baseline: qpsolvers.solve_qp osqp rebuilt "
                                 "every cycle")
        else:
            row = percentile_row(f"control cycle stage: {stage}", timings[:, i], "us",
                                 btimes[:, i] if stage == "qp" else None)
        rows.append(row)
    near, share = _run_near(seconds)
    t_near = near.status.timings_s[near.t > 0.1]
    bit = STATUS_NAMES.index("clearance")
    active = float(np.mean((near.status.active[near.t > 0.1] >> bit) & 1))
    note = (f"above the work table: {share:.0%} of cycles with clearance rows, the clearance "
            f"constraint active in {active:.0%}")
    rows.append(percentile_row("near obstacles: control cycle total", t_near[:, -1], "us",
                               note=note))
    rows.append(percentile_row("near obstacles: stage qp (with the clearance)",
                               t_near[:, STAGES.index("qp")], "us"))
    rows.extend(compare_solvers(qps[:: 2 if quick else 1]))
    return rows


if __name__ == "__main__":  # pragma: no cover
    from robocrane.apps.bench import format_rows

    print(format_rows(run()))
