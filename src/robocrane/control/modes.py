"""Control modes and parameters: the seed's cm and cp, buttons and front-panel commands.

The operator selects what the controller does with named *commands*, sent by
joystick buttons (through the hardware profile's button map; the seed's map by
default), by the front panel, or by a script:

======================  =====================================================
command                 effect
======================  =====================================================
``servo``               servo on: rate-position control from the current pose
``servo-off``           drives disabled, brakes on
``rate-zero``           cp := 0 (seed button 1)
``rate-down``/``-up``   cp −= / += step, bounded to [0, 1] (seed buttons 2, 3)
``translate-one-axis`` toggle translation only along one direction (button 5):
                        the direction is the dominant translation axis of the
                        first input after selecting it; rotations are ignored
``force``               toggle force control along platform Z (button 6)
``tool-frame``          toggle motion about the tool frame (button 7)
``frame:NAME``          command frame base | platform | tool | base-aligned
``stiffness``           toggle the Cartesian stiffness mode (torque control)
``home``                move to the home pose, then back to rate control
``stop``                zero commands, drives disabled, terminated (seed's stop)
``reset``               clear a latched fault or a stop (drives stay off until
                        ``servo``)
======================  =====================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

from robocrane.control.commands import (
    FRAME_BASE,
    FRAME_BASE_ALIGNED,
    FRAME_NAMES,
    FRAME_PLATFORM,
    FRAME_TOOL,
)
from robocrane.errors import RobocraneError


class Mode(IntEnum):
    """What the controller is doing (the seed's control mode cm)."""

    OFF = 0
    RATE = 1
    FORCE = 2
    STIFFNESS = 3
    HOME = 4
    STOPPED = 5
    FAULT = 6


MODE_NAMES = {m: m.name.lower() for m in Mode}

DEFAULT_BUTTONS: dict[int, str] = {
    1: "rate-zero",
    2: "rate-down",
    3: "rate-up",
    5: "translate-one-axis",
    6: "force",
    7: "tool-frame",
}
"""The seed's button map (DESIGN §4)."""

COMMANDS = (
    "servo", "servo-off", "rate-zero", "rate-down", "rate-up", "translate-one-axis", "force",
    "tool-frame", "stiffness", "home", "stop", "reset",
)


def valid_command(name: str) -> bool:
    """True for a command name this module understands (including ``frame:NAME``)."""
    if name.startswith("frame:"):
        return name[6:].split(":", 1)[0] in FRAME_NAMES
    return name in COMMANDS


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
    events: list[tuple[float, str]] = field(default_factory=list)

    def command(self, name: str, t_s: float = 0.0, tools: tuple[str, ...] = ()) -> bool:
        """Apply a named command; returns False (and changes nothing) when not allowed now.

        Raises:
            RobocraneError: unknown command name (a programming or script error,
                checked before the loop by the callers that take user input).
        """
        if not valid_command(name):
            raise RobocraneError(f"unknown command {name!r}; commands: {', '.join(COMMANDS)}, "
                                 f"frame:{'|'.join(FRAME_NAMES)}")
        m = self.mode
        ok = True
        if name == "reset":
            if m in (Mode.FAULT, Mode.STOPPED):
                self.mode = Mode.OFF
                self.fault_reason = ""
            else:
                ok = False
        elif m in (Mode.FAULT, Mode.STOPPED):
            ok = False  # only reset leaves a latched fault or a stop
        elif name == "servo":
            self.mode = Mode.RATE if m in (Mode.OFF, Mode.HOME) else m
        elif name == "servo-off":
            self.mode = Mode.OFF
        elif name == "stop":
            self.mode = Mode.STOPPED
        elif name == "rate-zero":
            self.rate = 0.0
        elif name == "rate-down":
            self.rate = max(0.0, round(self.rate - self.rate_step, 9))
        elif name == "rate-up":
            self.rate = min(1.0, round(self.rate + self.rate_step, 9))
        elif m == Mode.OFF:
            ok = name.startswith("frame:") or name in ("translate-one-axis", "tool-frame")
            if ok:
                self._frame_command(name, tools)
        elif name == "force":
            self.mode = Mode.RATE if m == Mode.FORCE else Mode.FORCE
        elif name == "stiffness":
            self.mode = Mode.RATE if m == Mode.STIFFNESS else Mode.STIFFNESS
        elif name == "home":
            self.mode = Mode.HOME
        else:
            ok = self._frame_command(name, tools)
        if ok:
            self.events.append((t_s, f"{name} -> {MODE_NAMES[self.mode]}"))
        return ok

    def _frame_command(self, name: str, tools: tuple[str, ...]) -> bool:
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
                    return False
                self.previous_frame = self.frame
                self.frame = FRAME_TOOL
            return True
        frame = name[6:]
        tool = ""
        if ":" in frame:
            frame, tool = frame.split(":", 1)
        code = {"base": FRAME_BASE, "platform": FRAME_PLATFORM, "tool": FRAME_TOOL,
                "base-aligned": FRAME_BASE_ALIGNED}[frame]
        if code in (FRAME_TOOL, FRAME_BASE_ALIGNED):
            chosen = tool or self.tool or (tools[0] if tools else "")
            if not chosen or (tools and chosen not in tools):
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
