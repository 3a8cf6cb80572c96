"""``robocrane study …``: run study files, evaluate poses in bulk.

* ``robocrane study run STUDY.toml [--out DIR] [--workers N | --dask-local N |
  --scheduler tcp://HOST:PORT] [--no-plots] [--json]``
* ``robocrane study evaluate MODEL (--pose X Y Z RX RY RZ)… | --poses FILE
  [--payload KG] [--payload-com CX CY CZ] [--json]``

Both print one JSON object with ``--json``; user errors raise
:class:`~robocrane.errors.RobocraneError` (one line, exit status 2).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from robocrane.apps.cli import checks
from robocrane.plausible import BODY, POSE, array_problem

EXIT_OK = 0


class StudyUsageError(checks.ArgumentError):
    """Bad command-line input to ``robocrane study``."""


def _cmd_run(args: argparse.Namespace) -> int:
    from robocrane._io import claim_all
    from robocrane.progress import progress_bar
    from robocrane.studies.engines import make_engine
    from robocrane.studies.output import json_ready, write_outputs
    from robocrane.studies.runner import run_study
    from robocrane.studies.spec import load_study

    study = load_study(args.study)
    out = Path(args.out) if args.out else Path("out") / study.name
    stem = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in study.name) or "study"
    # (refused before the study runs, not after: a directory that can be written, and
    # no result replaced without --force)
    checks.output_dir(out)
    claim_all([out / f"{stem}.npz", out / f"{stem}.json"], args.force)
    engine = make_engine(args.workers, args.dask_local, args.scheduler)
    try:
        total = study.grid.size * len(study.cases)
        bar = progress_bar(total, unit="poses", desc=study.name,
                           enabled=False if args.json else None)
        res = run_study(study, engine, bar)
    finally:
        engine.close()
    files = write_outputs(res, out, plots=study.plots and not args.no_plots,
                          max_plots=study.max_plots,
                          on_exists="overwrite" if args.force else "error")
    if args.json:
        print(json.dumps(json_ready(res.summary), allow_nan=False))
        return EXIT_OK
    s = res.summary
    unit = s["cases"][0]["volume_unit"] if s["cases"] else ""
    lines = [f"{study.name} ({study.kind}): {s['poses']:,} poses in {s['elapsed_s']:.2f} s "
             f"on {s['engine']} ({s['workers']} worker{'s' if s['workers'] != 1 else ''})"]
    for c in s["cases"]:
        margin = "-" if c["min_margin_n"] is None else f"{c['min_margin_n']:.0f} N"
        lines.append(f"  [{c['case']}] {c['label']}: feasible {c['feasible_volume']:.4g} {unit} "
                     f"({100 * c['feasible_fraction']:.1f} %), min margin {margin}")
    for rank, d in enumerate(s.get("best_designs", []), 1):
        lines.append(f"  best #{rank}: " + ", ".join(f"{k}={v:g}" for k, v in d["design"].items())
                     + f"  score {d['score']}")
    lines.append(f"  data {files['data']}, summary {files['summary']}, "
                 f"{len(files['plots'])} plot(s) in {out}")
    print("\n".join(lines))
    return EXIT_OK


def _read_poses(args: argparse.Namespace) -> np.ndarray:
    if (args.pose is None) == (args.poses is None):
        raise StudyUsageError("give --pose (one or more times) or --poses FILE")
    if args.pose is not None:
        q = np.array(args.pose, dtype=float)
    else:
        p = checks.input_file(args.poses, "--poses")
        try:
            q = np.load(p) if p.suffix == ".npy" else np.loadtxt(p, delimiter=",", ndmin=2)
        except (OSError, ValueError) as exc:
            raise StudyUsageError(f"--poses {p}: cannot read poses ({exc})") from None
        if q.ndim != 2 or q.shape[1] != 6:
            raise StudyUsageError(f"--poses {p}: need N rows of x, y, z, rx, ry, rz; "
                                  f"got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise StudyUsageError("poses: every value must be finite")
    problem = array_problem(POSE, q)
    if problem is not None:
        raise StudyUsageError(f"poses: {problem}")
    return q


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from robocrane.model import load_crane
    from robocrane.studies.evaluate import STATUS_BITS, evaluate

    crane = load_crane(args.model)
    q = _read_poses(args)
    payload = checks.payload(crane, args.payload)
    com = checks.numbers(args.payload_com, "--payload-com", BODY)
    r = evaluate(crane, q, payload, com, exact_condition=True)
    rows: list[dict[str, Any]] = []
    for i in range(len(r)):
        bits = int(r.status[i])
        rows.append({
            "pose_xyzrpy": q[i].tolist(),
            "feasible": bool(r.feasible[i]),  # (never with a non-finite tension)
            "tensions_n": [None if math.isnan(t) else float(t) for t in r.tensions[i]],
            "min_margin_n": float(r.min_margin[i]) if math.isfinite(r.min_margin[i]) else None,
            "limiting_cable": int(r.limiting_cable[i]) + 1,
            "min_plane_distance_m": float(r.min_plane_distance[i])
            if math.isfinite(r.min_plane_distance[i]) else None,
            "condition": float(r.condition[i]) if r.condition is not None
            and math.isfinite(r.condition[i]) else None,
            "problems": [name for name, bit in
                         STATUS_BITS.items() if bits & bit],
        })
    data = {"model": str(args.model), "payload_kg": payload, "poses": rows,
            "feasible": int(r.feasible.sum()), "count": len(r)}
    if args.json:
        print(json.dumps(data, allow_nan=False))
    else:
        for row in rows:
            state = ("feasible" if row["feasible"]
                     else "INFEASIBLE (" + ", ".join(row["problems"]) + ")")
            margin = "-" if row["min_margin_n"] is None else f"{row['min_margin_n']:.1f} N"
            print(f"{' '.join(f'{v:g}' for v in row['pose_xyzrpy'])}: {state}; "
                  f"min margin {margin} (cable {row['limiting_cable']})")
        print(f"{data['feasible']}/{data['count']} feasible")
    return EXIT_OK


def register(subparsers: Any) -> None:
    """Add the ``study`` verb and its sub-commands to the main parser."""
    sp = subparsers.add_parser("study", help="offline tension-feasibility studies",
                               description="offline tension-feasibility studies")
    sub = sp.add_subparsers(dest="study_command", required=True, parser_class=type(sp))

    run = sub.add_parser("run", help="run a study file", description="run a study file "
                         "(workspace, orientation, payload or design sweep)")
    run.set_defaults(func=_cmd_run)
    run.add_argument("study", help="study file (TOML)")
    run.add_argument("--out", default=None, help="output directory (default out/<name>)")
    eng = run.add_mutually_exclusive_group()
    eng.add_argument("--workers", type=int, default=None, metavar="N",
                     help="local worker processes (default: this process only)")
    eng.add_argument("--dask-local", type=int, default=None, metavar="N",
                     help="start a local Dask cluster of N worker processes")
    eng.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                     help="use the Dask scheduler at this address")
    run.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    run.add_argument("--force", action="store_true",
                     help="replace an existing result in the output directory")
    run.add_argument("--json", action="store_true", help="print one JSON object (the summary)")

    ev = sub.add_parser("evaluate", help="tensions and feasibility of many poses",
                        description="tensions and feasibility of many poses (batched)")
    ev.set_defaults(func=_cmd_evaluate)
    ev.add_argument("model", help="crane model file or shipped name (e.g. nist-large)")
    ev.add_argument("--pose", nargs=6, type=float, action="append", default=None,
                    metavar=("X", "Y", "Z", "RX", "RY", "RZ"), help="[m, rad]; repeatable")
    ev.add_argument("--poses", default=None, metavar="FILE",
                    help="poses as .npy (N, 6) or CSV rows x,y,z,rx,ry,rz")
    ev.add_argument("--payload", type=float, default=0.0, metavar="KG")
    ev.add_argument("--payload-com", nargs=3, type=float, default=(0.0, 0.0, 0.0),
                    metavar=("CX", "CY", "CZ"), help="payload centre of mass in {P} [m]")
    ev.add_argument("--json", action="store_true", help="print one JSON object")
    ev.set_defaults(strict_numerics=True)


if __name__ == "__main__":  # pragma: no cover
    from robocrane.apps.cli import main

    sys.exit(main(["study", *sys.argv[1:]]))
