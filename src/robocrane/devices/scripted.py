"""A scripted operator: a timeline of joystick states played on a clock.

Scripted regression tests drive the controller with this instead of a
Spaceball. It is a real :class:`~robocrane.devices.interfaces.OperatorInputDevice`:
:meth:`ScriptedOperatorInput.read` looks at the clock and reports the state the
script holds at that time, as a device that keeps sending packets would.

Timeline semantics: each :class:`ScriptStep` ``(t_s, axes, buttons)`` holds from
its time until the next step's (piecewise constant). A step with ``axes=None``
is a *dropout*: the device stops sending, so the reading keeps the last values
and its timestamp, and turns stale once ``timeout_s`` has passed. Before the
first step no packet has arrived: the reading is idle and stale. After the
last step its state holds for ever.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from robocrane.devices.interfaces import N_AXES, Clock, FloatArray, OperatorInput
from robocrane.errors import RobocraneError

DEFAULT_TIMEOUT_S = 0.25
"""Input older than this is stale (matches the default hardware profile) [s]."""
CACHE_GUARD_S = 1e-9
"""Reads this close to a change of the reading (a step, a packet, turning stale)
look it up instead of reusing the last one [s]."""


@dataclass(frozen=True, eq=False)
class ScriptStep:
    """One step of a script.

    Attributes:
        t_s: when it starts [s].
        axes: ``(6,)`` normalised command in ``[-1, 1]``, or ``None`` for a dropout.
        buttons: pressed buttons (numbered from 1).
    """

    t_s: float
    axes: FloatArray | None
    buttons: frozenset[int] = frozenset()


def _step(t_s: float, axes: ArrayLike | None, buttons: Iterable[int], where: str) -> ScriptStep:
    t = float(t_s)
    if not math.isfinite(t):
        raise RobocraneError(f"{where}: time must be finite, got {t_s!r}")
    a: FloatArray | None = None
    if axes is not None:
        a = np.array(axes, dtype=np.float64)
        if a.shape != (N_AXES,):
            raise RobocraneError(f"{where}: axes must be 6 numbers, got shape {a.shape}")
        if not np.all(np.isfinite(a)) or np.any(np.abs(a) > 1.0):
            raise RobocraneError(f"{where}: axes must be finite and within [-1, 1], got "
                                 f"{a.tolist()}")
        a.setflags(write=False)
    b = frozenset(int(x) for x in buttons)
    if any(x < 1 for x in b):
        raise RobocraneError(f"{where}: buttons are numbered from 1, got {sorted(b)}")
    return ScriptStep(t, a, b)


def _reading(t_s: float, axes: FloatArray, buttons: frozenset[int],
             stale: bool) -> OperatorInput:
    """An :class:`OperatorInput` of axes that are already a validated, read-only
    float64 ``(6,)`` array (a script step's): the same reading the constructor
    makes, without its defensive copy."""
    r = object.__new__(OperatorInput)
    object.__setattr__(r, "t_s", t_s)
    object.__setattr__(r, "axes", axes)
    object.__setattr__(r, "buttons", buttons)
    object.__setattr__(r, "stale", stale)
    return r


class ScriptedOperatorInput:
    """Plays a timeline of operator states on a clock.

    Args:
        timeline: steps as :class:`ScriptStep` or ``(t_s, axes, buttons)``
            tuples, in non-decreasing time order.
        clock: the controller's clock (normally the simulated crane's).
        timeout_s: age after which a reading is stale [s].
        packet_period_s: spacing of the simulated packets; ``0`` means every
            read sees a fresh packet (``t_s`` = now). With a period ``P`` the
            timestamp is the last multiple of ``P`` after the step's start,
            like a device that reports at a fixed rate.
        origin_s: clock time at which the script's time 0 falls (reported
            ``t_s`` values are clock times).

    Raises:
        RobocraneError: a malformed step (the message names its index).
    """

    def __init__(
        self,
        timeline: Iterable[ScriptStep | tuple[float, ArrayLike | None, Iterable[int]]],
        clock: Clock,
        *,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        packet_period_s: float = 0.0,
        origin_s: float = 0.0,
    ) -> None:
        steps: list[ScriptStep] = []
        for i, s in enumerate(timeline):
            where = f"script step {i}"
            if isinstance(s, ScriptStep):
                s = (s.t_s, s.axes, s.buttons)
            if len(s) != 3:
                raise RobocraneError(f"{where}: expected (t_s, axes, buttons), got {s!r}")
            steps.append(_step(s[0], s[1], s[2], where))
            if len(steps) > 1 and steps[-1].t_s < steps[-2].t_s:
                raise RobocraneError(f"{where}: times must not decrease "
                                     f"({steps[-1].t_s} after {steps[-2].t_s})")
        if not timeout_s > 0.0 or not packet_period_s >= 0.0:
            raise RobocraneError("timeout_s must be positive and packet_period_s not negative")
        self.steps: tuple[ScriptStep, ...] = tuple(steps)
        self._times = [s.t_s for s in steps]
        self.clock = clock
        self.timeout_s = float(timeout_s)
        self.packet_period_s = float(packet_period_s)
        self.origin_s = float(origin_s)
        # per step: the last live step at or before it (for dropouts)
        last_live: list[int] = []
        live = -1
        for i, s in enumerate(steps):
            if s.axes is not None:
                live = i
            last_live.append(live)
        self._last_live = last_live
        self._cache_key: tuple[int, float, bool] | None = None
        self._cache = OperatorInput.idle(-math.inf)
        # script times strictly between these read the cached reading without the
        # lookup below (the bounds sit CACHE_GUARD_S inside the reading's own interval,
        # so a read near an edge takes the lookup and gets exactly what it computes)
        self._cache_lo = math.inf
        self._cache_hi = -math.inf

    @classmethod
    def from_records(
        cls, records: Sequence[Mapping[str, Any]], clock: Clock, **kwargs: Any
    ) -> ScriptedOperatorInput:
        """Build from dicts ``{"t_s": ..., "axes": [...6], "buttons": [...]}``;
        ``{"t_s": ..., "dropout": true}`` is a dropout (scenario files)."""
        steps: list[ScriptStep] = []
        for i, r in enumerate(records):
            unknown = set(r) - {"t_s", "axes", "buttons", "dropout"}
            if unknown:
                raise RobocraneError(f"script step {i}: unknown field {sorted(unknown)[0]!r}")
            if "t_s" not in r:
                raise RobocraneError(f"script step {i}: missing t_s")
            dropout = bool(r.get("dropout", False))
            if dropout and "axes" in r:
                raise RobocraneError(f"script step {i}: a dropout has no axes")
            axes = None if dropout else r.get("axes", [0.0] * N_AXES)
            steps.append(_step(r["t_s"], axes, r.get("buttons", ()), f"script step {i}"))
        return cls(steps, clock, **kwargs)

    def _cache_interval(self, k: int, rel: float, packet_rel: float, stale: bool) -> None:
        """Where the reading just computed for step ``k`` at script time ``rel`` holds:
        until the next step, the next packet, or the reading turning stale."""
        if self.packet_period_s <= 0.0:  # every read is a new packet
            self._cache_lo, self._cache_hi = math.inf, -math.inf
            return
        hi = self._times[k + 1] if k + 1 < len(self._times) else math.inf
        hi = min(hi, packet_rel + self.packet_period_s)
        if not stale:
            hi = min(hi, packet_rel + self.timeout_s)
        self._cache_lo = packet_rel + CACHE_GUARD_S
        self._cache_hi = hi - CACHE_GUARD_S

    @property
    def end_s(self) -> float:
        """Start time of the last step [s] (``-inf`` for an empty script)."""
        return self._times[-1] if self._times else -math.inf

    def read(self) -> OperatorInput:
        """The script's state at the clock's current time."""
        now = self.clock.now()
        rel = now - self.origin_s
        if self._cache_lo < rel < self._cache_hi:
            return self._cache
        k = bisect.bisect_right(self._times, rel) - 1
        if k < 0:
            return OperatorInput.idle(-math.inf, stale=True)
        step = self.steps[k]
        if step.axes is not None:
            t_packet = now
            if self.packet_period_s > 0.0:
                n = math.floor((rel - step.t_s) / self.packet_period_s)
                t_packet = self.origin_s + step.t_s + n * self.packet_period_s
            stale = now - t_packet > self.timeout_s
            key = (k, t_packet, stale)
            if key != self._cache_key:  # a new packet (readings are immutable: reuse them)
                self._cache_key = key
                self._cache = _reading(t_packet, step.axes, step.buttons, stale)
            self._cache_interval(k, rel, t_packet - self.origin_s, stale)
            return self._cache
        self._cache_lo, self._cache_hi = math.inf, -math.inf
        # dropout: the last packet was sent when the dropout began
        live = self._last_live[k]
        t_last = self.origin_s + step.t_s
        if live < 0:
            return OperatorInput.idle(-math.inf, stale=True)
        src = self.steps[live]
        axes = src.axes if src.axes is not None else np.zeros(N_AXES)
        return OperatorInput(t_last, axes, src.buttons, now - t_last > self.timeout_s)
