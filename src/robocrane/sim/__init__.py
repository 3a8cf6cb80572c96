"""The simulated crane: MuJoCo plant, servo-board emulation, encoders, force
sensor, faults — behind the same device interfaces as real hardware.

>>> import robocrane
>>> from robocrane.sim import SimulatedCrane
>>> sim = SimulatedCrane(robocrane.load_crane("nist-large"))
>>> sim.advance_to(0.1)
>>> round(sim.time_s, 6)
0.1

The names below load lazily, so importing :mod:`robocrane.sim` (as the
command line does) does not import MuJoCo.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from robocrane.sim.analog import SimAnalogInputs, contact_force_from_volts, joystick_leg_volts
    from robocrane.sim.devices import SimDevices, open_simulated
    from robocrane.sim.drives import SimTorqueOutput, SimWinchDrives
    from robocrane.sim.faults import FAULT_KINDS, Fault, FaultKind
    from robocrane.sim.options import SensorNoise, SimOptions
    from robocrane.sim.plant import SimulatedCrane

_EXPORTS = {
    "SimulatedCrane": "robocrane.sim.plant",
    "SimOptions": "robocrane.sim.options",
    "SensorNoise": "robocrane.sim.options",
    "SimWinchDrives": "robocrane.sim.drives",
    "SimTorqueOutput": "robocrane.sim.drives",
    "SimAnalogInputs": "robocrane.sim.analog",
    "contact_force_from_volts": "robocrane.sim.analog",
    "joystick_leg_volts": "robocrane.sim.analog",
    "Fault": "robocrane.sim.faults",
    "FaultKind": "robocrane.sim.faults",
    "FAULT_KINDS": "robocrane.sim.faults",
    "SimDevices": "robocrane.sim.devices",
    "open_simulated": "robocrane.sim.devices",
}

__all__ = [
    "FAULT_KINDS",
    "Fault",
    "FaultKind",
    "SensorNoise",
    "SimAnalogInputs",
    "SimDevices",
    "SimOptions",
    "SimTorqueOutput",
    "SimWinchDrives",
    "SimulatedCrane",
    "contact_force_from_volts",
    "joystick_leg_volts",
    "open_simulated",
]


def __getattr__(name: str) -> Any:
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'robocrane.sim' has no attribute {name!r}") from None
    return getattr(importlib.import_module(module), name)
