"""The simulated crane: MuJoCo rigid-body dynamics plus cables, winches and boards.

:class:`SimulatedCrane` builds the plant from any crane model and exposes

* the device interfaces the controller uses — :attr:`~SimulatedCrane.drives`
  (:class:`~robocrane.sim.drives.SimWinchDrives`),
  :attr:`~SimulatedCrane.torque_output`, :attr:`~SimulatedCrane.analog` and
  :attr:`~SimulatedCrane.clock` — which are all the controller may see;
* ground truth for traces and tests (pose, twist, tensions, unstretched
  lengths, motor torques, sensor deflection, contact force, time);
* stepping (:meth:`~SimulatedCrane.step`, :meth:`~SimulatedCrane.advance_to`;
  the simulated clock's ``sleep_until`` calls the latter), fault injection and
  an external wrench for tests.

It starts in static equilibrium at the requested pose: the tensions are the
statics' ``t = −W⁻¹·w`` (:meth:`robocrane.crane.Crane.tensions`) and each
cable's unstretched length is ``λ = L·EA/(EA + t)``, so those tensions hold
exactly; the boards hold the current counts with their integrators pre-loaded
with ``(r/N)·t``, so it hangs still. The cable and winch models are in
:mod:`robocrane.sim.kernel`, the MuJoCo model in :mod:`robocrane.sim.mjcf`.

Cable mass is not simulated (the statics ignore it too); only the sensor
plate collides with obstacles (the model gives no payload geometry).
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from robocrane._cabi import NATIVE_ENV, mujoco_steppers, mujoco_structs, native_requested
from robocrane.crane import Crane
from robocrane.devices.clock import SimulatedClock
from robocrane.devices.interfaces import N_DRIVES, FloatArray
from robocrane.errors import ConfigError, RobocraneError
from robocrane.poses import as_pose
from robocrane.sim import kernel as k
from robocrane.sim.analog import SimAnalogInputs
from robocrane.sim.drives import SimTorqueOutput, SimWinchDrives
from robocrane.sim.faults import Fault, FaultKind, clear, inject
from robocrane.sim.mjcf import Inertial, build_mjcf, combine, plate_inertial, plate_spec, subtract
from robocrane.sim.options import SensorNoise, SimOptions
from robocrane.sim.servo import BRAKE_FACTOR, tune_servo

MAX_MODE_STEP = 0.5
"""Largest ``ω·Δt`` of the fastest mode the physics step accepts (semi-implicit
Euler is stable below 2 and within 1 % of the frequency below about 0.5)."""
STABLE_RADIUS = 1.0 + 1e-9
"""Largest spectral radius of the linearised physics step accepted (1: an undamped
mode keeps its amplitude under semi-implicit Euler; rounding aside)."""


class StartPoseError(RobocraneError):
    """The plant cannot start at the requested pose (the cables cannot hold it, the
    sensor plate touches an obstacle)."""


class SimParameterError(ConfigError):
    """A model or profile parameter the simulator cannot integrate stably; ``file`` is
    the model (or :data:`PROFILE`) and ``field`` the parameter to change."""


PROFILE = "the hardware profile"
"""The ``file`` of a :class:`SimParameterError` about a profile's ``[sim]`` field (the
plant is given the profile's settings, not its file; callers that know it substitute)."""


def mass_matrix(pose: FloatArray, inertial: Inertial) -> FloatArray:
    """The rigid body's 6×6 mass matrix for twists ``(v, ω)`` of the platform origin in
    {B} (``inertial`` given in {P})."""
    rot = pose[:3, :3]
    m = inertial.mass_kg
    c = rot @ inertial.com_m
    cx = np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])
    mass = np.zeros((6, 6))
    mass[:3, :3] = m * np.eye(3)
    mass[:3, 3:] = -m * cx
    mass[3:, :3] = m * cx
    mass[3:, 3:] = rot @ inertial.about(np.zeros(3)) @ rot.T
    return mass


def fastest_mode(crane: Crane, pose: FloatArray, payload_mass: float, payload_com: FloatArray,
                 inertial: Inertial, plate_stiffness: float, plate_mass: float) -> float:
    """The fastest natural angular frequency of the plant at ``pose`` [rad/s]: the
    platform on its six elastic cables (stiffness :meth:`Crane.stiffness`, mass
    matrix of ``inertial`` about the platform origin in {B}) or the sensor plate
    on its spring."""
    return max(platform_mode(crane, pose, payload_mass, payload_com, inertial),
               math.sqrt(plate_stiffness / plate_mass))


def platform_mode(crane: Crane, pose: FloatArray, payload_mass: float, payload_com: FloatArray,
                  inertial: Inertial) -> float:
    """The fastest natural angular frequency of the platform on its cables [rad/s]."""
    mass = mass_matrix(pose, inertial)
    stiff = crane.stiffness(pose, payload_mass, payload_com)
    stiff = 0.5 * (stiff + stiff.T)
    # generalised eigenvalues of (K, M) through the Cholesky factor of M
    try:
        low = np.linalg.cholesky(mass)
        inv = np.linalg.inv(low)
        w2 = float(np.abs(np.linalg.eigvalsh(inv @ stiff @ inv.T)).max())
    except np.linalg.LinAlgError:
        raise SimParameterError(crane.source or crane.name, "platform",
                                "the mass matrix of platform + payload is not positive "
                                "definite (check mass_kg, com_m and inertia_kg_m2)") from None
    if not math.isfinite(w2):
        raise SimParameterError(crane.source or crane.name, "cables.ea_n",
                                "the platform's stiffness on its cables is not finite")
    return math.sqrt(w2)


def step_radius(mass: FloatArray, stiff: FloatArray, damp: FloatArray, dt: float) -> float:
    """Spectral radius of one physics step of ``M·ẍ + D·ẋ + K·x = 0`` linearised.

    The plant integrates as MuJoCo's Euler does with ``eulerdamp`` off (the damping
    explicit, :mod:`robocrane.sim.mjcf`): ``v⁺ = v − Δt·M⁻¹(K·x + D·v)``,
    ``x⁺ = x + Δt·v⁺``. The step is stable when the map's spectral radius is at most 1.
    For one mode (ω, ζ) it is stable exactly when ``(ωΔt)² + 4ζωΔt < 4``, so a
    damping ratio too large for the step makes it blow up however soft the cables are.
    """
    n = mass.shape[0]
    with np.errstate(all="ignore"):
        try:
            minv = np.linalg.inv(mass)
        except np.linalg.LinAlgError:
            return math.inf
        a_vx = -dt * (minv @ stiff)
        a_vv = np.eye(n) - dt * (minv @ damp)
        step = np.block([[np.eye(n) + dt * a_vx, dt * a_vv], [a_vx, a_vv]])
    if not np.all(np.isfinite(step)):
        return math.inf
    return float(np.abs(np.linalg.eigvals(step)).max())


def cable_damping(crane: Crane, lam: FloatArray, mass_kg: float, ratio: float) -> FloatArray:
    """The cables' damping coefficients ``c_i = 2·ζ·√((EA/λ_i)·M/6)`` [N·s/m]."""
    return np.asarray(2.0 * ratio * np.sqrt(crane.cables.ea_n / lam * mass_kg / 6.0))


_MUJOCO_LOG: Path | None = None


def route_mujoco_log() -> Path:
    """Send MuJoCo's log to the private runtime directory (:mod:`robocrane.runtime`),
    off the console; returns the log file's path.

    By default MuJoCo appends its warnings to ``MUJOCO_LOG.TXT`` in the *current
    working directory* and prints them to stdout (MuJoCo ≥ 4: its default log handler,
    configured by ``mju_setLogConfig``, whose ``logfile`` defaults to that relative
    name; older versions: ``mju_warning`` writes the same file unless a user warning
    handler is set). A command run in a repository or a shared directory would litter
    it, and the warning would break ``--json``'s one object on stdout. The plant checks
    its own state instead (:meth:`SimulatedCrane.instability`) and the message names
    this file.
    """
    global _MUJOCO_LOG
    if _MUJOCO_LOG is not None:
        return _MUJOCO_LOG
    from robocrane.runtime import RuntimeDirError, runtime_dir

    try:
        directory = runtime_dir()
    except RuntimeDirError:
        directory = Path(tempfile.mkdtemp(prefix="robocrane-mujoco-"))  # 0700
    path = directory / "MUJOCO_LOG.TXT"
    config_type = getattr(mujoco, "MjLogConfig", None)
    if config_type is not None:
        config = config_type.get()
        config.logfile = str(path)
        config.logto_console = False
        config.set()
    else:  # pragma: no cover - MuJoCo before 4

        def warn(message: str) -> None:
            with open(path, "a", encoding="utf-8") as f:
                f.write(f"WARNING {time.ctime()}: {message}\n")

        mujoco.set_mju_user_warning(warn)
    _MUJOCO_LOG = path
    return path


class SimulatedCrane:
    """A crane model simulated with MuJoCo, behind the device interfaces.

    Args:
        crane: the model (any :func:`robocrane.load_crane` result with winches,
            encoders, limits and a force sensor).
        payload_mass: payload carried [kg] (None: the model's default payload).
        payload_com: its centre of mass in {P} [m] (None: the model's).
        payload_inertia: its inertia about its centre of mass, ``(3, 3)``
            [kg·m²] (None: the model's, scaled by the mass ratio; a point mass
            when the model has no payload).
        pose: initial pose ``T_BP`` (None: home); it must be statically holdable.
        seed: noise seed (overrides ``options.seed``).
        noise: sensor noise (overrides ``options.noise``).
        options: everything else (:class:`~robocrane.sim.options.SimOptions`).

    Raises:
        RobocraneError: the model lacks a needed section, the pose needs a
            negative tension, or the sensor plate starts in contact.
    """

    def __init__(
        self,
        crane: Crane,
        *,
        payload_mass: float | None = None,
        payload_com: ArrayLike | None = None,
        payload_inertia: ArrayLike | None = None,
        pose: ArrayLike | None = None,
        seed: int | None = None,
        noise: SensorNoise | None = None,
        options: SimOptions | None = None,
    ) -> None:
        opts = options or SimOptions()
        if seed is not None:
            opts = replace(opts, seed=int(seed))
        if noise is not None:
            opts = replace(opts, noise=noise)
        if crane.winches is None or crane.encoders is None or crane.limits is None:
            raise RobocraneError(f"model {crane.name!r} needs [winches], [encoders] and [limits] "
                                 "to be simulated")
        self.crane = crane
        self.options = opts
        self.rng = np.random.default_rng(opts.seed)
        self.counter_bits = crane.encoders.counter_bits
        self.dt_s = float(opts.physics_dt_s)
        if not 0.0 < self.dt_s <= 0.002:
            raise RobocraneError(f"physics_dt_s must be in (0, 0.002] s, got {self.dt_s}")
        board = float(opts.board_dt_s)
        nsub = round(self.dt_s / board) if 0.0 < board <= self.dt_s else 0
        if nsub < 1 or abs(self.dt_s / nsub - board) > 0.05 * board:
            raise RobocraneError(f"board_dt_s must divide physics_dt_s ({self.dt_s:.6g} s) "
                                 f"into whole steps, got {board}")
        self.board_steps = nsub
        """Servo-board steps per physics step."""
        self.board_dt_s = self.dt_s / nsub
        """Servo-board, winch and encoder step [s]."""
        self._steps = 0

        # -- mass properties and the initial equilibrium -------------------------
        self.payload_mass_kg, self.payload_com_m, pay_inertia = self._payload(
            payload_mass, payload_com, payload_inertia)
        parts = [Inertial(crane.platform.mass_kg, np.asarray(crane.platform.com_m),
                          np.asarray(crane.platform.inertia_kg_m2))]
        if self.payload_mass_kg > 0.0:
            parts.append(Inertial(self.payload_mass_kg, self.payload_com_m, pay_inertia))
        self.total_inertial = combine(parts)
        self.plate = plate_spec(crane, opts.plate_mass_kg)
        try:
            body = subtract(self.total_inertial, plate_inertial(self.plate))
        except RobocraneError as exc:
            raise SimParameterError(crane.source or crane.name, "force_sensor.plate_half_size_m",
                                    f"{exc} (the plate is too large or far for the platform's "
                                    "mass and inertia)") from None
        start = np.array(crane.home if pose is None else as_pose(pose))
        t0 = crane.tensions(start, self.payload_mass_kg, self.payload_com_m)
        if np.any(t0 < 0.0):
            bad = int(np.argmin(t0))
            raise StartPoseError(f"the cables cannot hold this pose: cable {bad + 1} would need "
                                 f"{t0[bad]:.1f} N (push); start at a tension-feasible pose")
        ea = crane.cables.ea_n
        lengths = crane.cable_lengths(start)
        lam = lengths * ea / (ea + t0)
        self.fastest_mode_rad_s = fastest_mode(crane, start, self.payload_mass_kg,
                                               self.payload_com_m, self.total_inertial,
                                               self.plate.stiffness_n_m, self.plate.mass_kg)
        """Angular frequency of the fastest platform-on-cables or plate mode at the
        start [rad/s]."""
        if self.fastest_mode_rad_s * self.dt_s > MAX_MODE_STEP:
            plate = self.fastest_mode_rad_s == math.sqrt(self.plate.stiffness_n_m
                                                         / self.plate.mass_kg)
            raise SimParameterError(
                crane.source or crane.name,
                "force_sensor.stiffness_n_m" if plate else "cables.ea_n",
                f"the hardware profile's sim.physics_dt_s ({self.dt_s:.6g} s) is too long for "
                f"the {'sensor plate' if plate else 'platform on its cables'} this stiff: its "
                f"fastest mode ({self.fastest_mode_rad_s:.0f} rad/s) needs a step of at most "
                f"{MAX_MODE_STEP / self.fastest_mode_rad_s:.3g} s")
        self._check_damping(start, lam, opts)

        # -- MuJoCo ---------------------------------------------------------------
        self.mujoco_log = route_mujoco_log()
        """Where MuJoCo's own warnings go (never the working directory)."""
        self.mjcf = build_mjcf(crane, body, self.plate, start, timestep_s=self.dt_s,
                               visual=opts.visual, tendons=opts.tendons)
        self.model = mujoco.MjModel.from_xml_string(self.mjcf)
        self.data = mujoco.MjData(self.model)
        m, d = self.model, self.data
        self._body = int(m.body("platform").id)
        self._plate_q = int(m.joint("sensor_plate").qposadr[0])
        self._plate_body = int(m.body("sensor_plate").id)
        self._qpos = d.qpos  # views into MuJoCo's buffers, fixed for the data's lifetime
        self._qvel = d.qvel
        self._rot9 = np.empty(9)
        self._rot33 = np.empty((3, 3))  # scratch of the compiled step
        self._geo = np.empty(8)
        lin, ang = opts.platform_damping
        m.dof_damping[0:3] = lin
        m.dof_damping[3:6] = ang
        mujoco.mj_forward(m, d)
        if m.nq != 8 or m.nv != 7 or m.jnt_qposadr[0] != 0 or m.jnt_dofadr[0] != 0:
            raise RobocraneError(f"unexpected MuJoCo model layout (nq {m.nq}, nv {m.nv})")
        if d.ncon > 0:
            names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g))
                     for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)}
            names.discard("sensor_plate")
            raise StartPoseError(f"the force-sensor plate touches {', '.join(sorted(names))} at "
                                 "the initial pose; start clear of obstacles")

        # -- kernel state ----------------------------------------------------------
        enc = crane.encoders
        self.gains = tune_servo(crane, self.total_inertial.mass_kg, opts.servo_bandwidth_hz)
        self._params = self._parameters(lam)
        rn = self.params[k.P_RN]
        s = np.zeros((k.N_S, N_DRIVES))
        s[k.S_LAM] = lam
        s[k.S_ENC] = lengths - crane.cable_lengths(crane.home)
        s[k.S_T] = t0
        s[k.S_L] = lengths
        s[k.S_TAU] = s[k.S_INT] = rn * t0
        self._state = s
        ist = np.zeros((k.N_I, N_DRIVES), dtype=np.int64)
        counts_now = np.floor(enc.counts_per_m * s[k.S_ENC] + 0.5).astype(np.int64)
        if opts.initial_counts is not None:
            init = np.asarray(opts.initial_counts, dtype=np.int64)
            if init.shape != (N_DRIVES,):
                raise RobocraneError(f"initial_counts must be 6 integers, got {init.shape}")
            ist[k.I_OFFSET] = init - counts_now
        ist[k.I_COUNT] = ist[k.I_OFFSET] + counts_now
        self._istate = ist
        self._globals = np.zeros(k.N_G)
        self._globals[k.G_DT] = self.board_dt_s
        self._globals[k.G_NSUB] = self.board_steps
        self._faults: set[Fault] = set()
        self._meta = self._kernel_meta()
        want = native_requested() if opts.native is None else opts.native
        steppers = None if want is False else mujoco_steppers()
        if want is True and steppers is None:
            raise RobocraneError("native stepping is not available with this MuJoCo build "
                                 f"(SimOptions(native=True) or {NATIVE_ENV}=1)")
        self._native = steppers is not None
        if steppers is not None:
            self._meta[k.M_STEP1], self._meta[k.M_STEP2] = steppers
            self._meta[k.M_MODEL], self._meta[k.M_DATA] = mujoco_structs(m, d)

        # -- devices ---------------------------------------------------------------
        self.drives = SimWinchDrives(self)
        self.torque_output = SimTorqueOutput(self)
        self.analog = SimAnalogInputs(self, opts.analog)
        self.clock = SimulatedClock(self)
        if opts.drives_enabled:
            self.drives.enable()


    def _check_damping(self, start: FloatArray, lam: FloatArray, opts: SimOptions) -> None:
        """Refuse cable or platform damping the explicit physics step cannot integrate
        (:func:`step_radius` of the platform on its cables at the start pose), naming
        the parameter and the largest value that would do."""
        crane = self.crane
        mass = mass_matrix(start, self.total_inertial)
        stiff = crane.stiffness(start, self.payload_mass_kg, self.payload_com_m)
        stiff = 0.5 * (stiff + stiff.T)
        w = crane.structure_matrix(start)
        lin, ang = opts.platform_damping
        drag = np.diag([lin, lin, lin, ang, ang, ang])
        m_kg = self.total_inertial.mass_kg

        def radius(ratio: float, drag_scale: float = 1.0) -> float:
            c = cable_damping(crane, lam, m_kg, ratio)
            return step_radius(mass, stiff, (w * c) @ w.T + drag_scale * drag, self.dt_s)

        zeta = crane.cables.damping_ratio
        if radius(zeta) <= STABLE_RADIUS:
            return
        if radius(0.0) > STABLE_RADIUS:
            hi_d, lo_d = 1.0, 0.0
            for _ in range(50):
                mid = 0.5 * (lo_d + hi_d)
                lo_d, hi_d = (mid, hi_d) if radius(0.0, mid) <= STABLE_RADIUS else (lo_d, mid)
            raise SimParameterError(
                PROFILE, "sim.platform_damping",
                f"[{lin:g}, {ang:g}] is too much explicit drag for the physics step "
                f"({self.dt_s:.6g} s): the simulation would blow up; at most about "
                f"[{lo_d * lin:.3g}, {lo_d * ang:.3g}] is stable")
        lo, hi = 0.0, min(zeta, 1e3)
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if radius(mid) <= STABLE_RADIUS else (lo, mid)
        raise SimParameterError(
            crane.source or crane.name, "cables.damping_ratio",
            f"{zeta:g} makes the cables' explicit damping unstable at the physics step "
            f"({self.dt_s:.6g} s, the hardware profile's sim.physics_dt_s): the largest "
            f"stable ratio here is {lo:.3g}")

    def instability(self) -> str | None:
        """Why the simulation has gone unstable (MuJoCo's warnings: NaN, infinite or huge
        positions, velocities or accelerations), or None while it is sound."""
        d = self.data
        bad = [name for name, w in (("positions", mujoco.mjtWarning.mjWARN_BADQPOS),
                                    ("velocities", mujoco.mjtWarning.mjWARN_BADQVEL),
                                    ("accelerations", mujoco.mjtWarning.mjWARN_BADQACC))
               if d.warning[int(w)].number > 0]
        if not bad and np.all(np.isfinite(self._qpos)) and np.all(np.isfinite(self._qvel)):
            return None
        what = ", ".join(bad) or "state"
        return (f"the simulation went unstable by {self.time_s:.3f} s (NaN or huge {what}; "
                f"MuJoCo's log: {self.mujoco_log})")

    def _parameters(self, lam: FloatArray) -> np.ndarray:
        """The kernel's parameter rows (``kernel.P_*``) from the model and the gains.

        Cable damping: ``c_i = 2·ζ·√((EA/λ_i)·M/6)``, ζ the model's
        ``damping_ratio`` and M/6 a sixth of platform plus payload.
        """
        crane, w, enc, g = self.crane, self.crane.winches, self.crane.encoders, self.gains
        if w is None or enc is None:
            raise RobocraneError("the model needs [winches] and [encoders]")
        ea = crane.cables.ea_n
        p = np.zeros((k.N_P, N_DRIVES))
        p[k.P_RN] = w.drum_radius_m / w.gear_ratio
        p[k.P_J] = w.inertia_kg_m2
        p[k.P_TC] = w.coulomb_friction_nm
        p[k.P_B] = w.viscous_friction_nm_s
        p[k.P_TLIM] = w.torque_limit_nm
        p[k.P_EA] = ea
        p[k.P_CD] = cable_damping(crane, lam, self.total_inertial.mass_kg,
                                  crane.cables.damping_ratio)
        p[k.P_CPM] = enc.counts_per_m
        p[k.P_LAM0] = lam
        p[k.P_KP] = g.kp_nm_per_m
        p[k.P_KI] = g.ki_nm_per_m_s
        p[k.P_KD] = g.kd_nm_s_per_m
        p[k.P_DALPHA] = self.board_dt_s / (g.derivative_filter_s + self.board_dt_s)
        p[k.P_KVP] = g.kv_nm_s_per_rad
        p[k.P_KVI] = g.kvi_nm_per_rad
        p[k.P_BRAKE] = BRAKE_FACTOR * w.torque_limit_nm
        p[k.P_FERR] = self.options.following_error_limit_m
        p[k.P_ILIM] = g.integral_limit_nm
        p[k.P_A:k.P_A + 3] = crane.base_points.T
        p[k.P_B_PT:k.P_B_PT + 3] = crane.platform_points.T
        return p

    def _kernel_meta(self) -> np.ndarray:
        """The int64 vector of addresses and sizes the compiled code reads (rows
        ``kernel.M_*``; MuJoCo's entry points and structs are added when stepping
        natively)."""
        m, d = self.model, self.data
        meta = np.zeros(k.N_M, dtype=np.int64)
        for row, arr in ((k.M_QPOS, d.qpos), (k.M_QVEL, d.qvel), (k.M_QFRC, d.qfrc_applied)):
            if not arr.flags.c_contiguous or arr.dtype != np.float64:
                raise RobocraneError("unexpected MuJoCo array layout")
            meta[row] = arr.ctypes.data
        meta[k.M_NQ], meta[k.M_NV] = m.nq, m.nv
        # the kernel arrays by address: they live as long as the plant and are never
        # rebound (read-only properties)
        for row, arr, shape, dtype in (
                (k.M_PAR, self._params, (k.N_P, N_DRIVES), np.float64),
                (k.M_ST, self._state, (k.N_S, N_DRIVES), np.float64),
                (k.M_IST, self._istate, (k.N_I, N_DRIVES), np.int64),
                (k.M_GLO, self._globals, (k.N_G,), np.float64),
                (k.M_ROT, self._rot33, (3, 3), np.float64),
                (k.M_GEO, self._geo, (8,), np.float64)):
            if arr.shape != shape or arr.dtype != dtype or not arr.flags.c_contiguous:
                raise RobocraneError("unexpected kernel array layout")
            meta[row] = arr.ctypes.data
        bits = self.counter_bits
        meta[k.M_MASK] = -1 if bits >= 64 else (1 << bits) - 1
        meta[k.M_HALF] = 0 if bits >= 64 else 1 << (bits - 1)
        return meta

    def _payload(
        self, mass: float | None, com: ArrayLike | None, inertia: ArrayLike | None
    ) -> tuple[float, FloatArray, FloatArray]:
        pl = self.crane.payload
        m = pl.mass_kg if mass is None else float(mass)
        if not math.isfinite(m) or m < 0.0:
            raise RobocraneError(f"payload mass must be finite and not negative, got {m}")
        c = np.array(pl.com_m if com is None else com, dtype=np.float64)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise RobocraneError(f"payload centre of mass must be 3 finite numbers, got {c}")
        if inertia is not None:
            i = np.array(inertia, dtype=np.float64)
            if i.shape != (3, 3):
                raise RobocraneError(f"payload inertia must be (3, 3), got {i.shape}")
        elif pl.mass_kg > 0.0:
            i = np.asarray(pl.inertia_kg_m2) * (m / pl.mass_kg)
        else:
            i = np.zeros((3, 3))
        return m, c, i

    # -- the kernel's arrays (fixed for the plant's lifetime: the compiled step holds
    # their addresses) ---------------------------------------------------------------
    @property
    def params(self) -> np.ndarray:
        """Kernel parameters, rows ``kernel.P_*`` by drive (float64 ``(N_P, 6)``)."""
        return self._params

    @property
    def state(self) -> np.ndarray:
        """Kernel float state, rows ``kernel.S_*`` by drive (``(N_S, 6)``)."""
        return self._state

    @property
    def istate(self) -> np.ndarray:
        """Kernel integer state, rows ``kernel.I_*`` by drive (int64 ``(N_I, 6)``)."""
        return self._istate

    @property
    def globals(self) -> np.ndarray:
        """Kernel globals ``kernel.G_*`` (external wrench, board step, board steps)."""
        return self._globals

    @property
    def plate_qpos_index(self) -> int:
        """Index of the force-sensor plate's joint in :attr:`qpos_view`."""
        return self._plate_q

    @property
    def qpos_view(self) -> FloatArray:
        """MuJoCo's ``qpos`` (a view, fixed for the plant's lifetime; read-only use)."""
        return self._qpos

    # -- time ----------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time since the start [s] (whole physics steps)."""
        return self._steps * self.dt_s

    @property
    def native(self) -> bool:
        """Whether batches of steps run in compiled code (else a Python loop)."""
        return self._native

    @property
    def kernel_meta(self) -> np.ndarray:
        """Addresses of the plant's kernel arrays (rows ``kernel.M_*``), for the
        compiled device handlers (:mod:`robocrane.sim.boards`); read-only use."""
        return self._meta

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps (MuJoCo; each :attr:`board_steps` steps of the
        cables, winches and boards)."""
        if n <= 0:
            return
        if self._native:
            k.run_native(n, self._meta)
        else:
            m, d = self.model, self.data
            qpos, qvel, qfrc = d.qpos, d.qvel, d.qfrc_applied
            for _ in range(n):
                mujoco.mj_step1(m, d)
                k.substep(self.board_dt_s, qpos, qvel, qfrc, self.params, self.state, self.istate,
                          self.globals)
                mujoco.mj_step2(m, d)
        self._steps += n

    def advance_to(self, t_s: float) -> None:
        """Step until the simulated time reaches ``t_s`` (to the physics step) [s]."""
        n = math.ceil((t_s - self.time_s) / self.dt_s - 1e-6)
        self.step(n)

    def default_limits_counts(self, i: int) -> tuple[float, float]:
        """The model's cable speed and acceleration limits for drive ``i`` [counts/s, /s²]."""
        lim = self.crane.limits
        cpm = abs(float(self.params[k.P_CPM, i]))
        if lim is None:
            return 0.1 * cpm, 0.1 * cpm
        return lim.cable_speed_m_s * cpm, lim.cable_accel_m_s2 * cpm

    # -- ground truth ------------------------------------------------------------------
    def pose(self, out: FloatArray | None = None) -> FloatArray:
        """Platform pose ``T_BP`` (4×4), into ``out`` when given."""
        q = self._qpos
        if out is None:
            out = np.eye(4)
        mujoco.mju_quat2Mat(self._rot9, q[3:7])
        out[:3, :3] = self._rot9.reshape(3, 3)
        out[:3, 3] = q[0:3]
        return out

    def twist(self) -> FloatArray:
        """Platform twist ``(v, ω)`` in {B}: velocity of the platform origin and
        angular velocity [m/s, rad/s]."""
        v = self.data.qvel
        rot = self.pose()[:3, :3]
        return np.concatenate([v[0:3], rot @ v[3:6]])

    def cable_lengths(self) -> FloatArray:
        """Geometric cable lengths ``L`` (exit point to attachment point) [m]."""
        return self.crane.cable_lengths(self.pose())

    def unstretched_lengths(self) -> FloatArray:
        """Unstretched cable lengths ``λ`` (they follow the drum angles) [m]."""
        return self.state[k.S_LAM].copy()

    def payout_speeds(self) -> FloatArray:
        """``λ̇ = (r/N)·ω``: cable paid out per second by each winch [m/s]."""
        return self.state[k.S_OMEGA] * self.params[k.P_RN]

    def tensions(self, out: FloatArray | None = None) -> FloatArray:
        """Cable tensions at the current state (the kernel's law), into ``out`` [N]."""
        if out is None:
            out = np.empty(N_DRIVES)
        k.tensions_now(self._qpos, self._qvel, self.params, self.state, self.istate, out)
        return out

    def motor_torques(self) -> FloatArray:
        """Motor torques applied in the last step [N·m, hauling in]."""
        return self.state[k.S_TAU].copy()

    def encoder_lengths(self) -> FloatArray:
        """Cable past each roller since home, before quantisation [m]."""
        return self.state[k.S_ENC].copy()

    def sensor_deflection_m(self) -> float:
        """Force-sensor plate deflection toward the platform [m]."""
        return -float(self._qpos[self._plate_q])

    def sensor_force_n(self) -> float:
        """Leaf-spring force ``k·δ`` (what the potentiometer measures) [N]."""
        return self.plate.stiffness_n_m * self.sensor_deflection_m()

    def contact_force(self) -> FloatArray:
        """Total contact force of the obstacles on the sensor plate, in {B} [N]
        (from the contacts of the last step)."""
        m, d = self.model, self.data
        total = np.zeros(3)
        f6 = np.zeros(6)
        for j in range(d.ncon):
            c = d.contact[j]
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if self._plate_body not in (b1, b2):
                continue
            mujoco.mj_contactForce(m, d, j, f6)
            frame = np.asarray(c.frame).reshape(3, 3)  # rows: normal, tangents (world)
            f = frame.T @ f6[:3]  # force on geom2 from geom1 ... sign by body order below
            total += f if b2 == self._plate_body else -f
        return total

    def apply_external_wrench(self, wrench: ArrayLike | None) -> None:
        """Apply a constant wrench ``(f, m)`` on the platform, moment about its
        origin, in {B} [N, N·m], until changed (``None`` removes it)."""
        w = np.zeros(6) if wrench is None else np.asarray(wrench, dtype=np.float64)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise RobocraneError(f"wrench must be 6 finite numbers, got {w}")
        self.globals[k.G_WRENCH:k.G_WRENCH + 6] = w

    def statics_tensions(self, pose: ArrayLike | None = None) -> FloatArray:
        """The statics' tensions for this plant's payload at ``pose`` (default: now) [N]."""
        return self.crane.tensions(self.pose() if pose is None else pose, self.payload_mass_kg,
                                   self.payload_com_m)

    # -- faults --------------------------------------------------------------------------
    @property
    def faults(self) -> frozenset[Fault]:
        """The injected faults in effect."""
        return frozenset(self._faults)

    def inject_fault(self, kind: FaultKind, index: int, *, counts: int = 0) -> Fault:
        """Inject a fault (:mod:`robocrane.sim.faults` lists the kinds and effects).

        Args:
            kind: ``"encoder-stuck"``, ``"encoder-jump"``, ``"drive-fault"``,
                ``"cable-slack"`` or ``"sensor-nan"``.
            index: cable/drive 0..5, or the A/D channel for ``sensor-nan``.
            counts: the jump of an ``encoder-jump`` [counts].
        """
        f = Fault(kind, int(index), int(counts))
        if inject(self, f):
            self._faults.add(f)
        return f

    def clear_fault(self, kind: FaultKind, index: int) -> None:
        """End an injected fault's condition (latched drive faults stay until
        :meth:`~robocrane.sim.drives.SimWinchDrives.reset_faults`)."""
        clear(self, kind, int(index))
        self._faults = {f for f in self._faults if not (f.kind == kind and f.index == index)}
