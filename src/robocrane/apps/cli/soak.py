"""``robocrane soak``: random operator timelines and fault drills on the simulated crane,
judged on its ground truth (:mod:`robocrane.apps.soak`).

``robocrane soak 200`` runs 200 seeded property runs over every core and prints a table
per crane; ``--drills K`` adds K drills of every fault class and their table (detection
latency, travel and tension after the detection, drives left enabled); ``--only SEED``
reruns one run and prints its violations; ``--json FILE`` writes every run's figures.
Exits 1 when a run broke an invariant or a drilled fault went unnoticed.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from robocrane.errors import RobocraneError

MAX_RUNS = 1_000_000


def register(subparsers: Any) -> None:
    """Add the ``soak`` verb to the ``robocrane`` command line."""
    sp = subparsers.add_parser(
        "soak", help="random operator timelines and fault drills, judged on the "
        "simulated crane's true tensions and pose",
        description="seeded random operator timelines on both shipped cranes (every "
        "command, frame and mode, go-to moves, dropouts, stops) and fault drills, checked "
        "on the simulated crane's ground truth; exits 1 on any violation")
    sp.set_defaults(func=_cmd_soak)
    sp.add_argument("runs", type=int, nargs="?", default=20, metavar="N",
                    help="property runs (default 20)")
    sp.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    sp.add_argument("--only", type=int, default=None, metavar="SEED",
                    help="rerun the property run of this seed alone")
    sp.add_argument("--duration", type=float, default=None, metavar="S",
                    help="simulated seconds per property run (default 12)")
    sp.add_argument("--drills", type=int, default=0, metavar="K",
                    help="also K drills of every fault class")
    sp.add_argument("--jobs", type=int, default=None, metavar="J",
                    help="worker processes (default: one per core)")
    sp.add_argument("--json", default=None, metavar="FILE",
                    help="write every run's figures to FILE (JSON)")


def _cmd_soak(args: argparse.Namespace) -> int:
    from robocrane import _io
    from robocrane.apps import soak
    from robocrane.apps.cli import checks
    from robocrane.progress import progress_bar

    if not 0 <= args.runs <= MAX_RUNS:
        raise RobocraneError(f"N: between 0 and {MAX_RUNS} runs")
    if not 0 <= args.drills <= 10_000:
        raise RobocraneError("--drills: between 0 and 10000 per fault class")
    if args.jobs is not None and not 1 <= args.jobs <= 256:
        raise RobocraneError("--jobs: between 1 and 256")
    if args.seed < 0 or (args.only is not None and args.only < 0):
        raise RobocraneError("--seed/--only: a seed is not negative")
    duration = soak.RUN_S if args.duration is None else args.duration
    if not (math.isfinite(duration) and 1.0 <= duration <= 600.0):
        raise RobocraneError("--duration: between 1 and 600 s")
    if args.json:
        checks.output_file(args.json, "--json")  # refused now, not after the runs
    if args.only is not None:
        results = [soak.run_property(args.only, duration)]
    else:
        bar = progress_bar(args.runs, unit="runs", desc="soak")
        try:
            results = soak.soak(args.runs, seed=args.seed, duration_s=duration,
                                jobs=args.jobs, progress=bar.update)
        finally:
            bar.close()
    print(soak.property_table(results))
    drilled = []
    if args.drills:
        bar = progress_bar(args.drills * len(soak.FAULT_KINDS), unit="drills", desc="drills")
        try:
            drilled = soak.drills(args.drills, seed=args.seed, jobs=args.jobs,
                                  progress=bar.update)
        finally:
            bar.close()
        print(soak.drill_table(drilled))
    if args.json:
        _io.write_text(args.json, json.dumps({"runs": soak.as_dicts(results),
                                              "drills": soak.as_dicts(drilled)}, indent=1))
    bad = sum(bool(r.violations) for r in results)
    missed = [r for r in drilled if not r.detected]
    for r in missed[:10]:
        print(f"  drill seed {r.seed} ({r.crane}): {r.kind} at {r.injected_s:.3f} s "
              "was not detected")
    if bad or missed:
        print(f"FAILED: {bad} of {len(results)} runs broke an invariant, "
              f"{len(missed)} of {len(drilled)} drilled faults went unnoticed")
        return 1
    print(f"ok: {len(results)} runs, {len(drilled)} drills")
    return 0
