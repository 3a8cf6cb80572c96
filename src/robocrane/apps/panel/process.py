"""Start and stop the panel process beside a host loop.

The panel runs in a process of its own at the lowest priority (``nice`` 19): the viser
server, the scopes' serialisation and the preview's checks never compete with the
control loop for the interpreter lock, and on a busy machine the scheduler gives the
loop the processor whenever it wakes (the panel takes what the loop leaves, which on a
crane's computer is most of it). It reaches the controller only through the command
socket and the snapshot.
"""

from __future__ import annotations

import ipaddress
import os
import subprocess
import sys
from pathlib import Path

from robocrane.errors import RobocraneError

PANEL_NICE = 19
"""The panel process's niceness (the control loop's is 0)."""
DEFAULT_PORT = 8080

REMOTE_WARNING = (
    "robocrane panel: WARNING: the panel listens on {host}:{port} — the page has no "
    "authentication: anyone who can reach that port can steer the crane. Prefer the "
    "default 127.0.0.1 and an SSH tunnel (ssh -L {port}:127.0.0.1:{port} HOST).")


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_panel_host(host: str, allow_remote: bool) -> None:
    """Refuse a non-loopback address without the explicit flag.

    Raises:
        RobocraneError: ``host`` is not a loopback address and ``allow_remote`` is off.
    """
    if not is_loopback(host) and not allow_remote:
        raise RobocraneError(
            f"--panel-host {host}: the panel has no authentication, so it listens on "
            "127.0.0.1 only unless --panel-allow-remote is given (anyone who reaches the "
            "port can steer the crane); an SSH tunnel is the safer way: "
            "ssh -L 8080:127.0.0.1:8080 CRANE-HOST")


class PanelProcess:
    """The panel process serving ``host:port`` for the controller on ``socket_path``
    (``stdout``: where its address line goes, a file descriptor; None: this process's
    standard output)."""

    def __init__(self, socket_path: str | Path, host: str = "127.0.0.1",
                 port: int = DEFAULT_PORT, allow_remote: bool = False,
                 stdout: int | None = None) -> None:
        check_panel_host(host, allow_remote)
        if not is_loopback(host):
            print(REMOTE_WARNING.format(host=host, port=port), file=sys.stderr)
        self.host, self.port = host, int(port)
        env = dict(os.environ)
        src = str(Path(__file__).resolve().parents[3])
        env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH")
                                   else "")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "robocrane.apps.panel", "--socket", str(socket_path),
             "--host", host, "--port", str(port)],
            env=env, close_fds=True, preexec_fn=_lower_priority, stdout=stdout)
        print(f"robocrane: the panel starts on http://{host}:{port}/ (it prints its address "
              "when it is up)", file=sys.stderr)

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the panel process (it also ends by itself when the controller does)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _lower_priority() -> None:
    """The panel's priority, whatever the parent's: a child inherits its parent's
    scheduling policy, and a panel started from a loop thread already under
    ``SCHED_FIFO`` would compete with the loop at its real-time priority."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass
    try:
        os.nice(PANEL_NICE)
    except OSError:
        pass


__all__ = ["DEFAULT_PORT", "PanelProcess", "check_panel_host", "is_loopback"]
