"""CiA 402 servo drives over CANopen as :class:`~robocrane.devices.interfaces.WinchDrives`
and :class:`~robocrane.devices.interfaces.TorqueOutput`.

:class:`CanopenDrives` drives six CiA 402 servo drives on one CAN bus with
python-canopen (the transport is injected: a :class:`canopen.Network` on any
python-can bus, the virtual bus in tests). It does the same job as the seed's
servo boards (:mod:`robocrane.sim.drives` is the simulated reference):

* **start-up** (:meth:`CanopenDrives.start`, blocking, before the loop): the
  object dictionary of each drive (built in, or from its EDS/DCF:
  :func:`load_eds`, which names any object the driver needs and the file
  lacks); one SDO read of 0x1000 per node that must be answered once (two
  answers: a second device, or a stale emulator, on that node id) by a CiA 402
  device of the type the EDS says; NMT pre-operational, SDO configuration
  (heartbeat producer 0x1017, the drive's consumer heartbeat of this master
  0x1016 and its abort-connection option 0x6007, the SYNC period 0x1006 for
  its SYNC watchdog, following error window 0x6065/0x6066, rated torque
  0x6076, quick stop 0x605A/0x6085, trapezoid profile 0x6086, software
  position limits 0x607D, interpolation period 0x60C2), the op mode set by SDO
  and *confirmed by re-reading 0x6061* (python-canopen's ``op_mode`` setter can
  time out silently), the PDO mapping below written by SDO, NMT operational,
  then the SYNC producer; it waits for every drive's first PDO. The master's
  own heartbeat (0x700 + ``master_node_id``) runs from the start.
* **the reference** (:meth:`CanopenDrives.set_reference`,
  :mod:`robocrane.devices.reference`): interface counts are drive positions
  less a per-drive offset, so the model's home pose reads 0; the software
  limits follow from it. With ``require_reference`` and none set,
  :meth:`~CanopenDrives.enable` latches :attr:`DriveFault.NOT_REFERENCED`.
  :meth:`~CanopenDrives.home` runs CiA 402 homing (mode 6).
* **the cycle** (every other method): PDOs only, never an SDO; no call waits
  for the bus. The 402 state machine (switch on disabled → ready to switch on
  → switched on → operation enabled; fault → fault reset) is advanced from the
  statusword as each TPDO arrives, in the network's receive thread, so
  :meth:`~CanopenDrives.enable` returns at once and the drives report
  ``enabled`` a few SYNC periods later.

PDO mapping (all sent asynchronously by the master, transmission type 255;
TPDOs on every SYNC, type 1)::

    RPDO1  0x6040 controlword u16 | 0x607A target position i32 | 0x6060 modes of operation i8
    RPDO2  0x60FF target velocity i32 | 0x6071 target torque i16
    RPDO3  0x6081 profile velocity u32 | 0x6083 profile acceleration u32
    RPDO4  0x6084 profile deceleration u32
    TPDO1  0x6041 statusword u16 | 0x6064 position actual i32 | 0x6061 modes display i8
    TPDO2  0x606C velocity actual i32 | 0x6077 torque actual i16 | 0x603F error code u16
    TPDO3  0x60F4 following error actual i32 | 0x60FD digital inputs u32

Interface modes → CiA 402 modes of operation:

* :attr:`DriveMode.POSITION` → profile position (1, the seed's trapezoid
  mode): 0x6081/0x6083/0x6084 from ``v_max``/``a_max``, each new target passed
  with the new-set-point handshake (controlword bit 4 ↔ statusword bit 12,
  "change set immediately" bit 5 set), so one set-point per SYNC at most;
* :attr:`DriveMode.VELOCITY` → profile velocity (3);
* :attr:`DriveMode.VELOCITY_PROFILE` → cyclic synchronous position (8): the
  reference speed is ramped at ``a_max`` here and its integral sent as the
  position target every call, so the drive's position loop tracks it;
* :attr:`DriveMode.TORQUE` → cyclic synchronous torque (10), the D/A path:
  targets in per mille of the rated torque 0x6076;
* :meth:`~CanopenDrives.command_cyclic_position` → cyclic synchronous position
  with the caller's targets (reported as :attr:`DriveMode.POSITION`);
* :attr:`DriveMode.HALT` (:meth:`~CanopenDrives.halt_all`): every drive
  decelerates at its own 0x6084 so that all six stop together — profile
  position with the halt bit, any other mode through profile velocity to
  zero, then the drive holds its position in profile position.

Units (the hardware profile's ``[drives]``): positions on the interface are
the crane's encoder counts (``counts_per_m``, the model's); the drive's
position unit is ``units_per_count`` of them (1 when the drive reads the cable
encoder itself), velocities and accelerations scale the same way per second.
The drive's 32-bit position wraps; it is unwrapped here and presented as the
``counter_bits`` raw counter of :mod:`robocrane.devices.interfaces`. Torque on
the interface is the haul-in motor torque [N·m]; ``torque_sign`` gives the
drive direction that hauls in, and CiA 402 torque is per mille of 0x6076.

Supervision, both ways. The master supervises the drives: a heartbeat older
than ``heartbeat_timeout_s``, a drive whose NMT state leaves operational, or
TPDOs that stop set :attr:`DriveFault.COMMUNICATION`; an EMCY sets the fault
its code names (:func:`fault_of_code`) and the code is reported on
:attr:`DriveStatus.fault_code`; a drive in the 402 fault state reports its
0x603F error code; a rising limit-switch input (0x60FD bits 0/1) sets
:attr:`DriveFault.LIMIT_SWITCH`, a drive at a software limit
:attr:`DriveFault.POSITION_LIMIT`, the e-stop input (``estop_bit``)
:attr:`DriveFault.ESTOP` (kept by :meth:`~CanopenDrives.reset_faults` while
the input is active). Any stopping fault of one drive halts all six
(:meth:`~CanopenDrives.halt_all`) at once, from the receive thread, without
waiting for the controller. Faults stay latched until
:meth:`~CanopenDrives.reset_faults`. The drives supervise the master: its
heartbeat, sent by the monitor thread only while the control cycle keeps
calling :meth:`~CanopenDrives.status` (a stalled loop with enabled drives falls
silent), and SYNC; a drive that loses either acts on 0x6007 by itself (quick
stop by default), so a dead controller or a cut bus stops the winches without
it. A drive whose state does not follow the controlword gets RPDO1 again
(:data:`RPDO_REFRESH_S`), and :meth:`~CanopenDrives.wait_disabled` confirms a
stop: a lost frame cannot leave a drive enabled.

Timeouts are the named ``*_S`` constants below, in seconds of ``time.monotonic``.
"""

from __future__ import annotations

import functools
import logging
import math
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import TYPE_CHECKING, Any, Final

import numpy as np
from numpy.typing import ArrayLike

from robocrane.devices.interfaces import (
    FAULT_CODE_OF,
    N_DRIVES,
    STOPPING_FAULTS,
    DriveFault,
    DriveMode,
    DriveStatus,
    FloatArray,
    IntArray,
)
from robocrane.errors import RobocraneError

if TYPE_CHECKING:
    import canopen

from robocrane.devices.canopen_bus import NOTIFIER_CYCLE_S, open_network, split_udp_channel
from robocrane.devices.cia402_dictionary import (
    CIA401_CHANNELS,
    CIA402_PROFILE,
    HOMING_OBJECTS,
    REQUIRED_OBJECTS,
    RPDO_LAYOUT,
    SUPERVISION_OBJECTS,
    SYNC_WATCHDOG_OBJECTS,
    TPDO_LAYOUT,
    cia401_object_dictionary,
    cia402_object_dictionary,
    load_eds,
)

log = logging.getLogger(__name__)

__all__ = [
    "BOOT_TIMEOUT_S",
    "CIA401_CHANNELS",
    "ENABLE_TIMEOUT_S",
    "HOMING_OBJECTS",
    "MODE_SWITCH_TIMEOUT_S",
    "NOTIFIER_CYCLE_S",
    "OPMODE_TIMEOUT_S",
    "REQUIRED_OBJECTS",
    "STARTUP_PDO_TIMEOUT_S",
    "CanopenAnalogInputs",
    "CanopenDrives",
    "CanopenError",
    "Cia402Config",
    "Cia402State",
    "DriveReference",
    "OpMode",
    "cia401_object_dictionary",
    "cia402_object_dictionary",
    "decode_state",
    "fault_of_code",
    "load_eds",
    "open_network",
    "split_udp_channel",
]

# -- named timeouts [s, time.monotonic] ---------------------------------------------
BOOT_TIMEOUT_S: Final = 2.0
"""Start-up: how long to wait for a drive's first heartbeat and TPDO after NMT start."""
STARTUP_PDO_TIMEOUT_S: Final = 2.0
"""Start-up: how long to wait for the first TPDO1 of every drive."""
OPMODE_TIMEOUT_S: Final = 0.5
"""Start-up: how long 0x6061 may take to confirm an op mode written by SDO."""
SDO_TIMEOUT_S: Final = 0.3
"""Response timeout of one SDO transfer (python-canopen's default)."""
SDO_ATTEMPTS: Final = 3
"""Attempts per SDO transfer before a drive counts as absent: a frame lost on a
busy bus, or a drive slow to answer while it boots, must not fail the start-up."""
MODE_SWITCH_TIMEOUT_S: Final = 0.1
"""Cycle: 0x6061 (TPDO1) must follow a mode written by RPDO within this, else the
drive is flagged :attr:`DriveFault.COMMAND`."""
ENABLE_TIMEOUT_S: Final = 0.5
"""Cycle: a drive asked to enable must reach "operation enabled" within this,
else it is flagged :attr:`DriveFault.COMMAND`."""
MONITOR_MIN_PERIOD_S: Final = 0.002
"""Shortest period of the link monitor thread."""
CLOSE_TIMEOUT_S: Final = 1.0
"""How long :meth:`CanopenDrives.close` waits for the monitor thread."""
VP_MAX_DT_S: Final = 0.1
"""Longest step of the velocity-profile ramp between two calls (a stalled caller
does not make the reference jump)."""

HEARTBEAT_PRODUCER_FRACTION: Final = 0.25
"""The drives' heartbeat period is this fraction of the heartbeat timeout."""
FRESH_TPDOS: Final = 2
"""TPDO1s to wait after a command before its feedback counts (one may be in flight)."""
VELOCITY_WINDOW_COUNTS_S: Final = 60.0
VELOCITY_WINDOW_FRACTION: Final = 0.01
"""Profile velocity is at its target within max(60 counts/s, 1 %) of it (and with
the drive's target-reached bit)."""
STOPPED_COUNTS_S: Final = 20.0
"""A drive slower than this [counts/s] is taken as stopped (halt → hold)."""

# -- CiA 402 words -------------------------------------------------------------------
CW_SWITCH_ON: Final = 0x0001
CW_ENABLE_VOLTAGE: Final = 0x0002
CW_QUICK_STOP: Final = 0x0004  # active low
CW_ENABLE_OPERATION: Final = 0x0008
CW_NEW_SETPOINT: Final = 0x0010
CW_CHANGE_IMMEDIATELY: Final = 0x0020
CW_FAULT_RESET: Final = 0x0080
CW_HALT: Final = 0x0100
CW_DISABLE_VOLTAGE: Final = 0x0000
CW_SHUTDOWN: Final = 0x0006
CW_SWITCH_ON_CMD: Final = 0x0007
CW_ENABLE_CMD: Final = 0x000F
CW_QUICK_STOP_CMD: Final = 0x0002

SW_FAULT: Final = 0x0008
SW_TARGET_REACHED: Final = 0x0400
SW_INTERNAL_LIMIT: Final = 0x0800
SW_SETPOINT_ACK: Final = 0x1000
SW_HOMING_ATTAINED: Final = 0x1000  # (homing mode)
SW_FOLLOWING_ERROR: Final = 0x2000
SW_HOMING_ERROR: Final = 0x2000  # (homing mode)

DIN_NEGATIVE_LIMIT: Final = 0x1
DIN_POSITIVE_LIMIT: Final = 0x2
DIN_HOME_SWITCH: Final = 0x4
DIN_INTERLOCK: Final = 0x8
"""0x60FD digital input bits (CiA 402): limit switches, home switch, interlock."""

ABORT_CONNECTION_CODES: Final = {"fault": 1, "disable-voltage": 2, "quick-stop": 3}
"""0x6007 abort connection option codes (CiA 402)."""
HEARTBEAT_ERROR_CODE: Final = 0x8130
"""EMCY code of a heartbeat consumer timeout (CiA 301 "life guard or heartbeat error")."""
SYNC_ERROR_CODE: Final = 0x8100
"""EMCY code a drive sends when SYNC stops (its 0x1006 watchdog)."""
RPDO_REFRESH_S: Final = 0.05
"""A drive whose state does not follow the controlword gets RPDO1 again after this:
a frame lost on a loaded host (a UDP bus drops, a real bus can) must not leave a
drive enabled after a stop."""
CLOSE_DISABLE_TIMEOUT_S: Final = 0.5
""":meth:`CanopenDrives.close` waits this long for every drive to confirm it is disabled."""
POSITION_SAVE_PERIOD_S: Final = 0.1
"""Positions go to the reference file's saver at most this often while they change."""
SOFT_LIMIT_WINDOW_COUNTS: Final = 50
"""A drive within this many interface counts of a software limit has reached it."""
DUPLICATE_LISTEN_S: Final = 0.05
"""Start-up: how long to listen for a second SDO answer from one node id."""

ERROR_REGISTER_BITS: Final = {0x2: 0x02, 0x3: 0x04, 0x4: 0x08, 0x8: 0x10}
"""Error register (0x1001) bit per EMCY code class (current, voltage,
temperature, communication); bit 0 (generic) is always set with a fault."""

COMMUNICATION_CODE: Final = 0x8100
"""Error code reported for a lost heartbeat or PDO stream (``FAULT_CODES``)."""

NMT_OPERATIONAL: Final = 5


class Cia402State(IntEnum):
    """The CiA 402 drive states (decoded from the statusword)."""

    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7


class OpMode(IntEnum):
    """CiA 402 modes of operation (0x6060/0x6061) this driver uses."""

    NONE = 0
    PROFILE_POSITION = 1
    PROFILE_VELOCITY = 3
    HOMING = 6
    CYCLIC_SYNC_POSITION = 8
    CYCLIC_SYNC_TORQUE = 10


STATUSWORD_STATES: Final = (
    (0x4F, 0x00, Cia402State.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, Cia402State.SWITCH_ON_DISABLED),
    (0x6F, 0x21, Cia402State.READY_TO_SWITCH_ON),
    (0x6F, 0x23, Cia402State.SWITCHED_ON),
    (0x6F, 0x27, Cia402State.OPERATION_ENABLED),
    (0x6F, 0x07, Cia402State.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, Cia402State.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, Cia402State.FAULT),
)
"""(mask, value, state) of the statusword (CiA 402 table "state coding")."""


def decode_state(statusword: int) -> Cia402State:
    """The 402 state a statusword reports (unknown codings read as not ready)."""
    for mask, value, state in STATUSWORD_STATES:
        if statusword & mask == value:
            return state
    return Cia402State.NOT_READY_TO_SWITCH_ON


def fault_of_code(code: int) -> DriveFault:
    """The :class:`DriveFault` an EMCY / 0x603F error code (CiA 301/402) stands for.

    0x86xx (positioning: following error) → FOLLOWING_ERROR; 0x73xx (sensor) →
    ENCODER; 0x81xx/0x82xx (communication, protocol) → COMMUNICATION; 0x6320
    (parameter) → COMMAND; any other non-zero code (current, voltage,
    temperature, hardware, device specific) → AMPLIFIER; 0 → NONE.
    """
    code &= 0xFFFF
    if code == 0:
        return DriveFault.NONE
    if code & 0xFF00 == 0x8600:
        return DriveFault.FOLLOWING_ERROR
    if code & 0xFF00 == 0x7300:
        return DriveFault.ENCODER
    if code & 0xFF00 in (0x8100, 0x8200):
        return DriveFault.COMMUNICATION
    if code == 0x6320:
        return DriveFault.COMMAND
    return DriveFault.AMPLIFIER


class CanopenError(RobocraneError):
    """A CANopen drive could not be set up (start-up only; the cycle never raises).

    Attributes:
        node_id: the drive's node id (0 when not about one drive).
    """

    def __init__(self, node_id: int, problem: str) -> None:
        self.node_id = int(node_id)
        where = f"CANopen node {node_id}: " if node_id else "CANopen: "
        super().__init__(where + problem)


_RPDO1 = struct.Struct("<Hib")
_RPDO2 = struct.Struct("<ih")
_RPDO3 = struct.Struct("<II")
_RPDO4 = struct.Struct("<I")
_TPDO1 = struct.Struct("<Hib")
_TPDO2 = struct.Struct("<ihH")
_TPDO3 = struct.Struct("<iI")


def _i32(x: int) -> int:
    """Wrap to a two's complement 32-bit integer."""
    return ((int(x) + 0x80000000) & 0xFFFFFFFF) - 0x80000000


def _u32(x: float) -> int:
    return max(0, min(0xFFFFFFFF, round(x)))


def _i16(x: float) -> int:
    return max(-0x8000, min(0x7FFF, round(x)))


def _vec6(name: str, value: ArrayLike, *, positive: bool = False) -> FloatArray:
    a = np.array(np.broadcast_to(np.asarray(value, dtype=np.float64), (N_DRIVES,)))
    if not np.all(np.isfinite(a)) or (positive and not np.all(a > 0)):
        raise RobocraneError(f"Cia402Config.{name}: need 6 finite{' positive' if positive else ''}"
                             f" numbers, got {value!r}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Cia402Config:
    """Scaling, limits and timeouts of a set of six CiA 402 drives.

    Attributes:
        counter_bits: width of the raw counter presented on the interface (the
            crane model's ``[encoders] counter_bits``), 2..62.
        units_per_count: drive position units per interface count, per drive
            (velocity and acceleration scale alike per second); 1 when the drive
            reads the cable encoder itself.
        torque_sign: ±1 per drive: the sign of the drive torque that hauls cable in.
        rated_torque_nm: rated torque written to 0x6076 [N·m] (the unit of 402
            torques, per mille), or None to read it from the drives.
        max_torque_permille: 0x6072 to write (per mille of rated), or None.
        following_error_window_counts: 0x6065 [counts], or None to leave the drives'.
        following_error_timeout_s: 0x6066 [s].
        sync_period_s: SYNC period (and the 0x60C2 interpolation period) [s].
        heartbeat_timeout_s: a drive silent this long is lost [s]; the drives
            are told to beat every ``HEARTBEAT_PRODUCER_FRACTION`` of it.
        pdo_timeout_s: TPDO1 older than this is a lost link [s] (default:
            ``heartbeat_timeout_s``).
        default_speed_counts_s: speed limit used before a command gives one [counts/s].
        default_accel_counts_s2: acceleration and halt deceleration used when none
            is given [counts/s²].
        quick_stop_decel_counts_s2: 0x6085 [counts/s²] (default twice the acceleration).
        halt_on_fault: a stopping fault on one drive halts all six at once.
        master_node_id: the controller's node id: it produces a heartbeat (0x700 + id)
            every ``master_heartbeat_s`` while its cycle runs, and every drive
            consumes it (0x1016) with ``master_timeout_s``; None: no supervision of
            the master.
        abort_connection: 0x6007 (1 fault, 2 disable voltage, 3 quick stop): what a
            drive does by itself when the master's heartbeat or SYNC stops.
        sync_watchdog: write the SYNC period to 0x1006 so the drives supervise SYNC.
        limit_switches: a rising limit-switch input (0x60FD bits 0/1) is a stopping
            fault :attr:`DriveFault.LIMIT_SWITCH`.
        estop_bit: the 0x60FD bit of the emergency-stop / STO input, or None.
        estop_drives: the drives (0-based) that input is wired to.
        eds: per drive an EDS/DCF file for its object dictionary, or ().
        require_reference: :meth:`CanopenDrives.enable` refuses (latching
            :attr:`DriveFault.NOT_REFERENCED`) until a reference is set.
    """

    counter_bits: int = 32
    units_per_count: FloatArray = field(default_factory=lambda: np.ones(N_DRIVES))
    torque_sign: FloatArray = field(default_factory=lambda: np.ones(N_DRIVES))
    rated_torque_nm: FloatArray | None = None
    max_torque_permille: int | None = None
    following_error_window_counts: FloatArray | None = None
    following_error_timeout_s: float = 0.05
    sync_period_s: float = 0.004
    heartbeat_timeout_s: float = 0.1
    pdo_timeout_s: float | None = None
    default_speed_counts_s: FloatArray = field(
        default_factory=lambda: np.full(N_DRIVES, 10_000.0))
    default_accel_counts_s2: FloatArray = field(
        default_factory=lambda: np.full(N_DRIVES, 50_000.0))
    quick_stop_decel_counts_s2: FloatArray | None = None
    halt_on_fault: bool = True
    master_node_id: int | None = 127
    master_heartbeat_s: float = 0.1
    master_timeout_s: float = 0.5
    abort_connection: int = 3
    sync_watchdog: bool = True
    limit_switches: bool = True
    estop_bit: int | None = None
    estop_drives: tuple[int, ...] = tuple(range(N_DRIVES))
    eds: tuple[str, ...] = ()
    require_reference: bool = False

    def __post_init__(self) -> None:
        if not 2 <= int(self.counter_bits) <= 62:
            raise RobocraneError(
                f"Cia402Config.counter_bits must be 2..62, got {self.counter_bits}")
        object.__setattr__(self, "units_per_count",
                           _vec6("units_per_count", self.units_per_count, positive=True))
        sign = _vec6("torque_sign", self.torque_sign)
        if not np.all(np.abs(sign) == 1.0):
            raise RobocraneError(f"Cia402Config.torque_sign: each must be +1 or -1, got {sign}")
        object.__setattr__(self, "torque_sign", sign)
        for name in ("rated_torque_nm", "following_error_window_counts",
                     "quick_stop_decel_counts_s2"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _vec6(name, v, positive=True))
        for name in ("default_speed_counts_s", "default_accel_counts_s2"):
            object.__setattr__(self, name, _vec6(name, getattr(self, name), positive=True))
        for name in ("following_error_timeout_s", "sync_period_s", "heartbeat_timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise RobocraneError(f"Cia402Config.{name} must be a positive time [s], got {v!r}")
        if self.pdo_timeout_s is not None and not self.pdo_timeout_s > 0:
            raise RobocraneError(
                f"Cia402Config.pdo_timeout_s must be > 0, got {self.pdo_timeout_s}")
        if self.sync_period_s > self.heartbeat_timeout_s:
            raise RobocraneError("Cia402Config.sync_period_s must not exceed heartbeat_timeout_s")
        if self.max_torque_permille is not None and not 1 <= self.max_torque_permille <= 0xFFFF:
            raise RobocraneError("Cia402Config.max_torque_permille must be 1..65535")
        if self.master_node_id is not None and not 1 <= self.master_node_id <= 127:
            raise RobocraneError("Cia402Config.master_node_id must be 1..127 or None")
        if not 0 < self.master_heartbeat_s * 2.0 <= self.master_timeout_s:
            raise RobocraneError("Cia402Config.master_timeout_s must be at least twice "
                                 "master_heartbeat_s")
        if self.abort_connection not in (0, 1, 2, 3):
            raise RobocraneError("Cia402Config.abort_connection must be 0..3 (0x6007)")
        if self.estop_bit is not None and not 0 <= self.estop_bit <= 31:
            raise RobocraneError("Cia402Config.estop_bit must be 0..31 (a 0x60FD bit)")
        if self.eds and len(self.eds) != N_DRIVES:
            raise RobocraneError(f"Cia402Config.eds: need {N_DRIVES} files or none")

    @property
    def link_timeout_s(self) -> float:
        """TPDO1 age that counts as a lost link [s]."""
        return self.heartbeat_timeout_s if self.pdo_timeout_s is None else self.pdo_timeout_s


@dataclass(frozen=True)
class DriveReference:
    """Where the interface's counts start, and the software limits, per drive.

    Attributes:
        offset_counts: per drive the interface count of drive position 0: the
            interface reads ``drive position / units_per_count − offset``, so the
            model's home pose reads 0 (:mod:`robocrane.devices.reference` makes it).
        limits_counts: per drive ``(min, max)`` interface counts written as
            software position limits (0x607D), or None for none.
    """

    offset_counts: tuple[int, ...]
    limits_counts: tuple[tuple[int, int], ...] | None = None


class _Axis:
    """Per-drive state: feedback (receive thread) and command image (both threads)."""

    def __init__(self, index: int, node_id: int, upc: float, sign: float) -> None:
        self.index = index
        self.node_id = node_id
        self.node: Any = None
        self.upc = upc
        self.sign = sign
        self.rated_nm = 1.0
        self.max_pm = 0x7FFF
        # feedback
        self.sw = 0
        self.pos32 = 0
        self.offset = 0  # interface counts of drive position 0 (the reference)
        self.limits: tuple[int, int] | None = None  # software limits [drive units]
        self.din = 0  # 0x60FD digital inputs
        self.din_prev = 0
        self.at_limit = False
        self.t_sent1 = -math.inf
        self.homing_start = False
        self.pos = 0  # continuous drive position [drive units]
        self.mode_disp = 0
        self.vel = 0
        self.torque_pm = 0
        self.err_code = 0
        self.ferr = 0
        self.got_tpdo1 = False
        self.seq1 = 0  # TPDO1 received
        self.fresh_after = 0  # TPDO1 count from which feedback reflects the last command
        self.t_tpdo1 = -math.inf
        self.t_hb = -math.inf
        self.nmt = -1
        # faults
        self.flags = 0  # latched stopping faults
        self.code = 0
        self.command = False  # informational COMMAND flag
        self.command_code = 0
        self.emcy_code = 0
        # command image
        self.want = False
        self.reset_req = False
        self.reset_since = 0.0
        self.want_since = 0.0
        self.bit4 = False
        self.halt = False
        self.mode = int(OpMode.PROFILE_POSITION)
        self.mode_since = 0.0
        self.target = 0
        self.tvel = 0
        self.ttorque = 0
        self.pvel = 0
        self.pacc = 0
        self.pdec = 0
        self.sent1: tuple[int, int, int] | None = None
        self.sent2: tuple[int, int] | None = None
        self.sent3: tuple[int, int] | None = None
        self.sent4: int | None = None
        self.iface = DriveMode.OFF
        self.csp_position = False
        self.sp_pending = False
        self.last_counts = 0  # continuous counts of the last position target
        self.last_raw = 0
        self.vp_p = 0.0
        self.vp_v = 0.0
        self.vp_cmd = 0.0
        self.vp_t = 0.0

    @property
    def state(self) -> Cia402State:
        return decode_state(self.sw)

    def counts(self) -> int:
        """Continuous position in interface counts (from the reference, if any)."""
        return (self.pos if self.upc == 1.0 else round(self.pos / self.upc)) - self.offset

    def to_drive(self, counts: float) -> int:
        """Interface counts → drive position units (continuous)."""
        return round((counts + self.offset) * self.upc)


class CanopenDrives:
    """Six CiA 402 drives on one CANopen network (see the module docstring).

    Args:
        network: a connected :class:`canopen.Network` (its bus injected by the caller).
        node_ids: node id of the drive of cable 1..6.
        config: scaling, limits and timeouts.
        clock: monotonic time source [s] for timeouts and status stamps.
        own_network: :meth:`close` also disconnects ``network``.

    Call :meth:`start` once (it blocks while it configures the drives), then
    use the :class:`~robocrane.devices.interfaces.WinchDrives` methods from the
    control cycle; :meth:`close` at the end.
    """

    def __init__(self, network: canopen.Network, node_ids: Sequence[int],
                 config: Cia402Config | None = None, *,
                 clock: Callable[[], float] = time.monotonic, own_network: bool = False) -> None:
        ids = [int(i) for i in node_ids]
        if len(ids) != N_DRIVES or len(set(ids)) != N_DRIVES or not all(1 <= i <= 127 for i in ids):
            raise RobocraneError(f"need {N_DRIVES} distinct node ids 1..127, got {list(node_ids)}")
        self.network = network
        self.node_ids = tuple(ids)
        self.config = cfg = config or Cia402Config()
        self._clock = clock
        self._own = own_network
        self._bits = int(cfg.counter_bits)
        self._mask = (1 << self._bits) - 1
        self._axes = [_Axis(i, nid, float(cfg.units_per_count[i]), float(cfg.torque_sign[i]))
                      for i, nid in enumerate(ids)]
        self._lock = threading.RLock()
        self._started = False
        self._stop = threading.Event()
        self._monitor: threading.Thread | None = None
        self.events: list[tuple[float, str]] = []
        self.reference: DriveReference | None = None
        self.reference_problem = "no position reference was given"
        self.on_positions: Callable[[list[int]], None] | None = None
        """Called from the monitor thread with the drives' positions [drive units] when
        they changed (at most every :data:`POSITION_SAVE_PERIOD_S`): the reference
        file keeps the last known positions for the start-up check."""
        self._t_cycle = -math.inf
        self._t_master_hb = -math.inf
        self._t_saved = -math.inf
        self._saved: list[int] | None = None

    def set_reference(self, reference: DriveReference | None, problem: str = "") -> None:
        """Use ``reference`` (None: none, ``problem`` says why); before the loop: after
        :meth:`start` it writes the software limits by SDO."""
        if reference is not None and len(reference.offset_counts) != N_DRIVES:
            raise RobocraneError("a DriveReference needs one offset per drive")
        with self._lock:
            self.reference = reference
            self.reference_problem = problem or ("" if reference else
                                                 "no position reference was given")
            for i, ax in enumerate(self._axes):
                ax.offset = 0 if reference is None else int(reference.offset_counts[i])
                lim = None if reference is None or reference.limits_counts is None else (
                    reference.limits_counts[i])
                ax.limits = None if lim is None else tuple(  # type: ignore[assignment]
                    sorted((ax.to_drive(lim[0]), ax.to_drive(lim[1]))))
                ax.last_counts = ax.counts()
                ax.last_raw = ax.last_counts & self._mask
                ax.vp_p = float(ax.last_counts)
        if self._started:  # start-up, before the loop: the limits by SDO
            for ax in self._axes:
                lo, hi = ax.limits if ax.limits is not None else (-0x80000000, 0x7FFFFFFF)
                self._sdo_write(ax, 0x607D, max(-0x80000000, lo), 1)
                self._sdo_write(ax, 0x607D, min(0x7FFFFFFF, hi), 2)

    def positions_drive_units(self) -> list[int]:
        """The drives' continuous positions [drive units] (from TPDO1)."""
        with self._lock:
            return [int(ax.pos) for ax in self._axes]

    # ---------------------------------------------------------------- lifecycle
    @property
    def counter_bits(self) -> int:
        """Width of the raw position counters on the interface."""
        return self._bits

    @property
    def started(self) -> bool:
        """True after a successful :meth:`start`."""
        return self._started

    def start(self) -> CanopenDrives:
        """Configure the drives and start the cyclic exchange (blocking; not in the cycle).

        Raises:
            CanopenError: a drive does not answer, refuses a setting, does not
                confirm its op mode, or sends no PDO after NMT start.
        """

        cfg = self.config
        self._t_cycle = self._clock()
        self._stop.clear()
        period = max(MONITOR_MIN_PERIOD_S, min(cfg.heartbeat_timeout_s / 4.0,
                                               cfg.master_heartbeat_s / 2.0))
        self._monitor = threading.Thread(target=self._watch, args=(period,),
                                         name="canopen402-monitor", daemon=True)
        self._monitor.start()  # (the controller's heartbeat from the start)
        try:
            self._start()
        except BaseException:
            self._stop.set()
            self._monitor.join(CLOSE_TIMEOUT_S)
            self._monitor = None
            raise
        return self

    def _start(self) -> None:
        import canopen

        cfg = self.config
        for ax in self._axes:
            od = (load_eds(cfg.eds[ax.index], ax.node_id, self._needed_objects())
                  if cfg.eds else cia402_object_dictionary(ax.node_id))
            node = canopen.RemoteNode(ax.node_id, od)
            node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
            node.sdo.MAX_RETRIES = SDO_ATTEMPTS
            self.network.add_node(node)
            ax.node = node
            node.nmt.add_heartbeat_callback(functools.partial(self._on_heartbeat, ax))
            node.emcy.add_callback(functools.partial(self._on_emcy_entry, ax))
        for ax in self._axes:
            self._check_one_device(ax)
        for ax in self._axes:
            ax.node.nmt.state = "PRE-OPERATIONAL"
        for ax in self._axes:
            self._configure(ax)
        t0 = self._clock()
        with self._lock:
            for ax in self._axes:
                ax.t_hb = t0  # grace until the first heartbeat
        for ax in self._axes:
            ax.node.nmt.state = "OPERATIONAL"
        self.network.sync.start(cfg.sync_period_s)
        deadline = time.monotonic() + STARTUP_PDO_TIMEOUT_S
        while time.monotonic() < deadline:
            with self._lock:
                missing = [ax.node_id for ax in self._axes
                           if not ax.got_tpdo1 or ax.nmt != NMT_OPERATIONAL]
            if not missing:
                break
            time.sleep(cfg.sync_period_s)
        if missing:
            self.network.sync.stop()
            raise CanopenError(missing[0], f"no TPDO1 or operational heartbeat within "
                               f"{STARTUP_PDO_TIMEOUT_S} s after NMT start (nodes {missing}); "
                               "check the bus, the node ids and the drives' NMT state")
        with self._lock:
            now = self._clock()
            for ax in self._axes:
                ax.target = ax.pos32
                ax.last_counts = ax.counts()
                ax.last_raw = ax.last_counts & self._mask
                ax.mode_since = now
                ax.t_hb = max(ax.t_hb, now)
                self._advance(ax, now)
            self._started = True
        self._t_cycle = self._clock()

    def close(self) -> None:
        """Disable the drives, stop SYNC and the monitor (and disconnect an owned network)."""
        if self._started:
            try:
                self.disable()
                self.wait_disabled(CLOSE_DISABLE_TIMEOUT_S)
            except Exception as exc:  # the bus may already be gone
                log.warning("closing CANopen drives: %s", exc)
        if self._started:  # a clean end: the drives stop supervising this master
            for ax in self._axes:
                try:
                    if self.config.master_node_id is not None:
                        self._sdo_write(ax, 0x1016, 0, 1)
                    if self.config.sync_watchdog:
                        self._sdo_write(ax, 0x1006, 0)
                except CanopenError as exc:
                    log.warning("closing CANopen drives: %s", exc)
        self._stop.set()
        if self._monitor is not None:
            self._monitor.join(CLOSE_TIMEOUT_S)
            self._monitor = None
        self._save_positions(self._clock(), force=True)
        if self._started:
            try:
                self.network.sync.stop()
                for ax in self._axes:
                    ax.node.nmt.state = "PRE-OPERATIONAL"
            except Exception as exc:  # the bus may already be gone
                log.warning("closing CANopen drives: %s", exc)
        self._started = False
        if self._own:
            try:
                self.network.disconnect()
            except Exception as exc:
                log.warning("disconnecting the CAN network: %s", exc)

    def wait_disabled(self, timeout_s: float) -> bool:
        """Until no drive is operation-enabled (RPDO1 re-sent meanwhile); False on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                on = [ax for ax in self._axes if ax.state == Cia402State.OPERATION_ENABLED]
                for ax in on:
                    self._send1(ax, force=True)
            if not on:
                return True
            if time.monotonic() >= deadline:
                log.warning("CANopen: nodes %s still enabled %.1f s after disable",
                            [ax.node_id for ax in on], timeout_s)
                return False
            time.sleep(min(0.02, timeout_s / 5.0))

    def __enter__(self) -> CanopenDrives:
        return self if self._started else self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def wait_until(self, predicate: Callable[[DriveStatus], bool], timeout_s: float) -> bool:
        """Poll :meth:`status` until ``predicate`` holds; False on timeout (tests, start-up)."""
        deadline = time.monotonic() + timeout_s
        st = DriveStatus()
        while True:
            if predicate(self.status(st)):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(min(0.002, self.config.sync_period_s))

    # ---------------------------------------------------------------- start-up (SDO)
    def _sdo_write(self, ax: _Axis, index: int, value: int, sub: int | None = None) -> None:
        from canopen.sdo import SdoAbortedError, SdoCommunicationError

        try:
            obj = ax.node.sdo[index] if sub is None else ax.node.sdo[index][sub]
            obj.raw = value
        except SdoAbortedError as exc:
            raise CanopenError(ax.node_id, f"drive refused 0x{index:04X} = {value} "
                               f"(SDO abort 0x{exc.code:08X})") from exc
        except SdoCommunicationError as exc:
            raise CanopenError(ax.node_id, f"no SDO answer writing 0x{index:04X} ({exc}); "
                               "is the drive on the bus with this node id?") from exc

    def _sdo_read(self, ax: _Axis, index: int) -> int:
        from canopen.sdo import SdoAbortedError, SdoCommunicationError

        try:
            return int(ax.node.sdo[index].raw)
        except (SdoAbortedError, SdoCommunicationError) as exc:
            raise CanopenError(ax.node_id, f"reading 0x{index:04X} failed ({exc})") from exc

    def set_op_mode_sdo(self, i: int, mode: int, timeout_s: float = OPMODE_TIMEOUT_S) -> None:
        """Write 0x6060 by SDO and re-read 0x6061 until it matches (start-up only).

        Raises:
            CanopenError: 0x6061 did not confirm ``mode`` within ``timeout_s``.
        """
        ax = self._axes[i]
        self._sdo_write(ax, 0x6060, int(mode))
        deadline = time.monotonic() + timeout_s
        while True:
            shown = self._sdo_read(ax, 0x6061)
            if shown == int(mode):
                return
            if time.monotonic() >= deadline:
                raise CanopenError(ax.node_id, f"op mode {int(mode)} written but 0x6061 still "
                                   f"shows {shown} after {timeout_s} s")
            time.sleep(0.005)

    def _configure(self, ax: _Axis) -> None:
        cfg = self.config
        i = ax.index
        upc = ax.upc
        hb_ms = max(1, round(cfg.heartbeat_timeout_s * HEARTBEAT_PRODUCER_FRACTION * 1000.0))
        self._sdo_write(ax, 0x1017, hb_ms)
        if cfg.following_error_window_counts is not None:
            self._sdo_write(ax, 0x6065, _u32(cfg.following_error_window_counts[i] * upc))
        self._sdo_write(ax, 0x6066, max(0, min(0xFFFF, round(cfg.following_error_timeout_s
                                                             * 1000.0))))
        if cfg.rated_torque_nm is not None:
            want_mnm = round(float(cfg.rated_torque_nm[i]) * 1000.0)
            try:
                self._sdo_write(ax, 0x6076, want_mnm)
            except CanopenError:
                pass  # read-only on some drives: then it must already agree
            have = self._sdo_read(ax, 0x6076)
            if abs(have - want_mnm) > 0.005 * want_mnm:
                raise CanopenError(ax.node_id, f"rated torque 0x6076 is {have} mN·m but the "
                                   f"hardware profile says {want_mnm} mN·m; fix "
                                   "torque.rated_torque_nm")
            ax.rated_nm = want_mnm / 1000.0
        else:
            ax.rated_nm = max(1, self._sdo_read(ax, 0x6076)) / 1000.0
        if cfg.max_torque_permille is not None:
            self._sdo_write(ax, 0x6072, int(cfg.max_torque_permille))
            ax.max_pm = min(0x7FFF, int(cfg.max_torque_permille))
        qs = (cfg.quick_stop_decel_counts_s2 if cfg.quick_stop_decel_counts_s2 is not None
              else 2.0 * cfg.default_accel_counts_s2)
        self._sdo_write(ax, 0x605A, 2)  # slow down on the quick stop ramp, then disable
        self._sdo_write(ax, 0x6085, _u32(qs[i] * upc))
        self._sdo_write(ax, 0x6086, 0)  # linear ramp (trapezoidal profile)
        ms = cfg.sync_period_s * 1000.0
        if ms >= 1.0 and abs(ms - round(ms)) < 1e-6 and round(ms) <= 255:
            self._sdo_write(ax, 0x60C2, round(ms), 1)
            self._sdo_write(ax, 0x60C2, -3, 2)
        else:
            self._sdo_write(ax, 0x60C2, max(1, min(255, round(ms * 10.0))), 1)
            self._sdo_write(ax, 0x60C2, -4, 2)
        ax.pvel = _u32(cfg.default_speed_counts_s[i] * upc)
        ax.pacc = ax.pdec = _u32(cfg.default_accel_counts_s2[i] * upc)
        self._sdo_write(ax, 0x6081, ax.pvel)
        self._sdo_write(ax, 0x6083, ax.pacc)
        self._sdo_write(ax, 0x6084, ax.pdec)
        if cfg.master_node_id is not None:
            ms_t = max(1, min(0xFFFF, round(cfg.master_timeout_s * 1000.0)))
            self._sdo_write(ax, 0x1016, (cfg.master_node_id << 16) | ms_t, 1)
            self._sdo_write(ax, 0x6007, int(cfg.abort_connection))
        if cfg.sync_watchdog:
            self._sdo_write(ax, 0x1006, max(1, round(cfg.sync_period_s * 1e6)))
        lo, hi = ax.limits if ax.limits is not None else (-0x80000000, 0x7FFFFFFF)
        self._sdo_write(ax, 0x607D, max(-0x80000000, lo), 1)
        self._sdo_write(ax, 0x607D, min(0x7FFFFFFF, hi), 2)
        self._sdo_write(ax, 0x6040, CW_SHUTDOWN if ax.want else CW_DISABLE_VOLTAGE)
        self.set_op_mode_sdo(i, OpMode.PROFILE_POSITION)
        ax.mode = int(OpMode.PROFILE_POSITION)
        ax.sent2, ax.sent3, ax.sent4 = (0, 0), (ax.pvel, ax.pacc), ax.pdec
        self._map_pdos(ax)

    def _needed_objects(self) -> tuple[tuple[int, str, str], ...]:
        cfg = self.config
        return (REQUIRED_OBJECTS + (SUPERVISION_OBJECTS if cfg.master_node_id is not None else ())
                + (SYNC_WATCHDOG_OBJECTS if cfg.sync_watchdog else ()))

    def _check_one_device(self, ax: _Axis) -> None:
        """One device answers as this node id, and it is the CiA 402 drive its EDS says.

        Two answers to one SDO request (a stale emulator left on a shared UDP group, a
        second drive with the same id) otherwise show up later as a baffling SDO
        protocol error ("Unexpected response").
        """
        answers: list[bytes] = []

        def count(can_id: int, data: bytearray, timestamp: float) -> None:
            answers.append(bytes(data))

        self.network.subscribe(0x580 + ax.node_id, count)
        try:
            device_type = self._sdo_read(ax, 0x1000)
            time.sleep(DUPLICATE_LISTEN_S)
        finally:
            self.network.unsubscribe(0x580 + ax.node_id, count)
        if len(answers) > 1:
            raise CanopenError(ax.node_id, f"{len(answers)} devices answer as node "
                               f"{ax.node_id}: another drive with that node id, or a stale "
                               "drive emulator on this bus (with udp_multicast: give each run "
                               "its own group, see hw/README.md)")
        if device_type & 0xFFFF != CIA402_PROFILE:
            raise CanopenError(ax.node_id, f"device type 0x1000 = 0x{device_type:08X} is not a "
                               "CiA 402 drive: check drives.node_ids")
        cfg = self.config
        if cfg.eds:
            want = int(ax.node.object_dictionary[0x1000].default or 0)
            if device_type != want:
                raise CanopenError(ax.node_id, f"the drive reports device type 0x1000 = "
                                   f"0x{device_type:08X} but its EDS {cfg.eds[ax.index]} says "
                                   f"0x{want:08X}: wrong EDS or wrong node id")

    def home(self, method: int, speeds_units_s: Sequence[tuple[float, float]],
             accel_units_s2: Sequence[float], offset_units: int = 0, timeout_s: float = 120.0,
             progress: Callable[[str], None] | None = None) -> list[int]:
        """CiA 402 homing (mode 6) of all six drives at once; returns their positions after.

        ``speeds_units_s`` (switch, zero) and ``accel_units_s2`` are per drive.

        Writes 0x6098 (method), 0x6099 (speeds), 0x609A (acceleration) and 0x607C
        (home offset) [drive units], enables the drives in homing mode, starts homing
        (controlword bit 4) and waits for "homing attained" (statusword bit 12) with
        "target reached" (bit 10) on every drive; then disables them and returns to
        profile position. Blocking: a commissioning step, not the cycle.

        Raises:
            CanopenError: a drive reports a homing error (bit 13), faults, or does not
                finish within ``timeout_s``.
        """
        if not self._started:
            raise CanopenError(0, "start() the drives before homing")
        say = progress or (lambda text: None)
        for ax in self._axes:
            self._sdo_write(ax, 0x6098, int(method))
            self._sdo_write(ax, 0x6099, _u32(speeds_units_s[ax.index][0]), 1)
            self._sdo_write(ax, 0x6099, _u32(speeds_units_s[ax.index][1]), 2)
            self._sdo_write(ax, 0x609A, _u32(accel_units_s2[ax.index]))
            self._sdo_write(ax, 0x607C, _i32(offset_units))
        with self._lock:
            now = self._clock()
            for ax in self._axes:
                ax.mode, ax.mode_since = int(OpMode.HOMING), now
                ax.iface, ax.homing_start = DriveMode.POSITION, False
                ax.want, ax.want_since = True, now
                self._send1(ax)
        try:
            for i in range(N_DRIVES):
                self.set_op_mode_sdo(i, OpMode.HOMING)
            if not self.wait_until(lambda st: bool(st.enabled.all()), ENABLE_TIMEOUT_S * 4):
                raise CanopenError(0, "drives did not enable for homing: "
                                   + ("; ".join(self.status().describe()) or "timeout"))
            with self._lock:
                for ax in self._axes:
                    ax.homing_start = True
                    self._send1(ax)
            say(f"homing method {method} started on nodes {list(self.node_ids)}")
            deadline = time.monotonic() + timeout_s
            while True:
                with self._lock:
                    self._t_cycle = self._clock()  # (homing is this master's cycle now)
                    errors = [ax.node_id for ax in self._axes if ax.sw & SW_HOMING_ERROR]
                    faults = [ax.node_id for ax in self._axes if ax.flags & int(STOPPING_FAULTS)]
                    done = all(ax.sw & SW_HOMING_ATTAINED and ax.sw & SW_TARGET_REACHED
                               and ax.seq1 >= ax.fresh_after for ax in self._axes)
                if errors:
                    raise CanopenError(errors[0], f"homing error (statusword bit 13) on nodes "
                                       f"{errors}: check 0x6098 method {method} and the switches")
                if faults:
                    raise CanopenError(faults[0], "fault during homing: "
                                       + "; ".join(self.status().describe()))
                if done:
                    break
                if time.monotonic() > deadline:
                    raise CanopenError(0, f"homing did not finish within {timeout_s:g} s "
                                       "(reference.homing_timeout_s)")
                time.sleep(0.01)
            return self.positions_drive_units()
        finally:
            with self._lock:
                for ax in self._axes:
                    ax.homing_start = False
            self.disable()
            self.wait_disabled(CLOSE_DISABLE_TIMEOUT_S)
            for i, ax in enumerate(self._axes):
                try:
                    self.set_op_mode_sdo(i, OpMode.PROFILE_POSITION)
                except CanopenError as exc:
                    log.warning("after homing: %s", exc)
                with self._lock:
                    ax.mode = int(OpMode.PROFILE_POSITION)
                    ax.iface = DriveMode.OFF

    def _map_pdos(self, ax: _Axis) -> None:
        from canopen.sdo import SdoAbortedError, SdoCommunicationError

        node = ax.node
        nid = ax.node_id
        try:
            for n, layout in enumerate(RPDO_LAYOUT, start=1):
                m = node.rpdo[n]
                m.clear()
                for index, bits in layout:
                    m.add_variable(index, 0, bits)
                m.cob_id = 0x100 + 0x100 * n + nid
                m.trans_type = 255
                m.enabled = True
                m.save()
            for n in range(1, 5):
                m = node.tpdo[n]
                m.clear()
                m.cob_id = 0x80 + 0x100 * n + nid
                if n <= len(TPDO_LAYOUT):
                    for index, bits in TPDO_LAYOUT[n - 1]:
                        m.add_variable(index, 0, bits)
                    m.trans_type = 1
                    m.enabled = True
                else:
                    m.trans_type = 255
                    m.enabled = False
                m.save()
        except (SdoAbortedError, SdoCommunicationError) as exc:
            raise CanopenError(nid, f"PDO mapping refused ({exc}); the drive must allow mapping "
                               "the objects listed in robocrane.devices.canopen402") from exc
        for n, handler in ((1, self._on_tpdo1), (2, self._on_tpdo2), (3, self._on_tpdo3)):
            node.tpdo[n].add_callback(_pdo_callback(handler, ax))

    # ---------------------------------------------------------------- receive thread
    def _on_tpdo1(self, ax: _Axis, data: bytes) -> None:
        if len(data) < _TPDO1.size:
            return
        sw, pos32, mode = _TPDO1.unpack_from(data)
        with self._lock:
            now = self._clock()
            if ax.got_tpdo1:
                ax.pos += _i32(pos32 - ax.pos32)
            else:
                ax.pos = pos32
                ax.got_tpdo1 = True
            ax.pos32 = pos32
            ax.sw = sw
            ax.mode_disp = mode
            ax.t_tpdo1 = now
            ax.seq1 += 1
            if not self._started:
                return
            state = decode_state(sw)
            resetting = ax.reset_req and now - ax.reset_since < ENABLE_TIMEOUT_S
            if state in (Cia402State.FAULT, Cia402State.FAULT_REACTION_ACTIVE) and not (
                    ax.flags & int(STOPPING_FAULTS)) and not resetting:
                ax.reset_req = False
                code = ax.err_code or ax.emcy_code
                flag = fault_of_code(code)
                if not flag & STOPPING_FAULTS:
                    flag = DriveFault.AMPLIFIER
                self._latch(ax, flag, code or 0x1000, now, "drive in fault state")
            self._advance(ax, now)
            self._refresh(ax, now)

    def _on_tpdo2(self, ax: _Axis, data: bytes) -> None:
        if len(data) < _TPDO2.size:
            return
        vel, torque, code = _TPDO2.unpack_from(data)
        with self._lock:
            ax.vel = vel
            ax.torque_pm = torque
            ax.err_code = code

    def _on_tpdo3(self, ax: _Axis, data: bytes) -> None:
        if len(data) < _TPDO3.size:
            return
        ferr, din = _TPDO3.unpack_from(data)
        with self._lock:
            ax.ferr = ferr
            ax.din = din
            if self._started:
                self._check_inputs(ax, self._clock())

    def _on_heartbeat(self, ax: _Axis, state: int) -> None:
        with self._lock:
            ax.t_hb = self._clock()
            ax.nmt = int(state)

    def _on_emcy_entry(self, ax: _Axis, entry: Any) -> None:
        self._on_emcy(ax, int(entry.code))

    def _on_emcy(self, ax: _Axis, code: int) -> None:
        with self._lock:
            now = self._clock()
            if code & 0xFF00 == 0:
                ax.emcy_code = 0  # error reset; latched faults stay until reset_faults
                return
            ax.emcy_code = code
            flag = fault_of_code(code)
            if flag & STOPPING_FAULTS:
                self._latch(ax, flag, code, now, "EMCY")
            else:
                ax.command = True
                ax.command_code = code

    def _watch(self, period_s: float) -> None:
        while not self._stop.wait(period_s):
            with self._lock:
                now = self._clock()
                if self._started:
                    self._check_links(now)
                self._send_master_heartbeat(now)
            self._save_positions(now)

    def _send_master_heartbeat(self, now: float) -> None:
        """The controller's heartbeat (NMT operational), only while its cycle runs: a
        stalled loop with enabled drives stops beating, and the drives stop themselves."""
        cfg = self.config
        if cfg.master_node_id is None or now - self._t_master_hb < cfg.master_heartbeat_s:
            return
        if any(ax.want for ax in self._axes) and now - self._t_cycle > cfg.master_timeout_s:
            return
        self._t_master_hb = now
        self._send(0x700 + cfg.master_node_id, b"\x05")

    def _save_positions(self, now: float, force: bool = False) -> None:
        if self.on_positions is None or (not self._started and not force):
            return
        if not force and now - self._t_saved < POSITION_SAVE_PERIOD_S:
            return
        pos = self.positions_drive_units()
        if pos == self._saved or not all(ax.got_tpdo1 for ax in self._axes):
            return
        self._t_saved = now
        self._saved = pos
        try:
            self.on_positions(pos)
        except Exception as exc:  # a full disk must not stop the drives
            log.warning("saving the drive positions: %s", exc)

    def _reaches_limit(self, ax: _Axis) -> bool:
        """Whether ``ax`` has just come within :data:`SOFT_LIMIT_WINDOW_COUNTS` of a limit."""
        lim = ax.limits
        at = lim is not None and ax.got_tpdo1 and (
            ax.pos <= lim[0] + SOFT_LIMIT_WINDOW_COUNTS * ax.upc
            or ax.pos >= lim[1] - SOFT_LIMIT_WINDOW_COUNTS * ax.upc)
        reached = at and not ax.at_limit and ax.want
        ax.at_limit = bool(at)
        return bool(reached)

    def _check_inputs(self, ax: _Axis, now: float) -> None:
        """Limit switches (rising edge) and the e-stop input (level), from 0x60FD."""
        cfg = self.config
        din = ax.din
        rising = din & ~ax.din_prev
        ax.din_prev = din
        if (cfg.limit_switches and rising & (DIN_NEGATIVE_LIMIT | DIN_POSITIVE_LIMIT)
                and ax.mode != OpMode.HOMING):  # (homing looks for the switch)
            side = "negative" if rising & DIN_NEGATIVE_LIMIT else "positive"
            self._latch(ax, DriveFault.LIMIT_SWITCH, FAULT_CODE_OF[DriveFault.LIMIT_SWITCH],
                        now, f"{side} limit switch (0x60FD = 0x{din:08X})")
        if self._estop_active(ax) and not ax.flags & DriveFault.ESTOP:
            self._latch(ax, DriveFault.ESTOP, FAULT_CODE_OF[DriveFault.ESTOP], now,
                        f"e-stop input (0x60FD bit {cfg.estop_bit}) active")

    def _estop_active(self, ax: _Axis) -> bool:
        bit = self.config.estop_bit
        return (bit is not None and ax.index in self.config.estop_drives
                and bool(ax.din >> bit & 1))

    def _check_links(self, now: float) -> None:
        cfg = self.config
        for ax in self._axes:
            if ax.flags & DriveFault.COMMUNICATION:
                continue
            why = ""
            if now - ax.t_hb > cfg.heartbeat_timeout_s:
                why = f"no heartbeat for {now - ax.t_hb:.3f} s"
            elif ax.nmt not in (-1, NMT_OPERATIONAL):
                why = f"NMT state {ax.nmt} (not operational)"
            elif now - ax.t_tpdo1 > cfg.link_timeout_s:
                why = f"no TPDO1 for {now - ax.t_tpdo1:.3f} s"
            if why:
                self._latch(ax, DriveFault.COMMUNICATION, ax.code or COMMUNICATION_CODE, now, why)
            elif ax.flags & int(STOPPING_FAULTS):
                continue
            elif self._reaches_limit(ax):  # (on reaching it: after a reset it may back off)
                lo, hi = ax.limits or (0, 0)
                self._latch(ax, DriveFault.POSITION_LIMIT, FAULT_CODE_OF[
                    DriveFault.POSITION_LIMIT], now, f"software position limit reached at "
                    f"{ax.pos} (limits {lo}..{hi} drive units)")
            elif (ax.want and ax.state != Cia402State.OPERATION_ENABLED
                  and now - ax.want_since > ENABLE_TIMEOUT_S):
                ax.command = True
            elif (ax.state == Cia402State.OPERATION_ENABLED and ax.mode != ax.mode_disp
                  and now - ax.mode_since > MODE_SWITCH_TIMEOUT_S):
                ax.command = True

    def _latch(self, ax: _Axis, flag: DriveFault, code: int, now: float, why: str) -> None:
        new = not ax.flags & int(STOPPING_FAULTS)
        ax.flags |= int(flag)
        if new or not ax.code:
            ax.code = int(code)
        self.events.append((now, f"drive {ax.index + 1} (node {ax.node_id}): {flag.name} "
                                 f"0x{code:04X}: {why}"))
        log.warning("CANopen node %d: %s (0x%04X): %s", ax.node_id, flag.name, code, why)
        if new and self._started and self.config.halt_on_fault:
            self._halt_locked(None, now)

    # ---------------------------------------------------------------- transmit
    def _cw(self, ax: _Axis) -> int:
        state = ax.state
        if state in (Cia402State.FAULT, Cia402State.FAULT_REACTION_ACTIVE):
            if ax.reset_req and state == Cia402State.FAULT:
                sent = ax.sent1[0] if ax.sent1 else 0
                return CW_DISABLE_VOLTAGE if sent & CW_FAULT_RESET else CW_FAULT_RESET
            return CW_DISABLE_VOLTAGE
        if not ax.want:
            return CW_DISABLE_VOLTAGE if state == Cia402State.QUICK_STOP_ACTIVE else CW_SHUTDOWN
        if state in (Cia402State.SWITCH_ON_DISABLED, Cia402State.NOT_READY_TO_SWITCH_ON):
            return CW_SHUTDOWN
        if state == Cia402State.READY_TO_SWITCH_ON:
            return CW_SWITCH_ON_CMD
        if state == Cia402State.QUICK_STOP_ACTIVE:
            return CW_DISABLE_VOLTAGE
        cw = CW_ENABLE_CMD
        if ax.mode == OpMode.HOMING and ax.homing_start:
            cw |= CW_NEW_SETPOINT  # homing operation start
        if ax.mode == OpMode.PROFILE_POSITION:
            cw |= CW_CHANGE_IMMEDIATELY
            if ax.bit4:
                cw |= CW_NEW_SETPOINT
            if ax.halt:
                cw |= CW_HALT
        return cw

    def _advance(self, ax: _Axis, now: float) -> None:
        """Step the 402 state machine and the set-point handshake; send RPDO1 if it changed."""
        state = ax.state
        if ax.reset_req and state not in (Cia402State.FAULT, Cia402State.FAULT_REACTION_ACTIVE):
            ax.reset_req = False
        enabled = state == Cia402State.OPERATION_ENABLED
        ack = bool(ax.sw & SW_SETPOINT_ACK)
        if ax.mode == OpMode.PROFILE_POSITION and enabled and ax.mode_disp == ax.mode:
            if ax.bit4 and ack:
                ax.bit4 = False
            elif not ax.bit4 and not ack and ax.sp_pending:
                ax.bit4 = True
                ax.sp_pending = False
        if (ax.iface == DriveMode.HALT and ax.mode == OpMode.PROFILE_VELOCITY and enabled
                and abs(ax.vel) <= STOPPED_COUNTS_S * ax.upc):
            # stopped: hold the position in profile position mode
            ax.mode = int(OpMode.PROFILE_POSITION)
            ax.mode_since = now
            ax.target = ax.pos32
            ax.bit4 = ax.sp_pending = ax.halt = False
        self._send1(ax)

    def _send1(self, ax: _Axis, force: bool = False) -> None:
        img = (self._cw(ax), ax.target, ax.mode)
        if img != ax.sent1:
            ax.sent1 = img
            ax.fresh_after = ax.seq1 + FRESH_TPDOS
        elif not force:
            return
        ax.t_sent1 = self._clock()
        self._send(0x200 + ax.node_id, _RPDO1.pack(*img))

    def _refresh(self, ax: _Axis, now: float) -> None:
        """RPDO1 once more when the drive's state does not follow it (a lost frame)."""
        enabled = ax.state == Cia402State.OPERATION_ENABLED
        if enabled != ax.want and now - ax.t_sent1 > RPDO_REFRESH_S and ax.sent1 is not None:
            self._send1(ax, force=True)

    def _send2(self, ax: _Axis) -> None:
        img = (ax.tvel, ax.ttorque)
        if img != ax.sent2:
            ax.sent2 = img
            ax.fresh_after = ax.seq1 + FRESH_TPDOS
            self._send(0x300 + ax.node_id, _RPDO2.pack(*img))

    def _send34(self, ax: _Axis) -> None:
        img3 = (ax.pvel, ax.pacc)
        if img3 != ax.sent3:
            ax.sent3 = img3
            self._send(0x400 + ax.node_id, _RPDO3.pack(*img3))
        if ax.pdec != ax.sent4:
            ax.sent4 = ax.pdec
            self._send(0x500 + ax.node_id, _RPDO4.pack(ax.pdec))

    def _send(self, cob_id: int, data: bytes) -> None:
        try:
            self.network.send_message(cob_id, data)
        except Exception as exc:  # a bus error must not raise into the cycle
            log.warning("CAN send 0x%03X failed: %s", cob_id, exc)

    # ---------------------------------------------------------------- WinchDrives
    def _accepts(self, ax: _Axis) -> bool:
        return self._started and ax.want and not ax.flags & int(STOPPING_FAULTS)

    def _accepts_velocity(self, ax: _Axis, v: float, a: float) -> bool:
        """Whether ``ax`` takes a speed ``v`` at acceleration ``a``; flags a refused command."""
        ax.command = not (self._accepts(ax) and math.isfinite(v) and math.isfinite(a) and a > 0)
        return not ax.command

    def _set_mode(self, ax: _Axis, mode: OpMode, iface: DriveMode, now: float) -> bool:
        """Switch the image to ``mode``; returns whether the interface mode changed."""
        if ax.mode != mode:
            ax.mode = int(mode)
            ax.mode_since = now
        changed = ax.iface != iface
        ax.iface = iface
        ax.halt = False
        return changed

    def enable(self) -> None:
        """Enable every drive without a stopping fault; each holds its current position.

        Returns at once: the state machine runs on the incoming statuswords and
        :attr:`DriveStatus.enabled` turns true a few SYNC periods later.
        """
        with self._lock:
            now = self._clock()
            if self.config.require_reference and self.reference is None:
                for ax in self._axes:
                    if not ax.flags & DriveFault.NOT_REFERENCED:
                        self._latch(ax, DriveFault.NOT_REFERENCED,
                                    FAULT_CODE_OF[DriveFault.NOT_REFERENCED], now,
                                    self.reference_problem)
                return
            for ax in self._axes:
                if ax.flags & int(STOPPING_FAULTS):
                    continue
                if not ax.want:
                    ax.want = True
                    ax.want_since = now
                if ax.iface in (DriveMode.OFF, DriveMode.HALT):
                    self._set_mode(ax, OpMode.PROFILE_POSITION, DriveMode.POSITION, now)
                    ax.csp_position = False
                    ax.target = ax.pos32
                    ax.last_counts = ax.counts()
                    ax.last_raw = ax.last_counts & self._mask
                    ax.bit4 = ax.sp_pending = False
                self._advance(ax, now)

    def disable(self) -> None:
        """Remove motor torque and apply the brakes (402 "shutdown": ready to switch on)."""
        with self._lock:
            for ax in self._axes:
                ax.want = False
                ax.iface = DriveMode.OFF
                ax.halt = ax.bit4 = ax.sp_pending = False
                if self._started:
                    self._send1(ax)

    def reset_faults(self) -> None:
        """Clear latched faults and send a fault reset (rising controlword bit 7) to
        drives in the fault state; the drives stay disabled (call :meth:`enable`).
        A lost link latches again at the next check if it is still lost."""
        with self._lock:
            now = self._clock()
            for ax in self._axes:
                keep = int(DriveFault.ESTOP) if self._estop_active(ax) else 0
                ax.flags = keep
                ax.code = FAULT_CODE_OF[DriveFault.ESTOP] if keep else 0
                ax.command = False
                ax.command_code = 0
                ax.emcy_code = 0
                ax.want = False
                ax.iface = DriveMode.OFF
                ax.halt = ax.bit4 = ax.sp_pending = False
                if ax.state in (Cia402State.FAULT, Cia402State.FAULT_REACTION_ACTIVE):
                    ax.reset_req = True
                    ax.reset_since = now
                if now - ax.t_hb > self.config.heartbeat_timeout_s:
                    ax.t_hb = now - self.config.heartbeat_timeout_s  # re-check from now on
                if self._started:
                    self._send1(ax)

    def read_counts(self, out: IntArray) -> IntArray:
        """Fill ``out`` with the raw counters in ``[0, 2**counter_bits)`` (from TPDO1)."""
        if out.shape != (N_DRIVES,):
            raise RobocraneError(f"out must have shape (6,), got {out.shape}")
        with self._lock:
            for i, ax in enumerate(self._axes):
                out[i] = ax.counts() & self._mask
        return out

    def command_position(self, target_counts: IntArray, v_max_counts_s: FloatArray,
                         a_max_counts_s2: FloatArray) -> None:
        """Profile-position move to raw targets (the short way) with speed and
        acceleration limits (0x6081, 0x6083 = 0x6084); new set-point handshake."""
        tgt = _shape6(target_counts, "target_counts")
        vmax = _shape6(v_max_counts_s, "v_max_counts_s")
        amax = _shape6(a_max_counts_s2, "a_max_counts_s2")
        with self._lock:
            now = self._clock()
            for i, ax in enumerate(self._axes):
                v, a = float(vmax[i]), float(amax[i])
                if not (self._accepts(ax) and math.isfinite(v) and math.isfinite(a)
                        and v > 0 and a > 0):
                    ax.command = True
                    continue
                ax.command = False
                if self._set_mode(ax, OpMode.PROFILE_POSITION, DriveMode.POSITION, now) or (
                        ax.csp_position):
                    ax.csp_position = False
                    ax.last_counts = ax.counts()
                    ax.last_raw = ax.last_counts & self._mask
                raw = int(tgt[i]) & self._mask
                ax.last_counts += _wrapdiff(raw, ax.last_raw, self._bits)
                ax.last_raw = raw
                target = _i32(ax.to_drive(ax.last_counts))
                pvel, pacc = _u32(v * ax.upc), _u32(a * ax.upc)
                if (pvel, pacc) != (ax.pvel, ax.pacc) or pacc != ax.pdec:
                    ax.pvel, ax.pacc, ax.pdec = pvel, pacc, pacc
                    self._send34(ax)
                    ax.sp_pending = True
                if target != ax.target:
                    ax.target = target
                    ax.sp_pending = True
                self._advance(ax, now)

    def command_cyclic_position(self, target_counts: IntArray) -> None:
        """Cyclic synchronous position: the drives follow these raw targets
        (call every cycle; consecutive targets must be close — no profile here)."""
        tgt = _shape6(target_counts, "target_counts")
        with self._lock:
            now = self._clock()
            for i, ax in enumerate(self._axes):
                if not self._accepts(ax):
                    ax.command = True
                    continue
                ax.command = False
                if self._set_mode(ax, OpMode.CYCLIC_SYNC_POSITION, DriveMode.POSITION, now) or (
                        not ax.csp_position):
                    ax.csp_position = True
                    ax.last_counts = ax.counts()
                    ax.last_raw = ax.last_counts & self._mask
                raw = int(tgt[i]) & self._mask
                ax.last_counts += _wrapdiff(raw, ax.last_raw, self._bits)
                ax.last_raw = raw
                ax.target = _i32(ax.to_drive(ax.last_counts))
                self._advance(ax, now)

    def command_velocity(self, v_counts_s: FloatArray, a_max_counts_s2: FloatArray) -> None:
        """Profile velocity mode: target velocity 0x60FF ramped at 0x6083/0x6084."""
        vel = _shape6(v_counts_s, "v_counts_s")
        amax = _shape6(a_max_counts_s2, "a_max_counts_s2")
        with self._lock:
            now = self._clock()
            for i, ax in enumerate(self._axes):
                v, a = float(vel[i]), float(amax[i])
                if not self._accepts_velocity(ax, v, a):
                    continue
                self._set_mode(ax, OpMode.PROFILE_VELOCITY, DriveMode.VELOCITY, now)
                ax.csp_position = False
                ax.tvel = _i32(round(max(-2.0**31, min(2.0**31 - 1, v * ax.upc))))
                ax.pacc = ax.pdec = _u32(a * ax.upc)
                self._send34(ax)
                self._send2(ax)
                self._advance(ax, now)

    def command_velocity_profile(self, v_counts_s: FloatArray,
                                 a_max_counts_s2: FloatArray) -> None:
        """Velocity profiling: the reference speed ramps to ``v`` at ``a_max`` here and
        its integral goes to the drive as a cyclic synchronous position target."""
        vel = _shape6(v_counts_s, "v_counts_s")
        amax = _shape6(a_max_counts_s2, "a_max_counts_s2")
        with self._lock:
            now = self._clock()
            for i, ax in enumerate(self._axes):
                v, a = float(vel[i]), float(amax[i])
                if not self._accepts_velocity(ax, v, a):
                    continue
                if self._set_mode(ax, OpMode.CYCLIC_SYNC_POSITION, DriveMode.VELOCITY_PROFILE,
                                  now):
                    ax.vp_p = float(ax.counts())
                    ax.vp_v = ax.vel / ax.upc
                    ax.vp_t = now
                ax.csp_position = False
                dt = min(max(now - ax.vp_t, 0.0), VP_MAX_DT_S)
                ax.vp_t = now
                v0 = ax.vp_v
                step = a * dt
                ax.vp_v = v if abs(v - v0) <= step else v0 + math.copysign(step, v - v0)
                ax.vp_cmd = v
                ax.vp_p += 0.5 * (v0 + ax.vp_v) * dt
                ax.target = _i32(ax.to_drive(ax.vp_p))
                self._advance(ax, now)

    def select_torque_path(self) -> None:
        """Cyclic synchronous torque for the enabled drives, starting from the torque
        they apply now (bumpless); any later ``command_*`` takes them back."""
        with self._lock:
            now = self._clock()
            for ax in self._axes:
                if not self._accepts(ax):
                    continue
                self._set_mode(ax, OpMode.CYCLIC_SYNC_TORQUE, DriveMode.TORQUE, now)
                ax.csp_position = False
                ax.ttorque = ax.torque_pm
                self._send2(ax)
                self._advance(ax, now)

    def write_torques(self, torques_nm: FloatArray) -> None:
        """Haul-in motor torques [N·m] → 0x6071 per mille of 0x6076 (drives in TORQUE).

        Beyond the drive's limit they saturate; a non-finite value sets that
        drive's torque to zero and flags :attr:`DriveFault.COMMAND`.
        """
        tau = _shape6(torques_nm, "torques_nm")
        with self._lock:
            for i, ax in enumerate(self._axes):
                if ax.iface != DriveMode.TORQUE:
                    continue
                t = float(tau[i])
                if not math.isfinite(t):
                    ax.command = True
                    pm = 0
                else:
                    ax.command = False
                    pm = _i16(max(-ax.max_pm, min(ax.max_pm,
                                                  t * ax.sign / ax.rated_nm * 1000.0)))
                ax.ttorque = pm
                self._send2(ax)

    def halt_all(self, a_max_counts_s2: FloatArray | None = None) -> None:
        """Synchronised stop: each drive decelerates at ``|v_i| / T`` (0x6084) with
        ``T`` the longest stop any drive needs within its ``a_max`` (default:
        ``default_accel_counts_s2``), so all stop together; then they hold."""
        a = (self.config.default_accel_counts_s2 if a_max_counts_s2 is None
             else _shape6(a_max_counts_s2, "a_max_counts_s2"))
        with self._lock:
            self._halt_locked(a, self._clock())

    def _halt_locked(self, a_max: FloatArray | None, now: float) -> None:
        a = self.config.default_accel_counts_s2 if a_max is None else a_max
        acc = [float(x) if math.isfinite(float(x)) and float(x) > 0 else
               float(self.config.default_accel_counts_s2[i]) for i, x in enumerate(a)]
        speeds = [abs(ax.vel) / ax.upc for ax in self._axes]
        t_stop = max((s / acc[i] for i, s in enumerate(speeds)), default=0.0)
        for i, ax in enumerate(self._axes):
            if not ax.want or ax.state in (Cia402State.FAULT, Cia402State.FAULT_REACTION_ACTIVE):
                continue
            dec = speeds[i] / t_stop if t_stop > 0 else acc[i]
            ax.pdec = _u32(max(dec, 1e-3 * acc[i]) * ax.upc)
            self._send34(ax)
            if ax.mode == OpMode.PROFILE_POSITION:
                ax.halt = True
                ax.sp_pending = False
            else:
                ax.mode = int(OpMode.PROFILE_VELOCITY)
                ax.mode_since = now
                ax.tvel = 0
                self._send2(ax)
                ax.halt = False
            ax.iface = DriveMode.HALT
            ax.csp_position = False
            self._send1(ax)

    def status(self, out: DriveStatus | None = None) -> DriveStatus:
        """Snapshot of the six drives (from the latest PDOs, EMCYs and heartbeats)."""
        st = DriveStatus() if out is None else out
        with self._lock:
            now = self._clock()
            self._t_cycle = now
            if self._started:
                self._check_links(now)
            st.t_s = now
            for i, ax in enumerate(self._axes):
                state = ax.state
                on = (state == Cia402State.OPERATION_ENABLED
                      and not ax.flags & int(STOPPING_FAULTS))
                st.enabled[i] = on
                st.mode[i] = int(ax.iface) if on else int(DriveMode.OFF)
                flags = ax.flags | (int(DriveFault.COMMAND) if ax.command else 0)
                st.fault_flags[i] = flags
                st.fault_code[i] = ax.code or (ax.command_code if ax.command else 0) or (
                    0x6320 if ax.command else 0)
                sw = ax.sw
                if ax.iface == DriveMode.POSITION and not ax.csp_position:
                    done = (not ax.sp_pending and not ax.bit4 and bool(sw & SW_TARGET_REACHED)
                            and not bool(sw & SW_SETPOINT_ACK))
                elif ax.iface == DriveMode.POSITION:
                    done = abs(_wrapdiff(ax.last_raw, ax.counts() & self._mask, self._bits)) <= 1
                elif ax.iface == DriveMode.VELOCITY:
                    # the statusword's bit may predate the new target (PDOs from
                    # SYNCs the drive answered before it read the RPDO): also ask
                    # for the measured speed at the target
                    done = bool(sw & SW_TARGET_REACHED) and abs(ax.vel - ax.tvel) <= max(
                        VELOCITY_WINDOW_COUNTS_S * ax.upc, VELOCITY_WINDOW_FRACTION * abs(ax.tvel))
                elif ax.iface == DriveMode.VELOCITY_PROFILE:
                    done = ax.vp_v == ax.vp_cmd
                elif ax.iface == DriveMode.HALT:
                    done = abs(ax.vel) <= STOPPED_COUNTS_S * ax.upc
                else:
                    done = False
                fresh = ax.seq1 >= ax.fresh_after or ax.iface in (
                    DriveMode.VELOCITY_PROFILE, DriveMode.TORQUE) or ax.csp_position
                st.trajectory_complete[i] = on and done and fresh
                st.saturated[i] = on and bool(sw & SW_INTERNAL_LIMIT)
                st.brake_applied[i] = not on
                st.following_error_counts[i] = ax.ferr / ax.upc
                st.feedback_seq[i] = ax.seq1
        return st

    # ---------------------------------------------------------------- extras
    def states(self) -> list[Cia402State]:
        """The 402 state of each drive (from the last statusword)."""
        with self._lock:
            return [ax.state for ax in self._axes]

    def digital_inputs(self) -> list[int]:
        """Each drive's digital inputs 0x60FD (from TPDO3): limit switches, home switch,
        interlock / e-stop."""
        with self._lock:
            return [ax.din for ax in self._axes]

    def velocities_counts_s(self) -> FloatArray:
        """Velocity actual values [counts/s] (from TPDO2)."""
        with self._lock:
            return np.array([ax.vel / ax.upc for ax in self._axes])

    def torques_nm(self) -> FloatArray:
        """Torque actual values as haul-in motor torque [N·m] (from TPDO2)."""
        with self._lock:
            return np.array([ax.torque_pm * ax.rated_nm / 1000.0 * ax.sign for ax in self._axes])


class CanopenAnalogInputs:
    """A CiA 401 analog input module as :class:`~robocrane.devices.interfaces.AnalogInputs`.

    Its 16 inputs (0x6401, INTEGER16) arrive in four TPDOs of four channels,
    mapped by SDO at :meth:`start` and sent on every SYNC of the network (the
    drives' SYNC producer, or ``sync_period_s`` here). A channel whose TPDO is
    older than ``timeout_s`` reads NaN, as a failed channel does.

    Args:
        network: the connected :class:`canopen.Network` (shared with the drives).
        node_id: the module's node id.
        volts_per_unit: volts per 0x6401 unit [V] (±10 V on ±32767 by default).
        timeout_s: age beyond which a reading is NaN [s].
        sync_period_s: start the network's SYNC at this period [s] (None: the
            drives produce it).
        clock: monotonic time source [s].
    """

    def __init__(self, network: canopen.Network, node_id: int, *,
                 volts_per_unit: float = 10.0 / 32767.0, timeout_s: float = 0.1,
                 sync_period_s: float | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not 1 <= int(node_id) <= 127:
            raise RobocraneError(f"CiA 401 node id must be 1..127, got {node_id}")
        if not (math.isfinite(volts_per_unit) and volts_per_unit > 0 and timeout_s > 0):
            raise RobocraneError("volts_per_unit and timeout_s must be positive")
        self.network = network
        self.node_id = int(node_id)
        self.volts_per_unit = float(volts_per_unit)
        self.timeout_s = float(timeout_s)
        self._sync = sync_period_s
        self._clock = clock
        self._lock = threading.Lock()
        self._raw = np.zeros(CIA401_CHANNELS)
        self._t = np.full(CIA401_CHANNELS, -math.inf)
        self.node: Any = None

    @property
    def n_channels(self) -> int:
        """16."""
        return CIA401_CHANNELS

    def start(self) -> CanopenAnalogInputs:
        """Map the TPDOs, start the node (and SYNC if asked) and wait for a first reading.

        Raises:
            CanopenError: the module does not answer or sends no PDO.
        """
        import canopen
        from canopen.sdo import SdoAbortedError, SdoCommunicationError

        node = canopen.RemoteNode(self.node_id, cia401_object_dictionary(self.node_id))
        node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
        node.sdo.MAX_RETRIES = SDO_ATTEMPTS
        self.network.add_node(node)
        self.node = node
        node.nmt.state = "PRE-OPERATIONAL"
        per = CIA401_CHANNELS // 4
        try:
            for n in range(1, 5):
                m = node.tpdo[n]
                m.clear()
                for k in range(per):
                    m.add_variable(0x6401, (n - 1) * per + k + 1, 16)
                m.cob_id = 0x80 + 0x100 * n + self.node_id
                m.trans_type = 1
                m.enabled = True
                m.save()
                m.add_callback(functools.partial(self._on_tpdo, (n - 1) * per))
        except (SdoAbortedError, SdoCommunicationError) as exc:
            raise CanopenError(self.node_id, f"CiA 401 module set-up failed ({exc})") from exc
        node.nmt.state = "OPERATIONAL"
        if self._sync is not None:
            self.network.sync.start(self._sync)
        deadline = time.monotonic() + STARTUP_PDO_TIMEOUT_S
        while time.monotonic() < deadline:
            with self._lock:
                if np.isfinite(self._t).all():
                    return self
            time.sleep(0.002)
        raise CanopenError(self.node_id, f"no analog input PDO within {STARTUP_PDO_TIMEOUT_S} s")

    def _on_tpdo(self, first: int, pdo_map: Any) -> None:
        data = bytes(pdo_map.data)
        n = len(data) // 2
        values = struct.unpack_from(f"<{n}h", data)
        with self._lock:
            now = self._clock()
            for k, v in enumerate(values):
                self._raw[first + k] = v
                self._t[first + k] = now

    def read(self, out: FloatArray) -> FloatArray:
        """Fill ``out`` (16,) with the channel voltages [V] (NaN when too old); return it."""
        with self._lock:
            now = self._clock()
            np.multiply(self._raw, self.volts_per_unit, out=out)
            out[now - self._t > self.timeout_s] = np.nan
        return out

    def close(self) -> None:
        """Return the module to pre-operational (and stop a SYNC started here)."""
        try:
            if self._sync is not None:
                self.network.sync.stop()
            if self.node is not None:
                self.node.nmt.state = "PRE-OPERATIONAL"
        except Exception as exc:
            log.warning("closing the CiA 401 module: %s", exc)


def _pdo_callback(handler: Callable[[_Axis, bytes], None], ax: _Axis) -> Callable[[Any], None]:
    """A PDO-map callback that hands the received bytes and the axis to ``handler``."""
    def on_pdo(pdo_map: Any) -> None:
        handler(ax, bytes(pdo_map.data))
    return on_pdo


def _shape6(x: ArrayLike, name: str) -> np.ndarray:
    a = np.asarray(x)
    if a.shape != (N_DRIVES,):
        raise RobocraneError(f"{name} must have shape (6,), got {a.shape}")
    return a


def _wrapdiff(a: int, b: int, bits: int) -> int:
    """Shortest signed difference ``a − b`` of ``bits``-wide counter values."""
    m = 1 << bits
    d = (a - b) % m
    return d - m if d >= m >> 1 else d
