"""Device-side Spaceball emulator over a pseudo-terminal (PROTOCOL.md §8).

``SpaceballEmulator(model)`` opens a pty (``os.openpty``, ``tty.setraw`` on the
slave), keeps the slave open itself (so the host may close and re-open it), and
runs the device side in a background thread: power-up banner, replies to the
host's commands as the chosen model does, D packets paced by the min/max pulse
periods, K / ``.`` packets on button changes, escaping of every data byte.

The host opens :attr:`SpaceballEmulator.port`: a symlink in a private temp
directory that points at the current ``/dev/pts/N``. :meth:`unplug` closes the
pty and removes the symlink (the port disappears; the host's reads fail);
:meth:`replug` makes a new pty (usually a different ``/dev/pts/N``) and points
the same symlink at it, so a driver re-opening the same path finds the new
device, which powers up again.

Run by hand: ``python -m robocrane.devices.spaceball_emulator --model 2003``
prints the port path and runs until Ctrl-C.

Choices PROTOCOL.md marks as assumed: 2003/3003 setting replies echo the
command padded with ``@`` to the §5.8 sizes; unknown 2003 commands answer ``?``
plus the command; unknown 4000 commands answer ``E`` with E10 (``44 40``); the
4000 answers ``k`` with a ``.`` packet (as spacenavd relies on); a 3003's right
button also sets the pick bit; the period field clamps at 0xFFFF.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import struct
import tempfile
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Final

from robocrane.devices.spaceball_protocol import SpaceballError

__all__ = ["DEFAULT_LINK_DIR", "MODELS", "SpaceballEmulator", "add_arguments", "encode_packet",
           "escape", "link_dir_path", "main", "run"]

MODELS: Final = {
    # model: (reply to hm, firmware, firmware date, valid buttons)
    "2003": ("Hm2003B", "2.02", "11-Jun-1991", frozenset(range(1, 10))),
    "3003": ("Hm3003C", "2.63", "04-Mar-1996", frozenset({1, 2, 8})),
    "4000FLX": ("HvFirmware", "2.42", "24-Oct-1997", frozenset(range(1, 13))),
}
FULL_SCALE_COUNTS: Final = (8000, 8000, 8000, 1600, 1600, 1600)
"""Counts for a normalised 1.0 in :meth:`SpaceballEmulator.move` (kernel ranges)."""
DEFAULT_MIN_PERIOD_S: Final = 0.040
DEFAULT_MAX_PERIOD_S: Final = 1.5
HOST_XOFF_GUARD_S: Final = 1.5
LOOP_PERIOD_S: Final = 0.002
REQUEST_TIMEOUT_S: Final = 5.0
COMMANDS_KEPT: Final = 4096
_ESCAPES: Final = {0x0D: b"^M", 0x11: b"^Q", 0x13: b"^S", 0x5E: b"^^"}
_HELP_2003: Final = (
    "H%[?]",
    "H@RESET",
    "HB<beep notes>",
    "HC<mode B|b|P|p>[xoff timeout]",
    "HF(T|R|B)<feel>",
    "Hh, help, HELP",
    "Hhv",
    "Hk",
    "HM<N|S|X>[N|S|X][V|X][L|R|X][A]",
    "HN<null region>",
    "HP<2 max pulse period><2 min pulse period>",
    "HZ",
)


def escape(payload: bytes) -> bytes:
    """Escape data bytes for the wire: 0x0D, 0x11, 0x13, 0x5E → ``^M ^Q ^S ^^``."""
    return b"".join(_ESCAPES.get(b, bytes((b,))) for b in payload)


def encode_packet(header: bytes, payload: bytes = b"") -> bytes:
    """One ball→host packet: header, escaped payload, CR."""
    return header + escape(payload) + b"\r"


def _period_ms(c1: int, c2: int) -> int:
    """Two-character 12-bit parameter (high 6 bits first) [ms] (§6.2)."""
    return ((c1 & 0x3F) << 6) | (c2 & 0x3F)


class SpaceballEmulator:
    """A Spaceball on the far side of a pty.

    Args:
        model: ``"2003"``, ``"3003"`` or ``"4000FLX"``.
        boot_delay_s: time from power-up or reset to the ``@1`` banner [s]
            (the real ball: about 2 s).
        crlf: end text lines with CR LF instead of CR.
        leading_nuls: NUL bytes sent before the power-up banner.
        xoff_on_reset: send XOFF when a reset starts (and XON with the banner).
        handedness: 4000 FLX ``"left"`` (the documented default) or ``"right"``.
        compat_k: 4000 FLX also sends the 8-button compatibility ``K`` packet.
        link_dir: directory for the ``spaceball`` symlink; a temp dir by default.
    """

    def __init__(
        self,
        model: str = "2003",
        *,
        boot_delay_s: float = 2.0,
        crlf: bool = False,
        leading_nuls: int = 0,
        xoff_on_reset: bool = False,
        handedness: str = "left",
        compat_k: bool = False,
        link_dir: str | os.PathLike[str] | None = None,
    ) -> None:
        if model not in MODELS:
            raise SpaceballError(f"unknown model {model!r}; use one of {sorted(MODELS)}")
        if handedness not in ("left", "right"):
            raise SpaceballError("handedness must be 'left' or 'right'")
        self.model = model
        self._hm, self.firmware, self._fw_date, self._valid = MODELS[model]
        self._is4000 = model == "4000FLX"
        self.boot_delay_s = float(boot_delay_s)
        self._eol = b"\r\n" if crlf else b"\r"
        self._nuls = int(leading_nuls)
        self._xoff_on_reset = xoff_on_reset
        self.handedness = handedness
        self._compat_k = compat_k
        self._own_dir = link_dir is None
        self._dir = Path(tempfile.mkdtemp(prefix="spaceball-") if link_dir is None else link_dir)
        self._link = self._dir / "spaceball"
        self._lock = threading.Lock()
        self._requests: deque[tuple[Callable[[], None], threading.Event]] = deque()
        self._failure: BaseException | None = None
        self._wake_r, self._wake_w = os.pipe()
        self._thread: threading.Thread | None = None
        self._stop = False
        self._master: int | None = None
        self._slave: int | None = None
        self._device = ""
        self._commands: deque[bytes] = deque(maxlen=COMMANDS_KEPT)
        self._force: tuple[int, ...] = (0, 0, 0, 0, 0, 0)
        self._pressed: frozenset[int] = frozenset()
        self._power_on_state()

    # ---------------------------------------------------------------- public API

    @property
    def port(self) -> str:
        """Path the host opens (a stable symlink to the current pty slave)."""
        return str(self._link)

    @property
    def device_path(self) -> str:
        """The current ``/dev/pts/N`` (changes on :meth:`replug`); '' while unplugged."""
        return self._device

    @property
    def commands(self) -> list[bytes]:
        """Commands received from the host so far (CR stripped), oldest first."""
        with self._lock:
            return list(self._commands)

    @property
    def enabled(self) -> bool:
        """True while the ball reports motion."""
        return self._enabled

    def start(self) -> SpaceballEmulator:
        """Plug in (power up) and start the device thread; returns self."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="sb-emulator", daemon=True)
            self._thread.start()
            self._call(self._plug)
        return self

    def stop(self) -> None:
        """Unplug, stop the thread and remove the temp directory."""
        if self._thread is not None:
            if self._thread.is_alive():
                self._call(self._unplug)
            self._stop = True
            os.write(self._wake_w, b"x")
            self._thread.join(REQUEST_TIMEOUT_S)
            self._thread = None
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
        self._wake_r = self._wake_w = -1
        if self._own_dir:
            try:
                self._dir.rmdir()
            except OSError:
                pass

    def __enter__(self) -> SpaceballEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def move(
        self,
        translation: Sequence[float],
        rotation: Sequence[float] = (0, 0, 0),
        *,
        normalised: bool = False,
    ) -> None:
        """Set the force/torque the operator applies (held until the next call).

        Args:
            translation: (Tx, Ty, Tz) [counts], or in [-1, 1] if ``normalised``.
            rotation: (Rx, Ry, Rz) [counts], or in [-1, 1] if ``normalised``.
            normalised: scale by :data:`FULL_SCALE_COUNTS` (±8000 / ±1600).
        """
        vals = [*translation, *rotation]
        if len(vals) != 6 or not all(math.isfinite(v) for v in vals):
            raise SpaceballError("move needs 3 finite translations and 3 rotations")
        if normalised:
            vals = [v * fs for v, fs in zip(vals, FULL_SCALE_COUNTS, strict=True)]
        counts = tuple(max(-32767, min(32767, round(v))) for v in vals)

        def apply() -> None:
            self._force = counts

        self._call(apply)

    def release(self) -> None:
        """Let go of the ball (zero force and torque)."""
        self.move((0, 0, 0))

    def press(self, buttons: Iterable[int] = ()) -> None:
        """Set the full set of held buttons (sends a key packet if it changed).

        Args:
            buttons: 2003: 1–8 keypad, 9 pick; 3003: 1 left, 2 right, 8 rezero;
                4000 FLX: 1–12. ``press()`` releases everything.
        """
        pressed = frozenset(int(b) for b in buttons)
        bad = pressed - self._valid
        if bad:
            raise SpaceballError(
                f"model {self.model} has no button(s) {sorted(bad)}; valid: {sorted(self._valid)}"
            )

        def apply() -> None:
            changed = pressed != self._pressed
            self._pressed = pressed
            if changed and self._master is not None and self._banner_at is None:
                self._send_keys()

        self._call(apply)

    def reset(self, kind: str = "watchdog") -> None:
        """Reset the ball by itself: motion off, then the ``@1``/``@2`` lines."""
        self._call(lambda: self._begin_reset(kind, time.monotonic()))

    def send_raw(self, data: bytes) -> None:
        """Send bytes to the host exactly as given (no escaping, no CR added)."""
        payload = bytes(data)

        def apply() -> None:
            self._out += payload

        self._call(apply)

    def unplug(self) -> None:
        """Pull the cable: close the pty and remove the port symlink."""
        self._call(self._unplug)

    def replug(self) -> None:
        """Plug in again: a new pty behind the same :attr:`port`, then power-up."""
        self._call(self._plug)

    def wait_for_command(self, prefix: bytes, timeout_s: float = 2.0, count: int = 1) -> bool:
        """Wait until ``count`` received commands start with ``prefix``; False on timeout."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if sum(c.startswith(prefix) for c in self.commands) >= count:
                return True
            time.sleep(0.002)
        return False

    # ---------------------------------------------------------------- thread side

    def _call(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` in the device thread and wait for it."""
        if self._thread is None or not self._thread.is_alive():
            raise SpaceballError("emulator is not running; call start() first")
        done = threading.Event()
        with self._lock:
            self._requests.append((fn, done))
        os.write(self._wake_w, b"x")
        if not done.wait(REQUEST_TIMEOUT_S):
            raise SpaceballError("emulator thread did not answer")
        failure, self._failure = self._failure, None
        if failure is not None:
            raise SpaceballError(f"emulator request failed: {failure}") from failure

    def _power_on_state(self) -> None:
        self._out = bytearray()
        self._cmd = bytearray()
        self._enabled = False
        self._zero_d_pending = False
        self._min_p = DEFAULT_MIN_PERIOD_S
        self._max_p = DEFAULT_MAX_PERIOD_S
        self._mode = bytearray(b"NNV")
        self._comm = b"B@"
        self._feel = b"B@"
        self._null = b"@"
        self._sens = b"S"
        self._autozero = (0x2710, 0x32, b"D")
        self._zero = self._force
        self._last_sent: tuple[int, ...] = (0, 0, 0, 0, 0, 0)
        self._last_d_t = time.monotonic()
        self._d_request = False
        self._banner_at: float | None = None
        self._banner_kind = "poweron"
        self._host_xoff_since: float | None = None

    def _plug(self) -> None:
        if self._master is not None:
            return
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self._device = os.ttyname(slave)
        self._out.clear()
        tmp = self._dir / f".spaceball-{os.getpid()}-{master}"
        tmp.unlink(missing_ok=True)
        os.symlink(self._device, tmp)
        os.replace(tmp, self._link)
        self._begin_reset("poweron", time.monotonic())

    def _unplug(self) -> None:
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None
        self._device = ""
        try:
            os.unlink(self._link)
        except OSError:
            pass
        self._out.clear()
        self._banner_at = None

    def _run(self) -> None:
        while not self._stop:
            with self._lock:
                requests = list(self._requests)
                self._requests.clear()
            for fn, done in requests:
                try:
                    fn()
                except Exception as exc:  # handed back to the caller of _call
                    self._failure = exc
                finally:
                    done.set()
            now = time.monotonic()
            master = self._master
            if master is not None:
                if self._banner_at is not None and now >= self._banner_at:
                    self._banner()
                self._motion(now)
                self._write(now)
            rlist = [self._wake_r] if master is None else [self._wake_r, master]
            try:
                ready, _, _ = select.select(rlist, [], [], LOOP_PERIOD_S)
            except (OSError, ValueError):
                continue
            if self._wake_r in ready:
                os.read(self._wake_r, 4096)
            if master is not None and master in ready and master == self._master:
                try:
                    data = os.read(master, 4096)
                except OSError:
                    data = b""
                self._host_bytes(data, time.monotonic())

    def _write(self, now: float) -> None:
        if not self._out or self._master is None:
            return
        if self._host_xoff_since is not None:
            if now - self._host_xoff_since < HOST_XOFF_GUARD_S:
                return
            self._host_xoff_since = None
        try:
            n = os.write(self._master, self._out)
        except BlockingIOError:
            return
        except OSError:
            self._out.clear()
            return
        del self._out[:n]

    def _host_bytes(self, data: bytes, now: float) -> None:
        for b in data:
            if b == 0x13:
                self._host_xoff_since = now
            elif b == 0x11:
                self._host_xoff_since = None
            elif b == 0x0A:
                continue
            elif b == 0x0D:
                cmd = bytes(self._cmd)
                self._cmd.clear()
                if cmd and cmd[0] not in (0x20, 0x09):
                    with self._lock:
                        self._commands.append(cmd)
                    if self._banner_at is None:  # a resetting ball is deaf
                        self._command(cmd, now)
            elif len(self._cmd) < 64:
                self._cmd.append(b)

    # ---------------------------------------------------------------- device behaviour

    def _packet(self, header: bytes, payload: bytes = b"") -> None:
        self._out += encode_packet(header, payload)

    def _line(self, text: str) -> None:
        self._out += text.encode("latin-1") + self._eol

    def _begin_reset(self, kind: str, now: float) -> None:
        force = self._force
        out = self._out
        self._power_on_state()
        self._out = out
        self._force = force
        self._banner_kind = kind
        self._banner_at = now + self.boot_delay_s
        if self._xoff_on_reset:
            self._out += b"\x13"

    def _banner(self) -> None:
        kind = self._banner_kind
        self._banner_at = None
        self._last_d_t = time.monotonic()
        if kind == "poweron":
            self._out += b"\x00" * self._nuls + b"\x11\r"
        elif self._xoff_on_reset:
            self._out += b"\x11\r"
        alive = "is alive" if self._is4000 and kind == "software" else "alive"
        self._line(f"@1 Spaceball {alive} and well after a {kind} reset.")
        self._line(f"@2 Firmware version {self.firmware} created on {self._fw_date}.")

    def _reported(self) -> tuple[int, ...]:
        pairs = zip(self._force, self._zero, strict=True)
        return tuple(max(-32767, min(32767, f - z)) for f, z in pairs)

    def _motion(self, now: float) -> None:
        if not self._enabled:
            self._d_request = False
            return
        vals = self._reported()
        elapsed = now - self._last_d_t
        if self._zero_d_pending:
            send, vals = True, (0, 0, 0, 0, 0, 0)
        elif self._d_request:
            send = True
        elif any(vals):
            send = elapsed >= self._min_p and (vals != self._last_sent or elapsed >= self._max_p)
        else:
            send = any(self._last_sent) and elapsed >= self._min_p
        if not send:
            return
        period = min(0xFFFF, round(elapsed * 16000))
        self._packet(b"D", struct.pack(">H6h", period, *vals))
        self._last_sent = vals
        self._last_d_t = now
        self._d_request = self._zero_d_pending = False

    def _send_keys(self) -> None:
        p = self._pressed
        if self._is4000:
            b0 = 0x40 | (0x20 if self.handedness == "right" else 0)
            b0 |= sum(1 << (n - 8) for n in p if n >= 8)
            b1 = 0x40 | sum(1 << (n - 1) for n in p if n <= 6) | (0x80 if 7 in p else 0)
            self._packet(b".", bytes((b0, b1)))
            if not self._compat_k:
                return
            b0 = 0x40 | sum(1 << (n - 5) for n in p if 5 <= n <= 7) | (0x10 if 8 in p else 0)
            b1 = 0x40 | sum(1 << (n - 1) for n in p if n <= 4)
        elif self.model == "3003":
            b0 = 0x40 | (0x20 if 8 in p else 0) | (0x10 if 2 in p else 0)  # right → pick too
            b1 = 0x40 | (0x10 if 1 in p else 0) | (0x20 if 2 in p else 0)
        else:
            b0 = 0x40 | sum(1 << (n - 5) for n in p if 5 <= n <= 8) | (0x10 if 9 in p else 0)
            b1 = 0x40 | sum(1 << (n - 1) for n in p if n <= 4)
        self._packet(b"K", bytes((b0, b1)))

    def _command(self, cmd: bytes, now: float) -> None:
        if self._is4000:
            self._command_4000(cmd, now)
        else:
            self._command_2003(cmd, now)

    def _echo(self, header: bytes, params: bytes, size: int) -> None:
        self._packet(header, (params + b"@" * size)[:size])

    def _command_2003(self, cmd: bytes, now: float) -> None:
        h, params = cmd[:1], cmd[1:]
        query = h.islower() or not params
        if h == b"@":
            self._begin_reset("software", now)
        elif h in (b"C", b"c"):
            if not query and params[:1] in (b"B", b"b", b"P", b"p"):
                self._comm = (params + self._comm[1:])[:2]
            elif not query:
                self._packet(b"?", cmd)
                return
            self._echo(b"C", self._comm, 2)
        elif h == b"M":
            if not params:
                self._echo(b"M", bytes(self._mode), 3)
                return
            allowed = (b"NSX", b"NSX", b"VX", b"LRX", b"A")
            if any(c not in ok for c, ok in zip(params, allowed, strict=False)) or len(params) > 5:
                self._packet(b"?", cmd)
                return
            for i, c in enumerate(params[:3]):
                if c != ord("X"):
                    self._mode[i] = c
            self._enabled = self._mode[0] == ord("S") or self._mode[1] == ord("S")
            self._echo(b"M", bytes(self._mode), 3)
        elif h == b"P":
            if len(params) >= 4:
                self._max_p = max(1, _period_ms(params[0], params[1])) / 1000.0
                self._min_p = max(1, _period_ms(params[2], params[3])) / 1000.0
            elif params:
                self._packet(b"?", cmd)
                return
            mx, mn = round(self._max_p * 1000), round(self._min_p * 1000)
            fields = (64 + (mx >> 6), 64 + (mx & 63), 64 + (mn >> 6), 64 + (mn & 63))
            self._echo(b"P", bytes(fields), 4)
        elif h == b"F":
            self._feel = (params or self._feel)[:2]
            self._echo(b"F", self._feel, 2)
        elif h == b"N":
            self._null = (params or self._null)[:1]
            self._echo(b"N", self._null, 1)
        elif h == b"Z":
            self._zero = self._force
            self._packet(b"Z", bytes(12))
        elif h == b"B":
            if not params:
                self._packet(b"B")
        elif h in (b"D", b"d"):
            self._d_request = True
        elif h in (b"K", b"k"):
            self._send_keys()
        elif h in (b"h", b"H"):
            if cmd.startswith(b"hm"):
                self._line(self._hm)
            elif cmd.startswith(b"hv"):
                self._line(f"HvFirmware version {self.firmware} created on {self._fw_date}")
            else:
                for text in _HELP_2003:
                    self._line(text)
        elif h == b"%":
            self._packet(b"%", params)
        else:
            self._packet(b"?", cmd)

    def _command_4000(self, cmd: bytes, now: float) -> None:
        h, params = cmd[:1], cmd[1:]
        if h == b"@":
            self._begin_reset("software", now)
        elif h == b"M":
            if not self._enabled:
                self._zero_d_pending = True
            self._enabled = True
            self._packet(b"M")
        elif h == b"-":
            self._enabled = False
            self._packet(b"-")
        elif h == b"S":
            self._packet(b"S")
        elif h == b"B":
            pass
        elif h == b'"':
            hand = "R" if self.handedness == "right" else "L"
            az = 1 if self._autozero[2] == b"E" else 0
            period, window = self._autozero[:2]
            sens = self._sens.decode()
            self._line('"1 Spaceball 4000 FLX')
            self._line(f'"2 B:12 {hand} PnP:0 Az:{az} Sns:{sens} {period:04X} {window:02X}')
            self._line('"3 V2.42 created on Oct-24-1997')
            self._line('"4 Copyright(C) 1997 Spacetec IMC Corporation')
        elif h == b"Z":
            self._zero = self._force
            self._packet(b"Z", bytes(12))
        elif h == b"h":
            self._line(f"HvFirmware version {self.firmware} created on {self._fw_date}")
        elif h == b"Y" and params[:1] in (b"C", b"S"):
            self._sens = params[:1]
            self._packet(b"Y", self._sens)
        elif h == b"A" and params[:1] in (b"E", b"D"):
            self._autozero = (*self._autozero[:2], params[:1])
            period, window, on = self._autozero
            self._packet(b"a", f"{period:04X}{window:02X}".encode() + on)
        elif h == b"A" and len(params) == 6:
            try:
                self._autozero = (int(params[:4], 16), int(params[4:], 16), self._autozero[2])
            except ValueError:
                self._packet(b"E", b"\x44\x40")
                return
            self._packet(b"A", params)
        elif h == b"%":
            self._packet(b"%", params)
        elif h in (b"k", b"K"):
            self._send_keys()
        else:
            self._packet(b"E", b"\x44\x40")  # E10 command unrecognized


DEFAULT_LINK_DIR: Final = "@runtime"
"""Where ``robocrane devices spaceball-emulator`` puts its ``spaceball`` link by
default: the private per-user runtime directory (:mod:`robocrane.runtime`, mode 0700),
which ``hw/sim-spaceball.toml`` names as ``port = "@runtime/spaceball"``. (A fixed
shared path such as ``/tmp/robocrane-spaceball`` let another user create it first and
feed the crane operator input.)"""


def link_dir_path(link_dir: str) -> Path:
    """The directory ``--link-dir`` names: ``@runtime`` is the private runtime directory
    (created and checked); any other directory is created if missing."""
    from robocrane import runtime

    if link_dir == DEFAULT_LINK_DIR:
        return runtime.runtime_dir()
    path = Path(link_dir)
    path.mkdir(parents=True, exist_ok=True)
    return path


def add_arguments(ap: argparse.ArgumentParser, *, link_dir: str | None = None) -> None:
    """The emulator's command-line options (shared by ``main`` and ``robocrane devices``)."""
    ap.add_argument("--model", choices=sorted(MODELS), default="2003")
    ap.add_argument("--boot-delay", type=float, default=2.0, help="seconds to the banner")
    ap.add_argument("--crlf", action="store_true", help="end text lines with CR LF")
    ap.add_argument("--leading-nuls", type=int, default=0, help="NULs before the banner")
    ap.add_argument("--xoff-on-reset", action="store_true")
    ap.add_argument("--handedness", choices=("left", "right"), default="left")
    ap.add_argument("--link-dir", default=link_dir,
                    help="directory for the 'spaceball' symlink (created if missing; "
                    f"default: {link_dir or 'a new temporary directory'}; @runtime is the "
                    "private per-user runtime directory)")
    ap.add_argument("--demo", action="store_true",
                    help="push the ball to and fro along X (2 s pushed, 2 s at rest)")
    ap.add_argument("--duration", type=float, default=None, metavar="S",
                    help="stop after this long (default: until Ctrl-C)")


def run(args: argparse.Namespace, out: Any = None) -> int:
    """Run an emulator as ``args`` says until Ctrl-C (or ``--duration``); prints the
    port path first. Returns the exit status 0."""
    import sys

    link_dir = None if args.link_dir is None else link_dir_path(args.link_dir)
    emu = SpaceballEmulator(
        args.model,
        boot_delay_s=args.boot_delay,
        crlf=args.crlf,
        leading_nuls=args.leading_nuls,
        xoff_on_reset=args.xoff_on_reset,
        handedness=args.handedness,
        link_dir=link_dir,
    ).start()
    print(emu.port, file=sys.stdout if out is None else out, flush=True)
    t0 = time.monotonic()
    t_end = math.inf if args.duration is None else t0 + args.duration
    try:
        while time.monotonic() < t_end:
            time.sleep(0.05)
            if args.demo:
                phase = (time.monotonic() - t0) % 4.0
                emu.move(
                    (0.5 * math.sin(phase * math.pi / 2), 0, 0) if phase < 2 else (0, 0, 0),
                    normalised=True,
                )
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
        if link_dir is not None:
            Path(link_dir, "spaceball").unlink(missing_ok=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run an emulator until Ctrl-C; prints the port path first.

    Args:
        argv: command-line arguments (without the program name).

    Returns:
        Exit status 0.
    """
    ap = argparse.ArgumentParser(
        prog="spaceball-emulator",
        description="Emulate a serial Spaceball on a pseudo-terminal; open the printed path.",
    )
    add_arguments(ap)
    return run(ap.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
