"""Study outputs: the data file (npz, reloads exactly), the JSON summary, PNG plots.

Files written by :func:`write_outputs` into the output directory:

* ``<name>.npz`` — the maps ``min_margin``, ``max_tension`` [N], ``limiting``
  (0-based cable), ``status`` (bits), the axes, and ``meta`` (JSON: labels,
  case parameters, summary); :func:`load_result` gives back an equal
  :class:`~robocrane.studies.runner.StudyResult`;
* ``<name>.json`` — the summary (also printed by ``robocrane study run --json``);
* ``<name>_case<i>.png`` — slices through the case's maps;
* ``<name>_designs.png`` (design studies), ``<name>_payload.png`` (several payloads).

Every file is written to a temporary name and renamed into place
(:mod:`robocrane._io`): an interrupt leaves the previous result whole. The data
file and the summary carry the same ``run_id``, and the summary is renamed into
place after the data file, so a summary never describes data that is not there
(:func:`load_result` with ``summary=`` checks the pair). :func:`write_outputs`
refuses to replace an existing result unless told to (``on_exists``).
"""

from __future__ import annotations

import json
import math
import os
import secrets
import time
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure

from robocrane import _io
from robocrane.errors import RobocraneError
from robocrane.studies.grid import UNITS
from robocrane.studies.runner import StudyResult

FORMAT_VERSION = 1
CABLE_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")


def json_ready(o: Any) -> Any:
    """Nested data with NaN/∞ as ``None`` and numpy scalars/arrays as Python values."""
    if isinstance(o, dict):
        return {str(k): json_ready(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [json_ready(v) for v in o]
    if isinstance(o, np.ndarray):
        return json_ready(o.tolist())
    if isinstance(o, np.generic):
        return json_ready(o.item())
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def new_run_id() -> str:
    """An identifier shared by the files of one write (time, process, random)."""
    return f"{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}-{secrets.token_hex(4)}"


def save_result(res: StudyResult, path: str | Path) -> Path:
    """Write the data file (compressed npz) atomically; the summary's ``run_id`` (one is
    made when absent) is stored with it."""
    p = Path(path)
    res.summary.setdefault("run_id", new_run_id())
    meta = {"format": FORMAT_VERSION, "name": res.name, "kind": res.kind,
            "axis_names": list(res.axis_names), "labels": res.labels, "params": res.params,
            "summary": res.summary}
    _io.save_npz(
        p, min_margin=res.min_margin, max_tension=res.max_tension, limiting=res.limiting,
        status=res.status, axis0=res.axes[0], axis1=res.axes[1], axis2=res.axes[2],
        meta=np.array(json.dumps(json_ready(meta))),
    )
    return p


class StaleSummaryError(RobocraneError):
    """A study summary does not belong to the data file beside it."""


def load_result(path: str | Path, summary: str | Path | None = None) -> StudyResult:
    """Read a data file written by :func:`save_result`; with ``summary`` (the JSON
    beside it), check that both come from the same write.

    Raises:
        StaleSummaryError: the summary's ``run_id`` is not the data file's.
    """
    with np.load(Path(path), allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        if summary is not None:
            theirs = json.loads(Path(summary).read_text(encoding="utf-8")).get("run_id")
            ours = meta["summary"].get("run_id")
            if theirs != ours:
                raise StaleSummaryError(f"{summary}: run_id {theirs!r} is not that of "
                                        f"{path} ({ours!r}); rerun the study")
        return StudyResult(
            name=meta["name"], kind=meta["kind"], axis_names=tuple(meta["axis_names"]),
            axes=(z["axis0"], z["axis1"], z["axis2"]), labels=meta["labels"],
            params=meta["params"], min_margin=z["min_margin"], max_tension=z["max_tension"],
            limiting=z["limiting"], status=z["status"], summary=meta["summary"],
        )


def _axis_label(name: str) -> str:
    pretty = {"x": "x", "y": "y", "z": "z (down)", "rx": "φx", "ry": "φy", "rz": "φz"}[name]
    return f"{pretty} [{UNITS[name]}]"


def _slice(res: StudyResult, case: int, keep: tuple[int, int], at: int) -> dict[str, Any]:
    """A 2-D slice: keep axes ``keep``, the third at index ``at``."""
    other = 3 - sum(keep)
    idx: list[Any] = [slice(None)] * 3
    idx[other] = at
    sl = tuple(idx)
    feas = res.status[case][sl] == 0
    if keep[0] > keep[1]:
        feas = feas.T
    def take(a: np.ndarray) -> np.ndarray:
        v = a[case][sl]
        return v.T if keep[0] > keep[1] else v
    return {"feasible": feas, "margin": take(res.min_margin), "tension": take(res.max_tension),
            "limiting": take(res.limiting).astype(float), "other": other,
            "value": float(res.axes[other][at])}


def plot_case(res: StudyResult, case: int, path: str | Path) -> Path:
    """Slices through one case: rows = two planes, columns = margin, max tension, cable.

    The planes go through the layer with the most feasible cells (first and second
    swept axes) and through the middle of the second axis (first and third axes).
    """
    feas = res.status[case] == 0
    counts = feas.sum(axis=(0, 1))
    k_best = int(np.argmax(counts)) if counts.any() else feas.shape[2] // 2
    planes = [((0, 1), k_best), ((0, 2), feas.shape[1] // 2)]
    fig = Figure(figsize=(15, 9.5), layout="constrained")
    axs = fig.subplots(2, 3)
    cable_map = ListedColormap(CABLE_COLOURS)
    for row, (keep, at) in enumerate(planes):
        s = _slice(res, case, keep, at)
        xa, ya = res.axes[keep[0]], res.axes[keep[1]]
        extent = (xa[0] - (xa[1] - xa[0]) / 2 if xa.size > 1 else xa[0] - 0.5,
                  xa[-1] + (xa[1] - xa[0]) / 2 if xa.size > 1 else xa[0] + 0.5,
                  ya[0] - (ya[1] - ya[0]) / 2 if ya.size > 1 else ya[0] - 0.5,
                  ya[-1] + (ya[1] - ya[0]) / 2 if ya.size > 1 else ya[0] + 0.5)
        other = res.axis_names[s["other"]]
        where = f"{other} = {s['value']:.3g} {UNITS[other]}"
        panels = (
            ("min tension margin [N]", np.where(s["feasible"], s["margin"], np.nan), "viridis"),
            ("max tension [N]", np.where(s["feasible"], s["tension"], np.nan), "magma"),
            ("limiting cable (infeasible cells)",
             np.where(~s["feasible"] & np.isfinite(s["margin"]), s["limiting"], np.nan), None),
        )
        for col, (title, data, cmap) in enumerate(panels):
            ax = axs[row, col]
            ax.set_facecolor("0.85")
            if cmap is None:
                im = ax.imshow(data.T, origin="lower", extent=extent, aspect="auto",
                               cmap=cable_map, vmin=-0.5, vmax=5.5, interpolation="nearest")
                cb = fig.colorbar(im, ax=ax, ticks=range(6))
                cb.ax.set_yticklabels([f"cable {i + 1}" for i in range(6)])
            else:
                im = ax.imshow(data.T, origin="lower", extent=extent, aspect="auto", cmap=cmap,
                               interpolation="nearest")
                fig.colorbar(im, ax=ax, label=title)
            if s["feasible"].any() and not s["feasible"].all() and min(data.shape) > 1:
                ax.contour(xa, ya, s["feasible"].T.astype(float), levels=[0.5], colors="k",
                           linewidths=0.8)
            if res.axis_names[keep[1]] == "z":
                ax.invert_yaxis()  # z points down: draw it downwards
            ax.set_xlabel(_axis_label(res.axis_names[keep[0]]))
            ax.set_ylabel(_axis_label(res.axis_names[keep[1]]))
            ax.set_title(f"{title}, {where}", fontsize=9)
    fig.suptitle(f"{res.name}: case {case} — {res.labels[case]}\n"
                 "grey: infeasible; black line: feasible boundary", fontsize=10)
    return _io.save_figure(fig, path, dpi=80)


def plot_designs(res: StudyResult, path: str | Path) -> Path:
    """Bar chart of the design scores (best first)."""
    ranked = res.summary.get("best_designs", [])
    allr = res.summary.get("all_designs", ranked)
    fig = Figure(figsize=(10, 5), layout="constrained")
    ax = fig.subplots()
    labels = ["\n".join(f"{k}={v:g}" for k, v in d["design"].items()) for d in allr]
    scores = [d["score"] if d["score"] is not None else 0.0 for d in allr]
    ax.bar(range(len(scores)), scores, color="#1f77b4")
    ax.set_xticks(range(len(scores)), labels, fontsize=6, rotation=90)
    obj = res.summary.get("objective", {})
    unit = "m³" if obj.get("name") == "feasible_volume" else "N"
    ax.set_ylabel(f"{obj.get('name', 'score')} [{unit}]")
    ax.set_title(f"{res.name}: designs ranked by {obj.get('meaning', '')}", fontsize=9)
    return _io.save_figure(fig, path, dpi=80)


def plot_payload(res: StudyResult, path: str | Path) -> Path:
    """Feasible volume against payload mass, one line per centre of mass / fixed pose."""
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.subplots()
    series: dict[str, list[tuple[float, float]]] = {}
    for c in res.summary["cases"]:
        key = f"com={tuple(c['payload_com_m'])}"
        for k in ("rpy_rad", "xyz_m"):
            if k in c:
                key += f", {k.split('_')[0]}={tuple(c[k])}"
        if "design" in c:
            key += ", " + ", ".join(f"{k}={v:g}" for k, v in c["design"].items())
        series.setdefault(key, []).append((c["payload_kg"], c["feasible_volume"]))
    for key, pts in series.items():
        pts.sort()
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=key)
    unit = res.summary["cases"][0]["volume_unit"]
    ax.set_xlabel("payload mass [kg]")
    ax.set_ylabel(f"feasible volume [{unit}]")
    ax.set_title(f"{res.name}: feasible volume vs payload", fontsize=9)
    ax.legend(fontsize=6)
    return _io.save_figure(fig, path, dpi=80)


def write_outputs(res: StudyResult, out_dir: str | Path, plots: bool = True,
                  max_plots: int = 6, *, on_exists: _io.OnExists = "overwrite"
                  ) -> dict[str, Any]:
    """Write data file, summary and plots; returns the file names (added to the summary).

    Each file is written atomically; the data file goes into place before the
    summary. ``on_exists``: an existing data file or summary is replaced
    (``"overwrite"``), refused before anything is written (``"error"``:
    :class:`~robocrane._io.OutputExistsError`), or kept while this result is
    written under a dated stem (``"dated"``).
    """
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    stem = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in res.name) or "study"
    data = d / f"{stem}.npz"
    if on_exists != "overwrite" and (data.exists() or (d / f"{stem}.json").exists()):
        if on_exists == "error":
            _io.claim_all([data, d / f"{stem}.json"], False)
        stem = _io.dated_path(data).stem
    files: dict[str, Any] = {"data": str(d / f"{stem}.npz"), "summary": str(d / f"{stem}.json"),
                             "plots": []}
    if plots:
        for i in range(min(max_plots, len(res.labels))):
            files["plots"].append(str(plot_case(res, i, d / f"{stem}_case{i}.png")))
        if res.kind == "design":
            files["plots"].append(str(plot_designs(res, d / f"{stem}_designs.png")))
        if len({c["payload_kg"] for c in res.summary["cases"]}) > 1:
            files["plots"].append(str(plot_payload(res, d / f"{stem}_payload.png")))
    res.summary["files"] = files
    res.summary["run_id"] = new_run_id()
    save_result(res, files["data"])
    _io.write_text(files["summary"],
                   json.dumps(json_ready(res.summary), indent=2, allow_nan=False) + "\n")
    return files
