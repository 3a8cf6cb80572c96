"""Clocks: the controller's notion of time.

* :class:`MonotonicClock` for hardware: ``time.monotonic()``, and
  :meth:`~MonotonicClock.sleep_until` really sleeps. Devices that stamp their
  readings (the Spaceball's :class:`~robocrane.devices.interfaces.OperatorInput`)
  use the same ``time.monotonic()`` seconds, so stale input can be detected.
* :class:`SimulatedClock` for simulation: time is the plant's; sleeping
  until ``t`` *advances the plant* to ``t``, so a simulated run is
  deterministic and as fast as the physics allows.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

from robocrane.errors import RobocraneError

SPIN_S = 0.0005
"""Last stretch of :meth:`MonotonicClock.sleep_until` spent polling instead of
sleeping (the OS sleep overshoots by up to about a scheduler tick) [s]."""


class MonotonicClock:
    """Wall time from ``time.monotonic()`` [s]."""

    def now(self) -> float:
        """``time.monotonic()`` [s]."""
        return time.monotonic()

    def sleep_until(self, t_s: float) -> None:
        """Sleep until ``time.monotonic() >= t_s`` (returns at once if past)."""
        while True:
            remaining = t_s - time.monotonic()
            if remaining <= 0.0:
                return
            if remaining > SPIN_S:
                time.sleep(remaining - SPIN_S)


@runtime_checkable
class TimeSource(Protocol):
    """Something that owns simulated time and can be advanced (the plant)."""

    @property
    def time_s(self) -> float:
        """Current simulated time [s]."""
        ...

    def advance_to(self, t_s: float) -> None:
        """Run until the simulated time reaches ``t_s`` [s]."""
        ...


class SimulatedClock:
    """Simulated time, driven by a :class:`TimeSource` (the simulated crane).

    Without a source the clock keeps its own time, which only
    :meth:`sleep_until` (or :meth:`advance`) moves — useful for tests of
    devices that need a clock but no plant.

    Args:
        source: the plant that owns time; ``None`` for a free-standing clock.
        start_s: initial time of a free-standing clock [s].
    """

    def __init__(self, source: TimeSource | None = None, start_s: float = 0.0) -> None:
        self._source = source
        self._t = float(start_s)

    def now(self) -> float:
        """Current simulated time [s]."""
        return self._source.time_s if self._source is not None else self._t

    def sleep_until(self, t_s: float) -> None:
        """Advance the simulation to ``t_s`` (nothing happens if it has passed)."""
        if t_s <= self.now():
            return
        if self._source is not None:
            self._source.advance_to(t_s)
        else:
            self._t = float(t_s)

    def advance(self, dt_s: float) -> None:
        """Advance by ``dt_s`` seconds (``dt_s >= 0``)."""
        if not dt_s >= 0.0:
            raise RobocraneError(f"cannot advance a clock by {dt_s} s")
        self.sleep_until(self.now() + dt_s)


class PacedClock:
    """Wall time that also drives a simulated plant: a simulated crane run in
    real time (the ``monotonic`` clock with ``sim`` drives, e.g. for a demo with a
    real Spaceball).

    :meth:`now` is ``time.monotonic()`` (so hardware input timestamps compare
    with it); :meth:`sleep_until` sleeps until ``t_s`` and then advances the
    plant to ``t_s − origin_s``, its own time axis starting at ``origin_s``.
    If the plant cannot keep up the loop simply runs late.
    """

    def __init__(self, source: TimeSource, origin_s: float | None = None) -> None:
        self._source = source
        self._wall = MonotonicClock()
        self.origin_s = time.monotonic() - source.time_s if origin_s is None else float(origin_s)

    def now(self) -> float:
        """``time.monotonic()`` [s]."""
        return self._wall.now()

    def sleep_until(self, t_s: float) -> None:
        """Sleep until ``t_s`` (wall), then bring the plant to the same instant."""
        self._wall.sleep_until(t_s)
        self._source.advance_to(t_s - self.origin_s)
