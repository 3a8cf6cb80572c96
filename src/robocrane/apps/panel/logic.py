"""The panel's logic, without a browser: who holds control, which buttons are lit, the
scopes' sliding window, the cables' colours.

Nothing here imports viser; :mod:`robocrane.apps.panel.app` puts it on the page.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robocrane.control.modes import FRAME_NAMES, Mode
from robocrane.poses import log_so3

FloatArray = NDArray[np.float64]

SCOPE_WINDOW_S = 10.0
"""The scopes' sliding window [s]."""


# -- the buttons ---------------------------------------------------------------------------
@dataclass(frozen=True)
class PanelButton:
    """One button of the left column: its label, the command it sends, and when it is lit
    (from a decoded snapshot row)."""

    label: str
    command: str
    hint: str
    lit: Callable[[dict[str, Any]], bool]


MODE_BY_VALUE = {int(m): m for m in Mode}


def row_mode(row: dict[str, Any]) -> Mode:
    """The :class:`Mode` of a decoded snapshot row."""
    return MODE_BY_VALUE[int(row["mode"])]


_mode = row_mode


def _frame(row: dict[str, Any]) -> str:
    return FRAME_NAMES[int(row["frame"])]


BUTTONS: tuple[PanelButton, ...] = (
    # the seed's six (Fig. 6) first, then the rest of the command list
    PanelButton("Servo on", "servo", "rate-position control from the current pose",
                lambda r: _mode(r).moves),
    PanelButton("Rate zero", "rate-zero", "the rate (throttle) to 0",
                lambda r: float(r["rate"]) == 0.0),
    PanelButton("Force control", "force", "toggle force control along platform Z",
                lambda r: _mode(r) == Mode.FORCE),
    PanelButton("Platform frame", "frame:platform", "commands in the platform frame",
                lambda r: _frame(r) == "platform"),
    PanelButton("Home", "home", "move to the home pose, then rate control",
                lambda r: _mode(r) == Mode.HOME),
    PanelButton("Stop", "stop", "zero commands, drives disabled, terminated",
                lambda r: _mode(r) == Mode.STOPPED),
    PanelButton("Base frame", "frame:base", "commands in the base frame (the default)",
                lambda r: _frame(r) == "base"),
    PanelButton("Tool frame", "tool-frame", "toggle motion about the tool frame",
                lambda r: _frame(r) == "tool"),
    PanelButton("Base-aligned at tool", "frame:base-aligned",
                "base-parallel axes through the tool point",
                lambda r: _frame(r) == "base-aligned"),
    PanelButton("One axis", "translate-one-axis", "toggle translation along one direction",
                lambda r: bool(r["translate_only"])),
    PanelButton("Stiffness", "stiffness", "toggle the Cartesian stiffness mode (torque)",
                lambda r: _mode(r) == Mode.STIFFNESS),
    PanelButton("Rate −", "rate-down", "the rate down by one step", lambda r: False),
    PanelButton("Rate +", "rate-up", "the rate up by one step", lambda r: False),
    PanelButton("Servo off", "servo-off", "drives disabled, brakes on",
                lambda r: _mode(r) == Mode.OFF),
)
"""The left column: every command of :data:`robocrane.control.modes.COMMANDS` that takes
no number (the numeric ones are the parameter fields and the go-to preview), plus reset
beside the status line."""


def lit_buttons(row: dict[str, Any]) -> list[bool]:
    """Which of :data:`BUTTONS` are lit for a decoded snapshot row."""
    return [b.lit(row) for b in BUTTONS]


# -- control: one browser at a time -------------------------------------------------------
class ControlLock:
    """Which browser holds control: the one that took it, until it releases it or
    disconnects; the others watch. Thread-safe (viser calls back from a pool)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.holder: int | None = None
        self.names: dict[int, str] = {}

    def connect(self, client_id: int, name: str) -> None:
        with self._lock:
            self.names[client_id] = name

    def disconnect(self, client_id: int) -> bool:
        """Forget a browser; True when it held control (now free)."""
        with self._lock:
            self.names.pop(client_id, None)
            if self.holder == client_id:
                self.holder = None
                return True
            return False

    def take(self, client_id: int) -> tuple[bool, str]:
        """``(True, "")`` when ``client_id`` now holds control, else ``(False, why)``."""
        with self._lock:
            if self.holder is None or self.holder == client_id:
                self.holder = client_id
                return True, ""
            return False, f"{self.names.get(self.holder, 'another browser')} holds control"

    def release(self, client_id: int) -> bool:
        with self._lock:
            if self.holder == client_id:
                self.holder = None
                return True
            return False

    def may_command(self, client_id: int | None) -> tuple[bool, str]:
        """Whether a browser may command now, and why not."""
        with self._lock:
            if client_id is not None and self.holder == client_id:
                return True, ""
            if self.holder is None:
                return False, "take control first (nobody holds it)"
            return False, (f"read-only: {self.names.get(self.holder, 'another browser')} "
                           "holds control")

    def describe(self, client_id: int | None = None) -> str:
        with self._lock:
            if self.holder is None:
                return "nobody (watching only)"
            name = self.names.get(self.holder, f"browser {self.holder}")
            return f"{name} (you)" if client_id == self.holder else name


# -- the scopes ----------------------------------------------------------------------------
class ScopeBuffer:
    """The last :data:`SCOPE_WINDOW_S` of snapshot rows, as the scopes' series.

    Positions and orientations are shown relative to the first row in the window (so a
    1 cm move fills the scope), cable lengths relative to each cable's measured length
    there.
    """

    def __init__(self, layout: Any, window_s: float = SCOPE_WINDOW_S,
                 capacity: int = 4096) -> None:
        self.layout = layout
        self.window_s = float(window_s)
        self.rows = np.zeros((0, layout.width))
        self.capacity = int(capacity)
        self._slot = {f.name: (f.offset, f.size) for f in layout.fields}

    def extend(self, rows: FloatArray) -> None:
        if len(rows) == 0:
            return
        data = np.vstack([self.rows, rows]) if len(self.rows) else np.array(rows)
        t = data[:, self._slot["t_s"][0]]
        keep = t >= t[-1] - self.window_s
        # (a clock that went back — a new run — starts the window afresh)
        back = np.flatnonzero(np.diff(t) < 0)
        if len(back):
            keep[: back[-1] + 1] = False
        self.rows = data[keep][-self.capacity:]

    def column(self, name: str) -> FloatArray:
        off, size = self._slot[name]
        return self.rows[:, off:off + size] if size > 1 else self.rows[:, off]

    def __len__(self) -> int:
        return len(self.rows)

    def series(self, max_points: int = 300) -> dict[str, Any]:
        """The scopes' data: ``t`` (s, the newest at 0) and each chart's columns."""
        n = len(self.rows)
        if n == 0:
            return {}
        step = max(1, math.ceil(n / max_points))
        idx = np.arange(n - 1, -1, -step)[::-1]
        t = self.column("t_s")
        pose = self.column("pose_est").reshape(-1, 4, 4)
        lengths_ref = self.column("lengths_meas")[0]
        p0 = pose[0, :3, 3]
        r0 = pose[0, :3, :3]
        rot = np.array([log_so3(r0.T @ pose[k, :3, :3]) for k in idx])
        cells = self.column("t_meas")[idx]
        tensions = cells if np.all(np.isfinite(cells)) else self.column("tensions_cmd")[idx]
        return {
            "t": t[idx] - t[-1],
            "lengths_cmd_mm": (self.column("lengths_cmd")[idx] - lengths_ref) * 1e3,
            "lengths_meas_mm": (self.column("lengths_meas")[idx] - lengths_ref) * 1e3,
            "tensions_n": tensions,
            "tensions_measured": bool(np.all(np.isfinite(cells))),
            "position_mm": (pose[idx, :3, 3] - p0) * 1e3,
            "orientation_deg": np.degrees(rot),
            "force_n": self.column("force_z_n")[idx],
            "force_setpoint_n": self.column("force_setpoint_n")[idx],
            "window_start_xyz": p0,
            "t_newest": float(t[-1]),
        }


# -- colours -------------------------------------------------------------------------------
def margin_colour(tension: float, t_min: float, t_max: float) -> tuple[float, float, float]:
    """A cable's colour by its tension margin: green in the middle of ``[t_min, t_max]``,
    through yellow to red at a limit; magenta beyond a limit (or unknown)."""
    if not math.isfinite(tension) or tension < t_min or tension > t_max:
        return (0.85, 0.0, 0.85)
    half = 0.5 * (t_max - t_min)
    m = min(tension - t_min, t_max - tension) / half if half > 0 else 0.0
    m = max(0.0, min(1.0, m * 3.0))  # full green from a third of the half range on
    if m >= 0.5:
        return (2.0 * (1.0 - m), 0.75, 0.1)
    return (0.9, 1.5 * m, 0.1)


def format_pose(xyzrpy: FloatArray) -> str:
    """A pose as the target field shows it: X Y Z [m], RX RY RZ [deg]."""
    x, y, z, rx, ry, rz = (float(v) for v in xyzrpy)
    return (f"{x:.3f}, {y:.3f}, {z:.3f}, {math.degrees(rx):.1f}, {math.degrees(ry):.1f}, "
            f"{math.degrees(rz):.1f}")


def mode_line(row: dict[str, Any], tool: str) -> str:
    """The current mode in words ("RATE · frame base · rate 0.50")."""
    m = _mode(row)
    frame = _frame(row)
    if frame in ("tool", "base-aligned") and tool:
        frame = f"{frame}:{tool}"
    extra = " · one axis" if row["translate_only"] else ""
    return f"{m.label.upper()} · frame {frame} · rate {float(row['rate']):.2f}{extra}"


__all__ = ["BUTTONS", "SCOPE_WINDOW_S", "ControlLock", "PanelButton", "ScopeBuffer",
           "format_pose", "lit_buttons", "margin_colour", "mode_line", "row_mode"]
