"""The validated, read-only crane and joystick models.

A :class:`Crane` is a :class:`~robocrane.kinematics.SixLegMechanism` plus the
physical data a controller, a simulator and a study need: masses, cable and
winch data, encoders, limits, the force sensor, safety margins, tools and
obstacles. Models are built by :func:`robocrane.model.load_crane` from TOML
files (``models/*.toml``); every array is read-only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robocrane import statics
from robocrane.errors import RobocraneError
from robocrane.kinematics import SixLegMechanism

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class MassProperties:
    """A rigid body's mass [kg], centre of mass in {P} [m] and inertia about it [kg·m²]."""

    mass_kg: float
    com_m: FloatArray
    inertia_kg_m2: FloatArray


@dataclass(frozen=True, eq=False)
class Payload:
    """The default payload carried by the platform and the rated maximum."""

    mass_kg: float
    max_mass_kg: float
    com_m: FloatArray
    inertia_kg_m2: FloatArray


@dataclass(frozen=True)
class CableSpec:
    """Cable data: tension limits [N], axial stiffness EA [N], mass per length [kg/m]."""

    t_min_n: float
    t_max_n: float
    ea_n: float
    linear_mass_kg_m: float
    damping_ratio: float


@dataclass(frozen=True, eq=False)
class WinchSpec:
    """Winch data per cable (arrays of 6), referred to the motor shaft.

    ``τ_i = (r_i / N_i)·t_i + τ_friction(ω_i) + J_i·ω̇_i`` with motor speed
    ``ω_i = N_i·L̇_i / r_i``, friction ``τ_c·sign(ω) + b·ω``.
    """

    drum_radius_m: FloatArray
    gear_ratio: FloatArray
    torque_limit_nm: FloatArray
    inertia_kg_m2: FloatArray
    coulomb_friction_nm: FloatArray
    viscous_friction_nm_s: FloatArray

    def holding_margin(self, t_max_n: float) -> FloatArray:
        """Per winch, how much torque is left beyond holding ``t_max_n`` against its
        Coulomb friction, as a share of that holding torque: ``τ_lim / ((r/N)·t_max + τ_c)
        − 1`` (the dynamic margin: accelerations, a bounce, the servo's own swing)."""
        hold = self.drum_radius_m / self.gear_ratio * t_max_n + self.coulomb_friction_nm
        return np.asarray(self.torque_limit_nm / hold - 1.0, dtype=np.float64)


DYNAMIC_TORQUE_MARGIN = 0.5
"""The least dynamic torque margin (:meth:`WinchSpec.holding_margin`) a model should have:
``robocrane check`` warns below it."""


@dataclass(frozen=True, eq=False)
class EncoderSpec:
    """Cable encoders: counts per metre of cable (per cable, sign included) and counter width."""

    counts_per_m: FloatArray
    counter_bits: int


@dataclass(frozen=True)
class MotionLimits:
    """Speed, acceleration and jerk limits of cables and platform (SI units)."""

    cable_speed_m_s: float
    cable_accel_m_s2: float
    cable_jerk_m_s3: float
    platform_speed_m_s: float
    platform_angular_speed_rad_s: float
    platform_accel_m_s2: float
    platform_angular_accel_rad_s2: float
    platform_jerk_m_s3: float = 2.0
    platform_angular_jerk_rad_s3: float = 2.0

    @property
    def stopping_time_s(self) -> float:
        """How long the platform takes to stop from full speed at the acceleration
        limits (the slower of translation and rotation) [s]."""
        return max(self.platform_speed_m_s / self.platform_accel_m_s2,
                   self.platform_angular_speed_rad_s / self.platform_angular_accel_rad_s2)


@dataclass(frozen=True, eq=False)
class ForceSensor:
    """The leaf-spring contact-force sensor under the platform (along platform Z).

    The potentiometer reads ``offset_v + scale_v_per_m·δ`` for a plate
    deflection ``δ``; the contact force is ``stiffness_n_m·δ``.
    """

    stiffness_n_m: float
    scale_v_per_m: float
    offset_v: float
    max_deflection_m: float
    position_m: FloatArray
    plate_half_size_m: float


@dataclass(frozen=True)
class SafetyMargins:
    """Margins the controller keeps: distance below the upper plane [m], tension margin [N]."""

    min_plane_distance_m: float
    tension_margin_n: float


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A box or a cylinder in the base frame.

    Attributes:
        name: label used in reports.
        shape: ``"box"`` or ``"cylinder"``.
        pose: ``(4, 4)`` obstacle frame in {B} (a cylinder's axis is its local Z).
        half_extents_m: box half sizes ``(hx, hy, hz)``; cylinder ``(radius, radius, half length)``.
    """

    name: str
    shape: Literal["box", "cylinder"]
    pose: FloatArray
    half_extents_m: FloatArray


@dataclass(frozen=True, eq=False)
class Crane(SixLegMechanism):
    """A cable-suspended Stewart-platform crane (see :func:`robocrane.load_crane`).

    Attributes (beyond :class:`SixLegMechanism`):
        name: the model's name.
        source: the file it was loaded from.
        gravity: ``(3,)`` gravity acceleration in {B} [m/s²] (+Z by convention).
        platform: mass properties of the empty platform.
        payload: default payload.
        tools: named tool frames ``T_PX`` (4×4, platform coordinates).
        cables, winches, encoders, limits, force_sensor, safety: physical data.
        obstacles: boxes and cylinders in {B}.
    """

    name: str = ""
    source: str = ""
    gravity: FloatArray = field(default_factory=lambda: np.array([0.0, 0.0, 9.80665]))
    platform: MassProperties = field(
        default_factory=lambda: MassProperties(0.0, np.zeros(3), np.zeros((3, 3)))
    )
    payload: Payload = field(
        default_factory=lambda: Payload(0.0, 0.0, np.zeros(3), np.zeros((3, 3)))
    )
    tools: dict[str, FloatArray] = field(default_factory=dict)
    cables: CableSpec = field(default_factory=lambda: CableSpec(0.0, np.inf, np.inf, 0.0, 0.0))
    winches: WinchSpec | None = None
    encoders: EncoderSpec | None = None
    limits: MotionLimits | None = None
    force_sensor: ForceSensor | None = None
    safety: SafetyMargins = field(default_factory=lambda: SafetyMargins(0.0, 0.0))
    obstacles: tuple[Obstacle, ...] = ()

    def tool(self, name: str) -> FloatArray:
        """The tool frame ``T_PX`` called ``name``."""
        try:
            return self.tools[name]
        except KeyError:
            known = ", ".join(sorted(self.tools)) or "none"
            msg = f"model {self.name!r} has no tool {name!r} (tools: {known})"
            raise RobocraneError(msg) from None

    def gravity_wrench(
        self,
        pose: ArrayLike,
        payload_mass: float | None = None,
        payload_com: ArrayLike | None = None,
    ) -> FloatArray:
        """Gravity wrench ``(f, m)`` of platform + payload about the platform origin, in {B}.

        ``payload_mass`` defaults to the model's payload; ``payload_com`` is in {P}.
        """
        return statics.gravity_wrench(self, pose, statics.Load.of(self, payload_mass, payload_com))

    def tensions(
        self,
        pose: ArrayLike,
        payload_mass: float | None = 0.0,
        payload_com: ArrayLike = (0.0, 0.0, 0.0),
        wrench: ArrayLike | None = None,
    ) -> FloatArray:
        """The unique cable tensions ``t = −W⁻¹·w`` at ``pose`` [N].

        Args:
            pose: ``(4, 4)`` platform pose.
            payload_mass: payload carried [kg] (``None`` = the model's default payload).
            payload_com: payload centre of mass in {P} [m].
            wrench: extra external wrench ``(f, m)`` on the platform, about its
                origin, in {B} [N, N·m].

        Raises:
            SingularConfigurationError: W is singular at this pose.
        """
        return statics.tensions(self, pose,
                                statics.Load.of(self, payload_mass, payload_com, wrench))

    def feasibility(
        self,
        pose: ArrayLike,
        payload_mass: float | None = 0.0,
        payload_com: ArrayLike = (0.0, 0.0, 0.0),
        wrench: ArrayLike | None = None,
    ) -> statics.FeasibilityReport:
        """Tension feasibility, plane distances and conditioning at ``pose``."""
        return statics.feasibility(self, pose,
                                  statics.Load.of(self, payload_mass, payload_com, wrench))

    def stiffness(
        self,
        pose: ArrayLike,
        payload_mass: float | None = 0.0,
        payload_com: ArrayLike = (0.0, 0.0, 0.0),
        wrench: ArrayLike | None = None,
    ) -> FloatArray:
        """Platform stiffness ``K`` (6×6) at ``pose``: ``δw_restoring = −K·δξ``."""
        return statics.stiffness_matrix(
            self, pose, statics.Load.of(self, payload_mass, payload_com, wrench))

    def total_mass(self, payload_mass: float | None = 0.0) -> float:
        """Platform plus payload mass [kg]."""
        m = self.payload.mass_kg if payload_mass is None else float(payload_mass)
        return self.platform.mass_kg + m


@dataclass(frozen=True, eq=False)
class StewartJoystick(SixLegMechanism):
    """The small Stewart-mechanism joystick of the seed's Fig. 3.

    Its legs are spring-loaded linear potentiometers; forward kinematics of the
    leg lengths gives the handle's displacement from the neutral pose
    (:attr:`home`), which becomes the operator's rate command.

    Attributes:
        leg_min_m, leg_max_m: potentiometer stroke [m] (readings outside are implausible).
        volts_per_m, offset_v: nominal potentiometer calibration (``V = offset + k·(L − leg_min)``).
        full_scale_m, full_scale_rad: handle displacement that maps to a full-scale input.
    """

    name: str = ""
    source: str = ""
    leg_min_m: float = 0.0
    leg_max_m: float = 0.0
    volts_per_m: float = 1.0
    offset_v: float = 0.0
    full_scale_m: float = 1.0
    full_scale_rad: float = 1.0
