"""The benchmark suite (``robocrane bench``): medians, p99 and ratios to a baseline.

Benchmarks are programs, not timed tests. Each suite returns rows
``{"name", "unit", "median", "p99", "baseline", "ratio", "note"}`` where the
baseline is a straightforward implementation measured in the same run on the
same inputs (machines here are shared and noisy: compare ratios and medians).
``ratio`` is baseline / ours (> 1 means faster than the baseline).

Suites: ``kinematics`` (this module), and those other packages provide
through a ``run(quick: bool) -> list[dict]`` function (:data:`SUITES`).
"""

from __future__ import annotations

import importlib
import json
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from robocrane.crane import Crane
from robocrane.model import load_crane
from robocrane.poses import integrate_twist, pose_from_xyzrpy

Row = dict[str, Any]

#: suite name -> module with ``run(quick) -> list[Row]``
SUITES: dict[str, str] = {
    "kinematics": "robocrane.bench",
    "studies": "robocrane.studies.bench",
    "sim": "robocrane.sim.bench",
    "control": "robocrane.control.bench",
}


def percentile_row(name: str, samples_s: np.ndarray, unit: str = "us",
                   baseline_s: np.ndarray | None = None, note: str = "") -> Row:
    """Summarise per-call times [s] as median/p99 in ``unit`` (``us`` or ``ms``)."""
    scale = {"us": 1e6, "ms": 1e3, "s": 1.0, "ns": 1e9}[unit]
    row: Row = {
        "name": name,
        "unit": unit,
        "median": float(np.median(samples_s) * scale),
        "p99": float(np.percentile(samples_s, 99) * scale),
        "baseline": None,
        "ratio": None,
        "note": note,
    }
    if baseline_s is not None:
        row["baseline"] = float(np.median(baseline_s) * scale)
        row["ratio"] = row["baseline"] / row["median"] if row["median"] > 0 else math.inf
    return row


def time_calls(fn: Callable[[], object], repeat: int) -> np.ndarray:
    """Per-call wall times [s] of ``repeat`` calls (after two warm-up calls)."""
    fn()
    fn()
    out = np.empty(repeat)
    clock = time.perf_counter
    for i in range(repeat):
        t0 = clock()
        fn()
        out[i] = clock() - t0
    return out


# -- baselines: the obvious numpy implementations ---------------------------
def numpy_lengths(crane: Crane, poses: np.ndarray) -> np.ndarray:
    pts = np.einsum("nij,kj->nki", poses[:, :3, :3], crane.platform_points) + poses[:, None, :3, 3]
    return np.linalg.norm(crane.base_points[None] - pts, axis=-1)


def numpy_structure(crane: Crane, pose: np.ndarray) -> np.ndarray:
    r = crane.platform_points @ pose[:3, :3].T
    ell = crane.base_points - (pose[:3, 3] + r)
    u = ell / np.linalg.norm(ell, axis=1, keepdims=True)
    return np.vstack([u.T, np.cross(r, u).T])


def numpy_fk(crane: Crane, lengths: np.ndarray, guess: np.ndarray, tol: float = 1e-11,
             max_iter: int = 50) -> tuple[np.ndarray, int]:
    """Plain Newton on SE3 with numpy per iteration (no damping): the FK baseline."""
    pose = guess.copy()
    for it in range(max_iter + 1):
        res = crane.cable_lengths(pose) - lengths
        if np.abs(res).max() <= tol:
            return pose, it
        step = np.linalg.solve(numpy_structure(crane, pose).T, res)
        pose = integrate_twist(pose, step)
    return pose, max_iter


def _fk_cases(crane: Crane, n: int, rng: np.random.Generator, near: bool) -> list[tuple]:
    cases: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    h = crane.home[2, 3]
    b = float(np.linalg.norm(crane.base_points[0, :2]))
    while len(cases) < n:
        x = rng.uniform(-1, 1, 6) * np.array([0.2 * b, 0.2 * b, 0.25 * h, 0.15, 0.15, 0.3])
        pose = pose_from_xyzrpy(x[0], x[1], h + x[2], *x[3:])
        if not crane.feasibility(pose).feasible:
            continue
        if near:
            d = rng.normal(size=6)
            d[:3] *= 0.01 / np.linalg.norm(d[:3])
            d[3:] *= math.radians(1.0) / np.linalg.norm(d[3:])
            guess = integrate_twist(pose, d)
        else:
            guess = np.array(crane.home)
        cases.append((crane.cable_lengths(pose), np.ascontiguousarray(guess), pose))
    return cases


def run(quick: bool = False, model: str = "nist-large") -> list[Row]:
    """Kinematics and statics figures of the foundation issue."""
    crane = load_crane(model)
    rng = np.random.default_rng(0)
    rows: list[Row] = []

    # inverse kinematics, one batch of 10^6 poses
    n = 100_000 if quick else 1_000_000
    xyzrpy = rng.uniform(-1, 1, (n, 6)) * np.array([0.5, 0.5, 0.5, 0.1, 0.1, 0.2])
    xyzrpy[:, 2] += crane.home[2, 3]
    from robocrane.poses import poses_from_xyzrpy

    poses = poses_from_xyzrpy(xyzrpy)
    reps = 3 if quick else 7
    ours = time_calls(lambda: crane.cable_lengths(poses), reps)
    base = time_calls(lambda: numpy_lengths(crane, poses), reps)
    check = poses[:1000]
    np.testing.assert_allclose(crane.cable_lengths(check), numpy_lengths(crane, check), atol=1e-12)
    row = percentile_row(f"IK batch of {n:.0e} poses", ours, "ms", base)
    row["note"] = f"{n / np.median(ours) / 1e6:.1f} M poses/s (numpy einsum baseline)"
    rows.append(row)

    # one structure matrix, one tension solve
    pose = poses[0]
    calls = 2000 if quick else 20000
    rows.append(percentile_row(
        "structure matrix W (one pose)",
        time_calls(lambda: crane.structure_matrix(pose), calls), "us",
        time_calls(lambda: numpy_structure(crane, pose), calls), "numpy baseline"))
    w = crane.structure_matrix(pose)
    wext = crane.gravity_wrench(pose, 0.0)
    from robocrane import _kernels

    t_out, work, rhs = np.empty(6), np.empty((6, 7)), np.ascontiguousarray(-wext)
    rows.append(percentile_row(
        "tension solve t = -W^-1 w (kernel)",
        time_calls(lambda: _kernels.solve6(w, rhs, t_out, work), calls), "us",
        time_calls(lambda: np.linalg.solve(w, rhs), calls), "numpy.linalg.solve baseline"))
    rows.append(percentile_row(
        "tensions(T) public API (W + gravity + solve)",
        time_calls(lambda: crane.tensions(pose), calls), "us",
        time_calls(lambda: np.linalg.solve(numpy_structure(crane, pose), -wext), calls),
        "baseline: numpy W + solve"))

    # forward kinematics, warm (1 cm / 1 deg away) and cold (from home)
    ncases = 300 if quick else 3000
    for label, near in (("warm 1 cm/1 deg", True), ("cold from home", False)):
        cases = _fk_cases(crane, ncases, rng, near)
        out = np.empty((4, 4))
        t_ours = np.empty(len(cases))
        t_base = np.empty(len(cases))
        iters = np.empty(len(cases), dtype=int)
        fk = crane.forward_kinematics_into
        clock = time.perf_counter
        fk(cases[0][0], cases[0][1], out, 1e-10)
        for k, (lengths, guess, _truth) in enumerate(cases):
            t0 = clock()
            _status, it, _res = fk(lengths, guess, out, 1e-10)
            t_ours[k] = clock() - t0
            iters[k] = it
            t0 = clock()
            numpy_fk(crane, lengths, guess, 1e-10)
            t_base[k] = clock() - t0
        row = percentile_row(f"FK {label} to 1e-10 m", t_ours, "us", t_base,
                             f"iterations median {np.median(iters):.0f}, max {iters.max()} "
                             "(baseline: numpy Newton)")
        row["iterations_median"] = float(np.median(iters))
        row["iterations_max"] = int(iters.max())
        rows.append(row)
        first_lengths, first_guess = cases[0][0], cases[0][1]

        def public_fk(lengths: np.ndarray = first_lengths, guess: np.ndarray = first_guess) -> None:
            crane.forward_kinematics(lengths, guess, tol=1e-10)

        rows.append(percentile_row(f"FK {label}, public API (validation + result object)",
                                   time_calls(public_fk, min(calls, 5000)), "us"))
    return rows


def format_rows(rows: list[Row]) -> str:
    head = f"{'benchmark':<52} {'median':>10} {'p99':>10} {'baseline':>10} {'ratio':>7}  note"
    lines = [head, "-" * len(head)]
    for r in rows:
        def f(v: Any) -> str:
            return "-" if v is None else f"{v:10.3f}"
        unit = r.get("unit", "")
        if r.get("median") is None and r.get("value") is not None:  # a single figure
            r = dict(r, median=r["value"])
            extra = {k: v for k, v in r.items() if k.endswith(("_us_per_period", "model"))}
            if extra and not r.get("note"):
                r["note"] = ", ".join(f"{k} {v:.1f}" if isinstance(v, float) else f"{k} {v}"
                                      for k, v in extra.items())
        ratio = r.get("ratio")
        rtext = "      -" if ratio is None else f"{ratio:6.1f}x"
        lines.append(f"{r['name'][:52]:<52} {f(r.get('median'))} {f(r.get('p99'))} "
                     f"{f(r.get('baseline'))} {rtext}  [{unit}] {r.get('note', '')}")
    return "\n".join(lines)


def run_benchmarks(suites: list[str], *, quick: bool = False, json_output: bool = False,
                   model: str = "nist-large") -> int:
    """Run the named suites (all when empty) and print their rows."""
    from robocrane.cli import UsageError

    names = suites or list(SUITES)
    unknown = [s for s in names if s not in SUITES]
    if unknown:
        raise UsageError(f"unknown benchmark suite {unknown[0]!r}; suites: {', '.join(SUITES)}")
    results: dict[str, list[Row]] = {}
    for name in names:
        try:
            mod = importlib.import_module(SUITES[name])
        except ModuleNotFoundError:
            if suites:
                raise UsageError(f"benchmark suite {name!r} is not available") from None
            continue
        rows = mod.run(quick=quick, model=model) if name == "kinematics" else mod.run(quick=quick)
        results[name] = rows
        if not json_output:
            print(f"\n== {name} ==")
            print(format_rows(rows), flush=True)
    if json_output:
        print(json.dumps(results))
    return 0


if __name__ == "__main__":  # pragma: no cover
    run_benchmarks([], quick=False)
