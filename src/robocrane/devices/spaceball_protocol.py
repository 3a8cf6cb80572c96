"""Spaceball 2003 / 3003 / 4000 FLX serial protocol: receive parser, events, identification.

This module is the ball→host half of ``shared/spaceball/PROTOCOL.md``: the
canonical receive algorithm of §3.4, the dispatch table of §3.5 and the
identification rules of §4.4. It does no I/O; :mod:`robocrane.devices.spaceball`
drives it from a serial port.

Wire format in one paragraph: every packet is a printable header byte, zero or
more data bytes and CR (0x0D). Data bytes 0x0D, 0x11, 0x13 and 0x5E are sent as
``^M``, ``^Q``, ``^S`` and ``^^``; a raw 0x11/0x13 is XON/XOFF flow control; a raw
CR always ends a packet. Numbers are 16-bit big-endian; the D packet period is
in units of 1/16 ms.

Events are small frozen objects whose :meth:`as_dict` is the form used by
``vectors.json`` (``expected_events``). Diagnostics (dropped, ignored, bad
escapes) are never events; they go to :attr:`SpaceballParser.diagnostics`.
"""

from __future__ import annotations

import re
import struct
from collections import deque
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, ClassVar, Final, Literal, TypeAlias

from robocrane.errors import RobocraneError

CR: Final = 0x0D
LF: Final = 0x0A
XON: Final = 0x11
XOFF: Final = 0x13
CARET: Final = 0x5E
MAX_PACKET_BYTES: Final = 128
"""Largest decoded packet (header included, CR excluded) kept, as the kernel's limit."""
DIAGNOSTICS_KEPT: Final = 256
"""How many diagnostics :class:`SpaceballParser` keeps (oldest are discarded)."""

D_LENGTH: Final = 15
KEYS_LENGTH: Final = 3
TEXT_HEADERS: Final = frozenset(b'@H"')
REPLY_HEADERS: Final = frozenset(b"CFMNPZSY-AaB%?")
"""Command replies/echoes (§3.5) plus ``?`` (bad command, §5.5), reported as replies."""

Family: TypeAlias = Literal["2003", "3003", "4000FLX"]


class SpaceballError(RobocraneError):
    """A Spaceball driver or emulator was used wrongly (bad model, bad button, ...)."""


# Byte classes for the receive loop (one table look-up per byte).
_NORMAL, _END, _FLOW, _ESCAPE, _SKIP = 0, 1, 2, 3, 4
_CLASS = bytearray(256)
_CLASS[CR] = _END
_CLASS[XON] = _FLOW
_CLASS[XOFF] = _FLOW
_CLASS[CARET] = _ESCAPE
_CLASS[LF] = _SKIP
_CLASS[0x00] = _SKIP
_CLASS_TABLE: Final = bytes(_CLASS)
_ESCAPED_LETTERS: Final = frozenset(b"MQS")
_D_STRUCT: Final = struct.Struct(">H6h")


@dataclass(frozen=True, slots=True)
class MotionEvent:
    """A ``D`` packet: ball displacement (§5.1).

    Attributes:
        period_raw: time since the previous D packet [1/16 ms].
        translation: (Tx, Ty, Tz) force counts in the device frame (signed 16 bit).
        rotation: (Rx, Ry, Rz) torque counts in the device frame (signed 16 bit).
    """

    period_raw: int
    translation: tuple[int, int, int]
    rotation: tuple[int, int, int]
    type: ClassVar[str] = "motion"

    @property
    def period_s(self) -> float:
        """Time since the previous D packet [s]."""
        return self.period_raw / 16000.0

    @property
    def counts(self) -> tuple[int, int, int, int, int, int]:
        """(Tx, Ty, Tz, Rx, Ry, Rz) [counts]."""
        return (*self.translation, *self.rotation)

    def as_dict(self) -> dict[str, Any]:
        """The ``vectors.json`` form (``period_ms`` in milliseconds)."""
        return {
            "type": "motion",
            "period_raw": self.period_raw,
            "period_ms": self.period_raw / 16,
            "translation": list(self.translation),
            "rotation": list(self.rotation),
        }


_K_BITS: Final = (  # (name, byte index, mask), in the vectors' ``pressed_order``
    *((str(i + 1), 1, 1 << i) for i in range(4)),
    *((str(i + 5), 0, 1 << i) for i in range(4)),
    ("left3003", 1, 0x10),
    ("pick", 0, 0x10),
    ("rezero3003", 0, 0x20),
    ("right3003", 1, 0x20),
)
_DOT_BITS: Final = (
    *((str(i + 1), 1, 1 << i) for i in range(6)),
    ("7", 1, 0x80),
    *((str(i + 8), 0, 1 << i) for i in range(5)),
)


@lru_cache(maxsize=512)
def _pressed(source: str, b0: int, b1: int) -> tuple[str, ...]:
    table = _K_BITS if source == "K" else _DOT_BITS
    data = (b0, b1)
    return tuple(name for name, index, mask in table if data[index] & mask)


@dataclass(frozen=True, slots=True)
class KeysEvent:
    """A ``K`` (8-button layout, §5.2) or ``.`` (4000 FLX, §5.3) packet.

    Attributes:
        source: ``"K"`` or ``"."``.
        raw: the two decoded data bytes.
        pressed: bit names set, in the vectors' order (numbers ascending, then
            ``left3003``, ``pick``, ``rezero3003``, ``right3003``). Names follow the
            bit positions only; which physical button a bit is depends on the model
            (see :func:`robocrane.devices.spaceball.buttons_from_keys`).
        handedness: ``"right"``/``"left"`` for ``.`` packets, else ``None``.
    """

    source: str
    raw: bytes
    pressed: tuple[str, ...]
    handedness: str | None = None
    type: ClassVar[str] = "keys"

    def as_dict(self) -> dict[str, Any]:
        """The ``vectors.json`` form."""
        out: dict[str, Any] = {
            "type": "keys",
            "source": self.source,
            "raw": self.raw.hex(),
            "pressed": list(self.pressed),
        }
        if self.source == ".":
            out["handedness"] = self.handedness
        return out


_E_FLAGS: Final = (  # (name, byte index, mask), ascending error number
    ("E1_eclipse_register_error", 1, 0x01),
    ("E2_eeprom_checksum_incorrect", 1, 0x02),
    ("E3_eclipse_timed_out", 1, 0x04),
    ("E4_transmit_timeout", 1, 0x08),
    ("E5_receive_queue_overflow", 1, 0x10),
    ("E6_receive_error", 1, 0x20),
    ("E8_packet_too_long", 0, 0x01),
    ("E9_packet_ignored", 0, 0x02),
    ("E10_command_unrecognized", 0, 0x04),
)


@dataclass(frozen=True, slots=True)
class ErrorEvent:
    """An ``E`` packet: device error (§5.4).

    Attributes:
        raw: the decoded payload after the header.
    """

    raw: bytes
    type: ClassVar[str] = "error"

    @property
    def text(self) -> str:
        """The payload as text (2003 letter codes; one char per byte)."""
        return self.raw.decode("latin-1")

    @property
    def sb4000_flags(self) -> tuple[str, ...]:
        """The 4000 FLX bit-field reading; empty unless the payload is two bytes."""
        if len(self.raw) != 2:
            return ()
        return tuple(name for name, i, mask in _E_FLAGS if self.raw[i] & mask)

    def as_dict(self) -> dict[str, Any]:
        """The ``vectors.json`` form."""
        return {
            "type": "error",
            "raw": self.raw.hex(),
            "text": self.text,
            "sb4000_flags": list(self.sb4000_flags),
        }


@dataclass(frozen=True, slots=True)
class TextEvent:
    """A text line: ``@`` reset/power-up, ``H`` help/version/model, ``"`` descriptor.

    Attributes:
        header: ``"@"``, ``"H"`` or ``'"'``.
        text: the whole decoded packet, header included (one char per byte).
    """

    header: str
    text: str
    type: ClassVar[str] = "text"

    def as_dict(self) -> dict[str, Any]:
        """The ``vectors.json`` form."""
        return {"type": "text", "header": self.header, "text": self.text}


@dataclass(frozen=True, slots=True)
class ReplyEvent:
    """A command reply or echo (``C F M N P Z S Y - A a B %``) or a bad-command ``?``.

    Attributes:
        header: the header character.
        raw: the decoded payload after the header.
    """

    header: str
    raw: bytes
    type: ClassVar[str] = "reply"

    def as_dict(self) -> dict[str, Any]:
        """The ``vectors.json`` form."""
        return {"type": "reply", "header": self.header, "raw": self.raw.hex()}


@dataclass(frozen=True, slots=True)
class UnknownEvent:
    """A packet whose header is not in the dispatch table; no state changes.

    Attributes:
        raw: the whole decoded packet, header included.
    """

    raw: bytes
    type: ClassVar[str] = "unknown"

    def as_dict(self) -> dict[str, Any]:
        """The ``vectors.json`` form."""
        return {"type": "unknown", "raw": self.raw.hex()}


@dataclass(frozen=True, slots=True)
class FlowEvent:
    """A raw XON (0x11) or XOFF (0x13) byte from the ball.

    Attributes:
        xon: True for XON (resume), False for XOFF (stop sending).
    """

    xon: bool

    @property
    def type(self) -> str:
        """``"xon"`` or ``"xoff"``."""
        return "xon" if self.xon else "xoff"

    def as_dict(self) -> dict[str, Any]:
        """The ``vectors.json`` form."""
        return {"type": self.type}


XON_EVENT: Final = FlowEvent(True)
XOFF_EVENT: Final = FlowEvent(False)

Event: TypeAlias = (
    MotionEvent | KeysEvent | ErrorEvent | TextEvent | ReplyEvent | UnknownEvent | FlowEvent
)


class SpaceballParser:
    """Incremental parser for the ball→host byte stream (PROTOCOL.md §3.4/§3.5).

    State persists across :meth:`feed` calls (a packet or an escape may be split
    over reads). The parser never raises on bytes-like input and keeps no
    per-byte objects: bytes go into one preallocated buffer.

    Attributes:
        sb4000: True once a valid ``.`` packet was seen (the ball is a 4000 FLX);
            from then on ``K`` packets are ignored.
        diagnostics: the last :data:`DIAGNOSTICS_KEPT` diagnostics as dicts with a
            ``type`` of ``dropped``, ``ignored`` or ``bad_escape``.
        diagnostic_count: diagnostics ever reported (including discarded ones).
    """

    __slots__ = ("_buf", "_escape", "_n", "_overflow", "diagnostic_count", "diagnostics", "sb4000")

    def __init__(self) -> None:
        self._buf = bytearray(MAX_PACKET_BYTES)
        self._n = 0
        self._escape = False
        self._overflow = False
        self.sb4000 = False
        self.diagnostics: deque[dict[str, Any]] = deque(maxlen=DIAGNOSTICS_KEPT)
        self.diagnostic_count = 0

    def reset(self) -> None:
        """Forget any partial packet and the 4000 flag (use for a new connection)."""
        self._n = 0
        self._escape = False
        self._overflow = False
        self.sb4000 = False

    def feed(self, data: bytes | bytearray | memoryview) -> list[Event]:
        """Consume received bytes.

        Args:
            data: the bytes of one read, in order.

        Returns:
            The events completed by these bytes, in stream order (XON/XOFF are
            reported where they occur, even inside a packet).
        """
        events: list[Event] = []
        buf = self._buf
        n = self._n
        escape = self._escape
        overflow = self._overflow
        cls = _CLASS_TABLE
        for b in data:
            c = cls[b]
            if c:
                if c == _END:  # CR ends the packet whatever the escape state
                    if escape:
                        escape = False
                        self._diag({"type": "bad_escape", "byte": "0d", "reason": "cut by CR"})
                    self._end(events, n, overflow)
                    n = 0
                    overflow = False
                    continue
                if c == _FLOW:  # reported, not stored; a pending escape stays pending
                    events.append(XON_EVENT if b == XON else XOFF_EVENT)
                    continue
                if escape:
                    pass  # '^' followed by '^', LF or NUL: handled as an escape below
                elif c == _ESCAPE:
                    escape = True
                    continue
                elif n == 0:  # LF / NUL before a packet has started
                    continue
            if escape:
                escape = False
                if b in _ESCAPED_LETTERS:
                    b &= 0x1F
                elif b != CARET:
                    self._diag({"type": "bad_escape", "byte": f"{b:02x}"})
            if n < MAX_PACKET_BYTES:
                buf[n] = b
                n += 1
            else:
                overflow = True
        self._n = n
        self._escape = escape
        self._overflow = overflow
        return events

    def _diag(self, item: dict[str, Any]) -> None:
        self.diagnostics.append(item)
        self.diagnostic_count += 1

    def _end(self, events: list[Event], n: int, overflow: bool) -> None:
        """Dispatch the finished packet ``buf[:n]`` (§3.5)."""
        buf = self._buf
        if overflow:
            self._diag({"type": "dropped", "reason": "overlong", "header": f"{buf[0]:02x}"})
            return
        if n == 0:
            return
        h = buf[0]
        if h == 0x44:  # D
            if n == D_LENGTH:
                p, tx, ty, tz, rx, ry, rz = _D_STRUCT.unpack_from(buf, 1)
                events.append(MotionEvent(p, (tx, ty, tz), (rx, ry, rz)))
            else:
                self._drop_length(h, n)
        elif h == 0x4B or h == 0x2E:  # K or .
            if n != KEYS_LENGTH:
                self._drop_length(h, n)
            elif h == 0x2E:
                self.sb4000 = True
                b0, b1 = buf[1], buf[2]
                hand = "right" if b0 & 0x20 else "left"
                events.append(KeysEvent(".", bytes(buf[1:3]), _pressed(".", b0, b1), hand))
            elif self.sb4000:
                self._diag({"type": "ignored", "reason": "K after '.'", "raw": buf[1:3].hex()})
            else:
                b0, b1 = buf[1], buf[2]
                events.append(KeysEvent("K", bytes(buf[1:3]), _pressed("K", b0, b1)))
        elif h == 0x45:  # E
            events.append(ErrorEvent(bytes(buf[1:n])))
        elif h in TEXT_HEADERS:
            events.append(TextEvent(chr(h), buf[:n].decode("latin-1")))
        elif h in REPLY_HEADERS:
            events.append(ReplyEvent(chr(h), bytes(buf[1:n])))
        else:
            events.append(UnknownEvent(bytes(buf[:n])))

    def _drop_length(self, header: int, n: int) -> None:
        self._diag({"type": "dropped", "reason": "length", "header": f"{header:02x}", "length": n})


# --------------------------------------------------------------------------- buttons

_KEYPAD = tuple((1, 1 << i, i + 1) for i in range(4))
_BUTTON_BITS: Final = {  # (byte index, mask, button number)
    ("2003", "K"): (*_KEYPAD, *((0, 1 << i, i + 5) for i in range(5))),  # bit4 = pick = 9
    ("3003", "K"): ((1, 0x10, 1), (1, 0x20, 2), (0, 0x20, 8)),  # pick bit ignored
    ("4000FLX", "K"): (*_KEYPAD, *((0, 1 << i, i + 5) for i in range(3)), (0, 0x10, 8)),
    ("any", "."): (
        *((1, 1 << i, i + 1) for i in range(6)),
        (1, 0x80, 7),
        *((0, 1 << i, i + 8) for i in range(5)),
    ),
}


@lru_cache(maxsize=512)
def _buttons(family: str, source: str, raw: bytes) -> frozenset[int]:
    if source == ".":
        return frozenset(n for i, mask, n in _BUTTON_BITS["any", "."] if raw[i] & mask)
    key = (family if family in ("3003", "4000FLX") else "2003", "K")
    return frozenset(n for i, mask, n in _BUTTON_BITS[key] if raw[i] & mask)


def buttons_from_keys(event: KeysEvent, family: str | None) -> frozenset[int]:
    """Button numbers pressed in a keys event, for a model family (§5.2, §5.3).

    Args:
        event: a ``K`` or ``.`` event.
        family: ``"2003"``, ``"3003"``, ``"4000FLX"``; None reads ``K`` as a 2003.
    """
    return _buttons(family or "2003", event.source, event.raw)


# --------------------------------------------------------------------------- identification

_RESET_KIND_RE: Final = re.compile(r"after an? (\w+) reset")
_FIRMWARE_RE: Final = re.compile(r"[Vv]ersion\s+(\d+\.\d+)")
_HM_MODELS: Final = {"Hm2003B": "2003B", "Hm2003C": "2003C", "Hm3003C": "3003C"}
FIRMWARE_FAMILY: Final[dict[str, Family]] = {
    "2.35": "3003",
    "2.62": "3003",
    "2.63": "3003",
    "2.43": "4000FLX",
    "2.45": "4000FLX",
    "2.02": "2003",
    "2.13": "2003",
    "2.15": "2003",
    "2.42": "2003",  # also the 4000 FLX firmware: a '.' packet upgrades the guess
}
"""spacenavd's firmware → family table (§4.4 item 3)."""


def reset_kind(text: str) -> str | None:
    """Reset kind of an ``@1`` line (``poweron``, ``software``, ...), else ``None``.

    Any text packet starting ``@1`` counts as a reset (§4.1); the kind is
    ``"unknown"`` when the wording is not recognised.
    """
    if not text.startswith("@1"):
        return None
    m = _RESET_KIND_RE.search(text)
    return m.group(1) if m else "unknown"


def firmware_version(text: str) -> str | None:
    """Firmware number (``"2.42"``) from an ``@2`` or ``Hv`` line, else ``None``."""
    if not (text.startswith("@2") or text.startswith("Hv")):
        return None
    m = _FIRMWARE_RE.search(text)
    return m.group(1) if m else None


def model_from_hm_reply(text: str) -> str | None:
    """Model named by the reply to ``hm`` (§4.4 item 1), else ``None``.

    ``Hm2003B``/``Hm2003C``/``Hm3003C`` name themselves; a 4000 FLX answers any
    ``h…`` with ``HvFirmware…``.
    """
    for prefix, model in _HM_MODELS.items():
        if text.startswith(prefix):
            return model
    if text.startswith("HvFirmware"):
        return "4000FLX"
    return None


def family_of(model: str | None) -> Family | None:
    """Protocol family of a model name (``"2003B"`` → ``"2003"``), else ``None``."""
    if not model:
        return None
    if model.startswith("4000"):
        return "4000FLX"
    if model.startswith("3003"):
        return "3003"
    if model.startswith(("1003", "2003")):
        return "2003"
    return None


def parse_descriptor_line2(text: str) -> tuple[int | None, str | None]:
    """Button count and handedness from a 4000 ``"2 B:BB H …`` line (§4.4 item 2).

    Returns:
        (buttons or None, ``"left"``/``"right"`` or None).
    """
    m = re.match(r'"2 B:(\d+) ([LR]) ', text)
    if not m:
        return None, None
    return int(m.group(1)), ("left" if m.group(2) == "L" else "right")
