"""A recorded simulated session shared by the log tests."""

from __future__ import annotations

from pathlib import Path

import pytest

TIMELINE = [
    (0.0, "button", "servo"),
    (0.05, "input", [0.5, 0.0, 0.0, 0.0, 0.0, 0.2]),
    (0.2, "frame", "platform"),
    (0.3, "button", 3),                       # a joystick button (rate up)
    (0.4, "input", None),                     # a dropout: the input goes stale
    (0.75, "input", [0.0, 0.4, 0.0, 0.0, 0.0, 0.0]),
    (0.9, "fault", ["drive-fault", 2]),
]
DURATION_S = 1.0


@pytest.fixture(scope="session")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    """``(log file, trace)`` of a 1 s recorded run on the simulated crane."""
    from robocrane.apps.simulate import simulate

    path = tmp_path_factory.mktemp("log") / "session.mcap"
    tr = simulate("nist-large", TIMELINE, duration_s=DURATION_S, payload_mass=200.0,
                  seed=3, record=path)
    return path, tr
