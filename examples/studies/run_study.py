"""Run the example studies through the Python API and print their headline figures.

    PYTHONPATH=src python examples/studies/run_study.py [--full] [--out DIR]

By default the studies run on coarse grids (16 cells per axis) with one plot each;
``--full`` uses the grids of the study files and all their plots.
The same studies run from the command line with ``robocrane study run FILE``.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

import robocrane
from robocrane.studies import evaluate
from robocrane.studies.grid import PoseGrid
from robocrane.studies.output import write_outputs
from robocrane.studies.runner import run_study
from robocrane.studies.spec import Study, load_study

HERE = Path(__file__).resolve().parent


def coarse(study: Study, cells: int) -> Study:
    """The same study on a coarser grid (for a quick run)."""
    g = study.grid
    small = PoseGrid(g.axes, g.lows, g.highs, (cells, cells, cells), g.fixed)
    cases = [dataclasses.replace(c, grid=small.with_fixed(c.grid.fixed)) for c in study.cases]
    return dataclasses.replace(study, grid=small, cases=cases)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--full", action="store_true", help="the study files' grids and plots")
    ap.add_argument("--out", default="out/studies")
    args = ap.parse_args()

    crane = robocrane.load_crane("nist-large")
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(-2, 2, (1000, 2)), rng.uniform(1, 5, 1000),
                             rng.uniform(-0.2, 0.2, (1000, 3))])
    r = evaluate(crane, poses, payload_mass=400.0, payload_com=(0.0, 0.0, 0.5))
    print(f"batched evaluator: {int(r.feasible.sum())}/{len(r)} random poses feasible, "
          f"worst margin {np.nanmin(r.min_margin):.0f} N")

    for name in ("workspace_nist_large.toml", "orientation_nist_large.toml", "design_nist.toml"):
        study = load_study(HERE / name)
        if not args.full:
            study = coarse(study, 16)
        res = run_study(study)
        write_outputs(res, Path(args.out) / study.name,
                      max_plots=study.max_plots if args.full else 1)
        s = res.summary
        print(f"{study.name}: {s['poses']:,} poses, {s['poses_per_s']:.3g} poses/s")
        for c in s["cases"][:3]:
            print(f"  {c['label']}: {c['feasible_volume']:.4g} {c['volume_unit']} feasible")
        for d in s.get("best_designs", []):
            print(f"  best design {d['design']} score {d['score']:.4g}")


if __name__ == "__main__":
    main()
