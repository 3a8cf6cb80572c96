"""Jerk-limited, phase-synchronised winch set-points (ruckig).

Each cycle the controller hands the six target cable lengths of the verified
commanded pose (and the QP's cable speeds as target velocities); ruckig
computes, from its own current state, a jerk-limited trajectory towards them
with phase synchronisation — so the six winches keep their ratios and the
platform its direction — and this module returns the first cycle of it as
the set-points for the drives. Limits come from the model (cable speed,
acceleration, jerk). ruckig's free version enforces no position limits and in
velocity mode ignores the velocity limit: those are the QP's job.
"""

from __future__ import annotations

import struct

import numpy as np
from numpy.typing import NDArray
from ruckig import InputParameter, OutputParameter, Result, Ruckig, RuckigError, Synchronization

from robocrane.crane import Crane

FloatArray = NDArray[np.float64]

SNAP_M_S = 1e-9
"""Target speeds below this are treated as zero (ruckig's phase synchronisation
rejects some motions of ~1e-15 m/s) [m/s]."""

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
    """

    def __init__(self, crane: Crane, dt: float, position: FloatArray | None = None) -> None:
        """``position``: optional C-contiguous float64 ``(6,)`` storage for the set-points
        (e.g. a view into the controller's packed state)."""
        lim = crane.limits
        assert lim is not None  # validated by the controller's constructor
        self.dt = float(dt)
        self._otg = Ruckig(6, self.dt)
        self._inp = InputParameter(6)
        self._out = OutputParameter(6)
        self._inp.max_velocity = [lim.cable_speed_m_s] * 6
        self._inp.max_acceleration = [lim.cable_accel_m_s2] * 6
        self._inp.max_jerk = [lim.cable_jerk_m_s3] * 6
        self._inp.synchronization = Synchronization.Phase
        self.position = np.zeros(6) if position is None else position
        self.position[:] = 0.0
        self._velocity = np.zeros(6)
        self._acceleration = np.zeros(6)
        # ruckig hands its outputs over as lists: packing them straight into the arrays'
        # bytes is several times cheaper than numpy's conversion of a list
        self._pos_bytes = memoryview(self.position.data).cast("B")
        self._pos_view = self._pos_bytes.cast("d")
        self._vel_bytes = memoryview(self._velocity.data).cast("B")
        self._acc_bytes = memoryview(self._acceleration.data).cast("B")
        # velocity and acceleration are copied out of ruckig only when asked for (the
        # position output needs neither)
        self._fresh = False
        self.calculation_us = 0.0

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

    def _copy_out(self) -> None:
        _SIX.pack_into(self._vel_bytes, 0, *self._out.new_velocity)
        _SIX.pack_into(self._acc_bytes, 0, *self._out.new_acceleration)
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
        """Advance one cycle towards the target state; set-points land in :attr:`position`.

        Returns:
            ``PROFILE_OK``, ``PROFILE_FINISHED`` (target reached) or
            ``PROFILE_ERROR`` (ruckig rejected the input; the set-points hold).
        """
        return self._update(target_position.tolist(),
                            [0.0 if abs(v) < SNAP_M_S else v for v in target_velocity.tolist()])

    def update_snapped(self, target_position: FloatArray, target_velocity: FloatArray) -> int:
        """:meth:`update` for target speeds already snapped to zero below :data:`SNAP_M_S`
        (the controller's check stage does it in compiled code)."""
        # (the cycle's path: :meth:`_update` written out in this one frame)
        inp = self._inp
        inp.target_position = target_position.tolist()
        inp.target_velocity = target_velocity.tolist()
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
        self.calculation_us = out.calculation_duration
        out.pass_to_input(inp)
        return PROFILE_FINISHED if res is _FINISHED else PROFILE_OK

    def _update(self, target_position: list[float], target_velocity: list[float]) -> int:
        inp = self._inp
        inp.target_position = target_position
        inp.target_velocity = target_velocity
        try:
            res = self._otg.update(inp, self._out)
        except RuckigError:
            res = Result.Error
        if res is not _WORKING and res is not _FINISHED:
            return self._time_synchronised(inp, res)
        return self._accept(res)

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
        return self._accept(res)

    def _accept(self, res: Result) -> int:
        """Take the new state: set-points out, ruckig's output becomes its next input."""
        out = self._out
        _SIX.pack_into(self._pos_bytes, 0, *out.new_position)
        self._fresh = True
        self.calculation_us = out.calculation_duration
        out.pass_to_input(self._inp)
        return PROFILE_FINISHED if res is _FINISHED else PROFILE_OK
