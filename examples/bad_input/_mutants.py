"""Mutants of every shipped file, and what a sound loader must do with each.

A *leaf* is a scalar, a string, a boolean or an array of numbers in a shipped model,
hardware profile, solver profile, scenario or study. Every leaf is deleted, given the
wrong type, the wrong shape and an unknown sibling key; every number in it (each entry
of an array, the first row of a table of rows) is made NaN, ±inf, ±1e300, 0 and
negative; a path gets ``../`` and absolute escapes; every file also gets broken TOML.

:func:`expectation` is the oracle. A mutant with NaN, inf, the wrong type or shape, an
unknown key, broken TOML or a path escape must be refused. A numeric mutant must be
refused when its value lies outside the field's plausible range
(:data:`robocrane.plausible`'s tables, read from *this* tree whichever tree is under
test), and may go either way inside it (cross-field rules such as ``t_min < t_max``
decide). A mutant that loads although the oracle says "reject" is *nonsense accepted*.
"""

from __future__ import annotations

import copy
import math
import sys
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "src"))  # the oracle's tables are this tree's
from robocrane import plausible  # noqa: E402

sys.path.pop(0)

KINDS = {
    "model": ("models", "*.toml", plausible.MODEL),
    "hw": ("hw", "*.toml", plausible.HW),
    "solver": ("solvers", "*.toml", plausible.SOLVER),
    "scenario": ("examples/scenarios", "*.scenario.toml", plausible.SCENARIO),
    "study": ("examples/studies", "*.toml", plausible.STUDY),
}
PATH_FIELDS = {
    "scenario": {"model", "hw", "solver", "expect.golden.file"},
    "study": {"study.model"},
    "hw": {"operator.model"},
}
"""The string fields that name files (they get path escapes)."""
FLEXIBLE_SHAPE = {
    "study": {"payload.mass_kg", "payload.com_m", "design.upper_half_side_m",
              "design.platform_half_side_m", "design.home_drop_m", "design.exit_offset_m",
              "orientations.rpy_rad", "positions.xyz_m", "grid.cells"},
    "model": {"geometry.exit_offset_m", "platform.inertia_kg_m2", "payload.inertia_kg_m2"},
}
"""Fields that accept more than one shape (a number or a list, a point or a list of
points, three moments or a 3×3 matrix): a changed shape may be legitimate there."""
SCENARIO_RUN_S = 0.05
"""Scenario mutants run this long (unless the duration is what is mutated)."""
STUDY_CELLS = 3
"""Study mutants sweep this many cells per axis (unless the cells are mutated)."""

Value = Any
Path_ = tuple[str | int, ...]


@dataclass(frozen=True)
class Mutant:
    """One mutated file.

    Attributes:
        id: a stable name (``models/nist-large.toml:cables.t_max_n:nan``).
        kind: ``model``, ``hw``, ``solver``, ``scenario`` or ``study``.
        source: the original's path relative to the repository.
        field: the dotted field mutated (``obstacles[0].center_m[2]``), ``""`` for the file.
        op: what was done (``delete``, ``nan``, ``big``, ``path_up``, ``invalid_toml``…).
        text: the mutant file's contents.
        expect: ``"reject"`` or ``"either"`` (:func:`expectation`).
        why: the oracle's reason.
    """

    id: str
    kind: str
    source: str
    field: str
    op: str
    text: str
    expect: str
    why: str


def _dotted(path: Path_) -> str:
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += f".{p}" if out else p
    return out


def _table_field(path: Path_) -> str:
    """The dotted field without a trailing array index (the key the loader names)."""
    q = list(path)
    while q and isinstance(q[-1], int):
        q.pop()
    return _dotted(tuple(q))


def _generic(path: Path_) -> str:
    return plausible.generic(_table_field(path))


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def leaves(data: Any, path: Path_ = (), light: bool = False
           ) -> Iterator[tuple[Path_, Any, bool]]:
    """Every leaf ``(path, value, light)``: tables and arrays of tables are walked into.

    ``light``: an entry of an array of tables with the same keys as an earlier one (the
    fifth ``[[events]]`` with an ``input``): its leaves get the structural mutations
    only, as its numbers go through the same code as the first one's.
    """
    if isinstance(data, dict):
        for k, v in data.items():
            yield from leaves(v, (*path, k), light)
    elif isinstance(data, list) and data and all(isinstance(e, dict) for e in data):
        seen: set[tuple[str, ...]] = set()
        for i, e in enumerate(data):
            keys = tuple(sorted(e))
            yield from leaves(e, (*path, i), light or keys in seen)
            seen.add(keys)
    else:
        yield path, data, light


def _get(data: Any, path: Path_) -> Any:
    for p in path:
        data = data[p]
    return data


def _set(data: Any, path: Path_, value: Any) -> None:
    parent = _get(data, path[:-1])
    parent[path[-1]] = value


def _delete(data: Any, path: Path_) -> None:
    parent = _get(data, path[:-1])
    del parent[path[-1]]


def _numbers_of(value: Any, path: Path_) -> Iterator[tuple[Path_, float]]:
    """The numeric entries of a leaf that get value mutations."""
    if _is_number(value):
        yield path, value
    elif isinstance(value, list) and value:
        if all(_is_number(e) for e in value) and len(value) <= 6:
            for i, e in enumerate(value):
                yield (*path, i), e
        elif all(isinstance(e, list) for e in value) and value[0] \
                and all(_is_number(e) for e in value[0]):
            for j, e in enumerate(value[0][:6]):
                yield (*path, 0, j), e
        elif isinstance(value[0], str) and all(_is_number(e) for e in value[1:]):
            for i, e in enumerate(value[1:], 1):  # [kind, index, counts]
                yield (*path, i), e


NUMBER_OPS: tuple[tuple[str, Any], ...] = (
    ("nan", math.nan), ("inf", math.inf), ("-inf", -math.inf), ("big", 1e300),
    ("-big", -1e300), ("zero", 0), ("negative", None))


def _negative(v: float) -> float:
    if v == 0:
        return -1 if isinstance(v, int) else -1.0
    return -abs(v)


def expectation(kind: str, path: Path_, op: str, new: Any, data: Any) -> tuple[str, str]:
    """What a sound loader must do with this mutant: ``("reject"|"either", why)``."""
    field = _generic(path)
    if op in ("nan", "inf", "-inf"):
        return "reject", "not finite"
    if op in ("wrong_type", "unknown_key", "invalid_toml", "path_up", "path_abs"):
        return "reject", op.replace("_", " ")
    if op == "wrong_shape":
        if field in FLEXIBLE_SHAPE.get(kind, set()):
            return "either", "a field that takes several shapes"
        return "reject", "wrong shape"
    if op in ("delete", "empty"):
        return "either", "a default may apply"
    if op in ("big", "-big", "zero", "negative"):
        if field == "gravity_m_s2" and kind == "model":
            g = _get(data, path[:-1]) if isinstance(path[-1], int) else new
            problem = plausible.gravity_problem(
                g, bool(data.get("gravity_any_direction", False)))
            return ("reject", f"gravity: {problem}") if problem else ("either", "plausible")
        spec = plausible.lookup(KINDS[kind][2], _table_field(path))
        if spec is None:
            return "either", "no plausible range known for the field"
        index = path[-1] if isinstance(path[-1], int) else 0
        if kind == "scenario" and field in ("events.fault", "events.clear_fault"):
            index = 0
        r = plausible.entry_range(spec, int(index))
        if isinstance(new, float) and field in _INTEGER_FIELDS.get(kind, ()):
            return "reject", "an integer field given a float"
        if r.contains(float(new)):
            return "either", f"inside {r.text()}"
        return "reject", f"outside the plausible range {r.text()}"
    return "either", op


_INTEGER_FIELDS = {
    "model": ("encoders.counter_bits",),
    "hw": ("sim.seed", "drives.bitrate", "drives.node_ids", "analog.node_id",
           "analog.force_sensor_channel", "analog.load_cell_channels",
           "analog.joystick_channels", "operator.baudrate"),
    "scenario": ("seed", "events.fault", "events.clear_fault"),
    "study": ("grid.cells", "design.top", "output.max_plots"),
    "solver": ("settings.iter_limit", "settings.max_iter"),
}


def _limit_run(kind: str, data: dict[str, Any], field: str) -> None:
    """Keep a scenario or study mutant cheap to run (unless the limit is what is mutated)."""
    if kind == "scenario" and not field.startswith("duration_s"):
        d: Any = data.get("duration_s")
        if _is_number(d) and math.isfinite(d) and d > SCENARIO_RUN_S:
            data["duration_s"] = SCENARIO_RUN_S
    if kind == "study" and not field.startswith("grid.cells"):
        g = data.get("grid")
        if isinstance(g, dict) and "cells" in g:
            g["cells"] = STUDY_CELLS


def _make(kind: str, source: str, path: Path_, op: str, data: dict[str, Any], original: Any,
          new: Any = None) -> Mutant:
    field = _dotted(path)
    _limit_run(kind, data, field)
    expect, why = expectation(kind, path, op, new, data)
    text = tomli_w.dumps(data)
    return Mutant(f"{source}:{field}:{op}", kind, source, field, op, text, expect, why)


def mutants_of(kind: str, file: Path) -> Iterator[Mutant]:
    """Every mutant of one shipped file."""
    source = file.relative_to(ROOT).as_posix()
    base = tomllib.loads(file.read_text(encoding="utf-8"))
    yield Mutant(f"{source}::invalid_toml", kind, source, "", "invalid_toml",
                 file.read_text(encoding="utf-8").rstrip() + "\n[broken\nx = = 1\n",
                 "reject", "invalid TOML")
    for path, value, light in list(leaves(base)):
        if not path:
            continue
        d = copy.deepcopy(base)
        _delete(d, path)
        yield _make(kind, source, path, "delete", d, value)
        d = copy.deepcopy(base)
        if isinstance(value, str):
            _set(d, path, 42)
        elif isinstance(value, bool):
            _set(d, path, "yes")
        else:
            _set(d, path, "many" if _is_number(value) or isinstance(value, list) else 1)
        yield _make(kind, source, path, "wrong_type", d, value)
        if light:
            continue
        if _is_number(value) or (isinstance(value, list) and value):
            d = copy.deepcopy(base)
            shaped = [value, value] if _is_number(value) else value[:-1] or [value]
            _set(d, path, shaped)
            yield _make(kind, source, path, "wrong_shape", d, value)
        d = copy.deepcopy(base)
        _get(d, path[:-1])[f"{path[-1]}_zz_unknown" if isinstance(path[-1], str)
                           else "zz_unknown"] = 1
        yield _make(kind, source, (*path[:-1], f"{path[-1]}_zz_unknown"), "unknown_key", d,
                    value)
        if isinstance(value, str) and value:
            d = copy.deepcopy(base)
            _set(d, path, "")
            yield _make(kind, source, path, "empty", d, value)
            if _generic(path) in PATH_FIELDS.get(kind, set()):
                for op, escape in (("path_up", "../../../../../../../../etc/passwd"),
                                   ("path_abs", "/etc/passwd")):
                    d = copy.deepcopy(base)
                    _set(d, path, escape)
                    yield _make(kind, source, path, op, d, value)
        for npath, x in _numbers_of(value, path):
            for op, new in NUMBER_OPS:
                v = _negative(x) if op == "negative" else new
                if op == "zero" and isinstance(x, float):
                    v = 0.0
                if v == x or (isinstance(v, float) and isinstance(x, float)
                              and math.isnan(v) and math.isnan(x)):
                    continue
                d = copy.deepcopy(base)
                _set(d, npath, v)
                yield _make(kind, source, npath, op, d, x, v)


def all_mutants() -> list[Mutant]:
    """The mutants of every shipped file, in a fixed order."""
    out: list[Mutant] = []
    for kind, (folder, pattern, _ranges) in KINDS.items():
        for file in sorted((ROOT / folder).glob(pattern)):
            out.extend(mutants_of(kind, file))
    return out


__all__ = ["KINDS", "Mutant", "all_mutants", "expectation", "leaves", "mutants_of"]
