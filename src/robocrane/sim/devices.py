"""Open the simulated devices a hardware profile asks for.

:func:`open_simulated` builds the :class:`~robocrane.sim.plant.SimulatedCrane`
with the profile's ``[sim]`` settings and channel map and returns the device
set the controller consumes. Devices the simulator cannot provide (a real
Spaceball or Stewart joystick) are left as None for the caller to open.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from numpy.typing import ArrayLike

from robocrane.crane import Crane
from robocrane.devices.clock import PacedClock
from robocrane.devices.interfaces import (
    AnalogInputs,
    Clock,
    OperatorInputDevice,
    TorqueOutput,
    WinchDrives,
)
from robocrane.devices.scripted import ScriptedOperatorInput, ScriptStep
from robocrane.hwprofile import HardwareProfile, HardwareProfileError
from robocrane.sim.options import SimOptions
from robocrane.sim.plant import SimulatedCrane


@dataclass(frozen=True, eq=False)
class SimDevices:
    """The devices of a simulated run.

    Attributes:
        plant: the simulated crane (ground truth, faults; not for the controller).
        drives, torque, analog, clock: the device interfaces.
        operator: the scripted operator, or None when the profile names a
            hardware device (or ``none``).
    """

    plant: SimulatedCrane
    drives: WinchDrives
    torque: TorqueOutput
    analog: AnalogInputs
    clock: Clock
    operator: OperatorInputDevice | None


def open_simulated(
    profile: HardwareProfile,
    crane: Crane,
    *,
    timeline: Iterable[ScriptStep | tuple[float, Any, Iterable[int]]] = (),
    payload_mass: float | None = None,
    payload_com: ArrayLike | None = None,
    pose: ArrayLike | None = None,
) -> SimDevices:
    """The simulated crane and its devices as ``profile`` configures them.

    Args:
        profile: a hardware profile whose drives are ``sim``.
        crane: the model to simulate.
        timeline: the script for a ``scripted`` operator.
        payload_mass, payload_com, pose: see :class:`SimulatedCrane`.

    Raises:
        HardwareProfileError: the profile's drives are not simulated.
    """
    if profile.drives.backend != "sim":
        raise HardwareProfileError(profile.source, "drives.backend",
                                   "open_simulated needs drives.backend = \"sim\"")
    plant = SimulatedCrane(crane, payload_mass=payload_mass, payload_com=payload_com, pose=pose,
                           options=SimOptions.from_profile(profile))
    clock: Clock
    origin = 0.0
    if profile.clock == "sim":
        clock = plant.clock
    else:
        paced = PacedClock(plant)
        clock, origin = paced, paced.origin_s
    operator: OperatorInputDevice | None = None
    if profile.operator.backend == "scripted":
        operator = ScriptedOperatorInput(timeline, clock, origin_s=origin,
                                         timeout_s=profile.timeouts.operator_timeout_s)
    return SimDevices(plant, plant.drives, plant.torque_output, plant.analog, clock, operator)
