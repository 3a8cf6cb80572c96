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
from numba import typeof

from robocrane._jit import entry_point, exact_array
from robocrane.devices.interfaces import (
    N_ANALOG_CHANNELS,
    N_DRIVES,
    DriveStatus,
    FloatArray,
    IntArray,
)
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


def warm_handlers(meta: np.ndarray) -> None:
    """Load (or compile) every board handler the simulated devices call, for the
    argument types a controller hands them, now: numba would otherwise load each on
    its first call — a few milliseconds inside a control cycle, e.g. the first stop's
    ``halt_all``."""
    m = typeof(meta)
    f = typeof(np.zeros(N_DRIVES))
    i = typeof(np.zeros(N_DRIVES, dtype=np.int64))
    for handler, sig in (
            (boards.enable, (m, f, f)), (boards.disable, (m,)), (boards.read_counts, (m, i)),
            (boards.command_position, (m, i, f, f)),
            (boards.command_velocity, (m, f, f, typeof(True))),
            (boards.select_torque_path, (m,)), (boards.write_torques, (m, f)),
            (boards.halt_all, (m, f, typeof(0.0))), (boards.status_at, (m, i)),
            (boards.analog_read, (typeof(np.zeros(N_ANALOG_CHANNELS)),
                                  typeof(np.zeros((4, N_ANALOG_CHANNELS))), i, m))):
        handler.compile(sig)


class _Checked:
    """Command arguments by call site: the array last accepted as is at each slot is
    kept (alive, so identity stays meaningful) and passes again without the checks —
    a controller hands the same preallocated arrays every cycle. Only C-contiguous
    arrays are kept: an array's dtype, size and layout cannot change in place, so a
    kept one has exactly the type the handlers' compiled entry points take."""

    __slots__ = ("last",)

    def __init__(self, slots: int) -> None:
        self.last: list[object] = [None] * slots

    def vector(self, slot: int, x: object, name: str, dtype: type = np.float64) -> np.ndarray:
        a = _vector(x, name, dtype)
        if a is x and a.flags.c_contiguous:
            self.last[slot] = x
        return a


class SimWinchDrives:
    """Six emulated servo boards (see :class:`~robocrane.devices.interfaces.WinchDrives`)."""

    def __init__(self, plant: SimulatedCrane) -> None:
        self._plant = plant
        self._meta = plant.kernel_meta
        self._ist = plant.istate
        bits = plant.counter_bits
        self._bits = bits
        self._mask = -1 if bits >= 64 else (1 << bits) - 1
        self._enc_sigma = plant.options.noise.encoder_counts
        self._noise = np.zeros(N_DRIVES)
        self._checked = _Checked(5)
        # status(): the output arrays by address (two arguments to the compiled call
        # instead of nine), re-taken whenever a different DriveStatus or array comes
        self._status_out: DriveStatus | None = None
        self._status_arrays: tuple[np.ndarray, ...] = ()
        self._status_addr = np.zeros(8, dtype=np.int64)
        limits = [plant.default_limits_counts(i) for i in range(N_DRIVES)]
        self._vmax_default = np.array([v for v, _ in limits])
        self._amax_default = np.array([a for _, a in limits])
        warm_handlers(self._meta)
        # the cycle's calls through their compiled entry points (skipping numba's type
        # dispatch): status_at takes only this object's arrays; read_counts and
        # command_position only arrays already checked and known by identity
        i6 = np.zeros(N_DRIVES, dtype=np.int64)
        f6 = np.zeros(N_DRIVES)
        self._status_at = entry_point(boards.status_at, self._meta, self._status_addr)
        self._read_counts = entry_point(boards.read_counts, self._meta, i6)
        self._command_position = entry_point(boards.command_position, self._meta, i6, f6, f6)
        self._counts_out: object = None

    @property
    def counter_bits(self) -> int:
        """Counter width (from the model's ``[encoders] counter_bits``)."""
        return self._bits

    def enable(self) -> None:
        """Enable every drive without a stopping fault; each holds its current count."""
        boards.enable(self._meta, self._vmax_default, self._amax_default)

    def disable(self) -> None:
        """Motor torque off, brakes applied."""
        boards.disable(self._meta)

    def reset_faults(self) -> None:
        """Clear latched faults; a fault whose condition persists latches again."""
        self._ist[boards.I_FAULT, :] = 0

    def read_counts(self, out: IntArray) -> IntArray:
        """Raw counters in ``[0, 2**bits)`` (plus read noise when enabled)."""
        if out is not self._counts_out:
            if not exact_array(out, np.int64, (N_DRIVES,)):
                raise RobocraneError("read_counts needs a writeable C-contiguous int64 "
                                     f"array of shape ({N_DRIVES},)")
            self._counts_out = out  # (kept alive: identity stays meaningful)
        self._read_counts(self._meta, out)
        sigma = self._enc_sigma
        if sigma > 0.0:
            self._plant.rng.standard_normal(out=self._noise)
            out += np.rint(self._noise * sigma).astype(np.int64)
            out &= self._mask
        return out

    def command_position(
        self, target_counts: IntArray, v_max_counts_s: FloatArray, a_max_counts_s2: FloatArray
    ) -> None:
        """Trapezoidal move of every drive to its raw target count."""
        c = self._checked
        last = c.last
        if target_counts is last[0] and v_max_counts_s is last[1] and a_max_counts_s2 is last[2]:
            self._command_position(self._meta, target_counts, v_max_counts_s, a_max_counts_s2)
            return
        boards.command_position(
            self._meta,
            target_counts if target_counts is last[0] else
            c.vector(0, target_counts, "target_counts", np.int64),
            v_max_counts_s if v_max_counts_s is last[1] else
            c.vector(1, v_max_counts_s, "v_max_counts_s"),
            a_max_counts_s2 if a_max_counts_s2 is last[2] else
            c.vector(2, a_max_counts_s2, "a_max_counts_s2"))

    def command_velocity(self, v_counts_s: FloatArray, a_max_counts_s2: FloatArray) -> None:
        """Amplifier velocity mode (armature feedback), set-point ramped at ``a_max``."""
        self._velocity(v_counts_s, a_max_counts_s2, True)

    def command_velocity_profile(
        self, v_counts_s: FloatArray, a_max_counts_s2: FloatArray
    ) -> None:
        """Board velocity-profiling mode: ramped reference speed, position loop."""
        self._velocity(v_counts_s, a_max_counts_s2, False)

    def _velocity(self, v: FloatArray, a: FloatArray, armature: bool) -> None:
        c = self._checked
        last = c.last
        boards.command_velocity(
            self._meta, v if v is last[3] else c.vector(3, v, "v_counts_s"),
            a if a is last[4] else c.vector(4, a, "a_max_counts_s2"), armature)

    def select_torque_path(self) -> None:
        """Hand the enabled drives to the D/A path, starting from their current torque."""
        boards.select_torque_path(self._meta)

    def halt_all(self, a_max_counts_s2: FloatArray | None = None) -> None:
        """Synchronised stop: decelerations scaled so that all six stop together.

        The stop takes ``n`` servo cycles, the fewest in which the drive that
        needs longest can stop within its ``a_max`` (default: the model's cable
        acceleration limit); drive ``i`` decelerates at ``|v_i|/(n·dt)``, so the
        speeds keep their ratios and reach zero in the same cycle.
        """
        a = (self._amax_default if a_max_counts_s2 is None
             else _vector(a_max_counts_s2, "a_max_counts_s2"))
        boards.halt_all(self._meta, a, self._plant.board_dt_s)

    def status(self, out: DriveStatus | None = None) -> DriveStatus:
        """Snapshot of the six boards."""
        st = DriveStatus() if out is None else out
        st.t_s = self._plant.time_s
        if st is not self._status_out or not self._same_arrays(st):
            self._bind_status(st)
        self._status_at(self._meta, self._status_addr)
        return st

    def _same_arrays(self, st: DriveStatus) -> bool:
        """Whether ``st`` still holds the arrays :meth:`_bind_status` took the addresses of."""
        a = self._status_arrays
        return (st.enabled is a[0] and st.mode is a[1] and st.fault_flags is a[2]
                and st.fault_code is a[3] and st.trajectory_complete is a[4]
                and st.saturated is a[5] and st.brake_applied is a[6]
                and st.following_error_counts is a[7])

    def _bind_status(self, st: DriveStatus) -> None:
        """Take the addresses of ``st``'s arrays (kept alive here) for :func:`boards.status_at`."""
        arrays = (st.enabled, st.mode, st.fault_flags, st.fault_code, st.trajectory_complete,
                  st.saturated, st.brake_applied, st.following_error_counts)
        for a, dtype in zip(arrays, boards.STATUS_DTYPES, strict=True):
            if not exact_array(a, dtype, (N_DRIVES,)):
                names = ", ".join(str(d) for d in boards.STATUS_DTYPES)
                raise RobocraneError("DriveStatus arrays must be writeable C-contiguous "
                                     f"{N_DRIVES}-vectors of ({names})")
        self._status_addr = np.array([a.ctypes.data for a in arrays], dtype=np.int64)
        st.feedback_seq[:] = -1  # (the boards' counters are read fresh every time)
        self._status_arrays = arrays
        self._status_out = st


class SimTorqueOutput:
    """The D/A torque path of the simulated crane (see
    :class:`~robocrane.devices.interfaces.TorqueOutput`)."""

    def __init__(self, plant: SimulatedCrane) -> None:
        self._meta = plant.kernel_meta
        self._checked = _Checked(1)

    def write_torques(self, torques_nm: FloatArray) -> None:
        """Set the six motor torques [N·m, hauling in]; used in ``DriveMode.TORQUE``."""
        c = self._checked
        boards.write_torques(self._meta, torques_nm if torques_nm is c.last[0] else
                             c.vector(0, torques_nm, "torques_nm"))
