"""Control modes and parameters: the seed's cm and cp, and the one list of commands that
joystick buttons, the front panel, hardware profiles and scripts all use.

The operator selects what the controller does with named *commands* (:data:`COMMANDS`):

======================  =====================================================
command                 effect
======================  =====================================================
``servo``               servo on: rate-position control from the current pose
``servo-off``           drives disabled, brakes on
``rate-zero``           cp := 0 (seed button 1)
``rate-down``/``-up``   cp −= / += step, bounded to [0, 1] (seed buttons 2, 3)
``translate-one-axis``  toggle translation only along one direction (button 5):
                        the direction is the dominant translation axis of the
                        first input after selecting it; rotations are ignored
``force``               toggle force control along platform Z (button 6)
``tool-frame``          toggle motion about the tool frame (button 7)
``frame:NAME``          command frame base | platform | tool[:TOOL] |
                        base-aligned[:TOOL]
``stiffness``           toggle the Cartesian stiffness mode (torque control)
``home``                move to the home pose, then back to rate control
``goto:X,Y,Z,RX,RY,RZ`` move to a pose under the same QP, limits and checks,
                        then back to rate control (home is its special case)
``rate:CP``             the rate cp := CP ∈ [0, 1]
``force-setpoint:N``    the contact force the force mode regulates to [N]
``stiffness-gains:KT,KR``  the stiffness mode's spring [N/m, N·m/rad]
``stop``                zero commands, drives disabled, terminated (seed's stop)
``reset``               clear a latched fault or a stop (drives stay off until
                        ``servo``)
======================  =====================================================

``stop`` and ``servo-off`` from a moving mode first bring the platform to rest under
control (``stopping``: the commanded twist shaped to zero within the platform's
acceleration and jerk limits, under the same QP, limits and exact check), then halt and
disable the drives; the stop cannot be interrupted (only a fault overrides it).

What each mode does is a row of :class:`Mode` (its path through the cycle, where its
twist comes from, whether only ``reset`` leaves it, whether it regulates the contact
force, whether entering it disables the drives): adding a mode is one member there
plus the commands that lead to it in :data:`COMMANDS`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Literal

from robocrane.errors import RobocraneError

FRAME_BASE = 0
FRAME_PLATFORM = 1
FRAME_TOOL = 2
FRAME_BASE_ALIGNED = 3
FRAME_NAMES = ("base", "platform", "tool", "base-aligned")
"""Command frames by code (DESIGN §3, "Command frames")."""
FRAME_TWIST = 4
"""Not an operator's frame: a command that is the platform twist in {B} itself (the
home move, automatic procedures)."""

Path = Literal["idle", "setpoint", "torque"]


Twist = Literal["none", "operator", "target"]


class Mode(IntEnum):
    """What the controller is doing (the seed's control mode cm), with what that means.

    Each member carries:

    * ``path`` — ``idle`` (no motion: the drives hold or are off), ``setpoint`` (the QP,
      the exact check, the profiles and the set-point output) or ``torque`` (the
      stiffness law through a tension QP to the D/A path);
    * ``twist`` — where the desired twist comes from: ``operator`` (the operator's axes
      in the command frame), ``target`` (the move to a target pose: home, go-to) or
      ``none``;
    * ``latched`` — only ``reset`` leaves it;
    * ``force_control`` — it regulates the contact force along platform Z;
    * ``disables_drives`` — entering it brings the six drives to rest together, then
      disables them (a fault halts them and keeps them holding until ``reset``).
    """

    _path: Path
    _twist: Twist
    _latched: bool
    _force_control: bool
    _disables_drives: bool

    def __new__(cls, value: int, path: Path, twist: Twist, latched: bool, force_control: bool,
                disables_drives: bool) -> Mode:
        obj = int.__new__(cls, value)
        obj._value_ = value
        obj._path = path
        obj._twist = twist
        obj._latched = latched
        obj._force_control = force_control
        obj._disables_drives = disables_drives
        return obj

    #           path        twist       latched force  disables
    OFF = (0, "idle", "none", False, False, True)
    RATE = (1, "setpoint", "operator", False, False, False)
    FORCE = (2, "setpoint", "operator", False, True, False)
    STIFFNESS = (3, "torque", "operator", False, False, False)
    HOME = (4, "setpoint", "target", False, False, False)
    STOPPED = (5, "idle", "none", True, False, True)
    FAULT = (6, "idle", "none", True, False, False)
    GOTO = (7, "setpoint", "target", False, False, False)
    STOPPING = (8, "setpoint", "none", True, False, False)

    @property
    def path(self) -> Path:
        """Its path through the cycle (see the class docstring)."""
        return self._path

    @property
    def moves(self) -> bool:
        """The platform is under control (the drives are enabled)."""
        return self._path != "idle"

    @property
    def twist(self) -> Twist:
        """Where its desired twist comes from."""
        return self._twist

    @property
    def accepts_input(self) -> bool:
        """The operator's axes move the platform."""
        return self._twist == "operator"

    @property
    def latched(self) -> bool:
        """Only ``reset`` leaves this mode."""
        return self._latched

    @property
    def force_control(self) -> bool:
        """The contact force along platform Z is regulated (admittance)."""
        return self._force_control

    @property
    def disables_drives(self) -> bool:
        """Entering it halts the six drives together, then disables them."""
        return self._disables_drives

    @property
    def label(self) -> str:
        """Its name in status and logs (``rate``, ``force``, …)."""
        return self.name.lower()


MODE_NAMES = {m: m.label for m in Mode}


def _servo(m: Mode) -> Mode | None:
    return Mode.RATE if m in (Mode.OFF, Mode.HOME, Mode.GOTO) else m


def _toggle(target: Mode) -> Callable[[Mode], Mode | None]:
    def nxt(m: Mode) -> Mode | None:
        if not m.moves:
            return None
        return Mode.RATE if m == target else target
    return nxt


def _enter_moving(target: Mode) -> Callable[[Mode], Mode | None]:
    return lambda m: target if m.moves else None


@dataclass(frozen=True)
class Command:
    """One operator command.

    Attributes:
        name: what buttons, profiles, the panel and scripts call it.
        doc: what it does (one line).
        kind: ``mode`` (changes the mode: ``next_mode``), ``rate`` (the throttle cp),
            ``frame`` (the command frame and its options) or ``parameter`` (a run-time
            parameter: the rate, the force set-point, the stiffness gains).
        next_mode: for ``mode`` commands, the mode it leads to from a given one (None:
            refused there). Latched modes refuse every command but ``reset``.
        takes_argument: written ``name:ARG`` (``frame:platform``).
    """

    name: str
    doc: str
    kind: Literal["mode", "rate", "frame", "parameter"]
    next_mode: Callable[[Mode], Mode | None] | None = None
    takes_argument: bool = False


COMMANDS: tuple[Command, ...] = (
    Command("servo", "servo on: rate-position control from the current pose", "mode", _servo),
    Command("servo-off", "to rest under control, then drives disabled, brakes on", "mode",
            lambda m: Mode.STOPPING if m.moves else Mode.OFF),
    Command("rate-zero", "the rate (throttle) to 0", "rate"),
    Command("rate-down", "the rate down by one step", "rate"),
    Command("rate-up", "the rate up by one step", "rate"),
    Command("translate-one-axis", "toggle translation along one direction only", "frame"),
    Command("force", "toggle force control along platform Z", "mode", _toggle(Mode.FORCE)),
    Command("tool-frame", "toggle motion about the tool frame", "frame"),
    Command("frame", "the command frame: base, platform, tool[:TOOL], base-aligned[:TOOL]",
            "frame", takes_argument=True),
    Command("stiffness", "toggle the Cartesian stiffness mode (torque control)", "mode",
            _toggle(Mode.STIFFNESS)),
    Command("home", "move to the home pose, then rate control", "mode",
            _enter_moving(Mode.HOME)),
    Command("goto", "move to a pose X,Y,Z,RX,RY,RZ [m, rad], then rate control", "mode",
            _enter_moving(Mode.GOTO), takes_argument=True),
    Command("rate", "the rate (throttle) := CP in [0, 1]", "parameter", takes_argument=True),
    Command("force-setpoint", "the force mode's contact force := N [N]", "parameter",
            takes_argument=True),
    Command("stiffness-gains", "the stiffness mode's spring := KT,KR [N/m, N·m/rad]",
            "parameter", takes_argument=True),
    Command("stop", "zero commands, to rest under control, drives disabled, terminated",
            "mode", lambda m: Mode.STOPPING if m.moves else Mode.STOPPED),
    Command("reset", "clear a latched fault or a stop (drives stay off)", "mode",
            lambda m: Mode.OFF if m.latched and m != Mode.STOPPING else None),
)
"""Every command the controller knows (the module docstring's table)."""

COMMAND_BY_NAME = {c.name: c for c in COMMANDS}
COMMAND_NAMES = tuple(c.name if not c.takes_argument else f"{c.name}:NAME" for c in COMMANDS)

MAX_STIFFNESS_N_M = 1.0e6
"""The stiffer a spring the stiffness mode takes [N/m or N·m/rad] (beyond it the cable
stiffness itself dominates and the torque path only adds noise)."""

DEFAULT_BUTTONS: dict[int, str] = {
    1: "rate-zero",
    2: "rate-down",
    3: "rate-up",
    5: "translate-one-axis",
    6: "force",
    7: "tool-frame",
}
"""The seed's button map (DESIGN §4), used when a hardware profile has no ``[buttons]``."""


ARGUMENT_COUNTS = {"goto": 6, "rate": 1, "force-setpoint": 1, "stiffness-gains": 2}
"""How many numbers each numeric command takes (comma-separated)."""


def parse_command(name: str) -> tuple[Command, str] | None:
    """``(command, argument)`` for a command name (``frame:platform`` → the ``frame``
    command and ``platform``), or None when it is not one (an unknown name, a missing
    or extra argument, a frame that does not exist, numbers that are not numbers)."""
    if not isinstance(name, str):
        return None
    base, _, arg = name.partition(":")
    cmd = COMMAND_BY_NAME.get(base)
    if cmd is None or cmd.takes_argument != bool(_):
        return None
    if cmd.name == "frame" and arg.split(":", 1)[0] not in FRAME_NAMES:
        return None
    if cmd.name in ARGUMENT_COUNTS and numbers(arg, ARGUMENT_COUNTS[cmd.name]) is None:
        return None
    return cmd, arg


def numbers(arg: str, n: int) -> tuple[float, ...] | None:
    """``n`` finite comma-separated numbers, or None."""
    parts = arg.split(",")
    if len(parts) != n:
        return None
    try:
        out = tuple(float(p) for p in parts)
    except ValueError:
        return None
    return out if all(math.isfinite(x) for x in out) else None


def valid_command(name: str) -> bool:
    """True for a command name this module understands (including ``frame:NAME``)."""
    return isinstance(name, str) and parse_command(name) is not None


def describe_commands() -> str:
    """The command names for error messages."""
    return ", ".join(COMMAND_NAMES)


@dataclass
class ModeState:
    """The mode logic's state; changed only by :meth:`command` and :meth:`fault`.

    Attributes:
        mode: current :class:`Mode`.
        frame: command-frame code (``FRAME_*``); ``tool`` frames use :attr:`tool`.
        tool: name of the tool frame for ``tool`` and ``base-aligned``.
        rate: the throttle cp in [0, 1].
        rate_step: increment of rate-up / rate-down.
        translate_only: translation along one direction only.
        translate_axis: the locked axis (0..2) or −1 while not yet chosen.
        fault_reason: why the controller latched a fault ("" when none).
        force_setpoint_n: the contact force the force mode regulates to [N].
        stiffness_n_m, stiffness_nm_rad: the stiffness mode's spring.
        goal_xyzrpy: the go-to move's target pose (x, y, z, rx, ry, rz).
        stop_to: the mode ``stopping`` ends in (``off`` after servo-off, else
            ``stopped``).
        refusal: why the last command was refused ("" when it took effect).
        events: a log of mode changes ``(t_s, text)`` (appended outside the cycle's
            hot path: only when a command or fault arrives).
    """

    mode: Mode = Mode.OFF
    frame: int = FRAME_BASE
    tool: str = ""
    rate: float = 0.5
    rate_step: float = 0.1
    translate_only: bool = False
    translate_axis: int = -1
    fault_reason: str = ""
    previous_frame: int = FRAME_BASE
    force_setpoint_n: float = 200.0
    stiffness_n_m: float = 2.0e4
    stiffness_nm_rad: float = 2.0e4
    goal_xyzrpy: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    stop_to: Mode = Mode.STOPPED
    refusal: str = ""
    force_range_n: float = 1.0e5
    events: list[tuple[float, str]] = field(default_factory=list)

    def command(self, name: str, t_s: float = 0.0, tools: tuple[str, ...] = ()) -> bool:
        """Apply a named command; returns False (and changes nothing) when not allowed now.

        Raises:
            RobocraneError: unknown command name (a programming or script error,
                checked before the loop by the callers that take user input).
        """
        parsed = parse_command(name)
        if parsed is None:
            raise RobocraneError(f"unknown command {name!r}; commands: {describe_commands()}")
        cmd, arg = parsed
        m = self.mode
        self.refusal = ""
        if m == Mode.STOPPING:
            self.refusal = f"{cmd.name}: the platform is stopping (a stop is not interrupted)"
            return False
        if m.latched and cmd.name != "reset":
            self.refusal = f"{cmd.name}: only reset leaves {m.label}"
            return False
        ok = True
        if cmd.kind == "mode":
            assert cmd.next_mode is not None
            nxt = cmd.next_mode(m)
            if nxt is None:
                self.refusal = f"{cmd.name}: not from {m.label}"
                return False
            if cmd.name == "goto":
                self.goal_xyzrpy = numbers(arg, 6) or self.goal_xyzrpy
            elif nxt == Mode.STOPPING:
                self.stop_to = Mode.OFF if cmd.name == "servo-off" else Mode.STOPPED
            self.mode = nxt
            if cmd.name == "reset":
                self.fault_reason = ""
        elif cmd.kind == "parameter":
            ok = self._parameter(cmd.name, arg)
        elif cmd.kind == "rate":
            if cmd.name == "rate-zero":
                self.rate = 0.0
            elif cmd.name == "rate-down":
                self.rate = max(0.0, round(self.rate - self.rate_step, 9))
            else:
                self.rate = min(1.0, round(self.rate + self.rate_step, 9))
        else:
            ok = self._frame_command(cmd.name, arg, tools)
        if ok:
            self.events.append((t_s, f"{name} -> {self.mode.label}"))
        return ok

    def next_mode(self, name: str) -> Mode | None:
        """The mode a command would switch to now (None: it is no mode command, or it is
        not allowed now); changes nothing."""
        parsed = parse_command(name)
        if parsed is None or parsed[0].kind != "mode":
            return None
        cmd = parsed[0]
        if self.mode == Mode.STOPPING or (self.mode.latched and cmd.name != "reset"):
            return None
        assert cmd.next_mode is not None
        return cmd.next_mode(self.mode)

    def _parameter(self, name: str, arg: str) -> bool:
        values = numbers(arg, ARGUMENT_COUNTS[name])
        assert values is not None  # (parse_command checked it)
        if name == "rate":
            if not 0.0 <= values[0] <= 1.0:
                self.refusal = f"rate: {values[0]:g} is not within [0, 1]"
                return False
            self.rate = values[0]
        elif name == "force-setpoint":
            if not 0.0 < values[0] < self.force_range_n:
                self.refusal = (f"force-setpoint: {values[0]:g} N is not within (0, "
                                f"{self.force_range_n:g}) N")
                return False
            self.force_setpoint_n = values[0]
        else:
            kt, kr = values
            if not (0.0 < kt <= MAX_STIFFNESS_N_M and 0.0 < kr <= MAX_STIFFNESS_N_M):
                self.refusal = (f"stiffness-gains: {kt:g}, {kr:g} are not within (0, "
                                f"{MAX_STIFFNESS_N_M:g}]")
                return False
            self.stiffness_n_m, self.stiffness_nm_rad = kt, kr
        return True

    def _frame_command(self, name: str, arg: str, tools: tuple[str, ...]) -> bool:
        if name == "translate-one-axis":
            self.translate_only = not self.translate_only
            self.translate_axis = -1
            return True
        if name == "tool-frame":
            if self.frame == FRAME_TOOL:
                self.frame = self.previous_frame
            else:
                if not self.tool and tools:
                    self.tool = tools[0]
                if not self.tool:
                    self.refusal = "tool-frame: the model has no tool frame"
                    return False
                self.previous_frame = self.frame
                self.frame = FRAME_TOOL
            return True
        frame, _, tool = arg.partition(":")
        code = FRAME_NAMES.index(frame)
        if code in (FRAME_TOOL, FRAME_BASE_ALIGNED):
            chosen = tool or self.tool or (tools[0] if tools else "")
            if not chosen or (tools and chosen not in tools):
                self.refusal = (f"frame:{arg}: the model has no tool {chosen!r} (tools: "
                                f"{', '.join(tools) or 'none'})")
                return False
            self.tool = chosen
        self.frame = code
        return True

    def fault(self, reason: str, t_s: float = 0.0) -> None:
        """Latch a fault: the controller stops all winches until ``reset``."""
        if self.mode != Mode.FAULT:
            self.mode = Mode.FAULT
            self.fault_reason = reason
            self.events.append((t_s, f"fault: {reason}"))
