"""The object dictionaries robocrane's CANopen devices use, and reading a drive's EDS.

* :func:`cia402_object_dictionary`: a CiA 402 servo drive as
  :mod:`robocrane.devices.canopen402` uses it (the emulator serves it, the driver
  reads it); ``hw/eds/robocrane-drive-emulator.eds`` is its EDS;
* :func:`cia401_object_dictionary`: a CiA 401 module with 16 analog inputs;
* :func:`load_eds`: a real drive's EDS or DCF (canopen's object dictionary
  import), checked for the objects the driver writes and maps
  (:data:`REQUIRED_OBJECTS` and the optional groups), its device type, and the
  PDO-mappability of what the driver maps (:data:`RPDO_LAYOUT`, :data:`TPDO_LAYOUT`);
  every mismatch is one :class:`~robocrane.devices.canopen402.CanopenError` line
  naming the file and the object.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Final

if TYPE_CHECKING:
    import canopen

__all__ = [
    "CIA401_CHANNELS",
    "CIA402_PROFILE",
    "HOMING_OBJECTS",
    "REQUIRED_OBJECTS",
    "RPDO_LAYOUT",
    "SUPERVISION_OBJECTS",
    "SYNC_WATCHDOG_OBJECTS",
    "TPDO_LAYOUT",
    "cia401_object_dictionary",
    "cia402_object_dictionary",
    "load_eds",
]


# -- object dictionary ----------------------------------------------------------------
_OD_VARIABLES: Final = (
    # index, name, type, access, default, pdo-mappable
    (0x1000, "Device type", "u32", "ro", 0x00020192, False),
    (0x1001, "Error register", "u8", "ro", 0, True),
    (0x1017, "Producer heartbeat time", "u16", "rw", 0, False),
    (0x603F, "Error code", "u16", "ro", 0, True),
    (0x6040, "Controlword", "u16", "rw", 0, True),
    (0x6041, "Statusword", "u16", "ro", 0, True),
    (0x605A, "Quick stop option code", "i16", "rw", 2, False),
    (0x6007, "Abort connection option code", "i16", "rw", 1, False),
    (0x6060, "Modes of operation", "i8", "rw", 0, True),
    (0x6061, "Modes of operation display", "i8", "ro", 0, True),
    (0x6062, "Position demand value", "i32", "ro", 0, True),
    (0x6064, "Position actual value", "i32", "ro", 0, True),
    (0x6065, "Following error window", "u32", "rw", 0xFFFFFFFF, False),
    (0x6066, "Following error time out", "u16", "rw", 10, False),
    (0x606C, "Velocity actual value", "i32", "ro", 0, True),
    (0x6071, "Target torque", "i16", "rw", 0, True),
    (0x6072, "Max torque", "u16", "rw", 3000, True),
    (0x6076, "Motor rated torque", "u32", "rw", 1000, False),
    (0x6077, "Torque actual value", "i16", "ro", 0, True),
    (0x607A, "Target position", "i32", "rw", 0, True),
    (0x607C, "Home offset", "i32", "rw", 0, False),
    (0x6081, "Profile velocity", "u32", "rw", 10000, True),
    (0x6083, "Profile acceleration", "u32", "rw", 100000, True),
    (0x6084, "Profile deceleration", "u32", "rw", 100000, True),
    (0x6085, "Quick stop deceleration", "u32", "rw", 200000, True),
    (0x6086, "Motion profile type", "i16", "rw", 0, False),
    (0x6098, "Homing method", "i8", "rw", 0, False),
    (0x609A, "Homing acceleration", "u32", "rw", 100000, False),
    (0x60F4, "Following error actual value", "i32", "ro", 0, True),
    (0x60FD, "Digital inputs", "u32", "ro", 0, True),
    (0x60FF, "Target velocity", "i32", "rw", 0, True),
    (0x6502, "Supported drive modes", "u32", "ro",
     (1 << 0) | (1 << 2) | (1 << 5) | (1 << 7) | (1 << 9),
     False),
)
"""The objects of :func:`cia402_object_dictionary` (index, name, type, access,
default, PDO-mappable). 0x6076 is in mN·m; 0x6072 and torques in per mille of it."""


def _od_var(name: str, index: int, sub: int, kind: str, access: str, default: int,
            mappable: bool = False) -> Any:
    from canopen.objectdictionary import ODVariable
    from canopen.objectdictionary import datatypes as dt

    types = {"u8": dt.UNSIGNED8, "u16": dt.UNSIGNED16, "u32": dt.UNSIGNED32,
             "i8": dt.INTEGER8, "i16": dt.INTEGER16, "i32": dt.INTEGER32}
    v = ODVariable(name, index, sub)
    v.data_type = types[kind]
    v.access_type = access
    v.default = default
    v.pdo_mappable = mappable
    return v


def _communication_od(node_id: int, device_type: int) -> canopen.ObjectDictionary:
    """0x1000, 0x1001, 0x1017 and four RPDOs and TPDOs, all invalid and unmapped."""
    import canopen
    from canopen.objectdictionary import ODRecord

    var = _od_var
    od = canopen.ObjectDictionary()
    od.node_id = node_id
    od.add_object(var("Device type", 0x1000, 0, "u32", "ro", device_type))
    od.add_object(var("Error register", 0x1001, 0, "u8", "ro", 0, True))
    od.add_object(var("Producer heartbeat time", 0x1017, 0, "u16", "rw", 0))
    od.add_object(var("Communication cycle period", 0x1006, 0, "u32", "rw", 0))
    hb = ODRecord("Consumer heartbeat time", 0x1016)
    hb.add_member(var("Highest sub-index supported", 0x1016, 0, "u8", "const", 1))
    hb.add_member(var("Consumer heartbeat time 1", 0x1016, 1, "u32", "rw", 0))
    od.add_object(hb)
    for base, cob, label in ((0x1400, 0x200, "RPDO"), (0x1800, 0x180, "TPDO")):
        for n in range(4):
            rec = ODRecord(f"{label}{n + 1} communication parameter", base + n)
            rec.add_member(var("Highest sub-index supported", base + n, 0, "u8", "const", 5))
            rec.add_member(var("COB-ID", base + n, 1, "u32", "rw",
                               (1 << 31) | (cob + 0x100 * n + node_id)))
            rec.add_member(var("Transmission type", base + n, 2, "u8", "rw", 255))
            rec.add_member(var("Inhibit time", base + n, 3, "u16", "rw", 0))
            rec.add_member(var("Event timer", base + n, 5, "u16", "rw", 0))
            od.add_object(rec)
            mrec = ODRecord(f"{label}{n + 1} mapping parameter", base + 0x200 + n)
            mrec.add_member(var("Number of mapped objects", base + 0x200 + n, 0, "u8", "rw", 0))
            for s in range(1, 9):
                mrec.add_member(var(f"Mapped object {s}", base + 0x200 + n, s, "u32", "rw", 0))
            od.add_object(mrec)
    return od


def cia402_object_dictionary(node_id: int) -> canopen.ObjectDictionary:
    """The object dictionary of a CiA 402 servo drive as this package uses it.

    Communication objects (0x1000, 0x1001, 0x1017, RPDO 0x1400–0x1403 /
    0x1600–0x1603, TPDO 0x1800–0x1803 / 0x1A00–0x1A03, all PDOs invalid and
    unmapped until the master configures them), the drive objects of
    :data:`_OD_VARIABLES` and the interpolation period 0x60C2. The emulator
    serves it (:class:`canopen.LocalNode`) and the driver reads it
    (:class:`canopen.RemoteNode`): an EDS file of a real drive can replace it.

    Args:
        node_id: the node id (1..127), for the default PDO COB-IDs.
    """
    from canopen.objectdictionary import ODRecord

    var = _od_var
    od = _communication_od(node_id, 0x00020192)
    for index, name, kind, access, default, mappable in _OD_VARIABLES:
        if index >= 0x2000:
            od.add_object(var(name, index, 0, kind, access, default, mappable))
    for index, name, subs in (
            (0x607D, "Software position limit", (("Min position limit", "i32", -0x80000000),
                                                 ("Max position limit", "i32", 0x7FFFFFFF))),
            (0x6099, "Homing speeds", (("Speed during search for switch", "u32", 1000),
                                       ("Speed during search for zero", "u32", 100)))):
        rec = ODRecord(name, index)
        rec.add_member(var("Highest sub-index supported", index, 0, "u8", "const", 2))
        for k, (sub_name, kind, default) in enumerate(subs, start=1):
            rec.add_member(var(sub_name, index, k, kind, "rw", default))
        od.add_object(rec)
    ip = ODRecord("Interpolation time period", 0x60C2)
    ip.add_member(var("Highest sub-index supported", 0x60C2, 0, "u8", "const", 2))
    ip.add_member(var("Interpolation time period value", 0x60C2, 1, "u8", "rw", 1))
    ip.add_member(var("Interpolation time index", 0x60C2, 2, "i8", "rw", -3))
    od.add_object(ip)
    return od


CIA401_CHANNELS: Final = 16
"""Analog inputs of the CiA 401 module (0x6401 sub-indices 1..16)."""


def cia401_object_dictionary(node_id: int) -> canopen.ObjectDictionary:
    """A CiA 401 I/O module with 16 analog inputs (0x6401, INTEGER16, read-only)."""
    from canopen.objectdictionary import ODRecord

    od = _communication_od(node_id, 0x000F0191)
    rec = ODRecord("Read analogue input 16-bit", 0x6401)
    rec.add_member(_od_var("Number of analogue inputs", 0x6401, 0, "u8", "const",
                           CIA401_CHANNELS))
    for k in range(1, CIA401_CHANNELS + 1):
        rec.add_member(_od_var(f"Analogue input {k}", 0x6401, k, "i16", "ro", 0, True))
    od.add_object(rec)
    return od


REQUIRED_OBJECTS: Final = (
    (0x1000, "device type", "identification"),
    (0x1017, "producer heartbeat time", "supervision of the drive"),
    (0x603F, "error code", "fault reports"),
    (0x6040, "controlword", "the CiA 402 state machine"),
    (0x6041, "statusword", "the CiA 402 state machine"),
    (0x605A, "quick stop option code", "stops"),
    (0x6060, "modes of operation", "op modes"),
    (0x6061, "modes of operation display", "op modes"),
    (0x6064, "position actual value", "feedback"),
    (0x6065, "following error window", "the following-error fault"),
    (0x6066, "following error time out", "the following-error fault"),
    (0x606C, "velocity actual value", "feedback"),
    (0x6071, "target torque", "the torque path"),
    (0x6076, "motor rated torque", "torque scaling"),
    (0x6077, "torque actual value", "feedback"),
    (0x607A, "target position", "position modes"),
    (0x6081, "profile velocity", "profile position"),
    (0x6083, "profile acceleration", "profiles"),
    (0x6084, "profile deceleration", "profiles and the halt"),
    (0x6085, "quick stop deceleration", "stops"),
    (0x6086, "motion profile type", "profiles"),
    (0x60C2, "interpolation time period", "cyclic synchronous modes"),
    (0x60F4, "following error actual value", "feedback"),
    (0x60FF, "target velocity", "profile velocity"),
    (0x607D, "software position limit", "software position limits"),
    (0x60FD, "digital inputs", "limit switches and the e-stop input"),
    *((0x1400 + n, f"RPDO{n + 1} communication parameter", "PDO mapping") for n in range(4)),
    *((0x1600 + n, f"RPDO{n + 1} mapping parameter", "PDO mapping") for n in range(4)),
    *((0x1800 + n, f"TPDO{n + 1} communication parameter", "PDO mapping") for n in range(4)),
    *((0x1A00 + n, f"TPDO{n + 1} mapping parameter", "PDO mapping") for n in range(4)),
)
"""Objects the driver needs in a drive's object dictionary (index, name, what for)."""
SUPERVISION_OBJECTS: Final = (
    (0x1016, "consumer heartbeat time", "the drives' supervision of the controller"),
    (0x6007, "abort connection option code", "the drives' supervision of the controller"),
)
SYNC_WATCHDOG_OBJECTS: Final = (
    (0x1006, "communication cycle period", "the drives' SYNC watchdog (drives.sync_watchdog)"),
)
HOMING_OBJECTS: Final = (
    (0x607C, "home offset", "homing"),
    (0x6098, "homing method", "homing"),
    (0x6099, "homing speeds", "homing"),
    (0x609A, "homing acceleration", "homing"),
)
CIA402_PROFILE: Final = 402
"""Device profile number in the low 16 bits of 0x1000 of a CiA 402 drive."""


def load_eds(path: str, node_id: int,
             needed: Sequence[tuple[int, str, str]] = REQUIRED_OBJECTS) -> canopen.ObjectDictionary:
    """A drive's object dictionary from an EDS or DCF file, checked for what the driver needs.

    Raises:
        CanopenError: the file is missing or does not parse, is not a CiA 402
            device, or lacks an object the driver uses or maps (named).
    """
    from canopen.objectdictionary import ODRecord, ODVariable, import_od

    from robocrane.devices.canopen402 import CanopenError

    where = f"EDS {path}"
    try:
        od = import_od(path, node_id)
    except FileNotFoundError:
        raise CanopenError(node_id, f"{where}: no such file (drives.eds)") from None
    except Exception as exc:  # configparser, value and key errors of a broken file
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CanopenError(node_id, f"{where}: cannot read it as an EDS/DCF ({first})") from None
    for index, name, purpose in needed:
        if index not in od:
            raise CanopenError(node_id, f"{where} lacks 0x{index:04X} {name} (needed for "
                               f"{purpose}): wrong EDS, or a drive without it")
    dev = od[0x1000]
    device_type = int(dev.default or 0) if isinstance(dev, ODVariable) else 0
    if device_type & 0xFFFF != CIA402_PROFILE:
        raise CanopenError(node_id, f"{where}: device type 0x1000 = 0x{device_type:08X} is not "
                           "a CiA 402 drive (profile 402 in the low 16 bits)")
    for layout in (*RPDO_LAYOUT, *TPDO_LAYOUT):
        for index, _bits in layout:
            obj = od.get(index) if hasattr(od, "get") else od[index]
            var = obj[0] if isinstance(obj, ODRecord) else obj
            if index in od and isinstance(var, ODVariable) and not var.pdo_mappable:
                raise CanopenError(node_id, f"{where}: 0x{index:04X} {var.name} is not "
                                   "PDO-mappable, but the driver maps it")
    return od


RPDO_LAYOUT: Final = (
    ((0x6040, 16), (0x607A, 32), (0x6060, 8)),
    ((0x60FF, 32), (0x6071, 16)),
    ((0x6081, 32), (0x6083, 32)),
    ((0x6084, 32),),
)
"""What each RPDO (1..4) carries: (index, bits) per mapped object."""
TPDO_LAYOUT: Final = (
    ((0x6041, 16), (0x6064, 32), (0x6061, 8)),
    ((0x606C, 32), (0x6077, 16), (0x603F, 16)),
    ((0x60F4, 32), (0x60FD, 32)),
)
"""What each TPDO (1..3) carries; TPDO4 is disabled."""
