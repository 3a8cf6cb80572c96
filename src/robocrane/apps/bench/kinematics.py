"""The kinematics benchmarks (``robocrane bench kinematics``): IK, W, FK and the public
API against the obvious numpy implementations, measured in the same run."""

from __future__ import annotations

import math
import time

import numpy as np

from robocrane.apps.bench import Row, percentile_row, time_calls
from robocrane.crane import Crane
from robocrane.model import load_crane
from robocrane.poses import integrate_twist, pose_from_xyzrpy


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
