"""Study files (TOML) → a validated :class:`Study`: a list of cases over one grid.

A study file (see ``examples/studies/*.toml``)::

    [study]
    name = "workspace-nist-large"
    kind = "workspace"          # workspace | orientation | design
    model = "nist-large"        # shipped name, or a path relative to this file

    [grid]                      # workspace/design: x_m, y_m, z_m; orientation: rx/ry/rz_rad
    x_m = [-3.0, 3.0]
    y_m = [-3.0, 3.0]
    z_m = [0.5, 6.0]
    cells = [40, 40, 40]        # or one integer for every axis

    [orientations]              # workspace/design: the fixed orientations (default 0, 0, 0)
    rpy_rad = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]

    [positions]                 # orientation: the fixed positions (default: home)
    xyz_m = [[0.0, 0.0, 3.0]]

    [payload]                   # every combination of mass and centre of mass is a case
    mass_kg = [0.0, 400.0]
    com_m = [0.0, 0.0, 0.5]     # one point or a list of points in {P}
    wrench = [0, 0, 0, 0, 0, 0] # optional extra wrench (f, m) in {B} [N, N·m]

    [design]                    # design: geometry parameters, each a number or a list
    upper_half_side_m = [2.5, 3.0]
    platform_half_side_m = [0.5, 0.75]
    home_drop_m = 3.0
    exit_offset_m = [0.0, 0.25]
    objective = "feasible_volume"   # feasible_volume | mean_margin | p10_margin
    top = 3

    [output]
    plots = true
    max_plots = 6               # plot at most this many cases

Every error names the file and the field (:class:`StudyError`).
"""

from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robocrane.config import Table, read_file_bytes, read_toml
from robocrane.crane import Crane
from robocrane.errors import ConfigError, ModelError
from robocrane.model import load_model_data
from robocrane.plausible import STUDY as STUDY_RANGES
from robocrane.studies.evaluate import pack
from robocrane.studies.grid import ORIENTATION, TRANSLATION, PoseGrid

KINDS = ("workspace", "orientation", "design")
OBJECTIVES = {
    "feasible_volume": "largest feasible volume [m³]",
    "mean_margin": "largest mean tension margin over the feasible cells [N]",
    "p10_margin": "largest 10th-percentile tension margin over the feasible cells [N]",
}
DESIGN_KEYS = ("upper_half_side_m", "platform_half_side_m", "home_drop_m", "exit_offset_m")
MAX_CELLS = 200_000_000


class StudyError(ConfigError):
    """A study file is malformed or asks for something impossible."""


@dataclass(frozen=True, eq=False)
class Case:
    """One evaluation of the grid: a crane (design), a load and the fixed coordinates.

    Attributes:
        index: position in the study (0-based).
        label: short human-readable description.
        params: JSON-ready description (payload, orientation or position, design).
        consts: the kernel's constants for this crane and load.
        grid: the grid with this case's fixed coordinates.
        crane: the crane model of this case.
    """

    index: int
    label: str
    params: dict[str, Any]
    consts: NDArray[np.float64]
    grid: PoseGrid
    crane: Crane


@dataclass(frozen=True, eq=False)
class Study:
    """A validated study (see the module docstring for the file format)."""

    name: str
    kind: str
    file: str
    model: str
    grid: PoseGrid
    cases: list[Case]
    objective: str | None = None
    top: int = 3
    plots: bool = True
    max_plots: int = 6
    text: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


def _list_of(t: Table, key: str, default: Any, *, nonnegative: bool = False) -> list[float]:
    """A number or a non-empty array of numbers, as a list."""
    v = t.raw(key, default)
    if isinstance(v, list):
        if not v:
            raise t.fail(key, "must be a number or a non-empty array of numbers, got []")
        return [float(x) for x in t.array(key, (len(v),), nonnegative=nonnegative)]
    return [t.number(key, default, nonnegative=nonnegative)]


def _points(t: Table, key: str, default: Any) -> list[tuple[float, float, float]]:
    """One 3-vector or an array of 3-vectors."""
    v = t.raw(key, default)
    if isinstance(v, list) and len(v) == 3 and all(not isinstance(e, list) for e in v):
        v = [v]
    if not isinstance(v, list) or not v:
        raise t.fail(key, "must be a 3-vector or a non-empty array of 3-vectors")
    out = []
    for i, p in enumerate(v):
        if (not isinstance(p, list) or len(p) != 3
                or any(isinstance(e, bool) or not isinstance(e, int | float) for e in p)):
            raise t.fail(key, f"entry {i} must be 3 numbers, got {p!r}")
        try:
            xyz = (float(p[0]), float(p[1]), float(p[2]))
        except OverflowError:
            raise t.fail(key, f"entry {i} must be finite, got {p!r}") from None
        if not all(np.isfinite(xyz)):
            raise t.fail(key, f"entry {i} must be finite")
        t.check_range(key, xyz)
        out.append(xyz)
    return out


def _range(t: Table, key: str) -> tuple[float, float]:
    lo, hi = t.array(key, (2,)).tolist()
    if not hi > lo:
        raise t.fail(key, f"must be [low, high] with high > low, got [{lo:g}, {hi:g}]")
    return float(lo), float(hi)


def _grid(root: Table, kind: str) -> PoseGrid:
    g = root.table("grid")
    axes = ORIENTATION if kind == "orientation" else TRANSLATION
    keys = ("rx_rad", "ry_rad", "rz_rad") if kind == "orientation" else ("x_m", "y_m", "z_m")
    ranges = [_range(g, k) for k in keys]
    raw = g.raw("cells")
    if isinstance(raw, int) and not isinstance(raw, bool):
        cell = g.integer("cells")
        cells = (cell, cell, cell)
    else:
        arr = g.array("cells", (3,))
        if not np.all(arr == np.round(arr)):
            raise g.fail("cells", "must be integers")
        cells = (int(arr[0]), int(arr[1]), int(arr[2]))
    if min(cells) < 1:
        raise g.fail("cells", f"every axis needs at least 1 cell, got {list(cells)}")
    if int(np.prod(cells)) > MAX_CELLS:
        raise g.fail("cells", f"{int(np.prod(cells)):,} cells is more than the "
                     f"{MAX_CELLS:,} a study may hold")
    g.finish()
    lows = (ranges[0][0], ranges[1][0], ranges[2][0])
    highs = (ranges[0][1], ranges[1][1], ranges[2][1])
    return PoseGrid(axes, lows, highs, cells, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))


def _designs(root: Table, base: dict[str, Any], model_file: str, study_file: str,
             kind: str) -> tuple[list[tuple[dict[str, float], Crane]], str | None, int]:
    """The crane variants: one (the model) unless the study is a design sweep."""
    if kind != "design":
        if root.has("design"):
            raise root.fail("design", "only a study of kind = \"design\" sweeps the geometry")
        return [({}, _load(base, model_file, study_file, "study.model"))], None, 3
    d = root.table("design")
    geometry = base.get("geometry", {})
    if "base_points_m" in geometry or "platform_points_m" in geometry:
        raise d.fail("", f"the model {model_file} gives explicit points; a design sweep needs "
                     "a model with upper_half_side_m, platform_half_side_m, ... parameters")
    swept: dict[str, list[float]] = {}
    for key in DESIGN_KEYS:
        if d.has(key):
            swept[key] = _list_of(d, key, None, nonnegative=True)
    if not swept:
        raise d.fail("", f"give at least one of {', '.join(DESIGN_KEYS)}")
    objective = d.string("objective", "feasible_volume", choices=tuple(OBJECTIVES))
    top = d.integer("top", 3, minimum=1)
    d.finish()
    out = []
    names = list(swept)
    for values in itertools.product(*(swept[k] for k in names)):
        data = copy.deepcopy(base)
        params = dict(zip(names, values, strict=True))
        data.setdefault("geometry", {}).update(params)
        label = ", ".join(f"{k}={v:g}" for k, v in params.items())
        out.append((params, _load(data, f"{model_file} [design {label}]", study_file, "design")))
    return out, objective, top


def _load(data: dict[str, Any], name: str, study_file: str, where: str) -> Crane:
    try:
        crane = load_model_data(data, name)
    except ModelError as exc:
        raise StudyError(study_file, where, f"invalid crane: {exc}") from None
    if not isinstance(crane, Crane):
        raise StudyError(study_file, where, f"{name} is not a crane model")
    return crane


def load_study_data(data: dict[str, Any], file: str = "<string>", text: str = "") -> Study:
    """Validate parsed study data (``file`` names it in errors; paths are relative to it)."""
    root = Table(data, file, "", StudyError, STUDY_RANGES)
    st = root.table("study")
    name = st.string("name")
    grid = data.get("grid")
    if "kind" not in st.data and isinstance(grid, dict) and "rx_rad" in grid:
        raise st.fail("kind", "missing: the grid sweeps angles (rx_rad, ...); say "
                      "kind = \"orientation\" (the default is a workspace study)")
    kind = st.string("kind", "workspace", choices=KINDS)
    # a shipped name, or a path relative to the study file where robocrane.paths allows
    model_path = Path(st.path_value("model", "models"))
    st.finish()
    try:
        base = read_toml(model_path, ModelError)
    except ModelError as exc:
        raise StudyError(file, "study.model", f"cannot read the model: {exc}") from None

    grid = _grid(root, kind)
    designs, objective, top = _designs(root, base, str(model_path), file, kind)

    if kind == "orientation":
        if root.has("orientations"):
            raise root.fail("orientations", "an orientation study sweeps the angles; "
                            "give fixed [positions] instead")
        pt = root.table("positions", required=False)
        fixed = [("xyz_m", p) for p in _points(pt, "xyz_m", None)] if pt.has("xyz_m") else []
        pt.finish()
        if not fixed:
            home = designs[0][1].home[:3, 3]
            fixed = [("xyz_m", (float(home[0]), float(home[1]), float(home[2])))]
    else:
        if root.has("positions"):
            raise root.fail("positions", "a translation study sweeps the position; "
                            "give fixed [orientations] instead")
        ot = root.table("orientations", required=False)
        fixed = [("rpy_rad", p) for p in _points(ot, "rpy_rad", [[0.0, 0.0, 0.0]])]
        ot.finish()

    pl = root.table("payload", required=False)
    masses = _list_of(pl, "mass_kg", 0.0, nonnegative=True)
    coms = _points(pl, "com_m", [[0.0, 0.0, 0.0]])
    wrench = pl.array("wrench", (6,)) if pl.has("wrench") else None
    pl.finish()

    out = root.table("output", required=False)
    plots = out.boolean("plots", True)
    max_plots = out.integer("max_plots", 6, minimum=0)
    out.finish()
    root.finish()

    cases: list[Case] = []
    for (dparams, crane), mass, com, (fkey, fval) in itertools.product(designs, masses, coms,
                                                                       fixed):
        if crane.payload.max_mass_kg and mass > crane.payload.max_mass_kg:
            raise StudyError(file, "payload.mass_kg", f"{mass:g} kg exceeds the model's rated "
                             f"payload max_mass_kg = {crane.payload.max_mass_kg:g} kg")
        full = [0.0] * 6
        if fkey == "xyz_m":
            full[0:3] = fval
        else:
            full[3:6] = fval
        params: dict[str, Any] = {"payload_kg": mass, "payload_com_m": list(com),
                                  fkey: list(fval)}
        if dparams:
            params["design"] = dict(dparams)
        label = f"m={mass:g} kg, com=({com[0]:g}, {com[1]:g}, {com[2]:g})"
        label += f", {'rpy' if fkey == 'rpy_rad' else 'xyz'}=({', '.join(f'{v:g}' for v in fval)})"
        if dparams:
            design = ", ".join(f"{k.removesuffix('_m')}={v:g}" for k, v in dparams.items())
            label = f"{design}; {label}"
        consts = pack(crane, mass, com, wrench)
        cases.append(Case(len(cases), label, params, consts, grid.with_fixed(tuple(full)), crane))
    return Study(name, kind, file, str(model_path), grid, cases, objective, top, plots,
                 max_plots, text, {"wrench": None if wrench is None else wrench.tolist()})


def load_study(path: str | Path) -> Study:
    """Read and validate a study file.

    Raises:
        StudyError: the file is missing, malformed, or describes an impossible study;
            the message names the file and the field.
    """
    p = Path(path)
    data = read_toml(p, StudyError)
    text = read_file_bytes(p, StudyError).decode("utf-8", errors="replace")
    return load_study_data(data, str(p), text)
