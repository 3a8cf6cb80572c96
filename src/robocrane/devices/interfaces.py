"""Device interfaces shared by real hardware and the simulated crane.

The controller talks to the world only through these :class:`~typing.Protocol`
classes, so it runs unchanged on a crane and on :mod:`robocrane.sim`. They are
modelled on the seed's hardware (shared/seed, "Computer and Power
Amplifiers"): two servo boards with a PID loop and trapezoidal-profile
position, velocity and velocity-profiling modes (the LM628-class boards of the
time, ~340 µs cycle), a D/A path that bypasses them for torque control, a
16-channel A/D for potentiometers and load cells, and an operator input device.

Conventions (DESIGN §3):

* drives, cables and encoders are indexed 0..5 in arrays (1..6 in text);
* **counts**: encoder counts of the cable roller; ``counts_per_m`` (with its
  sign, from the model) converts cable-length change to counts. Counters are
  ``counter_bits`` wide and wrap: every position on this interface (read and
  commanded) is the raw counter value in ``[0, 2**bits)``; positions are
  compared modulo ``2**bits`` (shortest signed difference), so a target less
  than half a counter range away is always reached the short way.
  :class:`CounterUnwrapper` turns raw readings into a continuous count;
* velocities are counts/s, accelerations counts/s² (convert with
  ``counts_per_m``);
* **torque** is motor-shaft torque [N·m], positive when it hauls cable in
  (shortens it). Holding tension ``t`` statically needs ``τ = (r/N)·t``; with
  friction and inertia ``τ = (r/N)·t + τ_f(ω_in) + J·ω̇_in`` where
  ``ω_in = −N·L̇/r`` is the haul-in motor speed;
* time is seconds on the controller's :class:`Clock`.

Cycle-side calls never allocate large objects and never raise for bad values
(a bad command is refused and flagged on :class:`DriveStatus`); they do raise
for programming errors such as a wrong array shape.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robocrane.errors import RobocraneError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

N_DRIVES = 6
"""Winch drives (one per cable)."""
N_ANALOG_CHANNELS = 16
"""A/D channels of the seed's converter board."""
N_AXES = 6
"""Operator input axes ``(vx, vy, vz, wx, wy, wz)``."""


class DriveMode(IntEnum):
    """What a winch drive is doing.

    * ``OFF``: disabled; no motor torque, fail-safe brake applied.
    * ``POSITION``: trapezoidal-profile position control: a profile generator
      moves the reference toward the target at ``v_max``/``a_max`` and the PID
      loop tracks it (the seed's servo-board position mode).
    * ``VELOCITY``: the power amplifier's velocity mode under armature feedback
      (no encoder loop; the seed's analog-joystick mode): the motor speed
      follows the commanded cable speed, ramped at ``a_max``; position drifts.
    * ``VELOCITY_PROFILE``: the board's velocity-profiling mode: the reference
      velocity ramps to the commanded one at ``a_max`` and the PID loop tracks
      the integrated reference position.
    * ``TORQUE``: the D/A path drives the amplifiers (:class:`TorqueOutput`),
      the board's loop is bypassed.
    * ``HALT``: a synchronised stop (:meth:`WinchDrives.halt_all`) in progress
      or finished; the drive then holds its stopping position.
    """

    OFF = 0
    POSITION = 1
    VELOCITY = 2
    VELOCITY_PROFILE = 3
    TORQUE = 4
    HALT = 5


class DriveFault(IntFlag):
    """Fault flags of one drive (several can be set). Any fault removes motor
    torque and applies the brake until :meth:`WinchDrives.reset_faults`."""

    NONE = 0
    FOLLOWING_ERROR = 1
    """Position error above the limit (the boards' "excessive position error")."""
    AMPLIFIER = 2
    """Power stage fault (over-current, over-temperature, supply)."""
    ENCODER = 4
    """Encoder signal fault the drive itself detected (lost channel)."""
    COMMAND = 8
    """A command was refused (not finite, non-positive limit, drive disabled).
    Informational: it does not stop the drive; cleared by the next good command."""
    COMMUNICATION = 16
    """Link to the drive lost (real backends)."""
    LIMIT_SWITCH = 32
    """A winch end-of-travel limit switch is active (CiA 402 0x60FD bits 0/1)."""
    POSITION_LIMIT = 64
    """The drive reached a software position limit (0x607D), a backstop beyond the
    cable-length range the controller keeps to."""
    ESTOP = 128
    """The emergency-stop / safe-torque-off input is active. Stays latched while the
    input is active: :meth:`WinchDrives.reset_faults` clears it only once released."""
    NOT_REFERENCED = 256
    """No valid position reference (homing) for the drive: the counts do not say
    where the cables are. Servo-on latches it; make one with ``robocrane home``."""


STOPPING_FAULTS = DriveFault.FOLLOWING_ERROR | DriveFault.AMPLIFIER | DriveFault.ENCODER | (
    DriveFault.COMMUNICATION | DriveFault.LIMIT_SWITCH | DriveFault.POSITION_LIMIT
    | DriveFault.ESTOP | DriveFault.NOT_REFERENCED
)
"""The faults that take the motor off and apply the brake."""

FAULT_CODES: dict[int, str] = {
    0x0000: "no error",
    0x2310: "continuous over-current (amplifier fault)",
    0x6320: "parameter error (command refused)",
    0x7305: "incremental encoder fault",
    0x8100: "communication error",
    0x8130: "heartbeat lost (the drive missed the controller's, or the controller the drive's)",
    0x8611: "following error",
    0x8612: "reference limit (software position limit 0x607D reached)",
    0xFF01: "limit switch active (end of cable travel)",
    0xFF02: "emergency stop / safe torque off input active (release it, then reset)",
    0xFF03: "no valid position reference: make one with `robocrane home --hw PROFILE`",
}
"""Drive error codes reported in :attr:`DriveStatus.fault_code` (CiA 301/402
emergency codes, which real CANopen drives report verbatim)."""

FAULT_CODE_OF: dict[DriveFault, int] = {
    DriveFault.FOLLOWING_ERROR: 0x8611,
    DriveFault.AMPLIFIER: 0x2310,
    DriveFault.ENCODER: 0x7305,
    DriveFault.COMMAND: 0x6320,
    DriveFault.COMMUNICATION: 0x8100,
    DriveFault.LIMIT_SWITCH: 0xFF01,
    DriveFault.POSITION_LIMIT: 0x8612,
    DriveFault.ESTOP: 0xFF02,
    DriveFault.NOT_REFERENCED: 0xFF03,
}
"""The error code a backend reports for each fault flag (the most severe wins)."""


@dataclass(eq=False)
class DriveStatus:
    """Status of the six drives, filled in place by :meth:`WinchDrives.status`.

    Attributes:
        t_s: clock time of the snapshot [s].
        enabled: drive enabled (power stage on, brake released).
        mode: :class:`DriveMode` value per drive.
        fault_flags: :class:`DriveFault` bits per drive.
        fault_code: device error code per drive (:data:`FAULT_CODES`), 0 when none.
        trajectory_complete: the profile reached its target (position, halt) or
            commanded speed (velocity modes).
        saturated: the motor torque was at its limit in the last servo cycle.
        brake_applied: the fail-safe brake holds the drum.
        following_error_counts: reference minus measured position [counts].
        feedback_seq: position samples received from each drive so far (a counter;
            unchanged means :meth:`WinchDrives.read_counts` had no new sample — a
            late bus frame, not a drum at rest); −1 (the default): not reported, every
            reading is a new sample.
    """

    t_s: float = 0.0
    enabled: BoolArray = field(default_factory=lambda: np.zeros(N_DRIVES, dtype=np.bool_))
    mode: NDArray[np.int8] = field(default_factory=lambda: np.zeros(N_DRIVES, dtype=np.int8))
    fault_flags: NDArray[np.int32] = field(
        default_factory=lambda: np.zeros(N_DRIVES, dtype=np.int32)
    )
    fault_code: NDArray[np.int32] = field(
        default_factory=lambda: np.zeros(N_DRIVES, dtype=np.int32)
    )
    trajectory_complete: BoolArray = field(
        default_factory=lambda: np.zeros(N_DRIVES, dtype=np.bool_)
    )
    saturated: BoolArray = field(default_factory=lambda: np.zeros(N_DRIVES, dtype=np.bool_))
    brake_applied: BoolArray = field(default_factory=lambda: np.ones(N_DRIVES, dtype=np.bool_))
    following_error_counts: FloatArray = field(default_factory=lambda: np.zeros(N_DRIVES))
    feedback_seq: NDArray[np.int64] = field(
        default_factory=lambda: np.full(N_DRIVES, -1, dtype=np.int64)
    )

    @property
    def faulted(self) -> BoolArray:
        """Drives with a stopping fault (:data:`STOPPING_FAULTS`)."""
        return (self.fault_flags & int(STOPPING_FAULTS)) != 0

    @property
    def any_fault(self) -> bool:
        """True when any drive has a stopping fault."""
        return bool(np.any(self.fault_flags & int(STOPPING_FAULTS)))

    def describe(self) -> list[str]:
        """Human-readable faults, drives numbered 1..6 (empty when none)."""
        out = []
        for i in range(N_DRIVES):
            flags = DriveFault(int(self.fault_flags[i]))
            if flags:
                names = "|".join(f.name or "?" for f in DriveFault if f and f in flags)
                code = int(self.fault_code[i])
                out.append(f"drive {i + 1}: {names} (code 0x{code:04X}: "
                           f"{FAULT_CODES.get(code, 'unknown')})")
        return out


@runtime_checkable
class WinchDrives(Protocol):
    """The six winch servo drives (the seed's servo boards, today's servo drives).

    Every command addresses all six drives at once (they start in the same
    servo cycle); to move one winch pass the others' current counts (position)
    or zero (velocity). A command to a disabled or faulted drive is refused
    and flagged :attr:`DriveFault.COMMAND`. Arrays are ``(6,)``.
    """

    @property
    def counter_bits(self) -> int:
        """Width of the position counters (they wrap at ``2**counter_bits``)."""
        ...

    def enable(self) -> None:
        """Power the drives and release the brakes; each holds its current position."""
        ...

    def disable(self) -> None:
        """Remove motor torque and apply the brakes."""
        ...

    def reset_faults(self) -> None:
        """Clear latched faults (the drives stay disabled; call :meth:`enable`)."""
        ...

    def read_counts(self, out: IntArray) -> IntArray:
        """Fill ``out`` (int64, ``(6,)``) with the raw counters in ``[0, 2**bits)``; return it."""
        ...

    def command_position(
        self, target_counts: IntArray, v_max_counts_s: FloatArray, a_max_counts_s2: FloatArray
    ) -> None:
        """Trapezoidal-profile move to ``target_counts`` (raw counter values,
        taken modulo ``2**bits``; reached the short way) with speed and
        acceleration limits (both ``> 0``)."""
        ...

    def command_velocity(self, v_counts_s: FloatArray, a_max_counts_s2: FloatArray) -> None:
        """Amplifier velocity mode (armature feedback, no position loop), the
        set-point ramped at ``a_max``."""
        ...

    def command_velocity_profile(
        self, v_counts_s: FloatArray, a_max_counts_s2: FloatArray
    ) -> None:
        """Board velocity-profiling mode: reference speed ramped at ``a_max``,
        position loop on the integrated reference."""
        ...

    def select_torque_path(self) -> None:
        """Hand the amplifiers to the D/A torque path (:class:`TorqueOutput`).

        The torques start from the ones the servo loop was applying (bumpless);
        any later ``command_*`` call takes the drives back.
        """
        ...

    def halt_all(self, a_max_counts_s2: FloatArray | None = None) -> None:
        """Synchronised stop of all six: each drive decelerates so that all
        stop in the same instant (the cable speeds keep their ratios, so the
        platform keeps its direction and attitude), then holds position.
        ``a_max`` bounds each deceleration (default: the drive's own)."""
        ...

    def status(self, out: DriveStatus | None = None) -> DriveStatus:
        """Fill ``out`` (or a new :class:`DriveStatus`) with the drives' status."""
        ...


@runtime_checkable
class TorqueOutput(Protocol):
    """The D/A torque path (the seed's D/A board into the power amplifiers)."""

    def write_torques(self, torques_nm: FloatArray) -> None:
        """Set the six motor torques [N·m], positive hauling in.

        Values beyond a drive's limit saturate; non-finite values are refused
        (that drive's torque goes to zero and :attr:`DriveFault.COMMAND` is
        flagged). Torques act only on drives in :attr:`DriveMode.TORQUE`.
        """
        ...


@runtime_checkable
class AnalogInputs(Protocol):
    """The A/D converter (16 channels): the contact-force potentiometer, optional
    cable load cells and the Stewart joystick's potentiometers. Which sensor is
    on which channel is the hardware profile's ``[analog]`` channel map."""

    @property
    def n_channels(self) -> int:
        """Number of channels (16)."""
        ...

    def read(self, out: FloatArray) -> FloatArray:
        """Fill ``out`` (``(n_channels,)``) with the channel voltages [V]; return it.

        A failed channel reads NaN.
        """
        ...


@dataclass(frozen=True, eq=False)
class OperatorInput:
    """One reading of the operator's 6-DOF input device.

    Attributes:
        t_s: clock time of the last packet the device received [s].
        axes: ``(6,)`` normalised command in ``[-1, 1]``, ordered
            ``(vx, vy, vz, wx, wy, wz)`` (read-only).
        buttons: the pressed buttons, numbered from 1.
        stale: no packet arrived within the device's timeout; the controller
            ramps the command to zero.
    """

    t_s: float
    axes: FloatArray
    buttons: frozenset[int]
    stale: bool

    def __post_init__(self) -> None:
        a = np.array(self.axes, dtype=np.float64)
        if a.shape != (N_AXES,):
            raise RobocraneError(f"operator axes must have shape (6,), got {a.shape}")
        a.setflags(write=False)
        object.__setattr__(self, "axes", a)

    @classmethod
    def idle(cls, t_s: float, *, stale: bool = True) -> OperatorInput:
        """Zero axes, no buttons (what a device reports before its first packet)."""
        return cls(float(t_s), np.zeros(N_AXES), frozenset(), stale)


@runtime_checkable
class OperatorInputDevice(Protocol):
    """A 6-DOF operator input (Spaceball, Stewart joystick, scripted timeline)."""

    def read(self) -> OperatorInput:
        """The latest input; ``stale`` tells whether it is too old to act on."""
        ...


@runtime_checkable
class Clock(Protocol):
    """The controller's time: monotonic on hardware, the plant's in simulation."""

    def now(self) -> float:
        """Current time [s]."""
        ...

    def sleep_until(self, t_s: float) -> None:
        """Return at (or just after) time ``t_s``; at once if it has passed."""
        ...


# -- counter wrap --------------------------------------------------------------
def wrap_counts(counts: ArrayLike, bits: int) -> IntArray:
    """Continuous counts → raw counter values in ``[0, 2**bits)`` (two's
    complement int64 for 64-bit counters)."""
    c = np.asarray(counts, dtype=np.int64)
    if bits >= 64:
        return c.copy()
    return np.bitwise_and(c, np.int64((1 << bits) - 1))


def wrapped_difference(a: ArrayLike, b: ArrayLike, bits: int) -> IntArray:
    """Shortest signed difference ``a − b`` of raw counter values [counts]."""
    ua = np.asarray(a, dtype=np.int64).astype(np.uint64)
    ub = np.asarray(b, dtype=np.int64).astype(np.uint64)
    d = ua - ub  # wraps modulo 2**64
    if bits < 64:
        d &= np.uint64((1 << bits) - 1)
        signed = d.astype(np.int64)
        half = np.int64(1 << (bits - 1))
        return np.where(signed >= half, signed - 2 * half, signed)
    return d.view(np.int64)


class CounterUnwrapper:
    """Turns raw wrapping counter readings into continuous counts.

    Call :meth:`update` at least once per half counter range of travel (with
    a 24-bit counter and 43 307 counts/m, every 190 m of cable).

    >>> u = CounterUnwrapper(bits=8, initial=np.array([250, 0, 0, 0, 0, 0]))
    >>> u.update(np.array([4, 0, 0, 0, 0, 0]), np.zeros(6, np.int64))[0]
    np.int64(260)
    """

    def __init__(self, bits: int, initial: ArrayLike | None = None, n: int = N_DRIVES) -> None:
        if not 2 <= bits <= 64:
            raise RobocraneError(f"counter_bits must be between 2 and 64, got {bits}")
        self.bits = int(bits)
        self._last = np.zeros(n, dtype=np.int64)
        self._total = np.zeros(n, dtype=np.int64)
        if initial is not None:
            self.reset(initial)

    def reset(self, raw: ArrayLike, continuous: ArrayLike | None = None) -> None:
        """Start from the raw reading ``raw``, calling it ``continuous`` (default: ``raw``)."""
        self._last[:] = np.asarray(raw, dtype=np.int64)
        self._total[:] = self._last if continuous is None else np.asarray(continuous, np.int64)

    def update(self, raw: IntArray, out: IntArray) -> IntArray:
        """Fill ``out`` with the continuous counts after the raw reading ``raw``."""
        self._total += wrapped_difference(raw, self._last, self.bits)
        self._last[:] = raw
        out[:] = self._total
        return out
