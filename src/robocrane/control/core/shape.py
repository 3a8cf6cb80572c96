"""Shape: jerk-limited, phase-synchronised winch set-points (ruckig) (DESIGN §4, step 6).

Each cycle the controller hands the six target cable lengths of the verified
commanded pose (and the QP's cable speeds as target velocities); ruckig
computes, from its own current state, a jerk-limited trajectory towards them
with phase synchronisation — so the six winches keep their ratios and the
platform its direction — and this module returns the first cycle of it as
the set-points for the drives. Limits come from the model (cable speed,
acceleration, jerk). ruckig's free version enforces no position limits and in
velocity mode ignores the velocity limit: those are the QP's job.

The generator is ruckig's Python binding: a same-run A/B against a native build
of the same ruckig sources called from compiled code measured 17.1 against
18.1 µs for the shape stage (1.1×, about 2 % of the cycle) — not worth a
compiler step in the set-up.
"""

from __future__ import annotations

import struct

import numpy as np
from numpy.typing import NDArray
from ruckig import InputParameter, OutputParameter, Result, Ruckig, RuckigError, Synchronization

from robocrane._jit import exact_array
from robocrane.control.core.check import SNAP_M_S
from robocrane.crane import Crane
from robocrane.errors import RobocraneError

FloatArray = NDArray[np.float64]

PROFILE_OK = 0
PROFILE_FINISHED = 1
PROFILE_ERROR = 2


_SIX = struct.Struct("=6d")
"""Six native float64 (the set-point arrays' bytes)."""

_WORKING = Result.Working
_FINISHED = Result.Finished


class WinchProfiles:
    """Six-DOF ruckig generator for the cable lengths, preallocated once.

    Args:
        crane: supplies the cable speed, acceleration and jerk limits.
        dt: control period [s].
        setpoints: optional C-contiguous float64 ``(6,)`` arrays (position, velocity,
            acceleration) for the set-points (e.g. views into the controller's state).
        targets: optional C-contiguous float64 ``(6,)`` arrays (target lengths,
            target speeds) that :meth:`advance` reads; by default its own, which
            :meth:`update` fills.

    Raises:
        RobocraneError: bad storage.
    """

    def __init__(self, crane: Crane, dt: float,
                 setpoints: tuple[FloatArray, FloatArray, FloatArray] | None = None,
                 targets: tuple[FloatArray, FloatArray] | None = None) -> None:
        lim = crane.limits
        assert lim is not None  # validated by the controller's constructor
        self.dt = float(dt)
        if setpoints is None:
            setpoints = (np.zeros(6), np.zeros(6), np.zeros(6))
        if targets is None:
            targets = (np.zeros(6), np.zeros(6))
        for a in (*setpoints, *targets):
            if not exact_array(a, np.float64, (6,)):
                raise RobocraneError("profile storage must be writeable C-contiguous float64 "
                                     "arrays of shape (6,)")
        self.target_position, self.target_velocity = targets
        self.position, self._velocity, self._acceleration = setpoints
        self.position[:] = 0.0
        self._velocity[:] = 0.0
        self._acceleration[:] = 0.0
        self._calculation_us = 0.0
        limits = (lim.cable_speed_m_s, lim.cable_accel_m_s2, lim.cable_jerk_m_s3)
        # (velocity, acceleration and the duration are copied out of ruckig only when
        # asked for — the position output needs none of them)
        self._fresh = False
        self._otg = Ruckig(6, self.dt)
        self._inp = InputParameter(6)
        self._out = OutputParameter(6)
        self._inp.max_velocity = [limits[0]] * 6
        self._inp.max_acceleration = [limits[1]] * 6
        self._inp.max_jerk = [limits[2]] * 6
        self._inp.synchronization = Synchronization.Phase
        # ruckig hands its outputs over as lists: packing them straight into the arrays'
        # bytes is several times cheaper than numpy's conversion of a list
        self._pos_bytes = memoryview(self.position.data).cast("B")
        self._pos_view = self._pos_bytes.cast("d")
        self._vel_bytes = memoryview(self._velocity.data).cast("B")
        self._acc_bytes = memoryview(self._acceleration.data).cast("B")

    @property
    def velocity(self) -> FloatArray:
        """Set-point cable speeds of the current cycle [m/s]."""
        if self._fresh:
            self._copy_out()
        return self._velocity

    @property
    def acceleration(self) -> FloatArray:
        """Set-point cable accelerations of the current cycle [m/s²]."""
        if self._fresh:
            self._copy_out()
        return self._acceleration

    @property
    def calculation_us(self) -> float:
        """ruckig's own duration of the last calculation [µs]."""
        if self._fresh:
            self._copy_out()
        return self._calculation_us

    def _copy_out(self) -> None:
        out = self._out
        _SIX.pack_into(self._vel_bytes, 0, *out.new_velocity)
        _SIX.pack_into(self._acc_bytes, 0, *out.new_acceleration)
        self._calculation_us = float(out.calculation_duration)
        self._fresh = False

    def reset(self, lengths: FloatArray) -> None:
        """Start at rest at ``lengths`` [m] (e.g. the measured lengths when servo turns on)."""
        self.position[:] = lengths
        self._velocity[:] = 0.0
        self._acceleration[:] = 0.0
        self._fresh = False
        self._inp.current_position = self.position.tolist()
        self._inp.current_velocity = [0.0] * 6
        self._inp.current_acceleration = [0.0] * 6

    def update(self, target_position: FloatArray, target_velocity: FloatArray) -> int:
        """Set the targets (speeds below :data:`SNAP_M_S` snapped to zero) and
        :meth:`advance` one cycle towards them."""
        self.target_position[:] = target_position
        v = self.target_velocity
        v[:] = target_velocity
        v[np.abs(v) < SNAP_M_S] = 0.0
        return self.advance()

    def advance(self) -> int:
        """One cycle towards the target arrays' current contents (target speeds already
        snapped to zero below :data:`SNAP_M_S`: the controller's check stage does it in
        compiled code); set-points land in :attr:`position`.

        Returns:
            ``PROFILE_OK``, ``PROFILE_FINISHED`` (target reached) or
            ``PROFILE_ERROR`` (ruckig rejected the input; the set-points hold).
        """
        inp = self._inp
        inp.target_position = self.target_position.tolist()
        inp.target_velocity = self.target_velocity.tolist()
        out = self._out
        try:
            res = self._otg.update(inp, out)
        except RuckigError:
            res = Result.Error
        if res is not _WORKING and res is not _FINISHED:
            return self._time_synchronised(inp, res)
        # (six subscript stores: about half of struct.pack_into's cost in the cycle)
        pv = self._pos_view
        pv[0], pv[1], pv[2], pv[3], pv[4], pv[5] = out.new_position
        self._fresh = True
        out.pass_to_input(inp)
        return PROFILE_FINISHED if res is _FINISHED else PROFILE_OK

    def _time_synchronised(self, inp: InputParameter, res: Result) -> int:
        """Phase synchronisation can fail on degenerate (near-zero) motions: fall back to
        time synchronisation for this cycle."""
        inp.synchronization = Synchronization.Time
        try:
            res = self._otg.update(inp, self._out)
        except RuckigError:
            res = Result.Error
        finally:
            inp.synchronization = Synchronization.Phase
        if res is not _WORKING and res is not _FINISHED:
            return PROFILE_ERROR
        out = self._out
        _SIX.pack_into(self._pos_bytes, 0, *out.new_position)
        self._fresh = True
        out.pass_to_input(inp)
        return PROFILE_FINISHED if res is _FINISHED else PROFILE_OK
