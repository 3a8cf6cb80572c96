"""Writing result files so that they are never lost or silently replaced.

Every file robocrane writes as a result (study data and summaries, traces, plots,
golden traces, session logs once closed) goes through this module:

* :func:`atomic_path` yields a temporary name in the target's directory (same
  suffix, so ``numpy.savez`` and ``matplotlib`` see the format they expect); when
  the block ends normally the file is flushed to disk and renamed onto the target
  in one ``os.replace``. An interrupt, an exception or a SIGKILL before that leaves
  the previous result untouched (at worst a ``.NAME.part-PID-…`` file, removed by
  the next write to the same target once its writer is gone);
* :func:`claim` decides what happens when a result already exists: an error that
  says to pass ``--force`` (the default), the overwrite when forced, or a new dated
  name beside it (``teleop.png`` → ``teleop-20250101-120000.png``);
* :func:`write_text`, :func:`write_bytes`, :func:`save_npz` and :func:`save_figure`
  are the usual writes done this way.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

from robocrane.errors import RobocraneError

OnExists = Literal["error", "overwrite", "dated"]


class OutputExistsError(RobocraneError):
    """A result file exists and the command was not told to replace it.

    Attributes:
        path: the existing file.
    """

    def __init__(self, path: str | Path, hint: str = "pass --force to overwrite it") -> None:
        self.path = Path(path)
        super().__init__(f"{self.path}: exists; {hint}")


def _part_name(target: Path) -> Path:
    return target.with_name(f".{target.stem}.part-{os.getpid()}-{secrets.token_hex(3)}"
                            f"{target.suffix}")


_PART = re.compile(r"^\.(?P<stem>.*)\.part-(?P<pid>\d+)-[0-9a-f]{6}(?P<suffix>.*)$")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_parts(target: Path) -> list[Path]:
    """Remove temporary files of ``target`` left by writers that no longer run."""
    removed: list[Path] = []
    if not target.parent.is_dir():
        return removed
    for p in target.parent.glob(f".{target.stem}.part-*"):
        m = _PART.match(p.name)
        if m and m["stem"] == target.stem and m["suffix"] == target.suffix \
                and not _alive(int(m["pid"])):
            with contextlib.suppress(OSError):
                p.unlink()
                removed.append(p)
    return removed


def fsync_dir(directory: Path) -> None:
    """Make a rename in ``directory`` durable (no-op where directories cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | Path, *, fsync: bool = True) -> Iterator[Path]:
    """A temporary path to write ``path``'s new content to; renamed onto ``path`` when the
    block ends without an exception, removed otherwise.

    The directory is created if needed. The temporary file keeps ``path``'s suffix.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_parts(target)
    tmp = _part_name(target)
    try:
        yield tmp
        if fsync:
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    if fsync:
        fsync_dir(target.parent)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))


def save_npz(path: str | Path, arrays: dict[str, Any] | None = None, /,
             **more: Any) -> Path:
    """``numpy.savez_compressed`` of ``arrays`` and ``more`` to ``path`` atomically."""
    import numpy as np

    data = dict(arrays or {}, **more)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **data)
    return Path(path)


def save_figure(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """``fig.savefig(path, **kwargs)`` atomically (the format from ``path``'s suffix)."""
    p = Path(path)
    with atomic_path(p) as tmp:
        kwargs.setdefault("format", p.suffix.lstrip(".") or None)
        fig.savefig(tmp, **kwargs)
    return p


def dated_path(path: str | Path, when: float | None = None) -> Path:
    """``path`` with the local date and time before its suffix, unique in its directory."""
    p = Path(path)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(time.time() if when is None else when))
    cand = p.with_name(f"{p.stem}-{stamp}{p.suffix}")
    k = 1
    while cand.exists():
        k += 1
        cand = p.with_name(f"{p.stem}-{stamp}-{k}{p.suffix}")
    return cand


def claim(path: str | Path, on_exists: OnExists = "error", *,
          hint: str = "pass --force to overwrite it") -> Path:
    """Where a new result meant for ``path`` goes: ``path`` itself when it does not exist
    (or ``on_exists="overwrite"``), a dated name beside it (``"dated"``); else
    :class:`OutputExistsError`."""
    p = Path(path)
    if not p.exists() or on_exists == "overwrite":
        return p
    if on_exists == "dated":
        return dated_path(p)
    raise OutputExistsError(p, hint)


def claim_all(paths: list[Path], force: bool, *,
              hint: str = "pass --force to overwrite it") -> None:
    """Refuse (before anything is written) when any of ``paths`` exists and not ``force``."""
    if force:
        return
    for p in paths:
        if p.exists():
            raise OutputExistsError(p, hint)


__all__ = ["OutputExistsError", "atomic_path", "claim", "claim_all", "dated_path",
           "fsync_dir", "remove_stale_parts", "save_figure", "save_npz", "write_bytes",
           "write_text"]
