"""Shared fixtures of the study tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import robocrane
from robocrane.crane import Crane

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def crane() -> Crane:
    return robocrane.load_crane(ROOT / "models" / "nist-large.toml")


@pytest.fixture(scope="session")
def mobile() -> Crane:
    return robocrane.load_crane(ROOT / "models" / "nist-mobile.toml")


def random_poses(rng: np.random.Generator, n: int, spread: float = 1.0) -> np.ndarray:
    """xyzrpy over (and beyond) the large crane's workspace: feasible and infeasible."""
    return np.column_stack([rng.uniform(-3.2, 3.2, (n, 2)) * spread, rng.uniform(0.1, 6.5, n),
                            rng.uniform(-0.7, 0.7, (n, 3)) * spread])
