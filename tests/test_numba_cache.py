"""robocrane._numba_cache and _sources: numba's cache directory is keyed by a stamp of the code.

A package tree in a temporary directory stands in for robocrane where a test edits
sources; the real package is checked for the directory it uses, in this process and
in fresh ones (``python -m``, another flag).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

import robocrane
from robocrane import _numba_cache as nc
from robocrane._sources import read_sources

FILES = {
    "__init__.py": "",
    "_jit.py": "from numba import njit\n\n\ndef kernel(**kw):\n    return njit(**kw)\n",
    "kern.py": (
        '"""Compiled code."""\n'
        "from typing import TYPE_CHECKING\n\n"
        "from numba import njit\n\n"
        "from pkg.consts import SCALE\n"
        "from pkg import helpers\n\n"
        "if TYPE_CHECKING:\n    from pkg import typing_only\n\n\n"
        "@njit(cache=True)\n"
        "def f(x):\n"
        '    """Scale x."""\n'
        "    return SCALE * x  # the constant comes from a plain module\n"
    ),
    "consts.py": "from pkg.deep import BASE\n\nSCALE = 2.0 * BASE\n",
    "deep.py": "BASE = 1.0\n",
    "helpers.py": "def later():\n    from pkg.lazy import X\n    return X\n",
    "lazy.py": "X = 1\n",
    "typing_only.py": "T = int\n",
    "cli.py": "from pkg import kern\n\nprint(kern.f(1.0))\n",
    "types_only.py": "from numba import typeof\n\nT = typeof(1.0)\n",
    "sub/__init__.py": "",
    "sub/fast.py": "from .._jit import kernel\n\n\n@kernel(cache=True)\ndef g(x):\n    return x\n",
    "sub/plain.py": "import pkg.sub.fast as fast\n\nY = fast\n",
}


def _package(tmp_path: Path) -> Path:
    root = tmp_path / "pkg"
    for rel, text in FILES.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return root


def _edit(path: Path, text: str) -> None:
    path.write_text(text)
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # a later mtime


def _digest(root: Path, index: Path | None = None) -> str:
    return read_sources(root, "pkg", index).digest()


def test_scan_finds_the_compiled_modules_and_their_closure(tmp_path: Path) -> None:
    src = read_sources(_package(tmp_path), "pkg")
    assert src.compiled == ["pkg._jit", "pkg.kern", "pkg.sub.fast"]
    assert src.scans["pkg.kern"].imports == ("pkg.consts", "pkg.helpers")  # not typing_only
    assert src.scans["pkg.helpers"].imports == ("pkg.lazy",)  # a function-level import
    assert src.scans["pkg.sub.fast"].imports == ("pkg._jit",)  # relative
    assert src.scans["pkg.sub.plain"].imports == ("pkg.sub.fast",)
    assert not src.scans["pkg.types_only"].compiled  # numba imported, nothing compiled
    assert src.closure(src.compiled) == ["pkg._jit", "pkg.consts", "pkg.deep", "pkg.helpers",
                                         "pkg.kern", "pkg.lazy", "pkg.sub.fast"]


@pytest.mark.parametrize(("rel", "text", "same"), [
    ("cli.py", "from pkg import kern\n\nprint(kern.f(2.0))\n", True),  # imports a kernel only
    ("sub/plain.py", "import pkg.sub.fast as fast\n\nY = 2\n", True),
    ("typing_only.py", "T = float\n", True),  # imported only for type checking
    ("kern.py", FILES["kern.py"].replace("Scale x.", "Scale x by SCALE.")
     .replace("# the constant", "# the scale"), True),  # docstring and comment
    ("consts.py", "from pkg.deep import BASE\n\n\nSCALE = 2.0 * BASE\n", True),  # layout
    ("kern.py", FILES["kern.py"].replace("SCALE * x", "SCALE * x + 1.0"), False),
    ("consts.py", "from pkg.deep import BASE\n\nSCALE = 3.0 * BASE\n", False),  # a constant
    ("deep.py", "BASE = 2.0\n", False),  # ...of a module it imports, transitively
    ("lazy.py", "X = 2\n", False),  # behind a function-level import
    ("sub/fast.py", FILES["sub/fast.py"].replace("return x", "return -x"), False),
    ("_jit.py", FILES["_jit.py"].replace("njit(**kw)", "njit(fastmath=True, **kw)"), False),
])
def test_edits_that_change_compiled_code_change_the_stamp(tmp_path: Path, rel: str, text: str,
                                                          same: bool) -> None:
    root = _package(tmp_path)
    before = _digest(root)
    _edit(root / rel, text)
    assert (_digest(root) == before) is same


def test_the_index_is_reused_and_follows_edits(tmp_path: Path) -> None:
    root = _package(tmp_path)
    index = tmp_path / "index.json"
    first = _digest(root, index)
    assert index.is_file() and _digest(root, index) == first
    stamp_of = json.loads(index.read_text())["modules"]["pkg.deep"]
    _edit(root / "deep.py", "BASE = 1.0\n")  # touched: same contents, later mtime
    assert _digest(root, index) == first
    assert json.loads(index.read_text())["modules"]["pkg.deep"][1] != stamp_of[1]
    _edit(root / "deep.py", "BASE = 5.0\n")
    assert _digest(root, index) != first == _digest(_package(tmp_path / "fresh"))
    (root / "extra.py").write_text("from numba import njit\n\nf = njit(lambda x: x)\n")
    assert "pkg.extra" in read_sources(root, "pkg", index).compiled


def test_a_module_edited_after_the_stamp_is_noticed(tmp_path: Path) -> None:
    """What a running process checks when it decorates a function: has a file of its
    module's closure changed since its stamp was taken?"""
    root = _package(tmp_path)
    stamp = nc.compute(root, "pkg", tmp_path / "base")
    assert stamp.module_of(str(root / "kern.py")) == "pkg.kern"
    assert stamp.module_of(str(tmp_path / "elsewhere.py")) is None
    _edit(root / "lazy.py", "X = 1\n")  # touched only
    _edit(root / "deep.py", "BASE = 3.0\n")
    assert not stamp.unchanged_since("pkg.kern")  # deep.py is in its closure
    assert stamp.unchanged_since("pkg.sub.fast")  # it is not in this one


def test_code_settings_and_versions_are_in_the_stamp() -> None:
    env = nc.environment()
    assert env["numba"] == numba.__version__ and env["numpy"] == np.__version__
    for name in ("BOUNDSCHECK", "OPT", "DEBUGINFO_DEFAULT", "DEBUG_ARRAY_OPT_RUNTIME",
                 "CPU_NAME", "LOOP_VECTORIZE"):
        assert f"config.{name}" in env
    assert env["cpu"]


def test_the_package_caches_in_its_stamp_directory() -> None:
    """robocrane's kernels are cached in ``<base>/<stamp>`` (and compiled there)."""
    stamp = nc.current()
    assert numba.core.config.CACHE_DIR == str(stamp.directory)
    assert stamp.directory.name == stamp.value == nc.compute(config=numba.core.config).value
    assert "robocrane._numba_cache.StampLocator" in numba.core.config.CACHE_LOCATOR_CLASSES
    assert {"robocrane._kernels", "robocrane.control.core.qp", "robocrane.sim.kernel",
            "robocrane.studies._kernel"} <= set(stamp.sources.compiled)
    closure = stamp.sources.closure(stamp.sources.compiled)
    assert "robocrane.errors" in closure and "robocrane.control.controller" not in closure
    assert "robocrane.apps.cli" not in closure
    crane = robocrane.load_crane("nist-large")
    crane.cable_lengths(np.stack([crane.home, crane.home]))  # a cached kernel
    assert list(stamp.directory.rglob("_kernels.*.nbi"))
    assert json.loads((stamp.directory / nc.STAMP_FILE).read_text())["stamp"] == stamp.value


def test_a_changed_module_is_cached_aside() -> None:
    """A robocrane module whose closure changed after the stamp (a lazy import after an
    edit) caches its kernels in a throw-away directory, not in the stamp's."""
    stamp = nc.current()
    fake = nc.Stamp(stamp.value, stamp.base, read_sources(nc.ROOT, nc.PACKAGE), stamp.environment)
    fake.sources.stats["robocrane._kernels"] = (-1, -1)  # "changed since the stamp"
    fake.sources.digests["robocrane._kernels"] = "0" * 64
    from robocrane import _kernels

    py_func = _kernels.lengths_batch.py_func
    saved = nc._CURRENT
    try:
        nc._CURRENT = fake
        aside = nc.StampLocator.from_function(py_func, _kernels.__file__)
        nc._CURRENT = stamp
        usual = nc.StampLocator.from_function(py_func, _kernels.__file__)
    finally:
        nc._CURRENT = saved
    assert Path(usual.get_cache_path()).is_relative_to(stamp.directory)
    assert not Path(aside.get_cache_path()).is_relative_to(stamp.base)
    assert Path(aside.get_cache_path()).is_relative_to(nc._scratch_dir())


def _python(code_or_args: list[str], env: dict[str, str]) -> str:
    done = subprocess.run([sys.executable, *code_or_args], env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_fresh_processes_use_the_stamp_directory_and_flags_move_it(tmp_path: Path) -> None:
    """``python -m``, ``-c`` and a changed flag; ``cache clean`` removes only other
    stamps' directories."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["NUMBA_CACHE_DIR"] = str(tmp_path)
    stale = tmp_path / "0123456789abcdef0123"
    stale.mkdir()
    (stale / nc.STAMP_FILE).write_text("{}")
    (tmp_path / "not-a-stamp").mkdir()
    info = json.loads(_python(["-m", "robocrane.apps.cli", "cache", "info", "--json"], env))
    assert Path(info["directory"]).parent == tmp_path and info["base"] == str(tmp_path)
    assert [s["directory"] for s in info["stale"]] == [str(stale)]
    show = "import numba, robocrane; print(numba.core.config.CACHE_DIR)"
    assert _python(["-c", show], env).strip() == info["directory"]
    checked = _python(["-c", show], dict(env, NUMBA_BOUNDSCHECK="1")).strip()
    assert Path(checked).parent == tmp_path and checked != info["directory"]
    cleaned = json.loads(_python(["-m", "robocrane.apps.cli", "cache", "clean", "--json"], env))
    assert str(stale) in cleaned["removed"] and checked in cleaned["removed"]
    assert not stale.exists() and (tmp_path / "not-a-stamp").is_dir()
    assert Path(info["directory"], nc.STAMP_FILE).is_file()
