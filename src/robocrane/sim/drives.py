"""The emulated servo boards behind the device interfaces.

:class:`SimWinchDrives` implements :class:`~robocrane.devices.interfaces.WinchDrives`
and :class:`SimTorqueOutput` the D/A path, both on a
:class:`~robocrane.sim.plant.SimulatedCrane`. They validate shapes (a
programming error raises) and hand the values to the compiled handlers of
:mod:`robocrane.sim.boards`, which refuse bad values per drive with
:attr:`~robocrane.devices.interfaces.DriveFault.COMMAND` and set the board
state the physics loop runs every servo cycle; they never step the plant.

Mode changes are bumpless (the reference starts at the current count and
speed, the integrator at the applied torque). Enabling a drive pre-loads its
integrator with the torque that holds the current cable tension (the "torque
proving" a crane drive does before it releases the brake), so the platform
does not dip.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from robocrane.devices.interfaces import N_DRIVES, DriveStatus, FloatArray, IntArray
from robocrane.errors import RobocraneError
from robocrane.sim import boards

if TYPE_CHECKING:
    from robocrane.sim.plant import SimulatedCrane


_DTYPES: dict[type, np.dtype] = {np.float64: np.dtype(np.float64), np.int64: np.dtype(np.int64)}


def _vector(x: object, name: str, dtype: type = np.float64) -> np.ndarray:
    if type(x) is np.ndarray and x.dtype is _DTYPES[dtype] and x.shape == (N_DRIVES,):
        return x  # (the common case, without np.asarray's conversion machinery)
    a: np.ndarray = np.asarray(x, dtype=dtype)
    if a.shape != (N_DRIVES,):
        raise RobocraneError(f"{name} must have shape (6,), got {a.shape}")
    return a


class SimWinchDrives:
    """Six emulated servo boards (see :class:`~robocrane.devices.interfaces.WinchDrives`)."""

    def __init__(self, plant: SimulatedCrane) -> None:
        self._plant = plant
        self._par, self._st, self._ist = plant.params, plant.state, plant.istate
        bits = plant.counter_bits
        self._bits = bits
        # (plain ints: numba types them as int64 like np.int64, but unboxes them faster)
        self._mask = -1 if bits >= 64 else (1 << bits) - 1
        self._half = 0 if bits >= 64 else 1 << (bits - 1)
        self._noise = np.zeros(N_DRIVES)
        limits = [plant.default_limits_counts(i) for i in range(N_DRIVES)]
        self._vmax_default = np.array([v for v, _ in limits])
        self._amax_default = np.array([a for _, a in limits])

    @property
    def counter_bits(self) -> int:
        """Counter width (from the model's ``[encoders] counter_bits``)."""
        return self._bits

    def enable(self) -> None:
        """Enable every drive without a stopping fault; each holds its current count."""
        boards.enable(self._par, self._st, self._ist, self._vmax_default, self._amax_default)

    def disable(self) -> None:
        """Motor torque off, brakes applied."""
        boards.disable(self._ist)

    def reset_faults(self) -> None:
        """Clear latched faults; a fault whose condition persists latches again."""
        self._ist[boards.I_FAULT, :] = 0

    def read_counts(self, out: IntArray) -> IntArray:
        """Raw counters in ``[0, 2**bits)`` (plus read noise when enabled)."""
        boards.read_counts(self._ist, self._mask, out)
        sigma = self._plant.options.noise.encoder_counts
        if sigma > 0.0:
            self._plant.rng.standard_normal(out=self._noise)
            out += np.rint(self._noise * sigma).astype(np.int64)
            out &= self._mask
        return out

    def command_position(
        self, target_counts: IntArray, v_max_counts_s: FloatArray, a_max_counts_s2: FloatArray
    ) -> None:
        """Trapezoidal move of every drive to its raw target count."""
        boards.command_position(
            self._par, self._st, self._ist,
            _vector(target_counts, "target_counts", np.int64),
            _vector(v_max_counts_s, "v_max_counts_s"),
            _vector(a_max_counts_s2, "a_max_counts_s2"),
            self._mask, self._half)

    def command_velocity(self, v_counts_s: FloatArray, a_max_counts_s2: FloatArray) -> None:
        """Amplifier velocity mode (armature feedback), set-point ramped at ``a_max``."""
        boards.command_velocity(self._par, self._st, self._ist, _vector(v_counts_s, "v_counts_s"),
                                _vector(a_max_counts_s2, "a_max_counts_s2"), True)

    def command_velocity_profile(
        self, v_counts_s: FloatArray, a_max_counts_s2: FloatArray
    ) -> None:
        """Board velocity-profiling mode: ramped reference speed, position loop."""
        boards.command_velocity(self._par, self._st, self._ist, _vector(v_counts_s, "v_counts_s"),
                                _vector(a_max_counts_s2, "a_max_counts_s2"), False)

    def select_torque_path(self) -> None:
        """Hand the enabled drives to the D/A path, starting from their current torque."""
        boards.select_torque_path(self._st, self._ist)

    def halt_all(self, a_max_counts_s2: FloatArray | None = None) -> None:
        """Synchronised stop: decelerations scaled so that all six stop together.

        The stop takes ``n`` servo cycles, the fewest in which the drive that
        needs longest can stop within its ``a_max`` (default: the model's cable
        acceleration limit); drive ``i`` decelerates at ``|v_i|/(n·dt)``, so the
        speeds keep their ratios and reach zero in the same cycle.
        """
        a = (self._amax_default if a_max_counts_s2 is None
             else _vector(a_max_counts_s2, "a_max_counts_s2"))
        boards.halt_all(self._par, self._st, self._ist, a, self._plant.board_dt_s)

    def status(self, out: DriveStatus | None = None) -> DriveStatus:
        """Snapshot of the six boards."""
        st = DriveStatus() if out is None else out
        st.t_s = self._plant.time_s
        boards.status_into(self._st, self._ist, st.enabled, st.mode, st.fault_flags,
                           st.fault_code, st.trajectory_complete, st.saturated,
                           st.brake_applied, st.following_error_counts)
        return st


class SimTorqueOutput:
    """The D/A torque path of the simulated crane (see
    :class:`~robocrane.devices.interfaces.TorqueOutput`)."""

    def __init__(self, plant: SimulatedCrane) -> None:
        self._st, self._ist = plant.state, plant.istate

    def write_torques(self, torques_nm: FloatArray) -> None:
        """Set the six motor torques [N·m, hauling in]; used in ``DriveMode.TORQUE``."""
        boards.write_torques(self._st, self._ist, _vector(torques_nm, "torques_nm"))
