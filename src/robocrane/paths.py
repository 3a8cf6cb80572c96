"""Where a path that a file names may lead.

A scenario names its model, hardware profile, solver profile and golden trace; a study
names its model; a hardware profile names its joystick model. A file found on a shared
drive or in a bug report must not make robocrane read ``/etc/passwd`` or write over a
file elsewhere, so such a path resolves — symbolic links followed — only to

* a shipped name (``nist-large``, ``sim``, ``gi``: :mod:`robocrane.resources`),
* a file inside the naming file's own directory (sub-directories included),
* a file inside the shipped data (``models/``, ``hw/``, ``solvers/``),
* a file inside a root the user allowed explicitly: ``robocrane --allow-path DIR``
  (repeatable) or ``$ROBOCRANE_ALLOW_PATH`` (directories separated by ``:``).

Anything else is refused with a message that says how to allow it
(:class:`PathRefused`). Paths given on the command line (``robocrane check FILE``) are
the user's own choice and are not confined, except ``--solver``, whose value is a
profile name in the first place: it resolves as if named by a file in the current
directory.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from robocrane.errors import RobocraneError
from robocrane.resources import KINDS, Kind, shipped_dir, shipped_file

ENV = "ROBOCRANE_ALLOW_PATH"
"""Environment variable: more allowed roots, separated by ``os.pathsep``."""

_allowed: list[Path] = []


class PathRefused(RobocraneError):
    """A path named by a file leads outside the places it may lead (module docstring)."""


def allow(directories: Iterable[str | Path]) -> None:
    """Allow paths under ``directories`` too (``--allow-path``), for this process."""
    for d in directories:
        p = Path(d).expanduser().resolve()
        if not p.is_dir():
            raise PathRefused(f"--allow-path {d}: not a directory")
        if p not in _allowed:
            _allowed.append(p)


def reset_allowed() -> None:
    """Forget the roots :func:`allow` added (tests)."""
    _allowed.clear()


def allowed_roots() -> list[Path]:
    """The explicitly allowed roots: :func:`allow`'s and ``$ROBOCRANE_ALLOW_PATH``'s."""
    env = [Path(p).expanduser().resolve() for p in os.environ.get(ENV, "").split(os.pathsep)
           if p.strip()]
    return [*_allowed, *env]


def _inside(p: Path, root: Path) -> bool:
    try:
        p.relative_to(root)
    except ValueError:
        return False
    return True


def is_shipped_name(value: str) -> bool:
    """Whether ``value`` has the form of a shipped name (no directory, no suffix)."""
    p = Path(value)
    return bool(value) and len(p.parts) == 1 and p.suffix == "" and value not in (".", "..")


def resolve_named(value: str, base_dir: str | Path, kind: Kind | None = None) -> Path:
    """The file a path or name in a file means, confined as the module docstring says.

    Args:
        value: the path or name as written (``"nist-large"``, ``"my-crane.toml"``,
            ``"../models/x.toml"``).
        base_dir: the directory of the file that names it (the current directory for
            a command-line option).
        kind: the kind of shipped data a bare name refers to (None: no shipped names).

    Returns:
        The resolved path (it need not exist: the loader reports a missing file).

    Raises:
        PathRefused: the path leads elsewhere; the message says how to allow it.
    """
    if "\x00" in value:
        raise PathRefused(f"{value!r}: a path may not hold a NUL character")
    base = Path(base_dir).resolve()
    if kind is not None and is_shipped_name(value) and not (base / value).exists():
        shipped = shipped_file(kind, value)
        if shipped is not None:
            return shipped
    p = Path(value).expanduser()
    target = (p if p.is_absolute() else base / p).resolve()
    roots = [base, *(shipped_dir(k).resolve() for k in KINDS), *allowed_roots()]
    if any(_inside(target, r) for r in roots):
        return target
    raise PathRefused(
        f"{value!r} leads to {target}, outside the naming file's directory ({base}) and "
        "the shipped data; put the file beside it, use a shipped name, or allow its "
        "directory with robocrane --allow-path DIR (or $ROBOCRANE_ALLOW_PATH)")


__all__ = ["ENV", "PathRefused", "allow", "allowed_roots", "is_shipped_name",
           "reset_allowed", "resolve_named"]
