"""Fixtures of the panel and command-channel tests: a private runtime directory, and a
controller on the simulated crane with its host link."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest


@pytest.fixture(autouse=True)
def runtime_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "run"
    d.mkdir(mode=0o700)
    monkeypatch.setenv("ROBOCRANE_RUNTIME_DIR", str(d))
    return d


@pytest.fixture
def linked(runtime_dir: Path) -> Iterator[tuple[Any, Any]]:
    """``(controller, host link)`` on the simulated crane (the sim clock: cycles run as
    fast as the tests call them)."""
    pytest.importorskip("mujoco")
    from robocrane.apps.channel import HostLink
    from robocrane.apps.servo import open_controller
    from robocrane.control.solvers import DEFAULT_SOLVER

    _crane, _profile, ctl = open_controller("nist-large", "sim", 0.0, DEFAULT_SOLVER)
    ctl.start()
    link = HostLink(ctl, socket_path=runtime_dir / "servo.sock", poll_every_s=0.001)
    yield ctl, link
    link.close()


def cycles(ctl: Any, link: Any, n: int) -> None:
    """``n`` cycles of the host loop (step, hook, sleep on the simulated clock)."""
    clock = ctl.devices.clock
    for _ in range(n):
        st = ctl.step()
        link(ctl, st)
        clock.sleep_until(clock.now() + ctl.dt)
