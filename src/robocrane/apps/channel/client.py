"""The clients' end of the command channel (``robocrane ctl``, the panel process)."""

from __future__ import annotations

import json
import socket
import threading
from pathlib import Path
from typing import Any

from robocrane.apps.channel.protocol import ChannelError, encode

TIMEOUT_S = 5.0
"""How long a request waits for its reply [s] (the host loop answers within a few
cycles; a controller that does not is hung or gone)."""


class ChannelClient:
    """A connection to a running controller's command socket; thread-safe (one request at
    a time).

    Raises:
        ChannelError: nothing listens at ``path``.
    """

    def __init__(self, path: str | Path, timeout_s: float = TIMEOUT_S) -> None:
        self.path = Path(path)
        self.timeout_s = float(timeout_s)
        self._lock = threading.Lock()
        self._buf = bytearray()
        self._id = 0
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(self.timeout_s)
        try:
            s.connect(str(self.path))
        except OSError as exc:
            s.close()
            raise ChannelError(f"{self.path}: no controller is listening there ({exc}); start "
                               "one with `robocrane servo` (or give --socket)") from exc
        self.sock = s

    def request(self, op: str, **fields: Any) -> dict[str, Any]:
        """Send one request, return its reply.

        Raises:
            ChannelError: the connection broke or no reply came within the timeout.
        """
        with self._lock:
            self._id += 1
            rid = self._id
            try:
                self.sock.sendall(encode({"op": op, "id": rid, **fields}))
                while True:
                    reply = self._line()
                    if reply.get("id", rid) == rid:
                        return reply
            except (OSError, ValueError) as exc:
                raise ChannelError(f"{self.path}: the controller did not answer ({exc})") \
                    from exc

    def _line(self) -> dict[str, Any]:
        while True:
            nl = self._buf.find(b"\n")
            if nl >= 0:
                line = bytes(self._buf[:nl])
                del self._buf[:nl + 1]
                out = json.loads(line)
                if not isinstance(out, dict):
                    raise ValueError("a reply that is not an object")
                return out
            data = self.sock.recv(65536)
            if not data:
                raise ValueError("connection closed")
            self._buf += data

    def command(self, name: str, source: str = "ctl") -> dict[str, Any]:
        """Apply a command (see :data:`robocrane.control.modes.COMMANDS`); the reply says
        whether it was applied or why it was refused."""
        return self.request("command", name=name, source=source)

    def status(self, timing: bool = False) -> dict[str, Any]:
        """The controller's status now; with ``timing`` also the cycle's timing over the
        last 10 s (computed here, from the snapshot's shared memory)."""
        reply = self.request("status")
        if not reply.get("ok"):
            raise ChannelError(str(reply.get("error")))
        out = dict(reply["status"])
        if timing:
            from robocrane.apps.channel.host import status_timing

            out["timing"] = status_timing(out, float(out.get("dt_s", 0.001)))
        return out

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> ChannelClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["ChannelClient"]
