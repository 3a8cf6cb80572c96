"""Where the shipped data is: crane models, hardware profiles, QP solver profiles.

The repository keeps them in its top-level ``models/``, ``hw/`` and ``solvers/``
directories. A wheel carries the same files inside the package, as
``robocrane/_data/{models,hw,solvers}/`` (``pyproject.toml`` maps the directories
there with ``[tool.setuptools.package-dir]``), and :func:`shipped_dir` finds them
with :mod:`importlib.resources`. A source checkout — an editable install, or
``src/`` on ``PYTHONPATH`` — has no ``_data/`` beside the code, so there it is the
checkout's own directories (the package sits at ``<checkout>/src/robocrane``).
Importing the mapped directories as packages would say the same in both cases, but
setuptools' editable finder cannot import a namespace package that ``package-dir``
maps (pypa/setuptools#4943), so the lookup goes through the package's own files.

robocrane is installed as files (as pip does): numba's cache and MuJoCo need them.
"""

from __future__ import annotations

import functools
from importlib.resources import files
from pathlib import Path
from typing import Literal

Kind = Literal["models", "hw", "solvers"]
KINDS: tuple[Kind, ...] = ("models", "hw", "solvers")
DATA = "_data"
"""The directory inside the installed package that holds the shipped data."""


@functools.cache
def shipped_dir(kind: Kind) -> Path:
    """The directory of the shipped ``kind`` files (``models``, ``hw`` or ``solvers``).

    In an installed wheel ``<site-packages>/robocrane/_data/<kind>``; in a source
    checkout ``<checkout>/<kind>``. Where neither exists (a broken install) it is the
    first, and reading a file from it reports the missing file.
    """
    package = Path(str(files(__package__ or "robocrane")))
    inside = package / DATA / kind
    if inside.is_dir():
        return inside
    checkout = package.parent.parent
    if package.parent.name == "src" and (checkout / "pyproject.toml").is_file() \
            and (checkout / kind).is_dir():
        return checkout / kind
    return inside


def shipped_file(kind: Kind, name: str) -> Path | None:
    """``<name>.toml`` among the shipped ``kind`` files, or None when there is none."""
    path = shipped_dir(kind) / f"{name}.toml"
    return path if path.is_file() else None
