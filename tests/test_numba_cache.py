"""robocrane._numba_cache: cached kernels are dropped when a module with compiled code changes."""

from __future__ import annotations

import os
from pathlib import Path

from robocrane import _numba_cache as nc


def _package(tmp_path: Path) -> Path:
    root = tmp_path / "pkg"
    (root / "sub" / "__pycache__").mkdir(parents=True)
    (root / "__pycache__").mkdir()
    (root / "kern.py").write_text("from numba import njit\n")
    (root / "sub" / "fast.py").write_text("from robocrane._jit import kernel\n")
    (root / "cli.py").write_text("print('no compiled code here')\n")
    return root


def _cached(root: Path) -> list[Path]:
    for name in ("kern.f-1.py311.nbi", "kern.f-1.py311.1.nbc"):
        (root / "__pycache__" / name).write_bytes(b"x")
    (root / "sub" / "__pycache__" / "fast.g-3.py311.nbi").write_bytes(b"x")
    return sorted(root.rglob("*.nb?"))


def _touch(path: Path, text: str) -> None:
    path.write_text(text)
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # a later mtime


def test_caches_survive_until_a_compiled_module_changes(tmp_path: Path) -> None:
    root = _package(tmp_path)
    assert nc.refresh(root)  # no stamp yet: start clean
    files = _cached(root)
    assert len(files) == 3
    assert not nc.refresh(root) and all(f.exists() for f in files)
    _touch(root / "cli.py", "print('edited, still no compiled code')\n")
    assert not nc.refresh(root) and all(f.exists() for f in files)
    _touch(root / "kern.py", "from numba import njit  # the kernel changed\n")
    assert nc.refresh(root)
    assert not any(f.exists() for f in files)
    files = _cached(root)
    assert not nc.refresh(root) and all(f.exists() for f in files)
    _touch(root / "sub" / "fast.py", "from robocrane._jit import kernel\nX = 2\n")
    assert nc.refresh(root) and not any(f.exists() for f in files)


def test_same_contents_with_a_new_mtime_keep_the_caches(tmp_path: Path) -> None:
    root = _package(tmp_path)
    nc.refresh(root)
    files = _cached(root)
    _touch(root / "kern.py", (root / "kern.py").read_text())  # e.g. a fresh checkout
    assert not nc.refresh(root) and all(f.exists() for f in files)


def test_the_package_has_a_stamp_after_import() -> None:
    import robocrane

    record = Path(robocrane.__file__).parent / "__pycache__" / nc.STAMP_NAME
    assert record.is_file()
    _quick, stamp = record.read_text().split()
    assert stamp == nc.sources_stamp(Path(robocrane.__file__).parent)
