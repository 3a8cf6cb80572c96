"""A session killed with SIGKILL leaves a log readable up to its last flush."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from robocrane.apps.log.channels import CYCLE_TOPICS
from robocrane.apps.log.reader import read_log

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = """
import sys
from robocrane.apps.simulate import simulate
simulate("nist-large", [(0.0, "button", "servo"), (0.1, "input", [0.3, 0, 0, 0, 0, 0.1])],
         duration_s=120.0, payload_mass=100.0, record=sys.argv[1])
"""


def _start(path: Path) -> subprocess.Popen[bytes]:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    return subprocess.Popen([sys.executable, "-c", SCRIPT, str(path)], env=env,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)


def _wait_for_data(part: Path, proc: subprocess.Popen[bytes], nbytes: int = 300_000) -> None:
    deadline = time.monotonic() + 120
    while not (part.exists() and part.stat().st_size > nbytes):
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        assert time.monotonic() < deadline, "the session wrote nothing"
        time.sleep(0.1)
    time.sleep(0.6)  # (into the next flush period)


def _consistent(log: object) -> int:
    status = log.messages["/controller/status"]  # type: ignore[attr-defined]
    n = len(status)
    assert n > 500
    assert np.array_equal([m["cycle"] for m in status], np.arange(n))
    for topic in CYCLE_TOPICS:
        assert abs(log.count(topic) - n) <= 1, topic  # type: ignore[attr-defined]
    return n


@pytest.mark.slow
def test_sigkill_of_session_and_writer_leaves_a_readable_part_file(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = _start(path)
    part = path.with_name(path.name + ".part")
    try:
        _wait_for_data(part, proc)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the session and its writer process at once
        proc.wait()
    time.sleep(0.2)
    assert part.exists() and not path.exists()
    log = read_log(path)  # (finds NAME.mcap.part)
    assert not log.complete
    n = _consistent(log)
    assert log.record("settings") is not None and log.session["kind"] == "simulate"
    from robocrane.apps.cli import main

    assert main(["log", "info", str(part)]) == 0
    assert n * 0.001 > 0.5


@pytest.mark.slow
def test_sigkill_of_the_session_alone_lets_the_writer_finish(tmp_path: Path) -> None:
    path = tmp_path / "orphan.mcap"
    proc = _start(path)
    try:
        _wait_for_data(path.with_name(path.name + ".part"), proc)
    finally:
        os.kill(proc.pid, signal.SIGKILL)  # the session only: the writer sees the pipe close
        proc.wait()
    deadline = time.monotonic() + 60
    while not path.exists():
        assert time.monotonic() < deadline, "the writer did not finish the file"
        time.sleep(0.1)
    log = read_log(path)
    assert log.complete
    _consistent(log)
