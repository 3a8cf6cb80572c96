"""Checks of command-line arguments, shared by every verb.

Each raises :class:`ArgumentError` (a :class:`~robocrane.errors.RobocraneError`: one
line, exit status 2) naming the option and what is wrong, *before* the verb computes
anything: a bad ``--out`` must not cost a whole study.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from robocrane.config import not_regular
from robocrane.errors import RobocraneError
from robocrane.plausible import MASS, RUN_TIME_POS, Range, Spec, array_problem

MAX_DATA_BYTES = 2**30
"""The largest data file (``--poses``) read [bytes]."""


class ArgumentError(RobocraneError):
    """A command-line argument is wrong (one line, exit status 2)."""


def numbers(values: Sequence[float], what: str, spec: Spec | None = None) -> list[float]:
    """``values`` as floats, finite and (with ``spec``) plausible."""
    out = [float(v) for v in values]
    if not all(math.isfinite(v) for v in out):
        raise ArgumentError(f"{what}: every value must be finite, got "
                            f"{' '.join(f'{v:g}' for v in out)}")
    if spec is not None:
        problem = array_problem(spec, out)
        if problem is not None:
            raise ArgumentError(f"{what}: {problem}")
    return out


def number(value: float, what: str, spec: Range) -> float:
    """One finite, plausible number."""
    x = float(value)
    if not spec.contains(x):
        raise ArgumentError(f"{what}: {spec.problem(x)}")
    return x


def duration(value: float | None, what: str = "--duration") -> float | None:
    """A run time in (0, 3600] s, or None (until interrupted)."""
    return None if value is None else number(value, what, RUN_TIME_POS)


def payload(crane: Any, mass: float | None, what: str = "--payload") -> float | None:
    """A payload mass: finite, not negative and at most the model's rating."""
    if mass is None:
        return None
    m = number(mass, what, MASS)
    rated = float(crane.payload.max_mass_kg)
    if m > rated:
        raise ArgumentError(f"{what}: {m:g} kg is above the rating of {crane.name} "
                            f"({rated:g} kg, payload.max_mass_kg in {crane.source})")
    return m


def input_file(path: str | Path, what: str, limit: int | None = MAX_DATA_BYTES) -> Path:
    """A regular file to read: a FIFO, a device, a socket or a directory is refused
    before it is opened (``os.stat``), and so is a file over ``limit`` bytes."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise ArgumentError(f"{what} {p}: file not found") from None
    except OSError as exc:
        raise ArgumentError(f"{what} {p}: cannot read it ({exc.strerror or exc})") from None
    special = not_regular(st.st_mode)
    if special is not None:
        raise ArgumentError(f"{what} {p}: is {special}, not a regular file; refusing to read it")
    if limit is not None and st.st_size > limit:
        raise ArgumentError(f"{what} {p}: {st.st_size:,} bytes is more than the {limit:,} "
                            "accepted")
    return p


def _nearest_existing(p: Path) -> Path:
    q = p.absolute()
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def _probe(directory: Path, what: str) -> None:
    """Create and remove a file in ``directory``: permissions, read-only mounts, quotas
    and root's powers all answer the same way as the real write will."""
    probe = directory / f".robocrane-probe-{os.getpid()}"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise ArgumentError(f"{what} {directory}: cannot write there "
                            f"({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)


def output_dir(path: str | Path, what: str = "--out") -> Path:
    """A directory results can be written into: created now if missing (its parents
    too), refused when it (or a parent) is not a directory or cannot be written."""
    p = Path(path)
    existing = _nearest_existing(p)
    if existing != p.absolute() and not existing.is_dir():
        raise ArgumentError(f"{what} {p}: {existing} is not a directory")
    if p.exists() and not p.is_dir():
        raise ArgumentError(f"{what} {p}: exists and is not a directory (give a directory; "
                            "the results are several files)")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ArgumentError(f"{what} {p}: cannot create the directory "
                            f"({exc.strerror or exc})") from None
    _probe(p, what)
    return p


def output_file(path: str | Path, what: str) -> Path:
    """A file a result can be written to (atomically, beside its target): an existing
    target must be a regular file and its directory writable."""
    p = Path(path)
    if p.exists() and not p.is_file():
        raise ArgumentError(f"{what} {p}: exists and is not a regular file")
    if p.name in ("", ".", ".."):
        raise ArgumentError(f"{what} {p}: give a file name")
    output_dir(p.parent if str(p.parent) else Path("."), what)
    return p


__all__ = ["ArgumentError", "duration", "input_file", "number", "numbers", "output_dir",
           "output_file", "payload"]
