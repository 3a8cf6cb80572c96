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
OperatorBackend = Literal["scripted", "spaceball", "stewart-joystick", "none"]
ClockBackend = Literal["sim", "monotonic"]

DRIVE_BACKENDS: tuple[DriveBackend, ...] = ("sim", "canopen")
TORQUE_BACKENDS: tuple[TorqueBackend, ...] = ("sim", "canopen")
ANALOG_BACKENDS: tuple[AnalogBackend, ...] = ("sim", "canopen", "none")
OPERATOR_BACKENDS: tuple[OperatorBackend, ...] = ("scripted", "spaceball", "stewart-joystick",
                                                  "none")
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
    """

    interface: str
    channel: str
    bitrate: int
    node_ids: tuple[int, ...]
    units_per_count: tuple[float, ...] = (1.0,) * N_DRIVES
    sync_period_s: float | None = None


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
        )
    t.finish()
    return DrivesConfig(backend, ferr, canopen)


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
                             baudrate=t.integer("baudrate", 9600, minimum=300, maximum=115200))
    elif backend == "stewart-joystick":
        cfg = OperatorConfig(backend,
                             joystick_model=t.path_value("model", "models", "stewart-joystick"))
    else:
        cfg = OperatorConfig(backend)
    t.finish()
    return cfg


def _port(t: _Table, key: str) -> str:
    """A serial port; ``@runtime/NAME`` is NAME in the private runtime directory
    (:mod:`robocrane.runtime`, created and checked here, so nobody else can take it)."""
    from robocrane import runtime

    port = t.string(key)
    if not port.strip():
        raise t.fail(key, "must name a serial port (e.g. \"/dev/ttyS0\" or "
                     "\"@runtime/spaceball\")")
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
        tt.number("heartbeat_s", 0.1, positive=True),
    )
    if timeouts.operator_timeout_s < period:
        raise tt.fail("operator_timeout_s", f"must be at least the control period ({period:g} s)")
    if timeouts.heartbeat_s < period:
        raise tt.fail("heartbeat_s", f"must be at least the control period ({period:g} s)")
    tt.finish()
    buttons = _buttons(root)
    calibration = _calibration(root)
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
