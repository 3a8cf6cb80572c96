"""Shared fixtures: the shipped models and seeded random feasible poses."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import robocrane
from robocrane.crane import Crane

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"
CRANE_MODELS = ("nist-large", "nist-mobile")


@pytest.fixture(autouse=True)
def _sessions_out_of_the_tree(tmp_path_factory: pytest.TempPathFactory,
                              monkeypatch: pytest.MonkeyPatch) -> None:
    """Servo sessions record by default: under the test's temporary directory, not the
    working tree (subprocesses inherit the variable)."""
    monkeypatch.setenv("ROBOCRANE_SESSION_DIR", str(tmp_path_factory.mktemp("sessions")))


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session", params=CRANE_MODELS)
def crane(request: pytest.FixtureRequest) -> Crane:
    return robocrane.load_crane(MODELS / f"{request.param}.toml")


@pytest.fixture(scope="session")
def large() -> Crane:
    return robocrane.load_crane(MODELS / "nist-large.toml")


def random_poses(crane: Crane, rng: np.random.Generator, n: int, *, spread: float = 1.0,
                 feasible: bool = True, payload_mass: float = 0.0) -> np.ndarray:
    """Seeded random poses around home; with ``feasible`` only tension-feasible ones.

    The box scales with the crane (half-side b) so both shipped models get
    comparable coverage of their workspace.
    """
    b = float(np.linalg.norm(crane.base_points[0, :2]))
    h = float(crane.home[2, 3])
    out = []
    while len(out) < n:
        x = rng.uniform(-1, 1, 6) * spread * np.array([0.25 * b, 0.25 * b, 0.3 * h, 0.2, 0.2, 0.4])
        pose = robocrane.pose_from_xyzrpy(*(np.array([0, 0, h, 0, 0, 0]) + x))
        if not feasible or crane.feasibility(pose, payload_mass).feasible:
            out.append(pose)
    return np.array(out)
