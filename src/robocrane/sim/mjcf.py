"""The MuJoCo model (MJCF) of a crane: free platform, six cable tendons,
force-sensor plate, obstacles.

* **platform**: one free body whose frame is {P}; its inertial is platform +
  payload (mass, combined centre of mass, inertia by the parallel-axis
  theorem) minus the sensor plate, which is a separate body;
* **cables**: world sites at the exit points ``a_i``, platform sites at the
  attachment points ``b_i`` and (optionally) one spatial tendon per cable
  between them, for rendering and as an independent measurement of ``L``,
  ``L̇`` and ``J``; the tension-only cable forces are applied by
  :mod:`robocrane.sim.kernel` from the same geometry;
* **force sensor**: a thin box plate (half-size ``plate_half_size_m``) on a
  slide joint along platform Z whose lower face is at ``position_m`` in {P}.
  The joint is the leaf spring (stiffness ``stiffness_n_m``, damping near
  critical, travel ``±max_deflection_m``) and its spring reference offsets the
  plate's own weight, so that at rest the deflection is ``δ = F/k`` for a
  contact force ``F`` along the plate axis (exactly, with the platform level);
* **obstacles**: boxes and cylinders as world geoms. Only the plate collides
  with them (contype/conaffinity), so contact force goes through the sensor.

Gravity is the model's (+Z down) and the integrator is Euler with explicit
damping (``eulerdamp`` off: the plate's and platform's damping are far inside
the explicit stability limit at the 1 ms physics step — ``c·Δt/m`` ≤ 0.26 for
the shipped models' plates — and the implicit variant costs a factorisation
every step). Note that MuJoCo ≥ 3.3 stores
``data.ten_J`` compressed by row (``model.ten_J_rowadr``, ``ten_J_rownnz``,
``ten_J_colind``), not as a dense ``(ntendon, nv)`` block.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robocrane.crane import Crane
from robocrane.errors import RobocraneError
from robocrane.poses import skew

FloatArray = NDArray[np.float64]

PLATE_HALF_THICKNESS_M = 0.005
"""Half thickness of the sensor plate's collision box [m]."""
PLATE_DAMPING_RATIO = 0.7
"""Damping ratio of the plate on its spring."""


@dataclass(frozen=True, eq=False)
class Inertial:
    """Mass [kg], centre of mass in the body frame [m], inertia about the CoM [kg·m²]."""

    mass_kg: float
    com_m: FloatArray
    inertia_kg_m2: FloatArray

    def about(self, point: FloatArray) -> FloatArray:
        """Inertia about ``point`` (parallel-axis theorem)."""
        d = self.com_m - point
        return self.inertia_kg_m2 - self.mass_kg * (skew(d) @ skew(d))


def combine(parts: list[Inertial]) -> Inertial:
    """Rigid union of bodies given in one frame."""
    m = float(sum(p.mass_kg for p in parts))
    if m <= 0.0:
        raise RobocraneError("total mass must be positive")
    c = np.sum([p.mass_kg * p.com_m for p in parts], axis=0) / m
    inertia = np.sum([p.about(c) for p in parts], axis=0)
    return Inertial(m, c, inertia)


def subtract(whole: Inertial, part: Inertial) -> Inertial:
    """``whole`` minus ``part`` (both in one frame); raises if the rest is not a rigid body."""
    m = whole.mass_kg - part.mass_kg
    if m <= 0.0:
        raise RobocraneError("the sensor plate is heavier than the platform")
    c = (whole.mass_kg * whole.com_m - part.mass_kg * part.com_m) / m
    inertia = whole.about(c) - part.about(c)
    inertia = 0.5 * (inertia + inertia.T)
    if np.linalg.eigvalsh(inertia).min() <= 0.0:
        raise RobocraneError("platform inertia minus the sensor plate is not positive definite")
    return Inertial(m, c, inertia)


@dataclass(frozen=True, eq=False)
class PlateSpec:
    """The force-sensor plate as simulated (derived from the model's ForceSensor)."""

    mass_kg: float
    stiffness_n_m: float
    damping_n_s_m: float
    max_deflection_m: float
    half_size_m: float
    centre_m: FloatArray  # body origin (plate centre) in {P}
    spring_ref_m: float


def plate_spec(crane: Crane, mass_kg: float | None = None) -> PlateSpec:
    """Plate mass (default ``min(1 kg, 0.5 % of the platform)``), spring and geometry."""
    fs = crane.force_sensor
    if fs is None:
        raise RobocraneError(f"model {crane.name!r} has no [force_sensor]")
    m = min(1.0, 0.005 * crane.platform.mass_kg) if mass_kg is None else float(mass_kg)
    if not m > 0.0:
        raise RobocraneError(f"plate mass must be positive, got {m}")
    k = fs.stiffness_n_m
    g = float(np.linalg.norm(crane.gravity))
    centre = np.asarray(fs.position_m, dtype=np.float64) - np.array([0, 0, PLATE_HALF_THICKNESS_M])
    return PlateSpec(
        mass_kg=m,
        stiffness_n_m=k,
        damping_n_s_m=2.0 * PLATE_DAMPING_RATIO * float(np.sqrt(k * m)),
        max_deflection_m=fs.max_deflection_m,
        half_size_m=fs.plate_half_size_m,
        centre_m=centre,
        spring_ref_m=-m * g / k,
    )


def plate_inertial(plate: PlateSpec) -> Inertial:
    """The plate as a thin uniform box, in {P}."""
    a, c = 2.0 * plate.half_size_m, 2.0 * PLATE_HALF_THICKNESS_M
    m = plate.mass_kg
    inertia = np.diag([m * (a * a + c * c) / 12, m * (a * a + c * c) / 12, m * (2 * a * a) / 12])
    return Inertial(m, plate.centre_m, inertia)


def _v(x: FloatArray | list[float] | tuple[float, ...]) -> str:
    return " ".join(repr(float(e)) for e in x)


def _quat(rot: FloatArray) -> FloatArray:
    """Rotation matrix → unit quaternion ``(w, x, y, z)`` (MuJoCo's order)."""
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=np.float64).ravel())
    return q


def build_mjcf(
    crane: Crane,
    body: Inertial,
    plate: PlateSpec,
    pose: FloatArray,
    *,
    timestep_s: float,
    visual: bool = True,
    tendons: bool = True,
) -> str:
    """The MJCF text of the plant.

    Args:
        crane: the model (geometry, gravity, obstacles).
        body: the free body's inertial in {P} (platform + payload − plate).
        plate: the sensor plate.
        pose: initial platform pose ``T_BP``.
        timestep_s: physics step [s].
        visual: add non-colliding geoms that draw the platform triangle.
        tendons: add the six spatial tendons (measurement and rendering only).
    """
    dt = float(timestep_s)
    contact_ref = f'solref="{2.0 * dt!r} 1"'
    i = body.inertia_kg_m2
    lines = [
        f'<mujoco model="robocrane-{crane.name or "crane"}">',
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{dt!r}" gravity="{_v(crane.gravity)}" integrator="Euler" '
        'cone="pyramidal">',
        '    <flag eulerdamp="disable"/>',
        "  </option>",
        "  <worldbody>",
    ]
    for k, a in enumerate(crane.base_points):
        lines.append(f'    <site name="exit{k + 1}" pos="{_v(a)}" size="0.03"/>')
    for ob in crane.obstacles:
        pos = ob.pose[:3, 3]
        quat = _quat(ob.pose[:3, :3])
        if ob.shape == "box":
            geom = f'type="box" size="{_v(ob.half_extents_m)}"'
        else:
            geom = f'type="cylinder" size="{_v(ob.half_extents_m[[0, 2]])}"'
        lines.append(f'    <geom name="obstacle:{ob.name}" {geom} pos="{_v(pos)}" '
                     f'quat="{_v(quat)}" contype="0" conaffinity="1" {contact_ref} '
                     'rgba="0.6 0.6 0.6 1"/>')
    lines += [
        f'    <body name="platform" pos="{_v(pose[:3, 3])}" quat="{_v(_quat(pose[:3, :3]))}">',
        '      <freejoint name="platform"/>',
        f'      <inertial pos="{_v(body.com_m)}" mass="{body.mass_kg!r}" '
        f'fullinertia="{_v([i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])}"/>',
    ]
    for k, b in enumerate(crane.platform_points):
        lines.append(f'      <site name="attach{k + 1}" pos="{_v(b)}" size="0.03"/>')
    if visual:
        pts = crane.platform_points
        seen: list[FloatArray] = []
        for q in pts:
            if all(np.linalg.norm(q - e) > 1e-6 for e in seen):
                seen.append(q)
        for k in range(len(seen) if len(seen) > 2 else len(seen) - 1):
            a, b = seen[k], seen[(k + 1) % len(seen)]
            lines.append(f'      <geom type="capsule" fromto="{_v(a)} {_v(b)}" size="0.02" '
                         'contype="0" conaffinity="0" rgba="0.2 0.4 0.8 1"/>')
    pi = plate_inertial(plate).inertia_kg_m2
    h = plate.half_size_m
    lines += [
        f'      <body name="sensor_plate" pos="{_v(plate.centre_m)}">',
        f'        <joint name="sensor_plate" type="slide" axis="0 0 1" '
        f'stiffness="{plate.stiffness_n_m!r}" springref="{plate.spring_ref_m!r}" '
        f'damping="{plate.damping_n_s_m!r}" '
        f'range="{-plate.max_deflection_m!r} {plate.max_deflection_m!r}" '
        f'solreflimit="{2.0 * dt!r} 1"/>',
        f'        <inertial pos="0 0 0" mass="{plate.mass_kg!r}" '
        f'diaginertia="{_v(np.diag(pi))}"/>',
        f'        <geom name="sensor_plate" type="box" size="{h!r} {h!r} '
        f'{PLATE_HALF_THICKNESS_M!r}" contype="1" conaffinity="0" {contact_ref} '
        'rgba="0.8 0.5 0.2 1"/>',
        "      </body>",
        "    </body>",
        "  </worldbody>",
    ]
    if tendons:
        lines.append("  <tendon>")
        for k in range(6):
            lines += [
                f'    <spatial name="cable{k + 1}" width="0.01">',
                f'      <site site="exit{k + 1}"/>',
                f'      <site site="attach{k + 1}"/>',
                "    </spatial>",
            ]
        lines.append("  </tendon>")
    lines += ["</mujoco>", ""]
    return "\n".join(lines)
