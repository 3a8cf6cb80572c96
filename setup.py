"""The package list for setuptools (everything else is in pyproject.toml).

The code's packages are found under ``src/``; the repository's top-level ``models/``,
``hw/`` and ``solvers/`` are added as ``robocrane._data.*``, which
``[tool.setuptools.package-dir]`` maps to those directories, so a wheel carries them
inside the package (read by :mod:`robocrane.resources`). pyproject.toml alone cannot
say this: its ``packages`` is either a found set or a fixed list, not both.
"""

from setuptools import find_packages, setup

DATA_PACKAGES = ["robocrane._data.models", "robocrane._data.hw", "robocrane._data.solvers"]

setup(packages=[*find_packages("src"), *DATA_PACKAGES])
