"""3Dconnexion SpaceMouse (and any 6-DOF device spacenavd serves) through spacenavd.

spacenavd, the free user-space driver of today's 6-DOF mice, serves its clients
on a Unix stream socket (default ``/var/run/spnav.sock``, the daemon's ``socket``
setting; libspnav also heeds ``SPNAV_SOCKET``). The protocol, as libspnav
speaks it (its ``proto.h``):

* every packet is eight native-endian ``int32`` (32 bytes);
* an **event** has its type in word 0: 0 motion (words 1..6 = x, y, z, rx, ry,
  rz in device units, word 7 = the period since the last motion event [ms]),
  1 button press and 2 button release (word 1 = the button number from 0),
  3 device (hot-plug), 4 configuration, 5/6 raw axis/button;
* protocol version 1 adds **requests**: a packet whose word 0 is
  ``REQ_TAG | request`` (``REQ_TAG = 0x7faa0000``), answered with a packet of
  the same word 0 and the status in word 6. A client asks for version 1 by
  sending the single word ``REQ_TAG | REQ_CHANGE_PROTO (0x5500) | 1``; a
  version-1 daemon answers with one word whose low byte is the version it
  speaks; an old (version 0) daemon answers nothing and takes the word as a
  sensitivity float, which the client then resets by sending the float 1.0.

:class:`SpacenavDriver` is an :class:`~robocrane.devices.interfaces.OperatorInputDevice`
on that socket: non-blocking, it never raises from :meth:`~SpacenavDriver.read`
(call it every cycle). Motion counts go through the Spaceball's mapping
(:class:`~robocrane.devices.spaceball_input.SpaceballMapper`: full scale, dead
zone, device→crane axis map, scales); buttons are numbered from 1 (device
button 0 is button 1) for the profile's ``[buttons]`` map; the throttle is the
seed's cp on buttons 1/2/3, as on the Spaceball.

Link observability: a resting mouse sends nothing, but a live daemon keeps the
socket open, so a connected, quiet socket is *fresh* input at rest; a deflected
cap is reported continuously (the device's report rate), so a non-zero motion
not refreshed within ``timeout_s`` is stale (a hung daemon must not hold a
motion). A closed socket (daemon stopped or restarted) is stale; the driver
reconnects every :data:`RECONNECT_INTERVAL_S`. A packet that is not spacenavd's
(an event type out of range) closes the connection with a notice and a
reconnect: garbage never reaches the controller.

Device frame: spacenavd reports x right, y up, z toward the user (the same as
the Spaceball's), so :data:`DEFAULT_MAPPING` is the Spaceball's default map:
crane (x, y, z) = device (x, z, −y), the same for rotations.
"""

from __future__ import annotations

import errno
import logging
import math
import os
import socket
import struct
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Final

from robocrane.devices.interfaces import OperatorInput
from robocrane.devices.spaceball_input import (
    ZERO_AXES,
    RateThrottle,
    SpaceballConfig,
    SpaceballMapper,
)

__all__ = [
    "DEFAULT_MAPPING",
    "DEFAULT_SOCKET",
    "PACKET",
    "REQ_CHANGE_PROTO",
    "REQ_TAG",
    "UEV_MOTION",
    "UEV_PRESS",
    "UEV_RELEASE",
    "SpacenavDriver",
    "SpacenavNotice",
    "change_proto_request",
]

log = logging.getLogger(__name__)

DEFAULT_SOCKET: Final = "/var/run/spnav.sock"
PACKET: Final = struct.Struct("=8i")
"""One packet: eight native-endian int32."""
WORD: Final = struct.Struct("=i")
UEV_MOTION, UEV_PRESS, UEV_RELEASE, UEV_DEV, UEV_CFG, UEV_RAWAXIS, UEV_RAWBUTTON = range(7)
MAX_UEV: Final = 7
REQ_TAG: Final = 0x7FAA0000
REQ_TAG_MASK: Final = 0xFFFF0000
REQ_CHANGE_PROTO: Final = 0x5500
PROTOCOL_VERSION: Final = 1

HANDSHAKE_TIMEOUT_S: Final = 0.3
"""How long to wait for a version-1 daemon's answer to the protocol change (libspnav's)."""
RECONNECT_INTERVAL_S: Final = 0.5
"""Pause between attempts to connect to the daemon."""
DEFAULT_FULL_SCALE: Final = 350.0
"""Device units that read full scale: a SpaceNavigator / SpaceMouse reports about ±350."""
NOTICES_KEPT: Final = 64

DEFAULT_MAPPING: Final = SpaceballConfig(full_scale_counts=(DEFAULT_FULL_SCALE,) * 6,
                                         timeout_s=0.5)
"""The default mapping: the Spaceball's axis map and dead zone, SpaceMouse full scale."""


def change_proto_request(version: int = PROTOCOL_VERSION) -> bytes:
    """The word a client sends to ask for protocol ``version``."""
    return WORD.pack(REQ_TAG | REQ_CHANGE_PROTO | version)


@dataclass(frozen=True, slots=True)
class SpacenavNotice:
    """Something the driver wants a person to know.

    Attributes:
        t_s: when [s, driver clock].
        kind: ``connected``, ``connect_failed``, ``lost``, ``garbage``, ``protocol``.
        detail: human-readable text.
    """

    t_s: float
    kind: str
    detail: str


class SpacenavDriver:
    """A 6-DOF mouse through spacenavd's Unix socket (see the module docstring).

    Args:
        socket_path: the daemon's socket (``[operator] socket``).
        config: mapping, timeout and throttle (default :data:`DEFAULT_MAPPING`).
        clock: time source [s] (the controller's clock ``now``).
        reconnect_interval_s: pause between connection attempts [s].

    Attributes:
        protocol: the protocol version the daemon speaks (None before the handshake).
        notices: recent :class:`SpacenavNotice` (newest last).
        packets: packets received (events and responses).
    """

    def __init__(self, socket_path: str = DEFAULT_SOCKET, config: SpaceballConfig | None = None,
                 *, clock: Callable[[], float] = time.monotonic,
                 reconnect_interval_s: float = RECONNECT_INTERVAL_S) -> None:
        self.socket_path = str(socket_path)
        self.config = cfg = config or DEFAULT_MAPPING
        self._clock = clock
        self._mapper = SpaceballMapper(cfg)
        self.throttle = RateThrottle(cfg.rate_step, cfg.rate_max, cfg.rate_initial)
        self.reconnect_interval_s = float(reconnect_interval_s)
        self.notices: deque[SpacenavNotice] = deque(maxlen=NOTICES_KEPT)
        self.protocol: int | None = None
        self.packets = 0
        self._sock: socket.socket | None = None
        self._buf = bytearray()
        self._handshake_until = -math.inf
        self._next_try = -math.inf
        self._counts = [0] * 6
        self._moving = False
        self._t_motion = -math.inf
        self._t_connected = -math.inf
        self._buttons: set[int] = set()
        self._axes = ZERO_AXES
        self._last_problem = ""

    # ---------------------------------------------------------------- public
    @property
    def connected(self) -> bool:
        """The socket to the daemon is open (and the handshake over)."""
        return self._sock is not None and self.protocol is not None

    @property
    def rate(self) -> float:
        """The throttle (the seed's cp) set with buttons 1/2/3."""
        return self.throttle.rate

    def read(self) -> OperatorInput:
        """The latest input; never raises, never blocks."""
        now = float(self._clock())
        try:
            self._poll(now)
        except Exception as exc:  # defensive: the cycle must not see an exception
            self._lose(now, "lost", f"unexpected {type(exc).__name__}: {exc}")
        return self._sample(now)

    poll = read

    def close(self) -> None:
        """Close the connection (idempotent)."""
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
        self._sock = None
        self.protocol = None

    def __enter__(self) -> SpacenavDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def status(self) -> dict[str, object]:
        """For monitors: connection, protocol, packets and the last notice."""
        last = self.notices[-1] if self.notices else None
        return {"socket": self.socket_path, "connected": self.connected,
                "protocol": self.protocol, "packets": self.packets,
                "notice": None if last is None else f"{last.kind}: {last.detail}"}

    # ---------------------------------------------------------------- connection
    def _notice(self, now: float, kind: str, detail: str) -> None:
        self.notices.append(SpacenavNotice(now, kind, detail))
        log.info("spacenavd %s: %s: %s", self.socket_path, kind, detail)

    def _connect(self, now: float) -> None:
        self._next_try = now + self.reconnect_interval_s
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            s.settimeout(0.05)
            s.connect(self.socket_path)
            s.setblocking(False)
            s.send(change_proto_request())
        except OSError as exc:
            s.close()
            problem = f"cannot connect to {self.socket_path} ({exc.strerror or exc}); is " \
                      "spacenavd running? ([operator] socket)"
            if problem != self._last_problem:
                self._notice(now, "connect_failed", problem)
                self._last_problem = problem
            return
        self._sock = s
        self._buf.clear()
        self.protocol = None
        self._handshake_until = now + HANDSHAKE_TIMEOUT_S
        self._last_problem = ""

    def _lose(self, now: float, kind: str, why: str) -> None:
        if self._sock is not None:
            self._notice(now, kind, why)
        self.close()
        self._buf.clear()
        self._rest()
        self._buttons.clear()
        self._next_try = now + self.reconnect_interval_s

    def _rest(self) -> None:
        self._counts = [0] * 6
        self._moving = False
        self._axes = ZERO_AXES

    def _poll(self, now: float) -> None:
        if self._sock is None:
            if now >= self._next_try:
                self._connect(now)
            if self._sock is None:
                return
        s = self._sock
        while True:
            try:
                chunk = s.recv(4096)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno == errno.EINTR:
                    continue
                self._lose(now, "lost", f"socket error ({exc.strerror or exc})")
                return
            if not chunk:
                self._lose(now, "lost", "spacenavd closed the connection (stopped or "
                           "restarted?)")
                return
            self._buf += chunk
        if self.protocol is None:
            if len(self._buf) >= WORD.size:
                word = WORD.unpack_from(self._buf)[0]
                if word & REQ_TAG_MASK == REQ_TAG and word & 0xFF00 == REQ_CHANGE_PROTO:
                    del self._buf[:WORD.size]
                    self.protocol = min(word & 0xFF, PROTOCOL_VERSION)
                else:  # an old daemon: it sends events only; take them as they come
                    self._version0(now)
            elif now >= self._handshake_until:
                self._version0(now)
            if self.protocol is None:
                return
            self._t_connected = now
            self._notice(now, "connected", f"{self.socket_path}, protocol {self.protocol}")
        self._packets(now)

    def _version0(self, now: float) -> None:
        """No answer to the protocol change: an old daemon took it as a sensitivity."""
        self.protocol = 0
        if self._sock is not None:
            try:
                self._sock.send(struct.pack("=f", 1.0))
            except OSError:
                pass

    def _packets(self, now: float) -> None:
        buf = self._buf
        n = len(buf) // PACKET.size
        for k in range(n):
            words = PACKET.unpack_from(buf, k * PACKET.size)
            self.packets += 1
            kind = words[0]
            if kind & REQ_TAG_MASK == REQ_TAG:
                continue  # a response to a request (none sent but the handshake)
            if not 0 <= kind < MAX_UEV:
                self._lose(now, "garbage", f"packet type 0x{kind & 0xFFFFFFFF:08X} is no "
                           f"spacenavd event: is {self.socket_path} spacenavd's socket?")
                return
            if kind == UEV_MOTION:
                self._counts = list(words[1:7])
                self._moving = any(self._counts)
                self._t_motion = now
                self._axes = self._mapper.map(self._counts) if self._moving else ZERO_AXES
            elif kind in (UEV_PRESS, UEV_RELEASE):
                b = int(words[1]) + 1
                if b < 1:
                    continue
                if kind == UEV_PRESS:
                    self._buttons.add(b)
                else:
                    self._buttons.discard(b)
        del buf[:n * PACKET.size]

    # ---------------------------------------------------------------- output
    def _sample(self, now: float) -> OperatorInput:
        if not self.connected:
            return OperatorInput.idle(self._t_motion, stale=True)
        timeout = self.config.timeout_s
        if self._moving and now - self._t_motion > timeout:
            # a deflected cap is reported continuously: a motion held this long is stale
            return OperatorInput.idle(self._t_motion, stale=True)
        pressed = frozenset(self._buttons)
        self.throttle.update(pressed)
        # connected and quiet: at rest, and fresh (the open socket is the evidence)
        return OperatorInput(now, self._axes, pressed, False)


def spacenav_config(mapping: object | None, timeout_s: float) -> SpaceballConfig:
    """:data:`DEFAULT_MAPPING` with a profile's ``[operator]`` mapping fields and timeout."""
    cfg = replace(DEFAULT_MAPPING, timeout_s=timeout_s)
    return apply_mapping(cfg, mapping)


def apply_mapping(cfg: SpaceballConfig, mapping: object | None) -> SpaceballConfig:
    """``cfg`` with the fields a profile's :class:`~robocrane.hwprofile.InputMapping` sets."""
    if mapping is None:
        return cfg
    changes: dict[str, object] = {}
    for src, dst in (("dead_zone", "dead_zone"), ("full_scale", "full_scale_counts"),
                     ("permutation", "permutation"), ("signs", "signs"), ("scales", "scales")):
        v = getattr(mapping, src, None)
        if v is not None:
            changes[dst] = tuple(v)
    return replace(cfg, **changes)  # type: ignore[arg-type]


def socket_exists(path: str) -> bool:
    """Whether ``path`` is a Unix socket (for messages)."""
    try:
        import stat

        return stat.S_ISSOCK(os.stat(path).st_mode)
    except OSError:
        return False
