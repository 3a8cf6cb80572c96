"""Run a :class:`~robocrane.studies.spec.Study` on an engine and summarise it.

For each case the runner fills four maps over the grid — smallest tension
margin [N], largest tension [N], limiting cable (0-based) and status bits —
and derives the feasible volume (midpoint rule: feasible cells × cell volume,
in m³ for translation grids and rad³ for orientation grids), its fraction of
the box, margin statistics over the feasible cells, and the boundary: feasible
cells with an infeasible face neighbour (the staircase area of the faces
between feasible and infeasible cells is reported as ``boundary_area``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robocrane.progress import Progress
from robocrane.studies.engines import Engine, LocalEngine, split, task_size
from robocrane.studies.grid import UNITS
from robocrane.studies.spec import OBJECTIVES, Study


@dataclass(eq=False)
class StudyResult:
    """The maps and the summary of a study (``save``/``load`` round-trip exactly).

    Attributes:
        name, kind: from the study file.
        axis_names: the swept coordinates (e.g. ``("x", "y", "z")``).
        axes: their cell centres [m or rad].
        labels: one per case; ``params``: JSON-ready description of each case.
        min_margin, max_tension: ``(cases, n0, n1, n2)`` [N].
        limiting: ``(cases, n0, n1, n2)`` limiting cable, 0-based (int8).
        status: ``(cases, n0, n1, n2)`` evaluator status bits (0 = feasible).
        summary: the JSON summary (:func:`summarise`).
    """

    name: str
    kind: str
    axis_names: tuple[str, ...]
    axes: tuple[NDArray[np.float64], ...]
    labels: list[str]
    params: list[dict[str, Any]]
    min_margin: NDArray[np.float64]
    max_tension: NDArray[np.float64]
    limiting: NDArray[np.int8]
    status: NDArray[np.uint8]
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def feasible(self) -> NDArray[np.bool_]:
        return self.status == 0

    def boundary(self, case: int) -> NDArray[np.float64]:
        """Centres ``(M, 3)`` of the boundary cells of ``case`` (feasible cells with an
        infeasible face neighbour), in the swept coordinates [m or rad]."""
        mask, _ = boundary_mask(self.status[case] == 0)
        idx = np.nonzero(mask)
        return np.column_stack([self.axes[k][idx[k]] for k in range(3)])


def boundary_mask(feasible: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], list[int]]:
    """Feasible cells with an infeasible face neighbour, and per axis the number of faces
    between a feasible and an infeasible cell."""
    mask = np.zeros_like(feasible)
    faces = []
    for axis in range(feasible.ndim):
        a = np.moveaxis(feasible, axis, 0)
        m = np.moveaxis(mask, axis, 0)  # a view: writes land in mask
        diff = a[1:] != a[:-1]
        faces.append(int(diff.sum()))
        m[1:] |= diff & a[1:]
        m[:-1] |= diff & a[:-1]
    return mask, faces


def case_summary(res: StudyResult, i: int, steps: NDArray[np.float64]) -> dict[str, Any]:
    """Volume, fraction, margins and boundary of case ``i``."""
    feas = res.status[i] == 0
    n = int(feas.sum())
    cell = float(np.prod(steps))
    unit = UNITS[res.axis_names[0]]
    margins = res.min_margin[i][feas]
    tmax = res.max_tension[i][feas]
    bmask, faces = boundary_mask(feas)
    area = sum(f * float(np.prod(np.delete(steps, a))) for a, f in enumerate(faces))
    lim = res.limiting[i][(~feas) & np.isfinite(res.min_margin[i])]
    bits = res.status[i].astype(np.int64)
    return {
        "case": i,
        "label": res.labels[i],
        **res.params[i],
        "cells": int(feas.size),
        "feasible_cells": n,
        "feasible_fraction": n / feas.size,
        "feasible_volume": n * cell,
        "volume_unit": f"{unit}³",
        "min_margin_n": float(margins.min()) if n else None,
        "mean_margin_n": float(margins.mean()) if n else None,
        "p10_margin_n": float(np.percentile(margins, 10)) if n else None,
        "max_tension_n": float(tmax.max()) if n else None,
        "boundary_cells": int(bmask.sum()),
        "boundary_area": area,
        "boundary_area_unit": f"{unit}²",
        "infeasible_cells_by_cause": {
            "slack": int(((bits & 1) != 0).sum()),
            "overloaded": int(((bits & 2) != 0).sum()),
            "too_close": int(((bits & 4) != 0).sum()),
            "singular": int(((bits & 8) != 0).sum()),
        },
        "limiting_cable_of_infeasible_cells": {
            str(c + 1): int((lim == c).sum()) for c in range(6)
        },
    }


def rank_designs(study: Study, cases: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Designs best first by the study's objective, each scored by its worst case."""
    key = {"feasible_volume": "feasible_volume", "mean_margin": "mean_margin_n",
           "p10_margin": "p10_margin_n"}[study.objective or "feasible_volume"]
    by_design: dict[str, dict[str, Any]] = {}
    for c in cases:
        label = ", ".join(f"{k}={v:g}" for k, v in c["design"].items())
        value = c[key] if c[key] is not None else -np.inf
        entry = by_design.setdefault(label, {"design": c["design"], "score": np.inf,
                                             "cases": []})
        entry["score"] = min(entry["score"], value)
        entry["cases"].append(c["case"])
    ranked = sorted(by_design.values(), key=lambda e: -e["score"])
    for e in ranked:
        e["score"] = None if not np.isfinite(e["score"]) else float(e["score"])
    return ranked


def run_study(study: Study, engine: Engine | None = None,
              progress: Progress | None = None) -> StudyResult:
    """Evaluate every case of ``study`` on ``engine`` (in-process by default)."""
    engine = LocalEngine() if engine is None else engine
    grid = study.grid
    n_cases = len(study.cases)
    shape = (n_cases, grid.size)
    min_margin = np.empty(shape)
    max_tension = np.empty(shape)
    limiting = np.empty(shape, dtype=np.int8)
    status = np.empty(shape, dtype=np.uint8)
    size = task_size(grid.size * n_cases, engine.workers)
    tasks = [t for c in study.cases for t in split(c.index, c.consts, c.grid, size)]
    t0 = time.perf_counter()
    for r in engine.run(tasks):
        sl = slice(r.start, r.start + r.status.size)
        min_margin[r.case, sl] = r.min_margin
        max_tension[r.case, sl] = r.max_tension
        limiting[r.case, sl] = r.limiting
        status[r.case, sl] = r.status
        if progress is not None:
            progress.update(r.status.size)
    elapsed = time.perf_counter() - t0
    if progress is not None:
        progress.close()
    full = (n_cases, *grid.shape)
    res = StudyResult(
        name=study.name,
        kind=study.kind,
        axis_names=grid.names(),
        axes=tuple(grid.centres(k) for k in range(3)),
        labels=[c.label for c in study.cases],
        params=[c.params for c in study.cases],
        min_margin=min_margin.reshape(full),
        max_tension=max_tension.reshape(full),
        limiting=limiting.reshape(full),
        status=status.reshape(full),
    )
    cases = [case_summary(res, i, grid.steps) for i in range(n_cases)]
    res.summary = {
        "study": study.name,
        "kind": study.kind,
        "file": study.file,
        "model": study.model,
        "grid": {
            "axes": list(grid.names()),
            "lows": list(grid.lows),
            "highs": list(grid.highs),
            "cells": list(grid.cells),
            "cell_volume": grid.cell_volume,
            "box_volume": grid.box_volume,
        },
        "poses": grid.size * n_cases,
        "tasks": len(tasks),
        "elapsed_s": elapsed,
        "poses_per_s": grid.size * n_cases / elapsed if elapsed > 0 else None,
        **engine.describe(),
        "cases": cases,
    }
    if study.kind == "design":
        ranked = rank_designs(study, cases)
        res.summary["objective"] = {"name": study.objective,
                                    "meaning": OBJECTIVES[study.objective or "feasible_volume"]
                                    + ", worst case over each design's loads and orientations"}
        res.summary["best_designs"] = ranked[: study.top]
        res.summary["all_designs"] = ranked
    return res
