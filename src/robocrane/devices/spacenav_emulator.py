"""An emulated spacenavd: its Unix-socket protocol, served to real clients.

:class:`SpacenavdEmulator` listens on a Unix stream socket as spacenavd does and
speaks its protocol (:mod:`robocrane.devices.spacenav`): it answers a client's
protocol-change word (version 1, or not at all with ``protocol=0``, as an old
daemon), answers version-1 requests with status 0, and sends motion and button
events (eight int32) to every client. Tests and the ``robocrane devices
spacenavd-emulator`` verb drive it: :meth:`~SpacenavdEmulator.motion` (one
event), :meth:`~SpacenavdEmulator.hold` (a deflection repeated at the device's
report rate, as a held cap is), :meth:`~SpacenavdEmulator.button`,
:meth:`~SpacenavdEmulator.send_raw` (garbage), :meth:`~SpacenavdEmulator.stop`
and :meth:`~SpacenavdEmulator.start` (a daemon restart), and
:meth:`~SpacenavdEmulator.drop_clients` (a cut connection).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import select
import socket
import stat
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any, Final

from robocrane.devices.spacenav import (
    DEFAULT_SOCKET,
    PACKET,
    REQ_CHANGE_PROTO,
    REQ_TAG,
    REQ_TAG_MASK,
    UEV_MOTION,
    UEV_PRESS,
    UEV_RELEASE,
    WORD,
)
from robocrane.errors import RobocraneError

__all__ = ["DEFAULT_EMULATOR_SOCKET", "SpacenavdEmulator", "add_arguments", "run"]

DEFAULT_EMULATOR_SOCKET: Final = "@runtime/spnav.sock"
"""Where ``robocrane devices spacenavd-emulator`` listens by default (``hw/sim-spacenav.toml``):
in the private per-user runtime directory (:mod:`robocrane.runtime`), where no other user
of the host can take the name first and feed operator input."""
REPORT_PERIOD_S: Final = 0.008
"""A held cap is reported every 8 ms (a SpaceNavigator's USB report rate)."""


class SpacenavdEmulator:
    """spacenavd on ``path`` (see the module docstring); a context manager.

    Args:
        path: the Unix socket path (its directory is created).
        protocol: 1 (answers the protocol change) or 0 (an old daemon).
    """

    def __init__(self, path: str, protocol: int = 1) -> None:
        if protocol not in (0, 1):
            raise RobocraneError(f"protocol must be 0 or 1, got {protocol}")
        self.path = str(path)
        self.protocol = protocol
        self.clients: list[socket.socket] = []
        self.requests: list[tuple[int, ...]] = []
        self._server: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._pending: dict[socket.socket, bytearray] = {}
        self._held: tuple[int, ...] | None = None
        self._t_held = 0.0
        self.accepted = 0

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> SpacenavdEmulator:
        """Listen (again); returns self."""
        if self._server is not None:
            return self
        os.makedirs(os.path.dirname(self.path) or ".", exist_ok=True)
        try:
            if not stat.S_ISSOCK(os.lstat(self.path).st_mode):
                raise RobocraneError(f"{self.path}: exists and is not a socket (not replaced)")
            os.unlink(self.path)  # a socket left by an earlier run
        except FileNotFoundError:
            pass
        srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        srv.bind(self.path)
        srv.listen(8)
        srv.setblocking(False)
        self._server = srv
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="spacenavd-emulator",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """The daemon exits: clients see the connection close, the socket file goes."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        self.drop_clients()
        if self._server is not None:
            self._server.close()
            self._server = None
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)

    def __enter__(self) -> SpacenavdEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def drop_clients(self) -> None:
        """Close every client connection (the daemon keeps listening)."""
        with self._lock:
            for c in self.clients:
                with contextlib.suppress(OSError):
                    c.close()
            self.clients.clear()
            self._pending.clear()

    def wait_clients(self, n: int = 1, timeout_s: float = 5.0) -> bool:
        """Until ``n`` clients have finished their handshake; False on timeout."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if sum(1 for c in self.clients if c not in self._pending) >= n:
                    return True
            time.sleep(0.005)
        return False

    # ---------------------------------------------------------------- events
    def motion(self, axes: Sequence[int], period_ms: int = 8) -> None:
        """One motion event ``(x, y, z, rx, ry, rz)`` [device units] to every client."""
        v = [int(a) for a in axes]
        if len(v) != 6:
            raise RobocraneError("a motion has 6 axes")
        self._broadcast(PACKET.pack(UEV_MOTION, *v, int(period_ms)))

    def hold(self, axes: Sequence[int] | None) -> None:
        """Hold the cap deflected at ``axes`` (reported every :data:`REPORT_PERIOD_S`);
        None releases it (one all-zero motion, then silence, as a real mouse)."""
        with self._lock:
            self._held = None if axes is None else tuple(int(a) for a in axes)
        if axes is None:
            self.motion([0] * 6)

    def button(self, number: int, pressed: bool) -> None:
        """Press or release device button ``number`` (from 0, as spacenavd numbers them)."""
        self._broadcast(PACKET.pack(UEV_PRESS if pressed else UEV_RELEASE, int(number),
                                    0, 0, 0, 0, 0, 0))

    def send_raw(self, data: bytes) -> None:
        """Bytes as they are to every client (garbage, half packets)."""
        self._broadcast(bytes(data))

    def _broadcast(self, data: bytes) -> None:
        with self._lock:
            for c in list(self.clients):
                if c in self._pending:
                    continue
                try:
                    c.sendall(data)
                except OSError:
                    self._drop(c)

    def _drop(self, c: socket.socket) -> None:
        with contextlib.suppress(OSError):
            c.close()
        if c in self.clients:
            self.clients.remove(c)
        self._pending.pop(c, None)

    # ---------------------------------------------------------------- server thread
    def _serve(self) -> None:
        while not self._stop.is_set():
            srv = self._server
            if srv is None:
                return
            with self._lock:
                socks: list[Any] = [srv, *self.clients]
            try:
                readable, _, _ = select.select(socks, [], [], REPORT_PERIOD_S)
            except (OSError, ValueError):
                readable = []
            for s in readable:
                if s is srv:
                    self._accept(srv)
                else:
                    self._receive(s)
            self._handshake_timeouts()
            with self._lock:
                held = self._held
            now = time.monotonic()
            if held is not None and now - self._t_held >= REPORT_PERIOD_S:
                self._t_held = now
                self.motion(held)

    def _accept(self, srv: socket.socket) -> None:
        try:
            c, _ = srv.accept()
        except OSError:
            return
        c.setblocking(True)
        c.settimeout(0.5)
        with self._lock:
            self.clients.append(c)
            self._pending[c] = bytearray()
            self.accepted += 1
        c.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 16)
        self._t_accept = time.monotonic()

    def _handshake_timeouts(self) -> None:
        """Clients that sent nothing within a while are served as version-0 clients."""
        with self._lock:
            waiting = [c for c, b in self._pending.items() if not b]
        now = time.monotonic()
        if waiting and now - getattr(self, "_t_accept", now) > 0.5:
            with self._lock:
                for c in waiting:
                    self._pending.pop(c, None)

    def _receive(self, c: socket.socket) -> None:
        try:
            data = c.recv(4096)
        except OSError:
            data = b""
        with self._lock:
            if not data:
                self._drop(c)
                return
            if c in self._pending:
                buf = self._pending[c]
                buf += data
                if len(buf) < WORD.size:
                    return
                word = WORD.unpack_from(buf)[0]
                del self._pending[c]
                if word & REQ_TAG_MASK == REQ_TAG and word & 0xFF00 == REQ_CHANGE_PROTO:
                    rest = bytes(buf[WORD.size:])
                    if self.protocol >= 1:
                        with contextlib.suppress(OSError):
                            c.sendall(WORD.pack(REQ_TAG | REQ_CHANGE_PROTO | 1))
                    data = rest
                else:
                    data = bytes(buf)
            if self.protocol >= 1:
                for k in range(len(data) // PACKET.size):
                    words = PACKET.unpack_from(data, k * PACKET.size)
                    self.requests.append(words)
                    if words[0] & REQ_TAG_MASK == REQ_TAG:
                        reply = list(words)
                        reply[7] = 0  # data[6]: the status
                        with contextlib.suppress(OSError):
                            c.sendall(PACKET.pack(*reply))


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The emulator's command-line options."""
    ap.add_argument("--socket", default=DEFAULT_EMULATOR_SOCKET,
                    help=f"Unix socket to listen on (default {DEFAULT_EMULATOR_SOCKET}; the "
                    f"real daemon's is {DEFAULT_SOCKET})")
    ap.add_argument("--demo", action="store_true",
                    help="push the cap to and fro along the device's x axis")
    ap.add_argument("--amplitude", type=int, default=200, help="demo deflection [device units]")
    ap.add_argument("--period", type=float, default=6.0, help="demo period [s]")
    ap.add_argument("--duration", type=float, default=None, metavar="S")
    ap.add_argument("--protocol", type=int, choices=(0, 1), default=1)


def run(args: argparse.Namespace, out: Any = None) -> int:
    """Serve until Ctrl-C (or ``--duration``); prints the socket path first."""
    stream = sys.stdout if out is None else out
    t_end = math.inf if args.duration is None else time.monotonic() + args.duration
    from robocrane import runtime

    try:
        path = runtime.expand(args.socket)
    except runtime.RuntimeDirError as exc:
        raise RobocraneError(f"--socket: {exc}") from None
    emu = SpacenavdEmulator(path, protocol=args.protocol)
    try:
        emu.start()
    except OSError as exc:
        raise RobocraneError(f"--socket {args.socket}: cannot listen there "
                             f"({exc.strerror or exc})") from None
    with emu:
        print(f"spacenavd emulator: {emu.path} (protocol {args.protocol})", file=stream,
              flush=True)
        t0 = time.monotonic()
        try:
            while (now := time.monotonic()) < t_end:
                if args.demo:
                    x = round(args.amplitude * math.sin(2 * math.pi * (now - t0) / args.period))
                    emu.hold([x, 0, 0, 0, 0, 0])
                time.sleep(0.05)
        except KeyboardInterrupt:
            pass
    return 0
