"""Model files (TOML) → validated, read-only :class:`Crane` / :class:`StewartJoystick`.

The file format is documented field by field in ``models/README.md``. Geometry
is given either by the seed's parameters (``[geometry]`` with
``upper_half_side_m`` b, ``platform_half_side_m`` a, ``home_drop_m`` h and a
per-vertex ``exit_offset_m``) or as six explicit ``base_points_m`` and
``platform_points_m`` (one row per cable, cable 1 first).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robocrane.config import Table, read_toml
from robocrane.crane import (
    CableSpec,
    Crane,
    EncoderSpec,
    ForceSensor,
    MassProperties,
    MotionLimits,
    Obstacle,
    Payload,
    SafetyMargins,
    StewartJoystick,
    WinchSpec,
)
from robocrane.errors import ModelError
from robocrane.kinematics import SixLegMechanism
from robocrane.plausible import MODEL as MODEL_RANGES
from robocrane.plausible import array_problem, gravity_problem
from robocrane.poses import pose_from_xyzrpy
from robocrane.resources import shipped_file

FloatArray = NDArray[np.float64]

#: cable i (0-based) runs from upper vertex CABLE_UPPER[i] to platform vertex CABLE_LOWER[i]
#: (seed eq. 7: 1 A–D, 2 B–D, 3 B–E, 4 C–E, 5 C–F, 6 A–F)
CABLE_UPPER = (0, 1, 1, 2, 2, 0)  # A B B C C A
CABLE_LOWER = (0, 0, 1, 1, 2, 2)  # D D E E F F
#: for the exit-point offset: the upper vertex each cable's exit point moves towards
CABLE_TOWARD = (1, 0, 2, 1, 0, 2)  # A→B, B→A, B→C, C→B, C→A, A→C

MAX_HOME_CONDITION = 1e6
MIN_HANG_COS = 0.5
"""The upper plane's normal towards the platform must lean at most 60° from +Z (the
platform hangs at +Z, by the conventions), unless gravity_any_direction is set."""


def seed_upper_vertices(b: float) -> FloatArray:
    """The seed's eq. (1): A, B, C of the upper triangle with half-side b [m]."""
    s = math.sqrt(3.0) / 3.0
    return np.array([[-b, -b * s, 0.0], [b, -b * s, 0.0], [0.0, 2.0 * b * s, 0.0]])


def seed_platform_vertices(a: float) -> FloatArray:
    """The seed's eq. (2): D, E, F of the platform triangle with half-side a [m]."""
    s = math.sqrt(3.0) / 3.0
    return np.array([[0.0, -2.0 * a * s, 0.0], [a, a * s, 0.0], [-a, a * s, 0.0]])


def seed_geometry(
    b: float, a: float, exit_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> tuple[FloatArray, FloatArray]:
    """Exit and attachment points of the seed's crane.

    With zero offsets both cables of an upper vertex leave from the vertex
    itself (the seed's simplification for eq. 7). A positive offset ``d_V``
    moves each of vertex V's two exit points by ``d_V`` along the upper
    triangle's edge towards the neighbouring vertex on its own cable's side,
    so the two cables of a vertex leave from two distinct sheaves.

    Returns:
        ``(base_points, platform_points)``, each ``(6, 3)``, cable 1 first.
    """
    upper = seed_upper_vertices(b)
    lower = seed_platform_vertices(a)
    base = np.empty((6, 3))
    plat = np.empty((6, 3))
    for i in range(6):
        v = upper[CABLE_UPPER[i]]
        toward = upper[CABLE_TOWARD[i]] - v
        base[i] = v + exit_offset[CABLE_UPPER[i]] * toward / np.linalg.norm(toward)
        plat[i] = lower[CABLE_LOWER[i]]
    return base, plat


def _inertia(t: Table, key: str, *, required: bool = False) -> FloatArray:
    """Inertia as three principal values or a full symmetric positive semi-definite 3×3
    (positive definite when ``required``: a platform is no point mass)."""
    if not t.has(key):
        if required:
            raise t.fail(key, "missing required field")
        t.raw(key, None)
        return np.zeros((3, 3))
    v = t.raw(key)
    if isinstance(v, list) and len(v) == 3 and all(not isinstance(e, list) for e in v):
        diag = t.array(key, (3,), nonnegative=True)
        out = np.diag(diag)
    else:  # (the range applies to the principal moments, not to off-diagonal entries)
        out = np.array(t.array(key, (3, 3), ranged=False))
        if not np.allclose(out, out.T, atol=1e-9 * max(1.0, float(np.abs(out).max()))):
            raise t.fail(key, "inertia matrix must be symmetric")
        spec = t.range_of(key)
        if spec is not None:
            moments = np.linalg.eigvalsh(out)
            problem = array_problem(spec, np.where(np.abs(moments) < 1e-12 * max(
                1.0, float(np.abs(moments).max())), 0.0, moments))
            if problem is not None:
                raise t.fail(key, f"principal moments {np.round(moments, 9).tolist()}: {problem}")
    eig = np.linalg.eigvalsh(out)
    if eig.min() < -1e-9 * max(1.0, float(eig.max())):
        raise t.fail(key, f"inertia must be positive semi-definite (eigenvalues {eig.tolist()})")
    if required and eig.min() <= 1e-12 * max(1.0, float(eig.max())):
        raise t.fail(key, f"a platform's inertia must be positive definite (principal moments "
                     f"{np.round(np.sort(eig), 9).tolist()} kg·m²); a rigid body has no zero "
                     "moment")
    e = np.sort(eig)
    if e[0] + e[1] < e[2] * (1.0 - 1e-9) - 1e-12:
        raise t.fail(key, "principal moments violate the triangle inequality (not a rigid body)")
    out.setflags(write=False)
    return out


def _geometry(root: Table, any_direction: bool = False
              ) -> tuple[FloatArray, FloatArray, FloatArray]:
    g = root.table("geometry")
    explicit = g.has("base_points_m") or g.has("platform_points_m")
    seed = any(g.has(k) for k in ("upper_half_side_m", "platform_half_side_m", "exit_offset_m"))
    if explicit and seed:
        raise g.fail("", "give either the seed parameters (upper_half_side_m, "
                     "platform_half_side_m, ...) or base_points_m/platform_points_m, not both")
    if explicit:
        base = np.array(g.array("base_points_m", (6, 3)))
        plat = np.array(g.array("platform_points_m", (6, 3)))
        h = g.number("home_drop_m", None) if g.has("home_drop_m") else None
    else:
        b = g.number("upper_half_side_m", positive=True)
        a = g.number("platform_half_side_m", positive=True)
        if g.has("exit_offset_m") and isinstance(g.data["exit_offset_m"], list):
            o3 = g.array("exit_offset_m", (3,), nonnegative=True)
            off = (float(o3[0]), float(o3[1]), float(o3[2]))
        else:
            o = g.number("exit_offset_m", 0.0, nonnegative=True)
            off = (o, o, o)
        if max(off) >= b * math.sqrt(3.0):
            raise g.fail("exit_offset_m", "offset must be shorter than the upper triangle's side")
        base, plat = seed_geometry(b, a, off)
        needs_h = g.has("home_drop_m") or not g.has("home_pose_xyzrpy")
        h = g.number("home_drop_m", positive=True) if needs_h else None
    if g.has("home_pose_xyzrpy"):
        home = pose_from_xyzrpy(*g.array("home_pose_xyzrpy", (6,)).tolist())
        if h is not None:
            raise g.fail("home_pose_xyzrpy", "give home_drop_m or home_pose_xyzrpy, not both")
    elif h is not None:
        home = pose_from_xyzrpy(0.0, 0.0, h)
    else:
        raise g.fail("home_pose_xyzrpy", "missing required field (or give home_drop_m)")
    g.finish()
    for name, pts in (("base_points_m", base), ("platform_points_m", plat)):
        centred = pts - pts.mean(axis=0)
        if np.linalg.matrix_rank(centred, tol=1e-9 * max(1.0, float(np.abs(pts).max()))) < 2:
            raise g.fail(name, "points are collinear (degenerate geometry)")
    mech = SixLegMechanism(base, plat, home)
    lengths = mech.cable_lengths(home)
    if np.any(lengths < 1e-6):
        raise g.fail("", "a leg has zero length at the home pose (degenerate geometry)")
    with np.errstate(all="ignore"):
        cond = float(np.linalg.cond(mech.structure_matrix(home)))
    if not np.isfinite(cond) or cond > MAX_HOME_CONDITION:
        raise g.fail(
            "",
            f"the structure matrix is singular at the home pose (condition {cond:.3g}); "
            "degenerate geometry (check the points and the home pose)",
        )
    normal, _ = mech.upper_plane()
    where = "home_pose_xyzrpy" if g.has("home_pose_xyzrpy") else "home_drop_m"
    if not any_direction and float(normal[2]) < MIN_HANG_COS:
        raise g.fail(where, "the platform must hang below the exit points, at +Z (the "
                     "conventions' down; a crane set up otherwise says "
                     "gravity_any_direction = true)")
    below = mech.plane_distances(home)
    if np.any(below <= 0.0):
        i = int(np.argmin(below))
        raise g.fail(where, f"at the home pose attachment point {i + 1} is {-below[i]:.3g} m "
                     "above the plane of the exit points; the platform hangs below it")
    return base, plat, home


def _obstacles(root: Table) -> tuple[Obstacle, ...]:
    out: list[Obstacle] = []
    names: set[str] = set()
    for t in root.tables("obstacles"):
        shape = t.string("shape", choices=("box", "cylinder"))
        name = t.string("name", f"obstacle{len(out) + 1}")
        if name in names:
            raise t.fail("name", f"duplicate obstacle name {name!r}")
        names.add(name)
        center = t.array("center_m", (3,))
        rpy = t.array("rpy_rad", (3,), (0.0, 0.0, 0.0))
        pose = pose_from_xyzrpy(*center.tolist(), *rpy.tolist())
        pose.setflags(write=False)
        if shape == "box":
            half = t.array("size_m", (3,), positive=True) / 2.0
        else:
            r = t.number("radius_m", positive=True)
            length = t.number("length_m", positive=True)
            half = np.array([r, r, length / 2.0])
        half.setflags(write=False)
        t.finish()
        out.append(Obstacle(name, shape, pose, half))  # type: ignore[arg-type]
    return tuple(out)


def _gravity(root: Table, any_direction: bool, down: FloatArray) -> FloatArray:
    gravity = root.array("gravity_m_s2", (3,), (0.0, 0.0, 9.80665))
    problem = gravity_problem(gravity, any_direction, down)
    if problem is not None:
        raise root.fail("gravity_m_s2", problem)
    return gravity


def _crane(root: Table, file: str) -> Crane:
    name = root.string("name")
    root.string("description", "")
    any_direction = root.boolean("gravity_any_direction", False)
    base, plat, home = _geometry(root, any_direction)
    normal, _ = SixLegMechanism(base, plat, home).upper_plane()
    gravity = _gravity(root, any_direction, normal)

    pt = root.table("platform")
    platform = MassProperties(
        pt.number("mass_kg", positive=True),
        pt.array("com_m", (3,), (0.0, 0.0, 0.0)),
        _inertia(pt, "inertia_kg_m2", required=True),
    )
    pt.finish()

    pl = root.table("payload", required=False)
    max_mass = pl.number("max_mass_kg", 0.0, nonnegative=True)
    payload = Payload(
        pl.number("mass_kg", 0.0, nonnegative=True),
        max_mass,
        pl.array("com_m", (3,), (0.0, 0.0, 0.0)),
        _inertia(pl, "inertia_kg_m2"),
    )
    if payload.mass_kg > max_mass:
        raise pl.fail("mass_kg", f"default payload {payload.mass_kg:g} kg exceeds max_mass_kg "
                      f"{max_mass:g} kg (the rating)")
    pl.finish()

    tools: dict[str, FloatArray] = {}
    for t in root.tables("tools"):
        tname = t.string("name")
        if tname in tools:
            raise t.fail("name", f"duplicate tool name {tname!r}")
        x = pose_from_xyzrpy(*t.array("xyzrpy", (6,)).tolist())
        x.setflags(write=False)
        tools[tname] = x
        t.finish()

    ct = root.table("cables")
    t_min = ct.number("t_min_n", nonnegative=True)
    t_max = ct.number("t_max_n", positive=True)
    if t_min >= t_max:
        raise ct.fail("t_min_n", f"t_min_n ({t_min:g} N) must be below t_max_n ({t_max:g} N)")
    cables = CableSpec(
        t_min,
        t_max,
        ct.number("ea_n", positive=True),
        ct.number("linear_mass_kg_m", 0.0, nonnegative=True),
        ct.number("damping_ratio", 0.05, nonnegative=True),
    )
    ct.finish()

    wt = root.table("winches")
    winches = WinchSpec(
        wt.array("drum_radius_m", (6,), positive=True, broadcast_scalar=True),
        wt.array("gear_ratio", (6,), positive=True, broadcast_scalar=True),
        wt.array("torque_limit_nm", (6,), positive=True, broadcast_scalar=True),
        wt.array("inertia_kg_m2", (6,), positive=True, broadcast_scalar=True),
        wt.array("coulomb_friction_nm", (6,), 0.0, nonnegative=True, broadcast_scalar=True),
        wt.array("viscous_friction_nm_s", (6,), 0.0, nonnegative=True, broadcast_scalar=True),
    )
    wt.finish()

    et = root.table("encoders")
    cpm = et.array("counts_per_m", (6,), broadcast_scalar=True)
    if np.any(np.abs(cpm) < 1.0):
        raise et.fail("counts_per_m", "must be at least 1 count per metre in magnitude")
    encoders = EncoderSpec(cpm, et.integer("counter_bits", 32, minimum=8, maximum=64))
    et.finish()

    lt = root.table("limits")
    p_acc = lt.number("platform_accel_m_s2", positive=True)
    p_ang = lt.number("platform_angular_accel_rad_s2", positive=True)
    limits = MotionLimits(
        lt.number("cable_speed_m_s", positive=True),
        lt.number("cable_accel_m_s2", positive=True),
        lt.number("cable_jerk_m_s3", positive=True),
        lt.number("platform_speed_m_s", positive=True),
        lt.number("platform_angular_speed_rad_s", positive=True),
        p_acc,
        p_ang,
        # (by default the acceleration builds up in a tenth of a second)
        lt.number("platform_jerk_m_s3", 10.0 * p_acc, positive=True),
        lt.number("platform_angular_jerk_rad_s3", 10.0 * p_ang, positive=True),
    )
    lt.finish()

    ft = root.table("force_sensor")
    sensor = ForceSensor(
        ft.number("stiffness_n_m", positive=True),
        ft.number("scale_v_per_m", positive=True),
        ft.number("offset_v", 0.0),
        ft.number("max_deflection_m", positive=True),
        ft.array("position_m", (3,), (0.0, 0.0, 0.0)),
        ft.number("plate_half_size_m", positive=True),
    )
    ft.finish()

    st = root.table("safety")
    safety = SafetyMargins(
        st.number("min_plane_distance_m", nonnegative=True),
        st.number("tension_margin_n", nonnegative=True),
    )
    if 2.0 * safety.tension_margin_n >= t_max - t_min:
        raise st.fail("tension_margin_n", "the margins leave no room between t_min_n and t_max_n")
    st.finish()
    full_v = sensor.offset_v + sensor.scale_v_per_m * sensor.max_deflection_m
    if abs(full_v) > 100.0:
        raise ft.fail("scale_v_per_m", f"the potentiometer would read {full_v:g} V at full "
                      "deflection (offset_v + scale_v_per_m·max_deflection_m), beyond any A/D "
                      "(±100 V)")

    obstacles = _obstacles(root)
    root.finish()
    crane = Crane(
        base,
        plat,
        home,
        name=name,
        source=file,
        gravity=gravity,
        platform=platform,
        payload=payload,
        tools=tools,
        cables=cables,
        winches=winches,
        encoders=encoders,
        limits=limits,
        force_sensor=sensor,
        safety=safety,
        obstacles=obstacles,
    )
    _check_hangs(crane, file)
    return crane


def _check_hangs(crane: Crane, file: str) -> None:
    """The cables must be able to hold the platform at home, empty and with the default
    payload: a model that needs a cable to push is no crane."""
    for section, mass in (("platform", 0.0), ("payload", None)):
        if section == "payload" and crane.payload.mass_kg == 0.0:
            continue
        t = crane.tensions(crane.home, mass)
        if np.any(t < 0.0):
            i = int(np.argmin(t))
            what = "the empty platform" if mass == 0.0 else "the platform with the default payload"
            raise ModelError(file, section, f"the cables cannot hold {what} at the home pose: "
                             f"cable {i + 1} would need {t[i]:.1f} N (a push); check com_m, "
                             "mass_kg and the geometry")


def _joystick(root: Table, file: str) -> StewartJoystick:
    name = root.string("name")
    root.string("description", "")
    base, plat, home = _geometry(root)
    lt = root.table("legs")
    lo = lt.number("min_length_m", positive=True)
    hi = lt.number("max_length_m", positive=True)
    if lo >= hi:
        raise lt.fail("min_length_m", f"min_length_m ({lo:g}) must be below max_length_m ({hi:g})")
    lt.finish()
    pt = root.table("potentiometers")
    vpm = pt.number("volts_per_m", positive=True)
    off = pt.number("offset_v", 0.0)
    pt.finish()
    it = root.table("input")
    fs_m = it.number("full_scale_m", positive=True)
    fs_rad = it.number("full_scale_rad", positive=True)
    it.finish()
    root.finish()
    joy = StewartJoystick(
        base, plat, home, name=name, source=file, leg_min_m=lo, leg_max_m=hi,
        volts_per_m=vpm, offset_v=off, full_scale_m=fs_m, full_scale_rad=fs_rad,
    )
    lengths = joy.cable_lengths(home)
    if np.any(lengths <= lo) or np.any(lengths >= hi):
        raise ModelError(file, "legs", f"neutral leg lengths {np.round(lengths, 4).tolist()} m "
                         f"lie outside the stroke [{lo:g}, {hi:g}] m")
    return joy


def load_model_data(data: dict[str, Any], file: str = "<string>") -> Crane | StewartJoystick:
    """Build a model from already-parsed TOML data (``file`` names it in errors).

    Every number is checked against its plausible range (:data:`robocrane.plausible.MODEL`,
    stated beside each field in ``models/README.md``)."""
    root = Table(data, file, "", ModelError, MODEL_RANGES)
    if "kind" not in data and "legs" in data:
        raise root.fail("kind", "missing: this file has a joystick's [legs]; say "
                        "kind = \"joystick\" (the default is a crane)")
    kind = root.string("kind", "crane", choices=("crane", "joystick"))
    if kind == "joystick":
        return _joystick(root, file)
    return _crane(root, file)


def load_model(path: str | Path) -> Crane | StewartJoystick:
    """Load and validate a model file of either kind (``kind = "crane" | "joystick"``)."""
    return load_model_data(read_toml(path, ModelError), str(path))


def resolve_model_path(name: str | Path) -> Path:
    """A model path as given, or a shipped model by name (``"nist-large"``)."""
    p = Path(name)
    if p.exists() or p.suffix == ".toml" or len(p.parts) > 1:
        return p
    shipped = shipped_file("models", str(name))
    return p if shipped is None else shipped


def load_crane(path: str | Path) -> Crane:
    """Load a crane model (``models/nist-large.toml`` or a shipped name like ``"nist-large"``).

    Raises:
        ModelError: the file is missing, malformed, physically impossible, or
            describes a joystick; the message names the file and the field.
    """
    p = resolve_model_path(path)
    m = load_model(p)
    if not isinstance(m, Crane):
        raise ModelError(str(p), "kind", "this is a joystick model; a crane model is needed")
    return m


def load_joystick(path: str | Path) -> StewartJoystick:
    """Load a Stewart-joystick model (``kind = "joystick"``)."""
    p = resolve_model_path(path)
    m = load_model(p)
    if not isinstance(m, StewartJoystick):
        raise ModelError(str(p), "kind", "this is a crane model; a joystick model is needed")
    return m
