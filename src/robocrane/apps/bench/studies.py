"""Benchmark of the batched evaluator and the study engines.

``run(quick)`` returns one row per figure in the format of :mod:`robocrane.apps.bench`:
``name``, ``unit`` (``ns/pose``), ``median`` and ``p99`` over the repetitions
(blocks of 10⁶ poses, or whole study runs), ``baseline`` (the same work done
another way, in the same run, same unit), ``ratio`` = baseline / median (> 1:
faster than the baseline; for the engines: the speed-up), ``note``, and
``value`` = poses per second (``value_unit``). Figures:

1. ``evaluate_xyzrpy_1core`` — poses per second on one core for 10⁷ random
   ``(N, 6)`` poses (10⁶ with ``quick``), timed in blocks of 10⁶; baseline: the
   same evaluation (W, gravity, tensions, margins, plane distances) in numpy
   with ``numpy.linalg.solve`` on stacked matrices, on 2·10⁵ poses;
2. ``evaluate_matrices_1core`` — the same with ``(N, 4, 4)`` poses;
3. ``study_processes_2`` and ``study_dask_2`` — poses per second of a
   translation-grid study on 2 local processes and on a 2-worker Dask
   LocalCluster; baseline: the in-process engine on the same study;
4. ``machine_parallel_capacity_2`` — what two cores give here at all: the
   throughput of the evaluator in two processes at once over one process
   (a shared or throttled virtual machine shows well under 2; the study
   speed-ups cannot beat this).

Run ``python -m robocrane.apps.bench.studies [--quick]`` for a table.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

import robocrane
from robocrane.poses import poses_from_xyzrpy
from robocrane.studies import _kernel as K
from robocrane.studies.engines import DaskEngine, LocalEngine, ProcessEngine, split, task_size
from robocrane.studies.evaluate import evaluate_raw, pack, structure_matrices
from robocrane.studies.grid import PoseGrid

BLOCK = 1_000_000


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """Poses over the NIST crane's workspace box, feasible and infeasible mixed."""
    return np.column_stack([rng.uniform(-3.0, 3.0, n), rng.uniform(-3.0, 3.0, n),
                            rng.uniform(0.3, 6.0, n), rng.uniform(-0.5, 0.5, (n, 3))])


def numpy_evaluate(consts: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The evaluation in plain numpy with stacked ``numpy.linalg.solve`` (the baseline)."""
    t = poses_from_xyzrpy(q)
    w = structure_matrices(consts, t)
    g = consts[K.C_GRAV:K.C_GRAV + 3]
    s = t[:, :3, :3] @ consts[K.C_MOMENT:K.C_MOMENT + 3]
    rhs = np.empty((q.shape[0], 6))
    rhs[:, :3] = -(consts[K.C_MASS] * g + consts[K.C_WRENCH:K.C_WRENCH + 3])
    rhs[:, 3:] = -(np.cross(s, g) + consts[K.C_WRENCH + 3:K.C_WRENCH + 6])
    tens = np.linalg.solve(w, rhs[..., None])[..., 0]
    lo, hi = consts[K.C_TMIN], consts[K.C_TMAX]
    margin = np.minimum(tens - lo, hi - tens)
    b = consts[K.C_PLAT:K.C_PLAT + 18].reshape(6, 3)
    pts = t[:, None, :3, 3] + np.einsum("nij,cj->nci", t[:, :3, :3], b)
    dist = pts @ consts[K.C_PLANE:K.C_PLANE + 3] - consts[K.C_PLANE + 3]
    feasible = (margin.min(axis=1) >= 0) & (dist.min(axis=1) >= consts[K.C_DMIN])
    return tens, feasible


def _blocks(consts: np.ndarray, n: int, rng: np.random.Generator,
            matrices: bool) -> list[float]:
    """Seconds per block of :data:`BLOCK` poses (generation not timed)."""
    times = []
    out = np.zeros((K.N_FIELDS, min(n, BLOCK)))  # touched: page faults are not timed
    for _ in range(max(1, n // BLOCK)):
        q = random_poses(rng, min(n, BLOCK))
        arg = poses_from_xyzrpy(q) if matrices else q
        t0 = time.perf_counter()
        evaluate_raw(consts, arg, out)
        times.append(time.perf_counter() - t0)
    return times


def _spin(seconds: float) -> int:
    """Evaluate a fixed batch over and over for ``seconds``; returns poses done."""
    crane = robocrane.load_crane("nist-large")
    consts = pack(crane, 400.0, (0.0, 0.0, 0.5))
    q = random_poses(np.random.default_rng(1), 200_000)
    out = np.zeros((K.N_FIELDS, q.shape[0]))
    evaluate_raw(consts, q, out)
    done = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        evaluate_raw(consts, q, out)
        done += q.shape[0]
    return done


def _capacity(seconds: float) -> dict[str, Any]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        for f in [pool.submit(_spin, 0.2) for _ in range(2)]:
            f.result()  # both workers up and compiled
        one = pool.submit(_spin, seconds).result() / seconds
        both = sum(f.result() for f in [pool.submit(_spin, seconds) for _ in range(2)]) / seconds
    return _row("machine_parallel_capacity_2", np.array([1 / both]), 1 / one,
                "two processes evaluating at once vs one: what 2 cores give on this machine",
                baseline_value=one)


def _engine_rate(engine: Any, grid: PoseGrid, consts: np.ndarray) -> float:
    tasks = split(0, consts, grid, task_size(grid.size, engine.workers))
    t0 = time.perf_counter()
    for _ in engine.run(tasks):
        pass
    return grid.size / (time.perf_counter() - t0)


def _row(name: str, per_pose_s: np.ndarray, baseline_s: float, note: str,
         **extra: Any) -> dict[str, Any]:
    """A row in ns/pose from per-pose times [s] of the repetitions."""
    med = float(np.median(per_pose_s)) * 1e9
    rate = 1.0 / float(np.mean(per_pose_s))
    return {"name": name, "unit": "ns/pose", "median": med,
            "p99": float(np.percentile(per_pose_s, 99)) * 1e9, "baseline": baseline_s * 1e9,
            "ratio": baseline_s * 1e9 / med, "value": rate, "value_unit": "poses/s",
            "note": note, **extra}


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Measure the figures (module docstring); ``quick`` uses 10× fewer poses."""
    crane = robocrane.load_crane("nist-large")
    consts = pack(crane, 400.0, (0.0, 0.0, 0.5))
    rng = np.random.default_rng(20240601)
    evaluate_raw(consts, random_poses(rng, 1000))  # compile / load the cache
    evaluate_raw(consts, poses_from_xyzrpy(random_poses(rng, 1000)))
    n = BLOCK if quick else 10 * BLOCK

    n_base = 200_000 if not quick else 50_000
    qb = random_poses(rng, n_base)
    numpy_evaluate(consts, qb[:1000])
    t0 = time.perf_counter()
    numpy_evaluate(consts, qb)
    base = (time.perf_counter() - t0) / n_base

    out: list[dict[str, Any]] = []
    for name, matrices in (("evaluate_xyzrpy_1core", False), ("evaluate_matrices_1core", True)):
        per = min(n, BLOCK)
        times = np.array(_blocks(consts, n, rng, matrices)) / per
        total = per * times.size
        out.append(_row(name, times, base,
                        f"{1 / times.mean() / 1e6:.1f} M poses/s over {total:.0e} poses, "
                        f"baseline numpy.linalg.solve on stacked W ({n_base:.0e} poses)",
                        n=total, baseline_value=1 / base))

    cells = (100, 100, 50) if quick else (200, 200, 100)
    grid = PoseGrid((0, 1, 2), (-3.0, -3.0, 0.3), (3.0, 3.0, 6.0), cells, (0.0,) * 6)
    reps = 1 if quick else 3
    local = LocalEngine()
    _engine_rate(local, PoseGrid(grid.axes, grid.lows, grid.highs, (8, 8, 8), grid.fixed),
                 consts)
    local_s = float(np.median([1 / _engine_rate(local, grid, consts) for _ in range(reps)]))
    for name, make in (("study_processes_2", lambda: ProcessEngine(2)),
                       ("study_dask_2", lambda: DaskEngine(local_workers=2))):
        t0 = time.perf_counter()
        engine = make()
        startup = time.perf_counter() - t0
        try:
            per_pose = np.array([1 / _engine_rate(engine, grid, consts) for _ in range(reps)])
        finally:
            engine.close()
        out.append(_row(name, per_pose, local_s,
                        f"speed-up over the in-process engine on a {grid.size:.0e}-cell study; "
                        f"engine start {startup:.1f} s (not timed)", n=grid.size,
                        baseline_value=1 / local_s, startup_s=startup))
    out.append(_capacity(0.5 if quick else 2.0))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description="benchmark of robocrane.studies")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = run(args.quick)
    if args.json:
        print(json.dumps(rows))
        return
    print(f"{'figure':30s} {'poses/s':>10s} {'median':>8s} {'p99':>8s} {'baseline':>9s} "
          f"{'ratio':>7s}  [ns/pose] note")
    for r in rows:
        print(f"{r['name']:30s} {r['value']:10.3g} {r['median']:8.1f} {r['p99']:8.1f} "
              f"{r['baseline']:9.1f} {r['ratio']:6.2f}x  {r['note']}")


if __name__ == "__main__":
    main()
