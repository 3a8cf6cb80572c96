"""The controller's end of the command channel: a non-blocking Unix-socket server that
the host loop polls between cycles.

:meth:`CommandServer.poll` never waits: it accepts what is pending, reads what has
arrived, hands each complete request line to the handler and queues its reply; a
reply the client does not read is kept up to :data:`MAX_PENDING_BYTES`, then the
client is dropped. Nothing runs on another thread, so the handler (which applies
commands to the controller) runs in the host loop, between two cycles.

The socket file is created with mode 0600 in a private directory
(:mod:`robocrane.apps.channel.rundir`); a socket left by a dead controller is
replaced, a live one is refused.
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
import stat
from collections.abc import Callable
from pathlib import Path
from typing import Any

from robocrane.apps.channel.protocol import MAX_LINE_BYTES, ChannelError, decode_request, encode

MAX_CLIENTS = 16
"""Connections served at once (more are accepted and closed with an error)."""
MAX_PENDING_BYTES = 1 << 20
"""Replies queued for a client that does not read them before it is dropped."""
RECV_BYTES = 65536
MAX_REQUESTS_PER_POLL = 32
"""Requests handled per client per poll (the rest wait for the next poll)."""

Handler = Callable[[dict[str, Any], "Peer"], dict[str, Any]]


class Peer:
    """One connected client."""

    def __init__(self, sock: socket.socket, number: int) -> None:
        self.sock = sock
        self.number = number
        self.inbox = bytearray()
        self.outbox = bytearray()
        self.closing = False
        self.name = f"client-{number}"


class CommandServer:
    """Listens on ``path`` (see the module docstring).

    Args:
        path: the socket file.
        handler: called with each well-formed request and its peer; returns the reply.

    Raises:
        ChannelError: another controller is listening there, or the socket cannot be made.
    """

    def __init__(self, path: str | Path, handler: Handler) -> None:
        self.path = Path(path)
        self.handler = handler
        self.peers: list[Peer] = []
        self._count = 0
        if self.path.exists() or self.path.is_symlink():
            if not stat.S_ISSOCK(os.lstat(self.path).st_mode):
                raise ChannelError(f"{self.path}: exists and is not a socket (give --socket "
                                   "another path)")
            if _listening(self.path):
                raise ChannelError(f"{self.path}: another controller is already listening "
                                   "there (stop it, or give --socket another path)")
            self.path.unlink()
        self.path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o177)
        try:
            sock.bind(str(self.path))
        except OSError as exc:
            sock.close()
            raise ChannelError(f"{self.path}: cannot listen there ({exc})") from exc
        finally:
            os.umask(old)
        os.chmod(self.path, 0o600)
        sock.listen(8)
        sock.setblocking(False)
        self.sock = sock
        self._ino = os.stat(self.path).st_ino

    # -- the host loop's call -------------------------------------------------------------
    def poll(self) -> int:
        """Accept, read, answer and write what is ready now; returns the requests handled."""
        socks: list[Any] = [self.sock, *[p.sock for p in self.peers]]
        writers = [p.sock for p in self.peers if p.outbox]
        try:
            readable, writable, _ = select.select(socks, writers, [], 0.0)
        except (OSError, ValueError):
            self._drop_dead()
            return 0
        handled = 0
        if readable and readable[0] is self.sock:
            self._accept()
        for p in list(self.peers):
            if p.sock in readable:
                handled += self._read(p)
            if p.outbox and (p.sock in writable or handled):
                self._write(p)
            if p.closing and not p.outbox:
                self._close(p)
        return handled

    def _accept(self) -> None:
        for _ in range(4):
            try:
                conn, _addr = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            conn.setblocking(False)
            self._count += 1
            peer = Peer(conn, self._count)
            if len(self.peers) >= MAX_CLIENTS:
                peer.outbox += encode({"ok": False, "error": f"too many clients (at most "
                                                             f"{MAX_CLIENTS})"})
                peer.closing = True
                self._write(peer)
                self._close(peer)
                continue
            self.peers.append(peer)

    def _read(self, p: Peer) -> int:
        try:
            data = p.sock.recv(RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return 0
        except OSError:
            data = b""
        if not data:
            self._close(p)
            return 0
        p.inbox += data
        handled = 0
        while handled < MAX_REQUESTS_PER_POLL:
            nl = p.inbox.find(b"\n")
            if nl < 0:
                if len(p.inbox) > MAX_LINE_BYTES:
                    p.outbox += encode({"ok": False, "error": f"request longer than "
                                                             f"{MAX_LINE_BYTES} bytes"})
                    p.inbox.clear()
                    p.closing = True
                break
            line = bytes(p.inbox[:nl]).strip()
            del p.inbox[:nl + 1]
            if not line:
                continue
            handled += 1
            req, why = decode_request(line)
            if req is None:
                reply: dict[str, Any] = {"ok": False, "error": why}
            else:
                try:
                    reply = self.handler(req, p)
                except Exception as exc:  # a bug in a handler must not end the loop
                    reply = {"ok": False, "error": f"internal error: {type(exc).__name__}: "
                                                   f"{exc}"}
                if "id" in req:
                    reply = {"id": req["id"], **reply}
            p.outbox += encode(reply)
            if len(p.outbox) > MAX_PENDING_BYTES:
                self._close(p)
                break
        return handled

    def _write(self, p: Peer) -> None:
        try:
            n = p.sock.send(p.outbox)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._close(p)
            return
        del p.outbox[:n]

    def _close(self, p: Peer) -> None:
        with contextlib.suppress(OSError):
            p.sock.close()
        if p in self.peers:
            self.peers.remove(p)

    def _drop_dead(self) -> None:
        for p in list(self.peers):
            if p.sock.fileno() < 0:
                self._close(p)

    def close(self) -> None:
        """Close every connection and remove the socket file (if it is still ours)."""
        for p in list(self.peers):
            self._close(p)
        with contextlib.suppress(OSError):
            self.sock.close()
        with contextlib.suppress(OSError):
            if os.stat(self.path).st_ino == self._ino:
                self.path.unlink()


def _listening(path: Path) -> bool:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(0.5)
    try:
        s.connect(str(path))
        return True
    except OSError:
        return False
    finally:
        s.close()


__all__ = ["MAX_CLIENTS", "CommandServer", "Peer"]
