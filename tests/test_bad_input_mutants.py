"""Property: whatever is done to a leaf of a shipped file — models, hardware and solver
profiles, scenarios, studies — the loaders and a short check/sim never raise a traceback,
never hang, and never accept a value no crane could have; a refusal is one line naming
the file and the field.

The mutants and the oracle are the bad-input audit's (``examples/bad_input``); each runs
in a worker process with a timeout (a hang is a failure, not the end of the run). The
default run takes a seeded sample; ``@pytest.mark.slow`` a larger one;
``ROBOCRANE_MUTANTS=N`` (or ``all``) sets how many the slow test runs (``python
examples/bad_input/audit.py --all`` prints the counts).
"""

from __future__ import annotations

import copy
import importlib.util
import math
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robocrane import plausible
from robocrane.config import read_toml
from robocrane.errors import ConfigError

from .conftest import ROOT

AUDIT = ROOT / "examples" / "bad_input" / "audit.py"
DEFAULT_SAMPLE = 50
SLOW_SAMPLE = 300


def _load_audit() -> ModuleType:
    spec = importlib.util.spec_from_file_location("robocrane_bad_input_audit", AUDIT)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


audit = _load_audit()
MUTANTS = audit.select_mutants(None, 0)


@pytest.fixture(scope="module")
def worker() -> Iterator[Any]:
    w = audit.Worker(ROOT)
    yield w
    w.close()


def _check(worker: Any, m: Any) -> None:
    o = audit.classify(m, worker.run(m))
    assert o.status in ("rejected_named", "accepted"), (
        f"{o.status}: {m.id} ({m.why}): {o.message[-800:]}")
    assert not o.warnings_printed and not o.mujoco_log_in_cwd, m.id


def test_every_shipped_file_has_mutants_of_every_kind() -> None:
    kinds = {m.kind for m in MUTANTS}
    assert kinds == {"model", "hw", "solver", "scenario", "study"}
    ops = {m.op for m in MUTANTS}
    assert {"delete", "nan", "inf", "-inf", "big", "-big", "zero", "negative", "wrong_type",
            "wrong_shape", "unknown_key", "invalid_toml", "path_up", "path_abs"} <= ops
    sources = {m.source for m in MUTANTS}
    for folder, pattern in (("models", "*.toml"), ("hw", "*.toml"), ("solvers", "*.toml"),
                            ("examples/scenarios", "*.scenario.toml"),
                            ("examples/studies", "*.toml")):
        for f in (ROOT / folder).glob(pattern):
            assert f.relative_to(ROOT).as_posix() in sources


@settings(max_examples=DEFAULT_SAMPLE, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(MUTANTS))
def test_a_sample_of_mutants_is_refused_or_plausible(worker: Any, m: Any) -> None:
    _check(worker, m)


def _slow_count() -> int | None:
    v = os.environ.get("ROBOCRANE_MUTANTS", str(SLOW_SAMPLE))
    return None if v == "all" else int(v)


@pytest.mark.slow
def test_many_mutants_are_refused_or_plausible(worker: Any) -> None:
    n = _slow_count()
    ms = audit.select_mutants(n, 7)
    bad = []
    for m in ms:
        o = audit.classify(m, worker.run(m))
        if o.status not in ("rejected_named", "accepted") or o.warnings_printed \
                or o.mujoco_log_in_cwd:
            bad.append(f"{o.status}: {m.id} ({m.why}): {o.message[-300:]}")
    assert not bad, f"{len(bad)} of {len(ms)} mutants:\n" + "\n".join(bad[:20])


# -- any number into any numeric leaf, loaders in-process --------------------------------------
_mutants = sys.modules["_mutants"]
LOADERS = ("model", "hw", "study", "solver")


def _numeric_leaves() -> list[tuple[str, Path, tuple[Any, ...]]]:
    out = []
    for kind in LOADERS:
        folder, pattern, _ranges = _mutants.KINDS[kind]
        for f in sorted((ROOT / folder).glob(pattern)):
            for path, value, light in _mutants.leaves(read_toml(f)):
                if not light:
                    out += [(kind, f, p) for p, _x in _mutants._numbers_of(value, path)]
    return out


NUMERIC = _numeric_leaves()


def _load(kind: str, data: dict[str, Any], file: Path) -> None:
    if kind == "model":
        from robocrane.model import load_model_data

        load_model_data(data, str(file))
    elif kind == "hw":
        from robocrane.hwprofile import load_hw_profile_data

        load_hw_profile_data(data, str(file))
    elif kind == "study":
        from robocrane.studies.spec import load_study_data

        load_study_data(data, str(file))
    else:
        import tomli_w

        from robocrane.control.solvers import load_solver_profile

        tmp = file.with_name(f".hypothesis-{os.getpid()}-{file.name}")
        try:
            tmp.write_text(tomli_w.dumps(data))
            load_solver_profile(tmp)
        finally:
            tmp.unlink(missing_ok=True)


@settings(max_examples=200, derandomize=True, deadline=None, database=None)
@given(leaf=st.sampled_from(NUMERIC),
       x=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.integers(-(2**70), 2**70),
                   st.sampled_from([0, -1, 1e300, -1e300, 5e-324, 1e15])))
def test_any_number_in_any_leaf_is_refused_or_plausible(leaf: tuple[str, Path, Any],
                                                        x: float) -> None:
    kind, file, path = leaf
    data = copy.deepcopy(read_toml(file))
    _mutants._set(data, path, x)
    try:
        _load(kind, data, file)
    except ConfigError as e:
        assert "\n" not in str(e) and e.file, str(e)
        return
    # accepted: the value must be one a crane could have
    table = _mutants._table_field(path)
    field = plausible.generic(table)
    if field == "gravity_m_s2":
        g = _mutants._get(data, path[:-1])
        assert plausible.gravity_problem(g) is None
        return
    spec = plausible.lookup(_mutants.KINDS[kind][2], table)
    assert spec is not None, f"{file.name}: {table} has no plausible range"
    index = path[-1] if isinstance(path[-1], int) else 0
    r = plausible.entry_range(spec, int(index))
    assert isinstance(x, int) or math.isfinite(x)
    assert r.contains(float(x)), f"{file.name}: {table} = {x} accepted outside {r.text()}"
