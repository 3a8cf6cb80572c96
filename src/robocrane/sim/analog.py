"""The simulated A/D converter: force-sensor potentiometer, load cells, joystick.

Channel voltages (the channel map is the profile's ``[analog]``):

* force sensor: ``V = offset_v + scale_v_per_m·δ`` with ``δ`` the plate's
  deflection toward the platform (the model's ``[force_sensor]``); the contact
  force is ``F = stiffness_n_m·δ`` (:func:`contact_force_from_volts`);
* load cell of cable i: ``V = load_cell_offset_v + load_cell_scale_v_per_n·t_i``
  with the tension of the last physics step;
* Stewart joystick legs and any other channel: whatever was set with
  :meth:`SimAnalogInputs.set_volts` (0 V otherwise);
  :func:`joystick_leg_volts` gives the legs' voltages for a handle pose.

Then seeded Gaussian noise (when on), clipping to ``±range_v``, and NaN for a
channel with an injected ``sensor-nan`` fault.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from robocrane._jit import entry_point, exact_array
from robocrane.crane import ForceSensor, StewartJoystick
from robocrane.devices.interfaces import N_ANALOG_CHANNELS, FloatArray
from robocrane.errors import RobocraneError
from robocrane.hwprofile import AnalogConfig
from robocrane.sim import boards
from robocrane.sim import kernel as k

if TYPE_CHECKING:
    from robocrane.sim.plant import SimulatedCrane


def contact_force_from_volts(sensor: ForceSensor, volts: float) -> float:
    """Contact force along platform Z from the potentiometer voltage [N]:
    ``F = k·(V − offset)/scale``."""
    return sensor.stiffness_n_m * (volts - sensor.offset_v) / sensor.scale_v_per_m


def joystick_leg_volts(joystick: StewartJoystick, handle_pose: ArrayLike) -> FloatArray:
    """The Stewart joystick's six potentiometer voltages at a handle pose:
    ``V = offset_v + volts_per_m·(L − leg_min_m)``."""
    legs = joystick.cable_lengths(np.asarray(handle_pose, dtype=np.float64))
    return joystick.offset_v + joystick.volts_per_m * (legs - joystick.leg_min_m)


class SimAnalogInputs:
    """16 A/D channels of the simulated crane (see
    :class:`~robocrane.devices.interfaces.AnalogInputs`)."""

    def __init__(self, plant: SimulatedCrane, config: AnalogConfig) -> None:
        self._plant = plant
        self.config = config
        # one buffer for the compiled read (boards.analog_read): external voltages,
        # noise, failed flags and the parameters
        self._buf = np.zeros((4, N_ANALOG_CHANNELS))
        self._external = self._buf[boards.A_EXTERNAL]
        self._noise = self._buf[boards.A_NOISE]
        self._nan = self._buf[boards.A_FAILED]
        self._cells = np.array(config.load_cell_channels, dtype=np.int64)
        fs = plant.crane.force_sensor
        if fs is None:
            raise RobocraneError("the simulated A/D needs a model with a [force_sensor]")
        self._sensor = fs
        ch = config.force_sensor_channel
        self._fs_channel = np.int64(-1 if ch is None else ch)
        par = self._buf[boards.A_PARAMS]
        par[boards.AP_CELL_OFFSET] = config.load_cell_offset_v
        par[boards.AP_CELL_SCALE] = config.load_cell_scale_v_per_n
        par[boards.AP_FS_CHANNEL] = self._fs_channel
        par[boards.AP_FS_OFFSET] = fs.offset_v
        par[boards.AP_FS_SCALE] = fs.scale_v_per_m
        par[boards.AP_RANGE] = config.range_v
        par[boards.AP_PLATE_Q] = plant.plate_qpos_index
        par[boards.AP_TENSION_ROW] = k.S_T
        self._meta = plant.kernel_meta
        self._sigma = plant.options.noise.analog_v
        # the compiled entry point (no type dispatch): its arguments are this object's
        # arrays and an output array checked once and then known by identity
        self._analog_read = entry_point(boards.analog_read, np.zeros(N_ANALOG_CHANNELS),
                                        self._buf, self._cells, self._meta)
        self._out: object = None

    @property
    def n_channels(self) -> int:
        """16."""
        return N_ANALOG_CHANNELS

    def set_volts(self, channels: ArrayLike, volts: ArrayLike) -> None:
        """Drive external channels (Stewart joystick, spare inputs) [V]."""
        ch = np.atleast_1d(np.asarray(channels, dtype=np.int64))
        if np.any((ch < 0) | (ch >= N_ANALOG_CHANNELS)):
            raise RobocraneError(f"A/D channels are 0..{N_ANALOG_CHANNELS - 1}, got {ch.tolist()}")
        self._external[ch] = volts

    def set_nan(self, channel: int, failed: bool) -> None:
        """Make a channel read NaN (fault injection) or read again."""
        self._nan[channel] = 1.0 if failed else 0.0

    @property
    def failed_channels(self) -> tuple[int, ...]:
        """Channels that read NaN."""
        return tuple(int(c) for c in np.flatnonzero(self._nan))

    def read(self, out: FloatArray) -> FloatArray:
        """Fill ``out`` (16,) with the channel voltages [V]; return it."""
        sigma = self._sigma
        if sigma > 0.0:
            self._plant.rng.standard_normal(out=self._noise)
            self._noise *= sigma
        if out is not self._out:
            if not exact_array(out, np.float64, (N_ANALOG_CHANNELS,)):
                raise RobocraneError("the A/D reads into a writeable C-contiguous float64 "
                                     f"array of shape ({N_ANALOG_CHANNELS},)")
            self._out = out  # (kept alive: identity stays meaningful)
        self._analog_read(out, self._buf, self._cells, self._meta)
        return out
