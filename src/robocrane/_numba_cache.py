"""Keep numba's on-disk cache of robocrane's kernels consistent with the sources.

numba caches each ``cache=True`` function next to its source and revalidates
the entry against that one file only. robocrane's kernels inline and call
kernels of other modules (the control cycle's stages, the plant's step), so
after an edit to a callee a cached caller would silently keep running the old
code. On import, :func:`refresh` compares a stamp of the package's sources
(path and contents) with the one recorded beside the cache; when they differ
it removes the package's cached kernels (``*.nbi``, ``*.nbc``) so that they
are compiled afresh, and records the new stamp. A quick stamp of the files'
sizes and modification times is recorded too: while it matches, nothing is
read.

The stamp covers the modules that hold compiled code (their text names numba
or :mod:`robocrane._jit`): editing the CLI or a docstring elsewhere does not
cost a recompilation of every kernel (over a minute on a small machine). A
constant a kernel reads from a module without compiled code is not covered;
clear ``__pycache__`` by hand after changing one. Where the package directory
is not writable (numba then caches elsewhere) nothing is done.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

STAMP_NAME = "numba-sources.stamp"
"""The stamp file, in the package's top ``__pycache__``."""


_MARKERS = (b"numba", b"_jit")


def sources_stamp(root: Path) -> str:
    """A digest of the path and contents of every ``*.py`` under ``root`` that holds
    compiled code."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        text = path.read_bytes()
        if any(m in text for m in _MARKERS):
            h.update(path.relative_to(root).as_posix().encode() + b"\0")
            h.update(hashlib.sha256(text).digest())
    return h.hexdigest()


def _stat_stamp(root: Path) -> str:
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        st = path.stat()
        h.update(f"{path.relative_to(root).as_posix()}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def refresh(root: Path) -> bool:
    """Drop the cached kernels under ``root`` if a module with compiled code changed
    since the last call; True when they were dropped (or there was no stamp yet)."""
    try:
        quick = _stat_stamp(root)
        cache = root / "__pycache__"
        record = cache / STAMP_NAME
        old = record.read_text().split() if record.is_file() else []
        if old[:1] == [quick]:
            return False
        stamp = sources_stamp(root)
        dropped = old[1:2] != [stamp]
        if dropped:
            for pattern in ("*.nbi", "*.nbc"):
                for stale in root.rglob(f"__pycache__/{pattern}"):
                    stale.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        tmp = cache / f"{STAMP_NAME}.{os.getpid()}"
        tmp.write_text(f"{quick}\n{stamp}\n")
        tmp.replace(record)
        return dropped
    except OSError:  # a read-only installation: numba caches in its user directory
        return False


refresh(Path(__file__).resolve().parent)
