"""Open the devices a hardware profile names: :func:`open_devices`.

``open_devices(profile, crane)`` returns the
:class:`~robocrane.control.controller.Devices` the controller consumes, built
from the profile's backends:

* ``drives = "sim"``: the simulated crane
  (:func:`robocrane.sim.devices.open_simulated`): drives, D/A torque path,
  A/D and clock from the plant; with ``clock = "monotonic"`` the plant is
  paced in real time (:class:`~robocrane.devices.clock.PacedClock`);
* ``drives = "canopen"``: CiA 402 drives
  (:class:`~robocrane.devices.canopen402.CanopenDrives`), started here, with
  their position reference from the profile's reference file checked
  (:mod:`robocrane.devices.reference`; without a valid one servo-on is
  refused) and the software limits, limit switches, e-stop input and the
  drives' supervision of the controller configured; ``torque = "canopen"`` is
  the same object (cyclic synchronous torque); the clock is ``time.monotonic``;
* ``analog = "canopen"``: a CiA 401 analog input module on the drives' bus
  (:class:`~robocrane.devices.canopen402.CanopenAnalogInputs`); load cells that
  all read 0 V are a start-up error (the controller would take every cable as
  slack and never move);
* ``operator``: ``scripted`` (a timeline on the controller's clock),
  ``spaceball`` (:class:`~robocrane.devices.spaceball.SpaceballDriver` on
  ``operator.port``, stamped on the controller's clock), ``spacenavd``
  (:class:`~robocrane.devices.spacenav.SpacenavDriver` on ``operator.socket``),
  ``stewart-joystick``
  (:class:`~robocrane.devices.stewart.StewartJoystickInput` on the A/D's
  ``joystick_channels``), ``none`` (always stale).

The result is a :class:`HardwareDevices` (a ``Devices`` with the plant, if
any, and a :meth:`~HardwareDevices.close` that releases ports and buses);
use it as a context manager.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from robocrane.control.controller import Devices
from robocrane.crane import Crane
from robocrane.devices.clock import MonotonicClock
from robocrane.devices.interfaces import (
    AnalogInputs,
    Clock,
    OperatorInput,
    OperatorInputDevice,
    TorqueOutput,
    WinchDrives,
)
from robocrane.errors import RobocraneError
from robocrane.hwprofile import HardwareProfile, HardwareProfileError

if TYPE_CHECKING:
    from robocrane.devices.canopen402 import Cia402Config, DriveReference
    from robocrane.devices.reference import ReferenceRecord
    from robocrane.devices.spaceball import DriverTimings, SpaceballConfig
    from robocrane.devices.stewart import LegCalibration, StewartInputConfig

__all__ = ["LOAD_CELL_ZERO_V", "HardwareDevices", "NoOperator", "cia402_config",
           "open_devices", "reference_for"]

LOAD_CELL_ZERO_V = 0.005
"""Load cells all within this of 0 V at start-up are not connected (or not powered) [V]."""
LOAD_CELL_SETTLE_S = 0.2
"""How long the start-up check averages the load cells [s]."""


class NoOperator:
    """The ``none`` operator: no input device, the input is always stale."""

    def __init__(self, clock: Clock) -> None:
        self._clock = clock

    def read(self) -> OperatorInput:
        """An idle, stale reading."""
        return OperatorInput.idle(-math.inf, stale=True)


@dataclass(eq=False)
class HardwareDevices(Devices):
    """:class:`~robocrane.control.controller.Devices` plus what opened them.

    Attributes:
        profile: the hardware profile.
        plant: the simulated crane when the drives are simulated, else None.
        closers: called in reverse order by :meth:`close`.
    """

    profile: HardwareProfile | None = None
    plant: Any = None
    closers: list[Callable[[], None]] = field(default_factory=list)
    reference_problem: str = ""
    """Why the drives have no valid position reference ("" when they have one, or
    need none): servo-on is refused until ``robocrane home`` makes one."""

    def close(self) -> None:
        """Release every port and bus opened for these devices (idempotent)."""
        while self.closers:
            fn = self.closers.pop()
            try:
                fn()
            except Exception:  # closing must go on for the rest
                pass

    def __enter__(self) -> HardwareDevices:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def cia402_config(profile: HardwareProfile, crane: Crane) -> Cia402Config:
    """The CiA 402 driver settings a profile and a crane model imply.

    Counter width and counts per metre come from the model's ``[encoders]``;
    ``units_per_count`` and the SYNC period (default: the control period) from
    ``[drives]``; the following-error window is ``following_error_limit_m``
    in counts; the haul-in torque direction is the direction of shortening
    cable (``−sign(counts_per_m)``); rated torque from ``[torque]``; speeds and
    accelerations used before the first command from the model's cable limits.

    Raises:
        HardwareProfileError: the profile's drives are not ``canopen``.
        RobocraneError: the model lacks encoders or limits.
    """
    from robocrane.devices.canopen402 import ABORT_CONNECTION_CODES, Cia402Config

    co = profile.drives.canopen
    if co is None:
        raise HardwareProfileError(profile.source, "drives.backend",
                                   "CiA 402 settings need drives.backend = \"canopen\"")
    if crane.encoders is None or crane.limits is None:
        raise RobocraneError(f"model {crane.name!r} lacks [encoders] or [limits], which the "
                             "CANopen drives need for their scaling")
    cpm = np.abs(np.asarray(crane.encoders.counts_per_m, dtype=np.float64))
    sign = -np.sign(np.asarray(crane.encoders.counts_per_m, dtype=np.float64))
    lim = crane.limits
    estop = profile.estop
    return Cia402Config(
        counter_bits=crane.encoders.counter_bits,
        units_per_count=np.array(co.units_per_count),
        torque_sign=sign,
        rated_torque_nm=profile.torque.rated_torque_nm,
        following_error_window_counts=profile.drives.following_error_limit_m * cpm,
        sync_period_s=co.sync_period_s or profile.period_s,
        heartbeat_timeout_s=profile.timeouts.heartbeat_s,
        default_speed_counts_s=lim.cable_speed_m_s * cpm,
        default_accel_counts_s2=lim.cable_accel_m_s2 * cpm,
        master_node_id=co.master_node_id,
        master_heartbeat_s=co.master_heartbeat_s,
        master_timeout_s=co.master_timeout_s,
        abort_connection=ABORT_CONNECTION_CODES[co.abort_connection],
        sync_watchdog=co.sync_watchdog,
        limit_switches=co.limit_switches,
        estop_bit=estop.input_bit if estop.source == "drive-input" else None,
        estop_drives=estop.drives,
        eds=co.eds,
        require_reference=True,
    )


def reference_for(profile: HardwareProfile, crane: Crane, drives: Any
                  ) -> tuple[DriveReference | None, str, ReferenceRecord | None]:
    """The drives' reference from the profile's reference file, checked against where the
    (started) drives are: ``(reference, "", record)``, or ``(None, problem, None)``."""
    from robocrane.devices.reference import (
        ReferenceError,
        check_reference,
        default_length_range,
        drive_reference,
        home_command,
        load_reference,
    )

    ref = profile.reference
    co = profile.drives.canopen
    if ref is None or co is None:
        return None, "the profile has no [reference]", None
    try:
        record = load_reference(ref.file)
    except ReferenceError as exc:
        return None, f"{exc}: make one with `{home_command(profile)}`", None
    problem = check_reference(record, profile, crane, drives.positions_drive_units(), ref.file)
    if problem:
        return None, problem, None
    limits = co.software_limits_m or default_length_range(crane)
    return drive_reference(record, crane, limits), "", record


def _check_load_cells(profile: HardwareProfile, analog: AnalogInputs, node_id: int) -> None:
    """All load cells at 0 V: not wired or not powered, so stop with a message."""
    chans = profile.analog.load_cell_channels
    if not chans:
        return
    buf = np.zeros(analog.n_channels)
    samples = []
    deadline = time.monotonic() + LOAD_CELL_SETTLE_S
    while time.monotonic() < deadline:
        analog.read(buf)
        samples.append(buf[list(chans)].copy())
        time.sleep(0.01)
    v = np.nanmean(np.array(samples), axis=0) if samples else np.full(len(chans), np.nan)
    if np.all(np.abs(np.nan_to_num(v, nan=0.0)) < LOAD_CELL_ZERO_V):
        from robocrane.devices.canopen402 import CanopenError

        raise CanopenError(node_id, f"every load cell (analog.load_cell_channels "
                           f"{list(chans)}) reads 0 V: the controller would take every cable "
                           "as slack and never move. Check the load cells' wiring and supply, "
                           f"and analog.node_id / load_cell_channels in {profile.source}")


def open_devices(
    profile: HardwareProfile,
    crane: Crane,
    *,
    timeline: Iterable[Any] = (),
    payload_mass: float | None = None,
    payload_com: ArrayLike | None = None,
    pose: ArrayLike | None = None,
    network: Any = None,
    spaceball_config: SpaceballConfig | None = None,
    spaceball_timings: DriverTimings | None = None,
    stewart_calibration: LegCalibration | None = None,
    stewart_config: StewartInputConfig | None = None,
) -> HardwareDevices:
    """Build the devices ``profile`` names for ``crane`` (see the module docstring).

    Args:
        profile: a validated hardware profile.
        crane: the crane model (scaling of encoders, limits; the simulated plant).
        timeline: the script of a ``scripted`` operator.
        payload_mass, payload_com, pose: the simulated crane's payload and start pose.
        network: a connected :class:`canopen.Network` to use instead of opening
            the profile's CAN interface (tests, or a bus shared with other nodes).
        spaceball_config: mapping of the Spaceball (default: the driver's, with
            the profile's operator timeout).
        spaceball_timings: the Spaceball driver's initialisation timeouts.
        stewart_calibration, stewart_config: the Stewart joystick's leg
            calibration (default: the model's nominal one) and input settings.

    Raises:
        HardwareProfileError: a backend combination this function cannot build.
        CanopenError: the CAN bus or a drive could not be set up.
    """
    closers: list[Callable[[], None]] = []
    try:
        return _open(profile, crane, closers, timeline, payload_mass, payload_com, pose,
                     network, spaceball_config, spaceball_timings, stewart_calibration,
                     stewart_config)
    except BaseException:
        HardwareDevices(drives=_NoDrives(), operator=NoOperator(MonotonicClock()),
                        clock=MonotonicClock(), closers=closers).close()
        raise


def _open(profile: HardwareProfile, crane: Crane, closers: list[Callable[[], None]],
          timeline: Iterable[Any], payload_mass: float | None, payload_com: ArrayLike | None,
          pose: ArrayLike | None, network: Any, spaceball_config: SpaceballConfig | None,
          spaceball_timings: DriverTimings | None, stewart_calibration: LegCalibration | None,
          stewart_config: StewartInputConfig | None) -> HardwareDevices:
    drives: WinchDrives
    torque: TorqueOutput | None = None
    analog: AnalogInputs | None = None
    operator: OperatorInputDevice | None = None
    clock: Clock
    plant: Any = None
    if profile.drives.backend == "sim":
        from robocrane.sim.devices import open_simulated

        sim = open_simulated(profile, crane, timeline=timeline, payload_mass=payload_mass,
                             payload_com=payload_com, pose=pose)
        plant = sim.plant
        drives, torque, clock, operator = sim.drives, sim.torque, sim.clock, sim.operator
        if profile.analog.backend == "sim":
            analog = sim.analog
    else:
        from robocrane.devices.canopen402 import CanopenAnalogInputs, CanopenDrives, open_network

        co = profile.drives.canopen
        if co is None:  # the loader guarantees it for canopen drives
            raise HardwareProfileError(profile.source, "drives", "canopen settings missing")
        if network is None:
            network = open_network(co.interface, co.channel, co.bitrate)
            closers.append(network.disconnect)
        can_drives = CanopenDrives(network, co.node_ids, cia402_config(profile, crane))
        closers.append(can_drives.close)
        can_drives.start()
        reference, reference_problem, record = reference_for(profile, crane, can_drives)
        can_drives.set_reference(reference, reference_problem)
        if record is not None and profile.reference is not None:
            can_drives.on_positions = _position_saver(profile.reference.file, record)
        drives = can_drives
        if profile.torque.backend == "canopen":
            torque = can_drives
        clock = MonotonicClock()
        if profile.analog.backend == "canopen":
            node_id = profile.analog.node_id
            if node_id is None:
                raise HardwareProfileError(profile.source, "analog.node_id", "missing")
            module = CanopenAnalogInputs(network, node_id,
                                         volts_per_unit=profile.analog.volts_per_unit,
                                         timeout_s=profile.timeouts.heartbeat_s)
            closers.append(module.close)
            module.start()
            _check_load_cells(profile, module, node_id)
            analog = module
        if profile.operator.backend == "scripted":
            from robocrane.devices.scripted import ScriptedOperatorInput

            operator = ScriptedOperatorInput(timeline, clock, origin_s=clock.now(),
                                             timeout_s=profile.timeouts.operator_timeout_s)
    op = profile.operator
    if op.backend == "spaceball":
        from robocrane.devices.spaceball import SpaceballConfig, SpaceballDriver
        from robocrane.devices.spacenav import apply_mapping

        cfg = spaceball_config or apply_mapping(
            SpaceballConfig(timeout_s=profile.timeouts.operator_timeout_s), op.mapping)
        ball = SpaceballDriver(op.port, cfg, timings=spaceball_timings, clock=clock.now,
                               baudrate=op.baudrate)
        closers.append(ball.close)
        operator = ball
    elif op.backend == "spacenavd":
        from robocrane.devices.spacenav import SpacenavDriver, spacenav_config

        mouse = SpacenavDriver(op.socket, spacenav_config(
            op.mapping, profile.timeouts.operator_timeout_s), clock=clock.now)
        closers.append(mouse.close)
        operator = mouse
    elif op.backend == "stewart-joystick":
        from robocrane.devices.stewart import StewartJoystickInput
        from robocrane.model import load_joystick

        if analog is None:
            raise HardwareProfileError(profile.source, "analog.backend",
                                       "the Stewart joystick needs an A/D (sim or canopen)")
        operator = StewartJoystickInput(load_joystick(op.joystick_model), analog,
                                        profile.analog.joystick_channels,
                                        calibration=stewart_calibration or (
                                            _stewart_calibration(profile)),
                                        config=stewart_config or _stewart_config(profile),
                                        clock=clock.now)
    if operator is None:
        operator = NoOperator(clock)
    a = profile.analog
    return HardwareDevices(
        drives=drives, operator=operator, clock=clock, torque=torque, analog=analog,
        force_channel=a.force_sensor_channel if analog is not None else None,
        load_cell_channels=tuple(a.load_cell_channels) if analog is not None else (),
        load_cell_scale_v_per_n=a.load_cell_scale_v_per_n,
        load_cell_offset_v=a.load_cell_offset_v,
        profile=profile, plant=plant, closers=closers,
        reference_problem=getattr(drives, "reference_problem", ""))


def _position_saver(path: str, record: ReferenceRecord) -> Callable[[list[int]], None]:
    """Keeps the reference file's last known positions up to date (monitor thread)."""
    from robocrane.devices.reference import save_reference, with_positions

    def save(positions: list[int]) -> None:
        save_reference(path, with_positions(record, positions))

    return save


def _stewart_calibration(profile: HardwareProfile) -> LegCalibration | None:
    from robocrane.devices.stewart import load_leg_calibration

    path = profile.operator.calibration
    return load_leg_calibration(path) if path else None


def _stewart_config(profile: HardwareProfile) -> StewartInputConfig | None:
    from robocrane.devices.stewart import StewartInputConfig

    m = profile.operator.mapping
    if m is None:
        return None
    changes: dict[str, Any] = {}
    if m.dead_zone is not None:
        changes["dead_zone"] = m.dead_zone
    if m.permutation is not None:
        changes["permutation"] = m.permutation
    if m.signs is not None:
        changes["signs"] = m.signs
    return StewartInputConfig(**changes)


class _NoDrives:
    """Stand-in drives of a :class:`HardwareDevices` used only to run closers."""

    counter_bits = 32

    def __getattr__(self, name: str) -> Any:
        raise RobocraneError("these devices failed to open")
