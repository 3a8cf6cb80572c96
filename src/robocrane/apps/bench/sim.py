"""Benchmark of the simulated crane: real-time factor with the boards running.

The plant is driven the way the controller drives it: one call per 1 ms
control period (one 1 ms MuJoCo step holding three 1/3 ms servo-board steps,
the default rates). Each case reports the
real-time factor (simulated time / wall time over the whole run) and the
median, p99 and worst wall time of one control period.

* ``sim.rtf.hanging``: nist-large holding its home pose (position mode); its
  baseline is the single-rate plant (MuJoCo at the boards' 1/3 ms step, three
  physics steps per period) run interleaved with it in chunks of 0.5 s, and
  its ratio the speed-up over it (real-time factors: higher is faster);
* ``sim.rtf.moving``: nist-large while all six winches run trapezoidal moves
  that carry the platform 0.2 m sideways and back;
* ``sim.rtf.mobile``: nist-mobile holding its home pose;
* ``sim.build_s``: building a plant (MJCF, MuJoCo compile, equilibrium).

Run ``python -m robocrane.apps.bench.sim [--quick] [--json]``; :func:`run` returns
the rows for ``robocrane bench``. Timings are wall-clock, so they vary with
machine load; no test depends on them.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from robocrane.model import load_crane
from robocrane.poses import pose_from_xyzrpy
from robocrane.sim.options import SimOptions
from robocrane.sim.plant import SimulatedCrane

PERIOD_S = 0.001


def _periods(sim: SimulatedCrane, seconds: float, each: Callable[[int], None] | None = None
             ) -> tuple[float, np.ndarray]:
    """Run ``seconds`` of simulated time in control periods; (wall total, per-period µs)."""
    n = round(seconds / PERIOD_S)
    steps = round(PERIOD_S / sim.dt_s)
    out = np.empty(n)
    clock = time.perf_counter_ns
    start = clock()
    for j in range(n):
        if each is not None:
            each(j)
        t0 = clock()
        sim.step(steps)
        out[j] = (clock() - t0) * 1e-3
    return (clock() - start) * 1e-9, out


def _row(name: str, seconds: float, wall: float, per: np.ndarray, **extra: Any) -> dict[str, Any]:
    return {
        "name": name,
        "value": seconds / wall,
        "unit": "x real time",
        "median_us_per_period": float(np.median(per)),
        "p99_us_per_period": float(np.percentile(per, 99)),
        "max_us_per_period": float(per.max()),
        "simulated_s": seconds,
        **extra,
    }


def _moving(sim: SimulatedCrane, seconds: float) -> Callable[[int], None]:
    """A callback that commands a 0.2 m sideways move and back, all six winches."""
    crane = sim.crane
    cpm = np.asarray(crane.encoders.counts_per_m if crane.encoders else np.ones(6))
    home = crane.home
    side = pose_from_xyzrpy(home[0, 3] + 0.2, home[1, 3], home[2, 3])
    counts0 = np.zeros(6, dtype=np.int64)
    sim.drives.read_counts(counts0)
    d_len = crane.cable_lengths(side) - crane.cable_lengths(home)
    there = counts0 + np.rint(d_len * cpm).astype(np.int64)
    v = np.full(6, 0.1) * np.abs(cpm)
    a = np.full(6, 0.3) * np.abs(cpm)
    half = round(seconds / PERIOD_S / 2)

    def each(j: int) -> None:
        if j == 0:
            sim.drives.command_position(there, v, a)
        elif j == half:
            sim.drives.command_position(counts0, v, a)

    return each


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Run the cases; rows with ``name``, ``value``, ``unit`` and period statistics."""
    seconds = 2.0 if quick else 10.0
    large = load_crane("nist-large")
    mobile = load_crane("nist-mobile")
    t0 = time.perf_counter()
    sim = SimulatedCrane(large)
    build = time.perf_counter() - t0
    sim.step(30)  # compile / load the cached kernels
    rows = []
    single = SimulatedCrane(large, options=SimOptions(physics_dt_s=sim.board_dt_s,
                                                      board_dt_s=sim.board_dt_s))
    single.step(30)
    chunk = 0.5
    walls, pers, base_walls = [], [], []
    for _ in range(max(1, round(seconds / chunk))):
        wall, per = _periods(sim, chunk)
        walls.append(wall)
        pers.append(per)
        base_walls.append(_periods(single, chunk)[0])
    done = chunk * len(walls)
    row = _row("sim.rtf.hanging", done, sum(walls), np.concatenate(pers), model="nist-large",
               native=sim.native, board_steps=sim.board_steps)
    row["baseline"] = done / sum(base_walls)
    row["ratio"] = row["value"] / row["baseline"]
    row["note"] = (f"median_us_per_period {row['median_us_per_period']:.1f}, p99_us_per_period "
                   f"{row['p99_us_per_period']:.1f}; baseline: single-rate plant, MuJoCo at "
                   f"{sim.board_dt_s * 1e3:.3g} ms (x real time)")
    rows.append(row)
    sim = SimulatedCrane(large)
    wall, per = _periods(sim, seconds, _moving(sim, seconds))
    rows.append(_row("sim.rtf.moving", seconds, wall, per, model="nist-large",
                     native=sim.native))
    sim = SimulatedCrane(mobile)
    wall, per = _periods(sim, seconds)
    rows.append(_row("sim.rtf.mobile", seconds, wall, per, model="nist-mobile",
                     native=sim.native))
    rows.append({"name": "sim.build_s", "value": build, "unit": "s", "model": "nist-large"})
    return rows


def format_rows(rows: Sequence[dict[str, Any]]) -> str:
    """A plain-text table of :func:`run`'s rows."""
    lines = []
    for r in rows:
        if "median_us_per_period" in r:
            lines.append(f"{r['name']:<18} {r['value']:8.1f} {r['unit']:<12} "
                         f"period median {r['median_us_per_period']:6.1f} µs, "
                         f"p99 {r['p99_us_per_period']:6.1f} µs, "
                         f"max {r['max_us_per_period']:7.1f} µs")
        else:
            lines.append(f"{r['name']:<18} {r['value']:8.3f} {r['unit']}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m robocrane.apps.bench.sim [--quick] [--json]``."""
    p = argparse.ArgumentParser(prog="python -m robocrane.apps.bench.sim", description=__doc__)
    p.add_argument("--quick", action="store_true", help="2 s of simulated time per case")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    rows = run(quick=args.quick)
    if args.json:
        print(json.dumps({"suite": "sim", "results": rows}))
    else:
        print(format_rows(rows))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
