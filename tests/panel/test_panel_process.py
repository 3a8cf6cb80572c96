"""The panel process's life: it refuses a port another server holds (the operator's
browser would reach that other server), and it ends when its controller dies without
closing the snapshot (a killed controller must not leave a panel serving on its port)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest


def test_a_panel_asked_for_a_busy_port_refuses_to_start(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from robocrane.apps.panel.app import main

    with socket.socket() as other:
        other.bind(("127.0.0.1", 0))
        other.listen()
        port = other.getsockname()[1]
        assert main(["--socket", str(tmp_path / "none.sock"), "--port", str(port)]) == 2
    err = capsys.readouterr().err
    assert f"port {port} on 127.0.0.1 is in use" in err


def _ended(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return True
    return "State:\tZ" in state  # (a zombie nobody reaps: ended all the same)


PARENT = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    from robocrane.apps.channel import HostLink
    from robocrane.apps.panel.process import PanelProcess
    from robocrane.apps.servo import open_controller
    from robocrane.control.solvers import DEFAULT_SOLVER

    _c, _p, ctl = open_controller("nist-large", "sim", 0.0, DEFAULT_SOLVER)
    ctl.start()
    link = HostLink(ctl, socket_path=Path(sys.argv[1]), poll_every_s=0.001)
    panel = PanelProcess(link.socket_path, "127.0.0.1", int(sys.argv[2]))
    print(panel.proc.pid, flush=True)
    clock = ctl.devices.clock
    t_end = time.monotonic() + 120.0
    while time.monotonic() < t_end:  # the host loop until the panel has said hello
        st = ctl.step()
        link(ctl, st)
        clock.sleep_until(clock.now() + ctl.dt)
        if os.path.exists(sys.argv[3]):
            break
        time.sleep(0.001)
    os._exit(0)  # killed: no close, no cleanup
""")


@pytest.mark.slow
def test_a_panel_ends_when_its_controller_dies_without_closing(tmp_path: Path) -> None:
    pytest.importorskip("viser")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    go = tmp_path / "go"
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(tmp_path / "servo.sock"),
                               str(port), str(go)], stdout=subprocess.PIPE, text=True,
                              env=dict(os.environ, ROBOCRANE_RUNTIME_DIR=str(tmp_path)))
    assert parent.stdout is not None
    panel_pid = int(parent.stdout.readline())
    try:
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline:  # the panel serves its page
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1.0):
                    break
            except OSError:
                time.sleep(0.5)
        else:
            pytest.fail("the panel never served its page")
        go.touch()
        assert parent.wait(60) == 0
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not _ended(panel_pid):
            time.sleep(0.2)
        assert _ended(panel_pid), "the panel outlived its controller"
    finally:
        if not _ended(panel_pid):
            os.kill(panel_pid, 9)
        parent.kill()
