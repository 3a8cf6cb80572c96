"""Numba's on-disk cache of robocrane's kernels, in a directory keyed by what they were
compiled from.

numba caches each ``cache=True`` function and revalidates the entry against that
function's own source file only, but robocrane's kernels inline and call kernels of
other modules and read constants of plain modules (the control cycle's offsets, the
plant's rows): after an edit elsewhere a cached caller would silently keep the old
code. So this module, imported first by ``robocrane/__init__.py`` (hence before any
robocrane kernel is decorated, whatever the entry point: the ``robocrane`` script,
``python -m``, a worker process, pytest), points ``numba.core.config.CACHE_DIR`` at

    <base>/<stamp>

where the stamp (:func:`current`) is a digest of

* the code of the modules that define compiled code (a decorator or call of
  numba's ``njit``/``jit``/``vectorize``/``intrinsic``/``overload``/… or of
  :func:`robocrane._jit.kernel`) **and of their robocrane-internal import
  closure** — ``import robocrane.x`` / ``from robocrane.x import …`` / relative
  imports, function-level ones included, followed transitively, read statically
  (:mod:`robocrane._sources`; imports under ``if TYPE_CHECKING:`` never run and
  are skipped);
  so a constant a kernel reads from a plain module is covered. "Code" is the
  syntax tree without docstrings and positions: editing a comment, a docstring or
  the layout changes no stamp (numba still recompiles the functions *of* an edited
  kernel module, as it checks each function against its own file);
* the numba, llvmlite, NumPy and Python versions and the CPU numba compiles for
  (``NUMBA_CPU_NAME``/``NUMBA_CPU_FEATURES`` or the host's);
* numba's settings that change the compiled code (:data:`CODE_SETTINGS`: bounds
  checks, optimisation level, vectorisers, AVX, SVML, debug info, the reference-count
  pruning passes, every ``NUMBA_DEBUG*``, …) as numba resolved them from the
  environment and ``.numba_config.yaml``.

Editing a module that no kernel module imports (the command line, the controller's
Python side, a plain module's docstring) keeps the stamp: nothing is recompiled.
Nothing is ever deleted by a heuristic either: the directories of other stamps are
simply never read, and ``robocrane cache clean`` removes them when asked
(``robocrane cache info`` lists them).

``<base>`` (:func:`base_dir`) is ``$NUMBA_CACHE_DIR`` when set (CI can point it at a
fresh directory), else ``<sys.prefix>/var/cache/robocrane-numba`` when writable, else
a per-environment directory in the user's cache (``$XDG_CACHE_HOME`` or
``~/.cache``). The stamp costs a stat of each package file while nothing changed:
what the parse found is kept in ``<base>/index-*.json``, keyed by size and mtime
(a changed file is re-read, and re-parsed only when its contents changed).

**A process running while the sources change** compiled its kernels from the code
it imported, which is what its stamp describes, so what it caches there stays
right. The exception is a module imported *after* an edit (a lazy import): its code
is newer than the stamp. A cache locator (numba's ``NUMBA_CACHE_LOCATOR_CLASSES``
hook) checks, when a robocrane function is decorated, that no file of its module's
closure changed since the stamp was taken; if one did, that module's kernels are
cached in a throw-away directory of this process instead (removed at exit).
"""

from __future__ import annotations

import atexit
import hashlib
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robocrane._sources import Sources, read_sources, write_atomic

SCHEMA = 2
"""Version of the stamp's recipe (part of the stamp)."""

PACKAGE = "robocrane"
ROOT = Path(__file__).resolve().parent
"""The package directory whose sources are stamped."""

STAMP_FILE = "robocrane-stamp.json"
"""Written into each stamp directory: what the stamp was made of (``cache info``
reads it; ``cache clean`` removes only directories that hold one)."""

CODE_SETTINGS = (
    "BOUNDSCHECK", "OPT", "LOOP_VECTORIZE", "SLP_VECTORIZE", "ENABLE_AVX",
    "DISABLE_INTEL_SVML", "USING_SVML", "DEBUGINFO_DEFAULT", "ENABLE_PROFILING",
    "EXTEND_VARIABLE_LIFETIMES", "DISABLE_JIT", "LLVM_REFPRUNE_PASS", "LLVM_REFPRUNE_FLAGS",
    "NRT_STATS", "JIT_COVERAGE", "PARFOR_MAX_TUPLE_SIZE", "CPU_NAME", "CPU_FEATURES",
)
"""``numba.core.config`` settings that change the code numba generates, besides every
``DEBUG*`` setting (numba has no global fastmath switch: ``fastmath`` is a decorator
option, so it is in the sources)."""


# -- the environment ------------------------------------------------------------------------
def environment(config: Any = None) -> dict[str, str]:
    """The versions, CPU and numba settings (``numba.core.config`` by default) the
    compiled code depends on."""
    import llvmlite
    import numba
    import numpy
    from numba.core import config as numba_config

    config = numba_config if config is None else config
    settings = sorted(set(CODE_SETTINGS) | {n for n in dir(config) if n.startswith("DEBUG")})
    cpu_name = getattr(config, "CPU_NAME", None)
    cpu_features = getattr(config, "CPU_FEATURES", None)
    if not cpu_name or cpu_features is None:
        import llvmlite.binding as ll

        cpu_name = cpu_name or ll.get_host_cpu_name()
        if cpu_features is None:
            cpu_features = ll.get_host_cpu_features().flatten()
    env = {
        "schema": str(SCHEMA),
        "python": f"{sys.implementation.name} {sys.version} {getattr(sys, 'abiflags', '')}",
        "numba": numba.__version__,
        "llvmlite": llvmlite.__version__,
        "numpy": numpy.__version__,
        "cpu": cpu_name,
        "cpu_features": hashlib.sha256(str(cpu_features).encode()).hexdigest()[:16],
    }
    for name in settings:
        env[f"config.{name}"] = repr(getattr(config, name, None))
    return env


# -- where ----------------------------------------------------------------------------------
def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK | os.X_OK)


def base_dir(environ: Mapping[str, str] | None = None) -> Path:
    """Where the stamp directories live (see the module docstring)."""
    environ = os.environ if environ is None else environ
    given = environ.get("NUMBA_CACHE_DIR", "")
    if given:
        return Path(given).expanduser().resolve()
    prefix = Path(sys.prefix).resolve()
    local = prefix / "var" / "cache" / "robocrane-numba"
    if _writable(local):
        return local
    xdg = environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    tag = hashlib.sha256(str(prefix).encode()).hexdigest()[:12]
    return Path(xdg) / "robocrane" / f"numba-{prefix.name or 'python'}-{tag}"


@dataclass
class Stamp:
    """The stamp of this process and what it was made of."""

    value: str
    base: Path
    sources: Sources
    environment: dict[str, str]
    root: Path = ROOT
    _fresh: dict[str, bool] = field(default_factory=dict, repr=False)
    _by_path: dict[str, str] = field(default_factory=dict, repr=False)

    @property
    def directory(self) -> Path:
        """``<base>/<stamp>``: numba's cache directory for this process."""
        return self.base / self.value

    def describe(self) -> dict[str, Any]:
        """What the stamp covers (written beside the cache, shown by ``cache info``)."""
        s = self.sources
        return {"stamp": self.value, "root": str(self.root), "compiled_modules": s.compiled,
                "closure": s.closure(s.compiled), "environment": self.environment}

    def module_of(self, py_file: str) -> str | None:
        """The package's module in ``py_file`` (None: not one of the package's files)."""
        if not self._by_path:
            self._by_path.update({os.path.realpath(f): m for m, f in self.sources.files.items()})
        return self._by_path.get(os.path.realpath(py_file))

    def unchanged_since(self, module: str) -> bool:
        """No file of ``module``'s import closure changed since the stamp was taken
        (contents compared where the size or mtime moved); memoised per module."""
        hit = self._fresh.get(module)
        if hit is None:
            hit = True
            src = self.sources
            for m in src.closure([module]):
                path = src.files[m]
                try:
                    st = path.stat()
                    if (st.st_size, st.st_mtime_ns) == src.stats[m]:
                        continue
                    hit = hashlib.sha256(path.read_bytes()).hexdigest() == src.digests[m]
                except OSError:
                    hit = False
                if not hit:
                    break
            self._fresh[module] = hit
        return hit


def compute(root: Path = ROOT, package: str = PACKAGE, base: Path | None = None,
            config: Any = None) -> Stamp:
    """The stamp of the package under ``root`` in this environment."""
    base = base_dir() if base is None else base
    index = base / f"index-{hashlib.sha256(str(root).encode()).hexdigest()[:16]}.json"
    sources = read_sources(root, package, index if _writable(base) else None)
    env = environment(config)
    h = hashlib.sha256(sources.digest().encode())
    h.update(json.dumps(env, sort_keys=True).encode())
    return Stamp(h.hexdigest()[:20], base, sources, env, root)


# -- the locator: modules imported after their sources changed ---------------------------------
_CURRENT: Stamp | None = None
_SCRATCH: list[Path] = []


def _scratch_dir() -> Path:
    if not _SCRATCH:
        d = Path(tempfile.mkdtemp(prefix="robocrane-numba-changed-"))
        _SCRATCH.append(d)
        atexit.register(shutil.rmtree, d, True)
    return _SCRATCH[0]


def _make_locator() -> Any:
    """numba's user-directory locator, sending the kernels of a module whose closure
    changed since the stamp into this process's scratch directory; None where this
    numba has no such class."""
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover - numba moved it
        return None
    parent = getattr(caching, "UserProvidedCacheLocator", None) or getattr(
        caching, "_UserProvidedCacheLocator", None)
    if parent is None:  # pragma: no cover - numba renamed it
        return None

    class StampLocator(parent):  # type: ignore[misc, valid-type]
        """``<base>/<stamp>/…``; for a robocrane module imported after its sources
        changed, or where that directory cannot be used, a throw-away directory of this
        process (never numba's in-tree ``__pycache__``, which nothing stamps)."""

        def __init__(self, py_func: Any, py_file: str) -> None:
            super().__init__(py_func, py_file)
            stamp = _CURRENT
            mod = None if stamp is None else stamp.module_of(py_file)
            if stamp is not None and mod is not None and not stamp.unchanged_since(mod):
                self._aside()

        def _aside(self) -> None:
            self._cache_path = str(_scratch_dir() / self.get_suitable_cache_subpath(
                self._py_file))

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            found = super().from_function(py_func, py_file)
            if found is None and _CURRENT is not None and _CURRENT.module_of(py_file):
                found = cls(py_func, py_file)
                found._aside()
                found.ensure_cache_path()
            return found

    StampLocator.__module__ = __name__
    StampLocator.__qualname__ = "StampLocator"
    return StampLocator


StampLocator: Any = None


_NUMBA_LOCATORS = ("InTreeCacheLocator", "UserWideCacheLocator", "IPythonCacheLocator",
                   "ZipCacheLocator")
"""numba's own locators, after ours, for what ours declines (a file that does not exist,
an unwritable directory): numba's default order without the user-directory one."""


def activate() -> Stamp:
    """Compute this process's stamp and point numba's cache at its directory."""
    global _CURRENT, StampLocator
    from numba.core import caching, config

    numba_config: Any = config  # its settings are set at run time, not declared
    stamp = compute(config=numba_config)
    directory = stamp.directory
    _CURRENT = stamp
    if not (directory / STAMP_FILE).is_file() and _writable(directory):
        write_atomic(directory / STAMP_FILE, json.dumps(stamp.describe(), indent=1))
    numba_config.CACHE_DIR = str(directory)
    if StampLocator is None:
        StampLocator = _make_locator()
    if StampLocator is not None and not getattr(numba_config, "CACHE_LOCATOR_CLASSES", "x"):
        # numba reads this hook (NUMBA_CACHE_LOCATOR_CLASSES) when a function is decorated;
        # where it is missing or the user set it, numba's own user-directory locator serves
        # CACHE_DIR alone (no guard for lazily imported, changed modules)
        names = [f"{__name__}.StampLocator"]
        names += [n for n in _NUMBA_LOCATORS if hasattr(caching, n)]
        numba_config.CACHE_LOCATOR_CLASSES = ",".join(names)
    return stamp


def current() -> Stamp:
    """This process's stamp (computed when robocrane was imported)."""
    return _CURRENT if _CURRENT is not None else activate()


# -- maintenance (``robocrane cache info|clean``) ----------------------------------------------
def _size(path: Path) -> int:
    total = 0
    for dirpath, _dirs, names in os.walk(path):
        for n in names:
            try:
                total += os.lstat(os.path.join(dirpath, n)).st_size
            except OSError:
                pass
    return total


def stamp_directories(base: Path) -> list[Path]:
    """The stamp directories under ``base`` (those holding a :data:`STAMP_FILE`)."""
    try:
        return sorted(p for p in base.iterdir() if (p / STAMP_FILE).is_file())
    except OSError:
        return []


def legacy_entries(root: Path = ROOT) -> list[Path]:
    """numba cache files inside the package's ``__pycache__`` directories (where robocrane
    cached before the stamped directories; never read now)."""
    return sorted(p for pat in ("*.nbi", "*.nbc", "numba-sources.stamp*")
                  for p in root.rglob(f"__pycache__/{pat}"))


def info() -> dict[str, Any]:
    """The current stamp directory, what it covers and the other stamp directories."""
    s = current()
    others = [p for p in stamp_directories(s.base) if p.name != s.value]
    legacy = legacy_entries()
    return {
        "base": str(s.base),
        "stamp": s.value,
        "directory": str(s.directory),
        "bytes": _size(s.directory) if s.directory.is_dir() else 0,
        "compiled_modules": s.sources.compiled,
        "closure_modules": len(s.sources.closure(s.sources.compiled)),
        "environment": s.environment,
        "stale": [{"directory": str(p), "bytes": _size(p)} for p in others],
        "legacy_files": len(legacy),
        "legacy_bytes": sum(p.stat().st_size for p in legacy if p.exists()),
    }


def clean() -> dict[str, Any]:
    """Remove the stamp directories other than the current one and the legacy in-tree
    entries (only when asked: ``robocrane cache clean``)."""
    s = current()
    removed: list[str] = []
    freed = 0
    for p in stamp_directories(s.base):
        if p.name != s.value:
            freed += _size(p)
            shutil.rmtree(p, ignore_errors=True)
            removed.append(str(p))
    legacy = legacy_entries()
    for p in legacy:
        try:
            freed += p.stat().st_size
            p.unlink()
        except OSError:
            pass
    return {"kept": str(s.directory), "removed": removed, "legacy_files": len(legacy),
            "bytes": freed}


activate()
