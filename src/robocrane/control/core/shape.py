"""Shape: the desired platform twist made jerk-limited and phase-synchronised (ruckig),
before the QP (DESIGN §4).

The operator's stick, a button or a mode switch changes the desired twist in a step;
the drives must see a smooth motion. :class:`TwistProfile` runs ruckig's velocity
interface on the six twist components ``ξ = (v, ω)``: from the current twist and its
rate it moves towards the target twist within the model's platform acceleration and
jerk limits (``platform_accel_m_s2``, ``platform_jerk_m_s3`` and their angular
counterparts), phase-synchronised, so that all six components change in proportion
and the twist keeps its direction (no motion opposite to the command at a start, no
sideways drift while it builds up or dies away). The QP then tracks the shaped twist
and keeps every limit; the exact check verifies the pose that results; the set-points
are the cable lengths of that pose (:mod:`robocrane.control.core.check`): what is
driven is what was verified.

When the QP had to take a slower twist (a limit in the way), :meth:`TwistProfile.
follow` scales the profile's twist down to the part of it the platform did make — its
direction stays the operator's — so the shaping goes on from where the platform is,
not from a motion it did not make, and a limit that gives way later does not release
a jump.
"""

from __future__ import annotations

import math
import struct

import numpy as np
from numpy.typing import NDArray
from ruckig import (
    ControlInterface,
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
)

from robocrane._jit import exact_array
from robocrane.crane import Crane
from robocrane.errors import RobocraneError

FloatArray = NDArray[np.float64]

PROFILE_OK = 0
PROFILE_FINISHED = 1
PROFILE_ERROR = 2

FOLLOW_CYCLES = 1.0
"""A twist taken that differs from the shaped one by more than the profile's largest
change in this many cycles (``a_max·dt`` per component) re-seeds the profile: a limit
held the platform back. Less is the QP's tracking (its smoothness term lags the shaped
twist by a fraction of a cycle's change); re-seeding from that every cycle would feed
the lag back into the profile's own acceleration and slow every start."""

_SIX = struct.Struct("=6d")
_WORKING = Result.Working
_FINISHED = Result.Finished


class TwistProfile:
    """Six-DOF ruckig shaping of the desired twist, preallocated once.

    Args:
        crane: supplies the platform's acceleration and jerk limits.
        dt: control period [s].
        target: C-contiguous float64 ``(6,)``: the twist to move towards (read by
            :meth:`advance`).
        out: C-contiguous float64 ``(6,)``: the shaped twist (written by :meth:`advance`).

    Raises:
        RobocraneError: bad storage.
    """

    def __init__(self, crane: Crane, dt: float, target: FloatArray, out: FloatArray) -> None:
        lim = crane.limits
        assert lim is not None  # validated by the controller's constructor
        for a in (target, out):
            if not exact_array(a, np.float64, (6,)):
                raise RobocraneError("profile storage must be writeable C-contiguous float64 "
                                     "arrays of shape (6,)")
        self.dt = float(dt)
        self.target, self.out = target, out
        self.max_acceleration = np.array([lim.platform_accel_m_s2] * 3
                                         + [lim.platform_angular_accel_rad_s2] * 3)
        self.max_jerk = np.array([lim.platform_jerk_m_s3] * 3
                                 + [lim.platform_angular_jerk_rad_s3] * 3)
        self._otg = Ruckig(6, self.dt)
        self._inp = InputParameter(6)
        self._out = OutputParameter(6)
        inp = self._inp
        inp.control_interface = ControlInterface.Velocity
        inp.synchronization = Synchronization.Phase
        inp.max_acceleration = self.max_acceleration.tolist()
        inp.max_jerk = self.max_jerk.tolist()
        self._zeros = [0.0] * 6
        self._acc = np.zeros(6)
        self._out_bytes = memoryview(out.data).cast("B")
        self._out_view = self._out_bytes.cast("d")
        self.calculation_us = 0.0
        self.reset()

    @property
    def acceleration(self) -> FloatArray:
        """The shaped twist's rate of the last cycle [m/s², rad/s²]."""
        self._acc[:] = self._inp.current_acceleration
        return self._acc

    def reset(self, twist: FloatArray | None = None, rate: FloatArray | None = None) -> None:
        """Start from ``twist`` (at rest when None) changing at ``rate`` (zero when None;
        clipped to the acceleration limits)."""
        inp = self._inp
        inp.current_position = self._zeros
        inp.current_velocity = self._zeros if twist is None else [float(x) for x in twist]
        if rate is None:
            inp.current_acceleration = self._zeros
        else:
            a = self.max_acceleration
            inp.current_acceleration = [min(a[i], max(-a[i], float(rate[i])))
                                        for i in range(6)]
        inp.target_acceleration = self._zeros
        self.out[:] = 0.0 if twist is None else twist

    def advance(self) -> int:
        """One cycle towards :attr:`target`; the shaped twist lands in :attr:`out`.

        Returns:
            ``PROFILE_OK``, ``PROFILE_FINISHED`` (the target twist is reached) or
            ``PROFILE_ERROR`` (ruckig rejected the input, e.g. a non-finite target;
            the shaped twist then holds).
        """
        inp = self._inp
        inp.target_velocity = self.target.tolist()
        out = self._out
        try:
            res = self._otg.update(inp, out)
        except RuckigError:
            res = Result.Error
        if res is not _WORKING and res is not _FINISHED:
            res = self._time_synchronised(inp)
            if res is None:
                return PROFILE_ERROR
        v = self._out_view
        v[0], v[1], v[2], v[3], v[4], v[5] = out.new_velocity
        self.calculation_us = out.calculation_duration
        out.pass_to_input(inp)
        return PROFILE_FINISHED if res is _FINISHED else PROFILE_OK

    def _time_synchronised(self, inp: InputParameter) -> Result | None:
        """Phase synchronisation can fail on degenerate motions: time synchronisation
        for this cycle (None when that fails too)."""
        inp.synchronization = Synchronization.Time
        try:
            res = self._otg.update(inp, self._out)
        except RuckigError:
            res = Result.Error
        finally:
            inp.synchronization = Synchronization.Phase
        return res if res is _WORKING or res is _FINISHED else None

    def follow(self, taken: FloatArray, previous: FloatArray) -> None:
        """After the QP and the check: when the twist ``taken`` this cycle fell short of
        the shaped one by more than the profile's change in :data:`FOLLOW_CYCLES`
        cycles, go on from the share of the shaped twist that was taken (its
        projection on the shaped twist, components weighed by their acceleration limits,
        between 0 and 1), at zero rate: the direction stays the shaped one (a limit may
        slow the command, not turn it). ``previous``: the twist taken the cycle before
        (unused: the rate restarts from zero)."""
        out = self.out
        a = self.max_acceleration
        tol = FOLLOW_CYCLES * self.dt
        for i in range(6):
            if abs(taken[i] - out[i]) > tol * a[i]:
                break
        else:
            return
        num = 0.0
        den = 0.0
        for i in range(6):
            u = out[i] / a[i]
            num += u * taken[i] / a[i]
            den += u * u
        share = 0.0 if den <= 0.0 else min(1.0, max(0.0, num / den))
        inp = self._inp
        inp.current_velocity = [share * x for x in out]
        inp.current_acceleration = self._zeros

    def stopping_distance(self) -> float:
        """How far the platform origin travels from now until the shaped twist is zero,
        at the limits (a braking profile from the current state) [m]."""
        otg = Ruckig(6, self.dt)
        inp = InputParameter(6)
        inp.control_interface = ControlInterface.Velocity
        inp.synchronization = Synchronization.Phase
        inp.max_acceleration = self.max_acceleration.tolist()
        inp.max_jerk = self.max_jerk.tolist()
        inp.current_position = self._zeros
        inp.current_velocity = list(self._inp.current_velocity)
        inp.current_acceleration = list(self._inp.current_acceleration)
        inp.target_velocity = self._zeros
        out = OutputParameter(6)
        travel = 0.0
        for _ in range(100000):
            res = otg.update(inp, out)
            travel += math.hypot(*out.new_velocity[:3]) * self.dt
            out.pass_to_input(inp)
            if res is not _WORKING:
                break
        return travel


__all__ = ["PROFILE_ERROR", "PROFILE_FINISHED", "PROFILE_OK", "TwistProfile"]
