"""Hardware-profile files (``hw/*.toml``) → validated, read-only objects.

A hardware profile says which backend serves each device interface of
:mod:`robocrane.devices.interfaces` and with what settings: the winch drives,
the torque (D/A) path, the A/D channels, the operator input device, the clock,
and the simulator's settings when something is simulated; plus the operator
timeouts, the button map, the friction calibration and the control period.
``hw/sim.toml`` is the default: the simulated crane for everything. The format
is documented field by field in ``hw/README.md``.

Every error names the file and the dotted field (:class:`HardwareProfileError`);
unknown keys are rejected, so a typo cannot silently fall back to a default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal, cast

import numpy as np

from robocrane.config import Table, as_float, read_toml
from robocrane.control.modes import DEFAULT_BUTTONS as SEED_BUTTONS
from robocrane.control.modes import describe_commands, valid_command
from robocrane.devices.interfaces import N_ANALOG_CHANNELS, N_DRIVES, FloatArray
from robocrane.errors import ConfigError
from robocrane.plausible import HW as HW_RANGES
from robocrane.resources import shipped_dir

DriveBackend = Literal["sim", "canopen"]
TorqueBackend = Literal["sim", "canopen"]
AnalogBackend = Literal["sim", "canopen", "none"]
OperatorBackend = Literal["scripted", "spaceball", "spacenavd", "stewart-joystick", "none"]
ClockBackend = Literal["sim", "monotonic"]

DRIVE_BACKENDS: tuple[DriveBackend, ...] = ("sim", "canopen")
TORQUE_BACKENDS: tuple[TorqueBackend, ...] = ("sim", "canopen")
ANALOG_BACKENDS: tuple[AnalogBackend, ...] = ("sim", "canopen", "none")
OPERATOR_BACKENDS: tuple[OperatorBackend, ...] = ("scripted", "spaceball", "spacenavd",
                                                  "stewart-joystick", "none")
AbortConnection = Literal["quick-stop", "disable-voltage", "fault"]
ABORT_CONNECTION: tuple[AbortConnection, ...] = ("quick-stop", "disable-voltage", "fault")
"""What a drive does by itself when it loses the master (0x6007 = 3, 2, 1)."""
ReferenceMethod = Literal["at-home", "homing"]
REFERENCE_METHODS: tuple[ReferenceMethod, ...] = ("at-home", "homing")
EstopSource = Literal["none", "drive-input"]
ESTOP_SOURCES: tuple[EstopSource, ...] = ("none", "drive-input")
CIA402_HOMING_METHODS: frozenset[int] = frozenset([*range(1, 36), 37])
"""CiA 402 homing methods (0x6098) the profile accepts."""
DEFAULT_SPACENAVD_SOCKET = "/var/run/spnav.sock"
"""Where spacenavd listens (libspnav's default; the daemon's ``socket`` setting)."""
CANOPEN_HEARTBEAT_S = 0.5
"""Default ``timeouts.heartbeat_s`` with CANopen drives: drives beat every 125 ms,
lost after 0.5 s (0.1 s failed at start-up on a loaded host)."""
CLOCK_BACKENDS: tuple[ClockBackend, ...] = ("sim", "monotonic")

DEFAULT_BUTTONS: MappingProxyType[int, str] = MappingProxyType(dict(SEED_BUTTONS))
"""The seed's button map (:data:`robocrane.control.modes.DEFAULT_BUTTONS`), used when a
profile has no ``[buttons]`` table."""

MAX_BUTTON = 32
DEFAULT_PHYSICS_DT_S = 1.0 / 1000.0
"""The simulated crane's rigid-body and contact step (MuJoCo) [s] (at most the
control period)."""
DEFAULT_BOARD_DT_S = 1.0 / 3000.0
"""The servo-board emulation's cycle: about the seed's 340 µs, a divisor of 1 ms [s]."""

HW_DIR = shipped_dir("hw")
DEFAULT_PROFILE = HW_DIR / "sim.toml"


class HardwareProfileError(ConfigError):
    """A hardware profile is malformed; the message names the file and the field."""


@dataclass(frozen=True)
class CanopenSettings:
    """CANopen (CiA 402) drive bus settings.

    Attributes:
        interface: python-can interface name (``"socketcan"``, ``"virtual"``, ...).
        channel: bus channel (``"can0"``).
        bitrate: bus bit rate [bit/s].
        node_ids: node id of the drive of cable 1..6.
        units_per_count: drive position units per encoder count of the crane
            model, per drive (velocities and accelerations scale alike); 1 when
            the drive reads the cable encoder itself.
        sync_period_s: SYNC (PDO exchange) period [s]; None: the control period.
        eds: per drive an EDS/DCF file describing its object dictionary (absolute
            paths), or () for the built-in CiA 402 dictionary.
        master_node_id: the controller's node id (its heartbeat COB-ID 0x700 + id).
        master_heartbeat_s: the controller's heartbeat period [s].
        master_timeout_s: the drives' consumer-heartbeat time (0x1016) [s]: a drive
            that hears no controller heartbeat this long acts on ``abort_connection``.
        abort_connection: 0x6007: what a drive does by itself when it loses the master.
        sync_watchdog: write the SYNC period to 0x1006 so the drives supervise SYNC.
        limit_switches: act on the drives' limit-switch inputs (0x60FD bits 0/1).
        software_limits_m: ``(min, max)`` cable length written as software position
            limits (0x607D) [m], or None for the model's range.
    """

    interface: str
    channel: str
    bitrate: int
    node_ids: tuple[int, ...]
    units_per_count: tuple[float, ...] = (1.0,) * N_DRIVES
    sync_period_s: float | None = None
    eds: tuple[str, ...] = ()
    master_node_id: int = 127
    master_heartbeat_s: float = 0.1
    master_timeout_s: float = 0.5
    abort_connection: AbortConnection = "quick-stop"
    sync_watchdog: bool = True
    limit_switches: bool = True
    software_limits_m: tuple[float, float] | None = None


@dataclass(frozen=True)
class DrivesConfig:
    """``[drives]``: the winch servo drives.

    Attributes:
        backend: ``"sim"`` (servo-board emulation on the simulated crane) or
            ``"canopen"`` (CiA 402 drives).
        following_error_limit_m: position error that faults a drive [m of cable].
        canopen: bus settings (``canopen`` backend only).
    """

    backend: DriveBackend
    following_error_limit_m: float
    canopen: CanopenSettings | None = None


@dataclass(frozen=True, eq=False)
class TorqueConfig:
    """``[torque]``: the D/A torque path.

    Attributes:
        backend: ``"sim"`` or ``"canopen"`` (cyclic synchronous torque).
        rated_torque_nm: per-drive rated torque, the unit of CiA 402 torque
            targets (per mille of it) [N·m] (``canopen`` only).
    """

    backend: TorqueBackend
    rated_torque_nm: FloatArray | None = None


@dataclass(frozen=True)
class AnalogConfig:
    """``[analog]``: the A/D converter and what is wired to which channel (0..15).

    Attributes:
        backend: ``"sim"``, ``"canopen"`` (a CiA 401 analog input module on the
            drives' bus) or ``"none"`` (no A/D: no force sensor, load cells or
            Stewart joystick).
        range_v: input range ``±range_v`` [V]; readings clip there.
        force_sensor_channel: the leaf-spring potentiometer's channel, or None.
        load_cell_channels: channels of the load cells of cables 1..6, or ().
        load_cell_scale_v_per_n, load_cell_offset_v: ``V = offset + scale·t``.
        joystick_channels: channels of the Stewart joystick's legs 1..6, or ().
        node_id: the CiA 401 module's node id (``canopen`` only).
        volts_per_unit: its 0x6401 reading → volts [V per unit] (``canopen`` only).
    """

    backend: AnalogBackend
    range_v: float
    force_sensor_channel: int | None
    load_cell_channels: tuple[int, ...]
    load_cell_scale_v_per_n: float
    load_cell_offset_v: float
    joystick_channels: tuple[int, ...]
    node_id: int | None = None
    volts_per_unit: float = 10.0 / 32767.0


DEFAULT_ANALOG = AnalogConfig(
    backend="sim",
    range_v=10.0,
    force_sensor_channel=0,
    load_cell_channels=(1, 2, 3, 4, 5, 6),
    load_cell_scale_v_per_n=0.001,
    load_cell_offset_v=0.0,
    joystick_channels=(8, 9, 10, 11, 12, 13),
)
"""The channel map of ``hw/sim.toml``: force sensor on 0, load cells of cables
1..6 on 1..6, Stewart joystick legs 1..6 on 8..13."""


@dataclass(frozen=True)
class OperatorConfig:
    """``[operator]``: the operator input device.

    Attributes:
        backend: ``"scripted"`` (a timeline, scripted tests), ``"spaceball"``
            (RS-232), ``"stewart-joystick"`` (through the A/D) or ``"none"``.
        port: serial port of the Spaceball.
        baudrate: its bit rate [bit/s].
        joystick_model: model file (or shipped name) of the Stewart joystick.
    """

    backend: OperatorBackend
    port: str = ""
    baudrate: int = 9600
    joystick_model: str = ""
    socket: str = DEFAULT_SPACENAVD_SOCKET
    mapping: InputMapping | None = None
    calibration: str = ""


@dataclass(frozen=True)
class InputMapping:
    """``[operator]`` mapping fields of the 6-DOF devices (Spaceball, spacenavd, Stewart).

    Attributes:
        dead_zone: per device axis fraction of full scale [0, 1) that reads zero.
        full_scale: device units that read 1.0 per device axis (None: the driver's).
        permutation: crane axis i takes device axis ``permutation[i]`` (0-based here,
            1..6 in the file).
        signs: ±1 per crane axis, after the permutation.
        scales: per crane axis gain ≥ 0 (None: 1).
    """

    dead_zone: tuple[float, ...] | None = None
    full_scale: tuple[float, ...] | None = None
    permutation: tuple[int, ...] | None = None
    signs: tuple[float, ...] | None = None
    scales: tuple[float, ...] | None = None


@dataclass(frozen=True, eq=False)
class ReferenceConfig:
    """``[reference]``: how the drives' counts are tied to cable lengths.

    Attributes:
        file: the reference file (absolute path), written by ``robocrane home``.
        method: ``"at-home"`` (the crane stands at the model's home pose when
            referenced) or ``"homing"`` (each drive runs CiA 402 homing).
        homing_method: 0x6098 for ``homing``.
        homing_speeds_m_s: 0x6099 (search for switch, search for zero) [m/s of cable].
        homing_accel_m_s2: 0x609A [m/s²].
        homing_lengths_m: per cable its length when its drive stands at the homing
            mark [m] (``homing`` only).
        homing_timeout_s: longest homing run [s].
        tolerance_m: at start-up a drive whose position differs from the one last
            saved in the file by more than this has lost the reference [m].
    """

    file: str
    method: ReferenceMethod = "at-home"
    homing_method: int = 37
    homing_speeds_m_s: tuple[float, float] = (0.02, 0.005)
    homing_accel_m_s2: float = 0.1
    homing_lengths_m: FloatArray | None = None
    homing_timeout_s: float = 120.0
    tolerance_m: float = 0.02


@dataclass(frozen=True)
class EstopConfig:
    """``[estop]``: the emergency-stop / safe-torque-off input.

    Attributes:
        source: ``"none"`` or ``"drive-input"`` (a bit of the drives' 0x60FD).
        input_bit: the 0x60FD bit (3: CiA 402's interlock; 16..31 manufacturer inputs).
        drives: the drives (0-based) the input is wired to.
    """

    source: EstopSource = "none"
    input_bit: int = 3
    drives: tuple[int, ...] = tuple(range(N_DRIVES))


@dataclass(frozen=True)
class SimConfig:
    """``[sim]``: settings of the simulated crane.

    Attributes:
        physics_dt_s: rigid-body and contact step (MuJoCo) [s]; adjusted so
            that the control period is a whole number of steps.
        board_dt_s: servo-board, winch and encoder step [s]; adjusted so that
            the physics step is a whole number of board steps.
        seed: seed of the sensor-noise generator.
        noise: whether sensor noise is on.
        encoder_noise_counts: standard deviation of the encoder read noise [counts].
        analog_noise_v: standard deviation of the A/D noise [V].
        servo_bandwidth_hz: position-loop bandwidth the emulated boards are tuned to.
        platform_damping: viscous drag on the platform ``(linear N·s/m,
            angular N·m·s/rad)`` (air drag; 0 by default).
    """

    physics_dt_s: float = DEFAULT_PHYSICS_DT_S
    board_dt_s: float = DEFAULT_BOARD_DT_S
    seed: int = 0
    noise: bool = False
    encoder_noise_counts: float = 1.0
    analog_noise_v: float = 0.002
    servo_bandwidth_hz: float = 8.0
    platform_damping: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class Timeouts:
    """``[timeouts]``: operator input older than ``operator_timeout_s`` is stale;
    a device or process silent for ``heartbeat_s`` is lost [s]."""

    operator_timeout_s: float = 0.25
    heartbeat_s: float = 0.1


@dataclass(frozen=True, eq=False)
class Calibration:
    """``[calibration]``: identified winch friction at the motor shaft, per winch.

    Attributes:
        coulomb_nm: Coulomb friction torque [N·m].
        viscous_nm_s: viscous friction [N·m per motor rad/s].
        note: free text (when and how it was identified).
    """

    coulomb_nm: FloatArray
    viscous_nm_s: FloatArray
    note: str = ""


@dataclass(frozen=True, eq=False)
class HardwareProfile:
    """A validated hardware profile (see ``hw/README.md``).

    Attributes:
        name, description, source: identification; ``source`` is the file.
        period_s: the control period (``[control] period_s``) [s].
        drives, torque, analog, operator: the device backends and settings.
        clock: ``"sim"`` (the plant's time) or ``"monotonic"``.
        sim: simulator settings (used by the ``sim`` backends).
        timeouts: operator and heartbeat timeouts.
        buttons: button number (1-based) → command (any of
            :data:`robocrane.control.modes.COMMANDS`).
        calibration: identified friction, or None (use the model's).
    """

    name: str
    description: str
    source: str
    period_s: float
    drives: DrivesConfig
    torque: TorqueConfig
    analog: AnalogConfig
    operator: OperatorConfig
    clock: ClockBackend
    sim: SimConfig = field(default_factory=SimConfig)
    timeouts: Timeouts = field(default_factory=Timeouts)
    buttons: MappingProxyType[int, str] = field(default_factory=lambda: DEFAULT_BUTTONS)
    calibration: Calibration | None = None
    reference: ReferenceConfig | None = None
    estop: EstopConfig = field(default_factory=EstopConfig)

    @property
    def uses_sim(self) -> bool:
        """Whether any device is served by the simulated crane."""
        return "sim" in (self.drives.backend, self.torque.backend, self.analog.backend,
                         self.clock)

    def button_action(self, button: int) -> str | None:
        """The action of a button (1-based), or None when it does nothing."""
        return self.buttons.get(button)

    def physics_steps_per_period(self) -> int:
        """Physics steps per control period (an integer by construction)."""
        return round(self.period_s / self.sim.physics_dt_s)


# -- reading -------------------------------------------------------------------
class _Table(Table):
    """:class:`Table` whose nested tables and unknown-key message point at hw/README.md."""

    def table(self, key: str, *, required: bool = True) -> _Table:
        v = self.raw(key, None if not required else ...)
        if v is ...:
            raise self.fail(key, "missing required table")
        if v is None:
            v = {}
        if not isinstance(v, dict):
            raise self.fail(key, "must be a table")
        return _Table(v, self.file, self.field(key), self.error, self.ranges)

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self._used)
        if unknown:
            raise self.fail(unknown[0], "unknown field (check the spelling; see hw/README.md)")


def _channel(t: _Table, key: str) -> int | None:
    if not t.has(key):
        t.raw(key, None)
        return None
    return t.integer(key, minimum=0, maximum=N_ANALOG_CHANNELS - 1)


def _channels(t: _Table, key: str, n: int) -> tuple[int, ...]:
    v = t.raw(key, [])
    if v == []:
        return ()
    if not isinstance(v, list) or len(v) != n:
        raise t.fail(key, f"must be an array of {n} channel numbers, got {v!r}")
    out = []
    for x in v:
        if isinstance(x, bool) or not isinstance(x, int) or not 0 <= x < N_ANALOG_CHANNELS:
            raise t.fail(key, f"channels are integers 0..{N_ANALOG_CHANNELS - 1}, got {x!r}")
        out.append(int(x))
    return tuple(out)


def _choice(t: _Table, key: str, choices: tuple[str, ...]) -> str:
    return t.string(key, choices=choices)


def _drives(root: _Table) -> DrivesConfig:
    t = root.table("drives")
    backend = cast(DriveBackend, _choice(t, "backend", DRIVE_BACKENDS))
    ferr = t.number("following_error_limit_m", 0.02, positive=True)
    canopen = None
    if backend == "canopen":
        ids = t.raw("node_ids")
        if (not isinstance(ids, list) or len(ids) != N_DRIVES
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in ids)):
            raise t.fail("node_ids", f"must be an array of {N_DRIVES} integers, got {ids!r}")
        if not all(1 <= x <= 127 for x in ids):
            raise t.fail("node_ids", f"CANopen node ids are 1..127, got {ids}")
        if len(set(ids)) != N_DRIVES:
            raise t.fail("node_ids", f"node ids must be distinct, got {ids}")
        upc = t.array("units_per_count", (N_DRIVES,), 1.0, positive=True, broadcast_scalar=True)
        sync = None
        if t.has("sync_period_s"):
            sync = t.number("sync_period_s", minimum=1e-4, maximum=0.1)
        else:
            t.raw("sync_period_s", None)
        canopen = CanopenSettings(
            t.string("interface", "socketcan"),
            t.string("channel", "can0"),
            t.integer("bitrate", 1_000_000, minimum=10_000, maximum=1_000_000),
            tuple(int(x) for x in ids),
            tuple(float(x) for x in upc),
            sync,
            **_canopen_supervision(t, ids),
        )
    t.finish()
    return DrivesConfig(backend, ferr, canopen)


def _relative_path(t: _Table, value: str) -> str:
    """A path from a profile, relative to the profile's directory unless absolute."""
    p = Path(value).expanduser()
    if not p.is_absolute() and t.file not in ("", "<string>"):
        p = Path(t.file).resolve().parent / p
    return str(p)


def _canopen_supervision(t: _Table, ids: list[int]) -> dict[str, Any]:
    """The ``[drives]`` fields of commissioning: EDS, master supervision, limits."""
    out: dict[str, Any] = {}
    eds = t.raw("eds", None)
    if eds is not None:
        names = [eds] * N_DRIVES if isinstance(eds, str) else eds
        if (not isinstance(names, list) or len(names) != N_DRIVES
                or not all(isinstance(x, str) and x for x in names)):
            raise t.fail("eds", f"must be a file name or an array of {N_DRIVES} file names, "
                         f"got {eds!r}")
        out["eds"] = tuple(_relative_path(t, x) for x in names)
    master = t.integer("master_node_id", 127, minimum=1, maximum=127)
    if master in ids:
        raise t.fail("master_node_id", f"node id {master} is already a drive's")
    out["master_node_id"] = master
    hb = t.number("master_heartbeat_s", 0.1, minimum=0.01, maximum=1.0)
    tmo = t.number("master_timeout_s", 0.5, minimum=0.05, maximum=10.0)
    if tmo < 2.0 * hb:
        raise t.fail("master_timeout_s", f"must be at least twice master_heartbeat_s "
                     f"({2.0 * hb:g} s), got {tmo:g}")
    out["master_heartbeat_s"], out["master_timeout_s"] = hb, tmo
    out["abort_connection"] = t.string("abort_connection", "quick-stop",
                                       choices=ABORT_CONNECTION)
    out["sync_watchdog"] = t.boolean("sync_watchdog", True)
    out["limit_switches"] = t.boolean("limit_switches", True)
    if t.has("software_limits_m"):
        lo, hi = (float(x) for x in t.array("software_limits_m", (2,), positive=True))
        if not lo < hi:
            raise t.fail("software_limits_m", f"must be [min, max] with min < max, got "
                         f"[{lo:g}, {hi:g}]")
        out["software_limits_m"] = (lo, hi)
    else:
        t.raw("software_limits_m", None)
    return out


def _reference(root: _Table, drives: DrivesConfig) -> ReferenceConfig | None:
    if drives.backend != "canopen":
        if root.has("reference"):
            raise root.fail("reference", "a position reference is for canopen drives only")
        root.raw("reference", None)
        return None
    t = root.table("reference", required=False)
    stem = Path(root.file).stem if root.file not in ("", "<string>") else "profile"
    cfg = ReferenceConfig(
        file=_relative_path(t, t.string("file", f"{stem}.reference.json")),
        method=cast(ReferenceMethod, t.string("method", "at-home", choices=REFERENCE_METHODS)),
        tolerance_m=t.number("tolerance_m", 0.02, positive=True, maximum=1.0),
    )
    if cfg.method == "homing":
        method = t.integer("homing_method", 37, minimum=1, maximum=37)
        if method not in CIA402_HOMING_METHODS:
            raise t.fail("homing_method", "CiA 402 homing methods are 1..35 and 37")
        speeds = t.array("homing_speeds_m_s", (2,), [0.02, 0.005], positive=True)
        lengths = t.array("homing_lengths_m", (N_DRIVES,), positive=True)
        cfg = replace(cfg, homing_method=method,
                      homing_speeds_m_s=(float(speeds[0]), float(speeds[1])),
                      homing_accel_m_s2=t.number("homing_accel_m_s2", 0.1, positive=True),
                      homing_lengths_m=lengths,
                      homing_timeout_s=t.number("homing_timeout_s", 120.0, minimum=1.0,
                                                maximum=3600.0))
    t.finish()
    return cfg


def _estop(root: _Table, drives: DrivesConfig) -> EstopConfig:
    if not root.has("estop"):
        root.raw("estop", None)
        return EstopConfig()
    t = root.table("estop")
    source = cast(EstopSource, t.string("source", "none", choices=ESTOP_SOURCES))
    if source == "drive-input" and drives.backend != "canopen":
        raise t.fail("source", "\"drive-input\" needs canopen drives")
    bit = t.integer("input_bit", 3, minimum=0, maximum=31)
    wired = t.raw("drives", list(range(1, N_DRIVES + 1)))
    if (not isinstance(wired, list) or not wired
            or not all(isinstance(x, int) and not isinstance(x, bool) and 1 <= x <= N_DRIVES
                       for x in wired) or len(set(wired)) != len(wired)):
        raise t.fail("drives", f"must list distinct drives 1..{N_DRIVES}, got {wired!r}")
    t.finish()
    return EstopConfig(source, bit, tuple(int(x) - 1 for x in wired))


def _mapping(t: _Table) -> InputMapping:
    """The axis-mapping fields shared by the 6-DOF operator devices."""
    def six(key: str, *, positive: bool = False, nonnegative: bool = False
            ) -> tuple[float, ...] | None:
        if not t.has(key):
            t.raw(key, None)
            return None
        a = t.array(key, (N_DRIVES,), positive=positive, nonnegative=nonnegative,
                    broadcast_scalar=True)
        return tuple(float(x) for x in a)

    dz = six("dead_zone", nonnegative=True)
    if dz is not None and not all(v < 1.0 for v in dz):
        raise t.fail("dead_zone", f"must be in [0, 1), got {list(dz)}")
    perm = None
    if t.has("permutation"):
        v = t.raw("permutation")
        if (not isinstance(v, list) or sorted(v) != list(range(1, 7))
                or any(isinstance(x, bool) for x in v)):
            raise t.fail("permutation", f"must be the device axes 1..6 in crane-axis order "
                         f"(a permutation of 1..6), got {v!r}")
        perm = tuple(int(x) - 1 for x in v)
    else:
        t.raw("permutation", None)
    signs = six("signs")
    if signs is not None and any(x not in (1.0, -1.0) for x in signs):
        raise t.fail("signs", f"each sign must be 1 or -1, got {list(signs)}")
    return InputMapping(dz, six("full_scale", positive=True), perm, signs,
                        six("scales", nonnegative=True))


def _torque(root: _Table) -> TorqueConfig:
    t = root.table("torque")
    backend = cast(TorqueBackend, _choice(t, "backend", TORQUE_BACKENDS))
    rated = None
    if backend == "canopen":
        rated = t.array("rated_torque_nm", (N_DRIVES,), positive=True, broadcast_scalar=True)
    t.finish()
    return TorqueConfig(backend, rated)


def _analog(root: _Table) -> AnalogConfig:
    t = root.table("analog")
    backend = cast(AnalogBackend, _choice(t, "backend", ANALOG_BACKENDS))
    cfg = AnalogConfig(
        backend,
        t.number("range_v", 10.0, positive=True),
        _channel(t, "force_sensor_channel"),
        _channels(t, "load_cell_channels", N_DRIVES),
        t.number("load_cell_scale_v_per_n", 0.001, positive=True),
        t.number("load_cell_offset_v", 0.0),
        _channels(t, "joystick_channels", N_DRIVES),
    )
    if abs(cfg.load_cell_offset_v) >= cfg.range_v:
        raise t.fail("load_cell_offset_v", f"{cfg.load_cell_offset_v:g} V lies outside the "
                     f"input range ±{cfg.range_v:g} V (range_v)")
    if backend == "canopen":
        cfg = replace(cfg, node_id=t.integer("node_id", minimum=1, maximum=127),
                      volts_per_unit=t.number("volts_per_unit", 10.0 / 32767.0, positive=True))
    used: dict[int, str] = {}
    named: list[tuple[str, list[int | None]]] = [
             ("force_sensor_channel", [cfg.force_sensor_channel]),
             ("load_cell_channels", list(cfg.load_cell_channels)),
             ("joystick_channels", list(cfg.joystick_channels))]
    for key, chans in named:
        for c in chans:
            if c is None:
                continue
            if c in used:
                raise t.fail(key, f"channel {c} is already used by {used[c]}")
            used[c] = key
    if backend == "none" and used:
        raise t.fail("backend", "backend \"none\" has no channels; remove the channel map")
    t.finish()
    return cfg


def _operator(root: _Table) -> OperatorConfig:
    t = root.table("operator")
    backend = cast(OperatorBackend, _choice(t, "backend", OPERATOR_BACKENDS))
    if backend == "spaceball":
        cfg = OperatorConfig(backend, port=_port(t, "port"),
                             baudrate=t.integer("baudrate", 9600, minimum=300, maximum=115200),
                             mapping=_mapping(t))
    elif backend == "spacenavd":
        cfg = OperatorConfig(backend, socket=_port(t, "socket", DEFAULT_SPACENAVD_SOCKET,
                                                   "spacenavd's socket"),
                             mapping=_mapping(t))
    elif backend == "stewart-joystick":
        cal = t.raw("calibration", "")
        if not isinstance(cal, str):
            raise t.fail("calibration", f"must be a file name, got {cal!r}")
        cfg = OperatorConfig(backend, joystick_model=t.path_value("model", "models",
                                                           "stewart-joystick"),
                             mapping=_mapping(t),
                             calibration=_relative_path(t, cal) if cal else "")
        m = cfg.mapping
        if m is not None and (m.full_scale is not None or m.scales is not None):
            raise t.fail("full_scale" if m.full_scale is not None else "scales",
                         "the Stewart joystick's full scale is its model's full_scale_m/_rad")
    else:
        cfg = OperatorConfig(backend)
    t.finish()
    return cfg


def _port(t: _Table, key: str, default: Any = None, what: str = "a serial port") -> str:
    """A serial port or socket; ``@runtime/NAME`` is NAME in the private runtime directory
    (:mod:`robocrane.runtime`, created and checked here, so nobody else can take it)."""
    from robocrane import runtime

    port = t.string(key) if default is None else t.string(key, default)
    if not port.strip():
        example = "\"/dev/ttyS0\" or \"@runtime/spaceball\"" if key == "port" else \
            "\"/var/run/spnav.sock\" or \"@runtime/spnav.sock\""
        raise t.fail(key, f"must name {what} (e.g. {example})")
    try:
        return runtime.expand(port)
    except runtime.RuntimeDirError as exc:
        raise t.fail(key, str(exc)) from None


def _snap(t: _Table, key: str, dt: float, whole_s: float, what: str) -> float:
    """``whole_s`` divided by the whole number of steps nearest ``dt`` (within 5 % of ``dt``)."""
    steps = max(1, round(whole_s / dt))
    snapped = whole_s / steps
    if abs(snapped - dt) > 0.05 * dt:
        raise t.fail(key, f"{what} {whole_s:.6g} s must be close to a whole number of steps "
                     f"(nearest: {steps} steps of {snapped:.6g} s)")
    return snapped


def _sim(root: _Table, period_s: float) -> SimConfig:
    t = root.table("sim", required=False)
    dt = t.number("physics_dt_s", min(DEFAULT_PHYSICS_DT_S, period_s), minimum=1e-5,
                  maximum=0.002)
    if dt > period_s:
        raise t.fail("physics_dt_s", f"must not exceed the control period ({period_s:g} s)")
    snapped = _snap(t, "physics_dt_s", dt, period_s, "the control period")
    given = "board_dt_s" in t.data
    board = t.number("board_dt_s", min(DEFAULT_BOARD_DT_S, snapped), minimum=1e-5,
                     maximum=0.002)
    if board > snapped:
        raise t.fail("board_dt_s", f"must not exceed the physics step ({snapped:.6g} s)")
    if given:
        board = _snap(t, "board_dt_s", board, snapped, "the physics step")
    else:  # the whole fraction of the physics step nearest the default
        board = snapped / max(1, round(snapped / board))
    damping = t.raw("platform_damping", [0.0, 0.0])
    if (not isinstance(damping, list) or len(damping) != 2
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in damping)
            or not all(math.isfinite(as_float(x)) and x >= 0 for x in damping)):
        raise t.fail("platform_damping", "must be [linear N·s/m, angular N·m·s/rad], "
                     f"two numbers not negative, got {damping!r}")
    t.check_range("platform_damping", damping)
    cfg = SimConfig(
        physics_dt_s=snapped,
        board_dt_s=board,
        seed=t.integer("seed", 0, minimum=0),
        noise=t.boolean("noise", False),
        encoder_noise_counts=t.number("encoder_noise_counts", 1.0, nonnegative=True),
        analog_noise_v=t.number("analog_noise_v", 0.002, nonnegative=True),
        servo_bandwidth_hz=t.number("servo_bandwidth_hz", 8.0, minimum=0.5, maximum=100.0),
        platform_damping=(float(damping[0]), float(damping[1])),
    )
    t.finish()
    return cfg


def _buttons(root: _Table) -> MappingProxyType[int, str]:
    if not root.has("buttons"):
        root.raw("buttons", None)
        return DEFAULT_BUTTONS
    t = root.table("buttons")
    out: dict[int, str] = {}
    seen: dict[str, int] = {}
    for key in list(t.data):
        try:
            n = int(key)
        except ValueError:
            raise t.fail(key, "button keys are button numbers (1, 2, ...)") from None
        if not 1 <= n <= MAX_BUTTON or str(n) != key.strip():
            raise t.fail(key, f"button numbers are 1..{MAX_BUTTON}")
        action = t.string(key)
        if not valid_command(action):
            raise t.fail(key, f"unknown command {action!r} (commands: {describe_commands()})")
        if action in seen:
            raise t.fail(key, f"action {action!r} is already on button {seen[action]}")
        seen[action] = n
        out[n] = action
    t.finish()
    return MappingProxyType(dict(sorted(out.items())))


def _calibration(root: _Table) -> Calibration | None:
    if not root.has("calibration"):
        root.raw("calibration", None)
        return None
    t = root.table("calibration")
    cal = Calibration(
        t.array("coulomb_nm", (N_DRIVES,), nonnegative=True, broadcast_scalar=True),
        t.array("viscous_nm_s", (N_DRIVES,), nonnegative=True, broadcast_scalar=True),
        t.string("note", ""),
    )
    problem = note_problem(cal.note)
    if problem is not None:
        raise t.fail("note", problem)
    t.finish()
    return cal


MAX_NOTE_CHARS = 500


def note_problem(note: str) -> str | None:
    """What is wrong with a calibration note (one line of text), or None."""
    if len(note) > MAX_NOTE_CHARS:
        return f"must be at most {MAX_NOTE_CHARS} characters, got {len(note)}"
    if any(ord(c) < 32 or ord(c) == 127 for c in note):
        return "must be one line of text (no control characters)"
    return None


def load_hw_profile_data(data: dict[str, Any], file: str = "<string>") -> HardwareProfile:
    """Build a profile from already-parsed TOML (``file`` names it in errors).

    Raises:
        HardwareProfileError: a missing, malformed, unknown or inconsistent field.
    """
    root = _Table(data, file, "", HardwareProfileError, HW_RANGES)
    name = root.string("name", Path(file).stem)
    description = root.string("description", "")
    ct = root.table("control", required=False)
    period = ct.number("period_s", 0.001, minimum=1e-4, maximum=0.1)
    ct.finish()
    clk = root.table("clock")
    clock = cast(ClockBackend, _choice(clk, "backend", CLOCK_BACKENDS))
    clk.finish()
    drives = _drives(root)
    torque = _torque(root)
    analog = _analog(root)
    operator = _operator(root)
    sim = _sim(root, period)
    tt = root.table("timeouts", required=False)
    timeouts = Timeouts(
        tt.number("operator_timeout_s", 0.25, positive=True),
        tt.number("heartbeat_s", CANOPEN_HEARTBEAT_S if drives.backend == "canopen" else 0.1,
                  positive=True),
    )
    if timeouts.operator_timeout_s < period:
        raise tt.fail("operator_timeout_s", f"must be at least the control period ({period:g} s)")
    if timeouts.heartbeat_s < period:
        raise tt.fail("heartbeat_s", f"must be at least the control period ({period:g} s)")
    tt.finish()
    buttons = _buttons(root)
    calibration = _calibration(root)
    reference = _reference(root, drives)
    estop = _estop(root, drives)
    root.finish()

    def need_sim_drives(section: str, what: str) -> None:
        if drives.backend != "sim":
            raise HardwareProfileError(
                file, f"{section}.backend",
                f"{what} needs the simulated crane, but drives.backend is {drives.backend!r}")

    if clock == "sim":
        need_sim_drives("clock", "the simulated clock")
    if torque.backend == "sim":
        need_sim_drives("torque", "the simulated torque path")
    if torque.backend == "canopen" and drives.backend != "canopen":
        raise HardwareProfileError(file, "torque.backend",
                                   "the canopen torque path needs canopen drives")
    if analog.backend == "sim":
        need_sim_drives("analog", "the simulated A/D")
    if analog.backend == "canopen":
        if drives.canopen is None:
            raise HardwareProfileError(file, "analog.backend",
                                       "the canopen A/D module sits on the drives' bus: it "
                                       "needs canopen drives")
        if analog.node_id in drives.canopen.node_ids:
            raise HardwareProfileError(file, "analog.node_id",
                                       f"node id {analog.node_id} is already a drive's")
    if drives.canopen is not None and drives.canopen.sync_period_s is not None and (
            drives.canopen.sync_period_s > timeouts.heartbeat_s):
        raise HardwareProfileError(file, "drives.sync_period_s",
                                   "must not exceed timeouts.heartbeat_s")
    if drives.canopen is not None and analog.node_id == drives.canopen.master_node_id:
        raise HardwareProfileError(file, "analog.node_id",
                                   f"node id {analog.node_id} is drives.master_node_id")
    if operator.backend == "stewart-joystick" and not analog.joystick_channels:
        raise HardwareProfileError(file, "analog.joystick_channels",
                                   "the Stewart joystick needs its six A/D channels")
    return HardwareProfile(
        name=name,
        description=description,
        source=file,
        period_s=period,
        drives=drives,
        torque=torque,
        analog=analog,
        operator=operator,
        clock=clock,
        sim=sim,
        timeouts=timeouts,
        buttons=buttons,
        calibration=calibration,
        reference=reference,
        estop=estop,
    )


def resolve_hw_profile_path(name: str | Path) -> Path:
    """A profile path as given, or a shipped profile by name (``"sim"`` → ``hw/sim.toml``)."""
    p = Path(name)
    if p.exists() or p.suffix == ".toml" or len(p.parts) > 1:
        return p
    shipped = HW_DIR / f"{name}.toml"
    return shipped if shipped.exists() else p


def load_hw_profile(path: str | Path = DEFAULT_PROFILE) -> HardwareProfile:
    """Load and validate a hardware profile (a path, or a shipped name like ``"sim"``).

    Raises:
        HardwareProfileError: the file is missing or malformed; the message
            names the file and the field.
    """
    p = resolve_hw_profile_path(path)
    return load_hw_profile_data(read_toml(p, HardwareProfileError), str(p))


def friction_or_model(
    profile: HardwareProfile, coulomb_nm: FloatArray, viscous_nm_s: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The calibrated friction if the profile has one, else the given (model) values."""
    if profile.calibration is None:
        return np.asarray(coulomb_nm), np.asarray(viscous_nm_s)
    return profile.calibration.coulomb_nm, profile.calibration.viscous_nm_s
