"""``robocrane devices …``: the emulators and the Spaceball monitor from the command line."""

from __future__ import annotations

import io
import json
import os
import threading
import uuid
from contextlib import redirect_stdout
from pathlib import Path

import pytest

from robocrane.apps.cli import main
from robocrane.devices.spaceball_emulator import SpaceballEmulator


def test_spaceball_monitor_reports_the_ball(tmp_path: Path) -> None:
    emu = SpaceballEmulator("2003", boot_delay_s=0.05, link_dir=tmp_path).start()
    try:
        pushed = threading.Event()

        def push() -> None:  # once initialised (a reset re-zeroes the ball)
            if emu.wait_for_command(b"k", timeout_s=8.0):
                emu.move((0.5, 0.0, 0.0), normalised=True)
                emu.press([3])
                pushed.set()

        threading.Thread(target=push, daemon=True).start()
        out = io.StringIO()
        with redirect_stdout(out):
            assert main(["devices", "spaceball-monitor", "--port", emu.port, "--duration", "4",
                         "--json"]) == 0
        rows = [json.loads(line) for line in out.getvalue().splitlines()]
        assert pushed.is_set() and len(rows) >= 20
        assert not rows[-1]["stale"] and rows[-1]["state"] == "running"
        assert rows[-1]["axes"][0] > 0.4 and rows[-1]["buttons"] == [3]
    finally:
        emu.stop()


def test_spaceball_emulator_verb_links_its_port(tmp_path: Path) -> None:
    out = io.StringIO()
    link = tmp_path / "ports"
    with redirect_stdout(out):
        assert main(["devices", "spaceball-emulator", "--link-dir", str(link), "--boot-delay",
                     "0", "--duration", "0.3", "--demo"]) == 0
    assert out.getvalue().strip() == str(link / "spaceball")
    assert link.is_dir() and not os.path.lexists(link / "spaceball")  # removed at exit


def test_drive_emulator_verb_runs_and_rejects_bad_nodes(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("canopen")
    channel = f"robocrane-cli-{uuid.uuid4().hex[:8]}"
    assert main(["devices", "drive-emulator", "--interface", "virtual", "--channel", channel,
                 "--nodes", "1..6", "--analog-node", "10", "--duration", "0.2"]) == 0
    assert "nodes 1,2,3,4,5,6 on virtual:" in capsys.readouterr().out
    assert main(["devices", "drive-emulator", "--interface", "virtual", "--channel", channel,
                 "--nodes", "0..3", "--duration", "0.1"]) != 0
    assert "node ids must be distinct and 1..127" in capsys.readouterr().err
