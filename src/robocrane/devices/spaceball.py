"""Spaceball 2003 / 3003 / 4000 FLX: pyserial driver and operator-input mapping.

The driver follows ``shared/spaceball/PROTOCOL.md`` §7: open 9600 8N1 without OS
flow control, DTR and RTS high; use the power-up banner or send ``\\r@RESET\\r``;
identify the model with ``hm`` (and the 4000's ``"`` descriptor); configure
(2003/3003: ``CB P@r@r NT FT? FR? MSSV``, 4000: ``YS M``); ask for the keys
(``k``); then stream. Any ``@1`` line restarts that sequence. It never blocks
and never raises from :meth:`SpaceballDriver.poll`: call it every control cycle.

Link observability: a resting ball sends nothing (a movement ends with one
all-zero ``D`` and then silence, §5.1), so silence is not a lost link. While the
line is idle the driver sends an echo request ``%`` (answered ``%`` by every
model, §6.1/§5.9) every ``timeout_s / 3``; the input is stale only when *no byte
at all* arrived for ``timeout_s``.

Output: :class:`robocrane.devices.interfaces.OperatorInput` (re-exported here);
``t_s`` is the time of the last byte received, buttons are numbered as in
:func:`~robocrane.devices.spaceball_protocol.buttons_from_keys` (2003: 1–8 keypad,
9 pick; 3003: 1 left, 2 right, 8 rezero; 4000 FLX: 1–12), and the throttle (the
seed's cp) is :attr:`SpaceballDriver.rate`.

Axes: raw counts → divided by ``full_scale_counts`` → dead zone with rescaling
(per device axis) → device→crane 6×6 map (permutation + signs, or a matrix) →
per-axis scale → saturated to [-1, 1]. Order (vx, vy, vz, wx, wy, wz). That
mapping (:class:`SpaceballConfig`, :class:`SpaceballMapper`,
:class:`RateThrottle`) lives in :mod:`robocrane.devices.spaceball_input` and is
re-exported here.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

import serial

from robocrane.devices.interfaces import OperatorInput
from robocrane.devices.spaceball_input import (
    MODELS,
    ZERO_AXES,
    RateThrottle,
    SpaceballConfig,
    SpaceballMapper,
)
from robocrane.devices.spaceball_protocol import (
    FIRMWARE_FAMILY,
    ErrorEvent,
    Event,
    FlowEvent,
    KeysEvent,
    MotionEvent,
    ReplyEvent,
    SpaceballError,
    SpaceballParser,
    TextEvent,
    UnknownEvent,
    buttons_from_keys,
    family_of,
    firmware_version,
    model_from_hm_reply,
    parse_descriptor_line2,
    reset_kind,
)

__all__ = [
    "MODELS",
    "ZERO_AXES",
    "DriverNotice",
    "DriverTimings",
    "ErrorEvent",
    "Event",
    "FlowEvent",
    "KeysEvent",
    "MotionEvent",
    "OperatorInput",
    "RateThrottle",
    "ReplyEvent",
    "SpaceballConfig",
    "SpaceballDriver",
    "SpaceballError",
    "SpaceballMapper",
    "SpaceballParser",
    "TextEvent",
    "UnknownEvent",
    "buttons_from_keys",
    "open_serial",
]

log = logging.getLogger(__name__)

# Named timeouts and periods [s] (PROTOCOL.md §2.2, §4, §6.4, §7).
OPEN_SETTLE_S: Final = 1.0
"""Quiet time after opening before the first command (spacenavd sleeps 1 s)."""
BANNER_WAIT_S: Final = 2.5
"""How long after opening to wait for an unprompted power-up banner."""
RESET_WAIT_S: Final = 3.0
"""How long to wait for ``@1`` after sending ``\\r@RESET\\r``."""
LINE_WAIT_S: Final = 1.0
"""Wait for ``@2`` after ``@1``, and for each reply packet during initialisation."""
MAX_SKIPPED_PACKETS: Final = 8
"""Unrelated packets tolerated while waiting for one reply (inputattach)."""
XOFF_GUARD_S: Final = 1.5
"""A received XOFF holds our output at most this long (the 4000's deadlock guard)."""
RECONNECT_INTERVAL_S: Final = 0.5
"""Pause between attempts to (re)open the port."""
SILENCE_REINIT_S: Final = 3.0
"""With keep-alives unanswered this long the ball is re-initialised from a reset."""
CONFIGURED_MAX_PERIOD_S: Final = 0.05
"""D-packet max period set by ``P@r@r`` on a 2003/3003."""
DEFAULT_MAX_PERIOD_S: Final = 1.5
"""Firmware default D-packet max period (used for the 4000, which has no ``P``)."""
MOTION_HOLD_MARGIN_S: Final = 0.2
"""A non-zero motion not refreshed within max period + this is treated as rest."""
WRITE_TIMEOUT_S: Final = 0.005
"""pyserial write timeout; a full output buffer drops the queued command bytes."""
TX_QUEUE_LIMIT: Final = 256
NOTICES_KEPT: Final = 64

_CONFIG_2003: Final = (
    (b"CB", b"C"),
    (b"P@r@r", b"P"),
    (b"NT", b"N"),
    (b"FT?", b"F"),
    (b"FR?", b"F"),
    (b"MSSV", b"M"),
)
_CONFIG_4000: Final = ((b"YS", b"Y"), (b"M", b"M"))
_KEY_QUERY: Final = (b"k", b"K.")
KEEPALIVE_COMMAND: Final = b"%\r"


# --------------------------------------------------------------------------- driver


@dataclass(frozen=True)
class DriverTimings:
    """The driver's timeouts [s]; defaults are the named module constants."""

    open_settle_s: float = OPEN_SETTLE_S
    banner_wait_s: float = BANNER_WAIT_S
    reset_wait_s: float = RESET_WAIT_S
    line_wait_s: float = LINE_WAIT_S
    reconnect_interval_s: float = RECONNECT_INTERVAL_S
    silence_reinit_s: float = SILENCE_REINIT_S
    xoff_guard_s: float = XOFF_GUARD_S


@dataclass(frozen=True, slots=True)
class DriverNotice:
    """Something the driver wants a person to know.

    Attributes:
        t_s: when [s, driver clock].
        kind: ``connected``, ``open_failed``, ``lost``, ``reset``, ``initialised``,
            ``no_answer``, ``rejected``, ``no_reply``, ``stale``, ``motion_timeout``,
            ``write_blocked``.
        detail: human-readable text.
    """

    t_s: float
    kind: str
    detail: str


def open_serial(port: str, baudrate: int = 9600) -> serial.SerialBase:
    """Open ``port`` (path or pyserial URL) as PROTOCOL.md §2.2 recommends.

    8N1, no OS flow control (XON/XOFF reach the parser), DTR and RTS high,
    non-blocking reads and a :data:`WRITE_TIMEOUT_S` write timeout.
    """
    ser = serial.serial_for_url(
        port,
        do_not_open=True,
        baudrate=baudrate,
        bytesize=serial.EIGHTBITS,
        parity=serial.PARITY_NONE,
        stopbits=serial.STOPBITS_ONE,
        xonxoff=False,
        rtscts=False,
        dsrdtr=False,
        timeout=0,
        write_timeout=WRITE_TIMEOUT_S,
    )
    ser.dtr = True  # applied by open(); raising them after open fails on a pty
    ser.rts = True
    ser.open()
    return ser


@dataclass
class _Link:
    """Per-connection state, rebuilt on every (re)open."""

    parser: SpaceballParser = field(default_factory=SpaceballParser)
    opened_s: float = 0.0
    bytes_rx: int = 0


class SpaceballDriver:
    """Non-blocking Spaceball driver: call :meth:`poll` every cycle.

    Args:
        port: device path or pyserial URL (``/dev/ttyS0``, ``/tmp/x/spaceball``,
            ``loop://``); the path is re-opened after a loss.
        config: mapping and timeout settings.
        timings: init/reconnect timeouts (tests shorten them).
        clock: monotonic time source [s] used when :meth:`poll` gets no time.
        event_sink: optional callable receiving every parsed protocol event (its
            exceptions are logged, never raised from :meth:`poll`).
        serial_factory: opens ``port``; defaults to :func:`open_serial` at ``baudrate``.
        baudrate: line speed [bit/s]; every Spaceball speaks 9600 (§2.1).

    Attributes:
        state: ``disconnected``, ``banner``, ``reset``, ``firmware``, ``hm``,
            ``descriptor``, ``config`` or ``running``.
        model: detected model (``"2003B"``, ``"3003C"``, ``"4000FLX"``…) or None.
        firmware: firmware number from ``@2`` (``"2.42"``) or None.
        handedness: ``"left"``/``"right"`` for a 4000 FLX, else None.
        notices: recent :class:`DriverNotice` (losses, resets, …).
        link_losses: how many times an open port failed.
        resets: ``@1`` lines seen.
    """

    def __init__(
        self,
        port: str,
        config: SpaceballConfig | None = None,
        *,
        timings: DriverTimings | None = None,
        clock: Callable[[], float] = time.monotonic,
        event_sink: Callable[[Event], None] | None = None,
        serial_factory: Callable[[str], serial.SerialBase] | None = None,
        baudrate: int = 9600,
    ) -> None:
        self.port = port
        self.config = config or SpaceballConfig()
        self.timings = timings or DriverTimings()
        self._clock = clock
        self._sink = event_sink
        self._factory = serial_factory or (lambda p: open_serial(p, baudrate))
        self._mapper = SpaceballMapper(self.config)
        self.throttle = RateThrottle(
            self.config.rate_step, self.config.rate_max, self.config.rate_initial
        )
        self.notices: deque[DriverNotice] = deque(maxlen=NOTICES_KEPT)
        self.link_losses = 0
        self.resets = 0
        self.state = "disconnected"
        self.model: str | None = None
        self.firmware: str | None = None
        self.handedness: str | None = None
        self._ser: serial.SerialBase | None = None
        self._link = _Link()
        self._next_open_s = -math.inf
        self._last_open_error = ""
        self._tx = bytearray()
        self._xoff_until = -math.inf
        self._deadline = math.inf
        self._skipped = 0
        self._queue: deque[tuple[bytes, bytes]] = deque()
        self._expect = b""
        self._last_rx_s = -math.inf
        self._last_keepalive_s = -math.inf
        self._was_stale = True
        self._counts = (0, 0, 0, 0, 0, 0)
        self._axes = ZERO_AXES
        self._last_motion_s = -math.inf
        self._buttons: frozenset[int] = frozenset()
        self._rebase_keys = True
        self._sample_key: tuple[float, bool] = (math.nan, True)
        self._dirty = True
        self._sample_out = OperatorInput.idle(-math.inf)

    # ---------------------------------------------------------------- public

    @property
    def connected(self) -> bool:
        """True while the port is open."""
        return self._ser is not None

    @property
    def family(self) -> str | None:
        """Protocol family in use: the config override, else detected, else guessed."""
        if self.config.model:
            return self.config.model
        if self._link.parser.sb4000:
            return "4000FLX"
        return family_of(self.model) or FIRMWARE_FAMILY.get(self.firmware or "")

    @property
    def rate(self) -> float:
        """Current throttle value [rate units]."""
        return self.throttle.rate

    def poll(self, now_s: float | None = None) -> OperatorInput:
        """Read what is available, advance the protocol, and sample the input.

        Args:
            now_s: current time [s] on the driver's clock; None reads the clock.

        Returns:
            The operator input at ``now_s``. Never raises for I/O problems.
        """
        now = self._clock() if now_s is None else float(now_s)
        if self._ser is None:
            if now >= self._next_open_s:
                self._open(now)
        else:
            try:
                data = self._ser.read(4096)
            except (serial.SerialException, OSError) as exc:
                self._lose(now, f"read failed: {exc}")
                data = b""
            if data:
                self._last_rx_s = now
                self._link.bytes_rx += len(data)
                for ev in self._link.parser.feed(data):
                    self._on_event(ev, now)
            if self._ser is not None:
                self._step(now)
                self._flush(now)
        return self._sample(now)

    def read(self) -> OperatorInput:
        """:class:`~robocrane.devices.interfaces.OperatorInputDevice`: poll at the clock's now."""
        return self.poll()

    def close(self) -> None:
        """Close the port; a later :meth:`poll` opens it again."""
        if self._ser is not None:
            try:
                self._ser.close()
            except (serial.SerialException, OSError):
                pass
        self._ser = None
        self.state = "disconnected"

    def __enter__(self) -> SpaceballDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- connection

    def _notice(self, now: float, kind: str, detail: str) -> None:
        self.notices.append(DriverNotice(now, kind, detail))
        log.info("spaceball %s: %s", kind, detail)

    def _open(self, now: float) -> None:
        self._next_open_s = now + self.timings.reconnect_interval_s
        try:
            self._ser = self._factory(self.port)
        except (serial.SerialException, OSError, ValueError) as exc:
            if str(exc) != self._last_open_error:
                self._last_open_error = str(exc)
                self._notice(now, "open_failed", f"{self.port}: {exc}")
            return
        self._last_open_error = ""
        self._link = _Link(opened_s=now)
        self.model = self.firmware = self.handedness = None  # maybe another ball now
        self._tx.clear()
        self._xoff_until = -math.inf
        self._last_rx_s = now  # grace: the ball has a chance to talk
        self._rest(now)
        self._enter(now, "banner", self.timings.banner_wait_s)
        self._notice(now, "connected", self.port)

    def _lose(self, now: float, why: str) -> None:
        self.link_losses += 1
        self.notices.append(DriverNotice(now, "lost", why))
        log.warning("spaceball link lost on %s: %s", self.port, why)
        self.close()
        self._next_open_s = now + self.timings.reconnect_interval_s
        self._rest(now)

    def _send(self, command: bytes) -> None:
        if len(self._tx) + len(command) <= TX_QUEUE_LIMIT:
            self._tx += command

    def _flush(self, now: float) -> None:
        if not self._tx or now < self._xoff_until or self._ser is None:
            return
        try:
            n = self._ser.write(bytes(self._tx))
            del self._tx[: n or 0]
        except serial.SerialTimeoutException:
            self._tx.clear()
            self._notice(now, "write_blocked", "output buffer full; command bytes dropped")
        except (serial.SerialException, OSError) as exc:
            self._lose(now, f"write failed: {exc}")

    # ---------------------------------------------------------------- protocol

    def _enter(self, now: float, state: str, wait_s: float) -> None:
        self.state = state
        self._deadline = now + wait_s
        self._skipped = 0

    def _rest(self, now: float) -> None:
        self._dirty = True
        self._counts = (0, 0, 0, 0, 0, 0)
        self._axes = ZERO_AXES
        self._buttons = frozenset()
        self._rebase_keys = True

    def _on_event(self, ev: Event, now: float) -> None:
        if self._sink is not None:
            try:
                self._sink(ev)
            except Exception:  # the control cycle must not die for a logging hook
                log.exception("spaceball event_sink failed on %r", ev)
        if isinstance(ev, FlowEvent):
            self._xoff_until = -math.inf if ev.xon else now + self.timings.xoff_guard_s
            return
        if isinstance(ev, MotionEvent):
            counts = ev.counts
            if counts != self._counts:
                self._counts = counts
                self._axes = self._mapper.map(counts) if any(counts) else ZERO_AXES
                self._dirty = True
            self._last_motion_s = now
            return
        if isinstance(ev, KeysEvent):
            self._buttons = buttons_from_keys(ev, self.family)
            self._dirty = True
            if ev.source == ".":
                self.handedness = ev.handedness
            if self._rebase_keys:
                self._rebase_keys = False
                self.throttle.rebase(self._buttons)
            else:
                self.throttle.update(self._buttons)
        if isinstance(ev, TextEvent) and ev.header == "@":
            kind = reset_kind(ev.text)
            if kind is not None:
                self.resets += 1
                self._notice(now, "reset", f"ball reset ({kind}); re-initialising")
                self._tx.clear()  # anything still queued was meant for the ball before it reset
                self._rest(now)
                self._enter(now, "firmware", self.timings.line_wait_s)
                return
            fw = firmware_version(ev.text)
            if fw:
                self.firmware = fw
            if self.state in ("banner", "reset", "firmware"):
                self._identify(now)
            return
        self._reply(ev, now)

    def _reply(self, ev: Event, now: float) -> None:
        """Advance the initialisation sequence with a reply-like event."""
        state = self.state
        if state == "hm" and isinstance(ev, TextEvent) and ev.header == "H":
            self.model = model_from_hm_reply(ev.text) or self.model
            if family_of(self.model) == "4000FLX":
                self._send(b'"\r')
                self._enter(now, "descriptor", self.timings.line_wait_s)
            else:
                self._configure(now)
        elif state == "descriptor" and isinstance(ev, TextEvent) and ev.header == '"':
            self._deadline = now + self.timings.line_wait_s
            if ev.text.startswith('"1') and "Spaceball 4000 FLX" in ev.text:
                self.model = "4000FLX"
            elif ev.text.startswith('"2'):
                self.handedness = parse_descriptor_line2(ev.text)[1] or self.handedness
            elif ev.text.startswith('"4'):
                self._configure(now)
        elif state == "config":
            accepted = (isinstance(ev, ReplyEvent) and ev.header.encode() in self._expect) or (
                isinstance(ev, KeysEvent) and ev.source.encode() in self._expect
            )
            if accepted:
                self._next_command(now)
            elif ev.type == "error" or (isinstance(ev, ReplyEvent) and ev.header == "?"):
                self._notice(now, "rejected", f"ball rejected a command: {ev.as_dict()}")
                self._next_command(now)
            elif ev.type in ("text", "reply", "unknown"):
                self._skip(now)
        elif state in ("hm", "descriptor") and ev.type in ("text", "reply", "error", "unknown"):
            self._skip(now)

    def _skip(self, now: float) -> None:
        self._skipped += 1
        self._deadline = now + self.timings.line_wait_s
        if self._skipped > MAX_SKIPPED_PACKETS:
            self._timeout(now)

    def _identify(self, now: float) -> None:
        if self.config.model:
            self._configure(now)
            return
        self._send(b"hm\r")
        self._enter(now, "hm", self.timings.line_wait_s)

    def _configure(self, now: float) -> None:
        family = self.family
        commands = _CONFIG_4000 if family == "4000FLX" else _CONFIG_2003
        self._queue = deque((*commands, _KEY_QUERY))
        self._rebase_keys = True
        self._next_command(now)

    def _next_command(self, now: float) -> None:
        if not self._queue:
            self._enter(now, "running", math.inf)
            self._notice(now, "initialised", f"model {self.model or '?'} ({self.family or '?'})")
            return
        command, self._expect = self._queue.popleft()
        self._send(command + b"\r")
        self._enter(now, "config", self.timings.line_wait_s)

    def _timeout(self, now: float) -> None:
        state = self.state
        if state == "banner":
            self._send(b"\r@RESET\r")
            self._enter(now, "reset", self.timings.reset_wait_s)
        elif state == "reset":
            if self._link.bytes_rx == 0:
                self._notice(now, "no_answer", f"nothing received on {self.port}; resetting again")
                self._send(b"\r@RESET\r")
                self._enter(now, "reset", self.timings.reset_wait_s)
            else:
                self._identify(now)
        elif state in ("firmware",):
            self._identify(now)
        elif state in ("hm", "descriptor"):
            self._configure(now)
        elif state == "config":
            self._notice(now, "no_reply", f"no reply to {self._expect!r} command; continuing")
            self._next_command(now)

    def _step(self, now: float) -> None:
        if self.state == "banner" and now < self._link.opened_s + self.timings.open_settle_s:
            return
        if now >= self._deadline:
            self._timeout(now)
        if self.state != "running":
            return
        idle = now - self._last_rx_s
        if idle > self.timings.silence_reinit_s:
            self._notice(now, "no_answer", f"silent for {idle:.1f} s; resetting the ball")
            self._rest(now)
            self._send(b"\r@RESET\r")
            self._enter(now, "reset", self.timings.reset_wait_s)
            return
        keepalive_s = self.config.timeout_s / 3.0
        if idle >= keepalive_s and now - self._last_keepalive_s >= keepalive_s:
            self._last_keepalive_s = now
            self._send(KEEPALIVE_COMMAND)
        if self._axes is not ZERO_AXES:
            is4000 = self.family == "4000FLX"
            max_period = DEFAULT_MAX_PERIOD_S if is4000 else CONFIGURED_MAX_PERIOD_S
            if now - self._last_motion_s > max_period + MOTION_HOLD_MARGIN_S:
                self._counts = (0, 0, 0, 0, 0, 0)
                self._axes = ZERO_AXES
                self._dirty = True
                self._notice(now, "motion_timeout", "motion stream stopped; ball taken at rest")

    def _sample(self, now: float) -> OperatorInput:
        stale = self.state != "running" or now - self._last_rx_s > self.config.timeout_s
        if stale and not self._was_stale and self._ser is not None:
            self._notice(now, "stale", f"no byte for {self.config.timeout_s} s")
        self._was_stale = stale
        t_s = self._last_rx_s
        key = (t_s, stale)
        if self._dirty or key != self._sample_key:  # at rest: no allocation per cycle
            self._dirty = False
            self._sample_key = key
            if stale:
                self._sample_out = OperatorInput.idle(t_s, stale=True)
            else:
                self._sample_out = OperatorInput(t_s, self._axes, self._buttons, False)
        return self._sample_out

    def status(self) -> dict[str, Any]:
        """A JSON-ready summary: state, model, firmware, counters."""
        return {
            "port": self.port,
            "state": self.state,
            "model": self.model,
            "family": self.family,
            "firmware": self.firmware,
            "handedness": self.handedness,
            "link_losses": self.link_losses,
            "resets": self.resets,
            "rate": self.throttle.rate,
        }
