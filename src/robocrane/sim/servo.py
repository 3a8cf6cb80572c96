"""Gains of the emulated servo boards, tuned from the crane model.

The boards close a PID loop on the encoder count at the physics rate. The
encoder is on the winch side of the cable, so the loop is *colocated* (motor
torque and measured position act on the same inertia) and a PD law with
positive gains cannot destabilise the cable-platform modes; the tuning only
sets how fast and how well damped the position loop is.

Effective mass seen at the cable, per winch: ``m = J·(N/r)² + M/6`` (the drum
inertia reflected to the cable plus a sixth of platform and payload). With
the loop bandwidth ``ω = 2π·f`` (``servo_bandwidth_hz``)::

    Kp = m·ω²·(r/N)    Kd = 2·ζ·m·ω·(r/N)    Ki = Kp·ω/20    [N·m per m, per m/s, per m·s]

the derivative filtered with ``τ_d = 1/(6ω)`` (it also smooths the count
quantisation). The integral's corner ``Ki/Kp = ω/20`` stays well below the
platform-on-cables modes: near the upper plane the vertical bounce of a loaded
platform drops to about 2 Hz, and an integral corner at ``ω/6`` (1.3 Hz at 8 Hz
bandwidth) gave the loop enough phase lag there to feed the lightly damped mode —
a growing oscillation with constant set-points, held only by torque saturation
(29 mm, 2.2 Hz at 800 kg). At ``ω/20`` it decays (``tests/sim/test_servo.py``).

The velocity mode (amplifier under armature feedback) is a PI
loop on the motor speed with bandwidth ``4ω`` on the motor-side inertia
``J + (M/6)·(r/N)²``. The integrators are limited to the torque limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robocrane.crane import Crane
from robocrane.errors import RobocraneError

FloatArray = NDArray[np.float64]

DAMPING_RATIO = 0.8
"""Damping ratio of the position loop."""
INTEGRAL_CORNER = 20.0
"""The position loop's integral corner is its bandwidth over this (``Ki = Kp·ω/20``)."""
BRAKE_FACTOR = 2.0
"""Brake holding torque as a multiple of the motor torque limit."""


@dataclass(frozen=True, eq=False)
class ServoGains:
    """Per-drive gains (arrays of 6), motor-shaft torque units.

    Attributes:
        kp_nm_per_m, ki_nm_per_m_s, kd_nm_s_per_m: position PID on cable metres.
        derivative_filter_s: time constant of the error-rate filter [s].
        kv_nm_s_per_rad, kvi_nm_per_rad: velocity-mode PI on motor speed.
        integral_limit_nm: integrator clamp [N·m].
    """

    kp_nm_per_m: FloatArray
    ki_nm_per_m_s: FloatArray
    kd_nm_s_per_m: FloatArray
    derivative_filter_s: FloatArray
    kv_nm_s_per_rad: FloatArray
    kvi_nm_per_rad: FloatArray
    integral_limit_nm: FloatArray


def tune_servo(crane: Crane, total_mass_kg: float, bandwidth_hz: float) -> ServoGains:
    """Gains for the model's winches carrying ``total_mass_kg`` (platform + payload)."""
    w = crane.winches
    if w is None:
        raise RobocraneError(f"model {crane.name!r} has no [winches]")
    if not bandwidth_hz > 0.0:
        raise RobocraneError(f"servo bandwidth must be positive, got {bandwidth_hz}")
    rn = w.drum_radius_m / w.gear_ratio
    m_cable = w.inertia_kg_m2 / rn**2 + total_mass_kg / 6.0
    om = 2.0 * math.pi * bandwidth_hz
    kp = m_cable * om**2 * rn
    kd = 2.0 * DAMPING_RATIO * m_cable * om * rn
    ki = kp * om / INTEGRAL_CORNER
    j_motor = w.inertia_kg_m2 + total_mass_kg / 6.0 * rn**2
    omv = 4.0 * om
    kv = j_motor * omv
    kvi = kv * omv / 4.0
    return ServoGains(
        kp_nm_per_m=kp,
        ki_nm_per_m_s=ki,
        kd_nm_s_per_m=kd,
        derivative_filter_s=np.full(6, 1.0 / (6.0 * om)),
        kv_nm_s_per_rad=kv,
        kvi_nm_per_rad=kvi,
        integral_limit_nm=np.array(w.torque_limit_nm, dtype=np.float64),
    )
