"""The automatic friction experiment (the seed: "the controller can be programmed to
perform this experiment without the assistance of the operator").

Procedure (:func:`run_friction_experiment`):

1. the controller takes the platform in torque control (the D/A path) with
   gravity compensation only (friction compensation off) and an integral term
   on each cable's set-point error;
2. it moves the platform along a safe path — straight up and down along the
   base Z axis through the current pose, which changes all six cables at
   once and keeps the attitude — at several constant speeds, every move
   checked by the QP and the exact tension check like any operator command;
3. on the constant-speed part of each move it averages, per winch, the haul-in
   motor speed ``ω = −N·L̇/r`` and the friction torque
   ``τ_f = τ_applied − (r/N)·t − J·ω̇`` (the torque the controller applied minus
   what the cable tension t needs: measured by the load cells when there are
   some, else the statics at the estimated pose; ω̇ ≈ 0 at constant speed);
4. it fits ``τ_f = τ_c·σ(ω) + b·ω`` per winch (:func:`fit_friction`)
   and can write the result into the hardware profile's ``[calibration]``
   (:func:`write_calibration`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robocrane.control.controller import STOP_TIMEOUT_S, Controller
from robocrane.control.core.statics import STATICS_WORKSPACE, tension_state
from robocrane.control.modes import Mode
from robocrane.control.torque import OMEGA_EPS_RAD_S
from robocrane.errors import RobocraneError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FrictionResult:
    """Identified friction per winch, at the motor shaft.

    Attributes:
        coulomb_nm, viscous_nm_s: the fit (6,) each.
        rms_nm: fit residual per winch.
        speeds_rad_s, torques_nm: the averaged samples ``(K, 6)`` the fit used.
    """

    coulomb_nm: FloatArray
    viscous_nm_s: FloatArray
    rms_nm: FloatArray
    speeds_rad_s: FloatArray
    torques_nm: FloatArray

    def as_dict(self) -> dict[str, Any]:
        return {"coulomb_nm": self.coulomb_nm.tolist(), "viscous_nm_s": self.viscous_nm_s.tolist(),
                "rms_nm": self.rms_nm.tolist()}


def run_friction_experiment(
    ctl: Controller,
    speeds_m_s: tuple[float, ...] = (0.02, 0.04, 0.06, 0.08),
    measure_s: float = 1.5,
    settle_s: float = 1.5,
    integral_gain: float = 2.0,
) -> FrictionResult:
    """Run the experiment on a started controller whose devices include a torque output.

    Args:
        ctl: the controller (its mode must be off; it is left off afterwards).
        speeds_m_s: platform speeds along base Z; each is run down and up (the
            platform returns to its start; a move is ``v·(settle_s + measure_s)`` long).
        measure_s: constant-speed time averaged per move [s].
        settle_s: first part of each move, discarded (acceleration, the profile
            catching up, integrator settling) [s].
        integral_gain: integral gain on the cable set-point error [1/s] of the
            cable-space PD, which learns the friction when there are no load cells
            (with load cells the tension loop does).

    Raises:
        RobocraneError: no torque output, a fault during the experiment, or too
            few samples for a fit.
    """
    if ctl.devices.torque is None:
        raise RobocraneError("the friction experiment needs a torque output (D/A path)")
    if ctl.mode.mode != Mode.OFF:
        raise RobocraneError("start the friction experiment with the servo off")
    saved = ctl.settings, ctl.coulomb.copy(), ctl.viscous.copy()
    ctl.settings = replace(ctl.settings, output="torque", torque_integral_1_s=integral_gain)
    ctl.coulomb[:] = 0.0
    ctl.viscous[:] = 0.0
    dt = ctl.dt
    clock = ctl.devices.clock
    crane = ctl.crane
    w = crane.winches
    assert w is not None
    k_motor = np.asarray(w.gear_ratio) / np.asarray(w.drum_radius_m)  # motor rad per m
    samples_w: list[FloatArray] = []
    samples_t: list[FloatArray] = []
    tens = np.empty(6)
    wmat, lengths, jac = np.empty((6, 6)), np.empty(6), np.empty((6, 6))
    ws = np.empty(STATICS_WORKSPACE)
    try:
        ctl.command("servo")
        _run(ctl, clock, 0.5, None)
        for v in speeds_m_s:
            for direction in (1.0, -1.0):
                twist = np.array([0.0, 0.0, direction * v, 0.0, 0.0, 0.0])
                n = round((settle_s + measure_s) / dt)
                skip = round(settle_s / dt)
                if n - skip < 20:
                    raise RobocraneError("measure_s is too short to average (< 20 cycles)")
                acc_w = np.zeros(6)
                acc_t = np.zeros(6)
                count = 0
                edge = max(1, (n - skip) // 10)
                w_first = np.zeros(6)
                w_last = np.zeros(6)
                ctl.auto_twist = twist
                for i in range(n):
                    st = ctl.step()
                    if st.mode == Mode.FAULT:
                        raise RobocraneError(f"friction experiment stopped: {st.fault}")
                    if i >= skip:
                        if len(ctl.cells):  # measured tensions: the best gravity estimate
                            tens[:] = ctl.t_meas
                        else:
                            tension_state(ctl.pose_est, crane.base_points,
                                                  crane.platform_points, crane.gravity,
                                                  ctl.masses, ctl.coms, ctl.extra, wmat,
                                                  lengths, tens, jac, ws)
                        omega = -k_motor * ctl.lspeed_meas
                        acc_w += omega
                        acc_t += ctl.torques - tens / k_motor
                        count += 1
                        if i < skip + edge:
                            w_first += omega
                        elif i >= n - edge:
                            w_last += omega
                    clock.sleep_until(clock.now() + dt)
                ctl.auto_twist = None
                _run(ctl, clock, 0.4, None)
                # the mean of J·ω̇ over the window is J·(ω_end − ω_start)/T
                span = (count - edge) * dt
                inertia = np.asarray(w.inertia_kg_m2) * (w_last - w_first) / edge / span
                samples_w.append(acc_w / count)
                samples_t.append(acc_t / count - inertia)
        ctl.command("servo-off")
        # servo-off brings the platform to rest under control first
        for _ in range(round(2.0 * STOP_TIMEOUT_S / dt)):
            if ctl.mode.mode != Mode.STOPPING:
                break
            ctl.step()
            clock.sleep_until(clock.now() + dt)
    finally:
        ctl.auto_twist = None
        ctl.settings, c0, v0 = saved
        ctl.coulomb[:] = c0
        ctl.viscous[:] = v0
    om = np.array(samples_w)
    tq = np.array(samples_t)
    coulomb, viscous, rms = fit_friction(om, tq)
    return FrictionResult(coulomb, viscous, rms, om, tq)


def _run(ctl: Controller, clock: Any, seconds: float, twist: FloatArray | None) -> None:
    ctl.auto_twist = twist
    for _ in range(round(seconds / ctl.dt)):
        st = ctl.step()
        if st.mode == Mode.FAULT:
            raise RobocraneError(f"friction experiment stopped: {st.fault}")
        clock.sleep_until(clock.now() + ctl.dt)


@dataclass(frozen=True)
class WrittenCalibration:
    """Where :func:`write_calibration` wrote: the profile, and the previous version kept
    (``NAME.toml.bak``), if there was one."""

    path: Path
    backup: Path | None


def _shipped(path: Path) -> bool:
    from robocrane.resources import shipped_dir

    try:
        path.resolve().relative_to(shipped_dir("hw").resolve())
    except ValueError:
        return False
    return True


def calibration_target(profile_path: str | Path, out: str | Path | None, note: str = "") -> Path:
    """Where a calibration of ``profile_path`` may be written, checked before the
    experiment: ``out`` (the profile itself when None), never a shipped profile, a regular
    file or a new one in a directory that exists; ``note`` must be one line.

    Raises:
        RobocraneError: the target is refused (the message says what to give instead).
    """
    from robocrane.hwprofile import note_problem

    problem = note_problem(note)
    if problem is not None:
        raise RobocraneError(f"--note: {problem}")
    target = Path(profile_path if out is None else out)
    if _shipped(target):
        raise RobocraneError(
            f"{target}: is a shipped profile, never rewritten; write the calibrated copy "
            "to a file of yours (robocrane friction --write --out my-crane.toml)")
    if target.exists() and not target.is_file():
        raise RobocraneError(f"{target}: exists and is not a regular file")
    if not target.parent.is_dir():
        raise RobocraneError(f"{target.parent}: the directory for the profile does not exist")
    return target


def calibration_text(text: str, calibration: dict[str, Any]) -> str:
    """``text`` (a profile) with its ``[calibration]`` table replaced by ``calibration``.

    The table is written by a TOML writer (``tomli_w``: a note with quotes, newlines or
    brackets stays a string), the rest of the file is kept with its comments when that
    provably gives the same document — the result is parsed back and must equal the
    original with only ``calibration`` replaced — and the whole profile is re-serialised
    (comments lost, content exact) otherwise.
    """
    import tomllib

    import tomli_w

    data = tomllib.loads(text)
    expected = dict(data)
    expected.pop("calibration", None)
    expected["calibration"] = calibration
    table = ("# identified by the automatic friction experiment (robocrane.apps.identification)\n"
             + tomli_w.dumps({"calibration": calibration}))
    pattern = re.compile(r"^\[calibration\][ \t]*(#[^\n]*)?\n(?:(?!^\[).*\n?)*", re.MULTILINE)
    kept = pattern.sub("", text, count=1).rstrip("\n")
    spliced = (kept + "\n\n" if kept else "") + table
    try:
        if tomllib.loads(spliced) == expected:
            return spliced
    except tomllib.TOMLDecodeError:
        pass
    return tomli_w.dumps(expected)


def write_calibration(profile_path: str | Path, result: FrictionResult, note: str = "", *,
                      out: str | Path | None = None) -> WrittenCalibration:
    """Write the profile at ``profile_path`` with its ``[calibration]`` table replaced by
    ``result`` to ``out`` (default: the profile itself), safely:

    * the table is written by a TOML writer, never by string formatting
      (:func:`calibration_text`), so no note can corrupt the file or add tables;
    * the new profile is validated (:func:`robocrane.hwprofile.load_hw_profile_data`)
      *before* anything is replaced;
    * it is written to a temporary file and renamed into place (:mod:`robocrane._io`),
      so an interrupt leaves the previous version whole;
    * an existing target is kept as ``NAME.toml.bak`` first;
    * a shipped profile (``hw/sim.toml``) is never the target (:func:`calibration_target`).

    Raises:
        RobocraneError: a non-finite fit, a refused target or note, or a profile that
            would not validate (nothing is written then).
    """
    from robocrane import _io
    from robocrane.config import read_file_bytes
    from robocrane.hwprofile import HardwareProfileError, load_hw_profile_data

    src = Path(profile_path)
    target = calibration_target(src, out, note)
    values = (*result.coulomb_nm, *result.viscous_nm_s)
    if not all(math.isfinite(float(x)) and float(x) >= 0.0 for x in values):
        raise RobocraneError("refusing to write a non-finite or negative friction calibration")
    calibration = {"coulomb_nm": [float(x) for x in result.coulomb_nm],
                   "viscous_nm_s": [float(x) for x in result.viscous_nm_s],
                   "note": note or "friction experiment"}
    text = read_file_bytes(src, HardwareProfileError).decode("utf-8")
    new = calibration_text(text, calibration)
    import tomllib

    load_hw_profile_data(tomllib.loads(new), str(target))  # validated before it replaces
    backup = None
    if target.exists():
        backup = target.with_name(target.name + ".bak")
        _io.write_bytes(backup, target.read_bytes())
    _io.write_text(target, new)
    return WrittenCalibration(target, backup)


def fit_friction(omega: FloatArray, torque: FloatArray,
                 omega_eps: float = OMEGA_EPS_RAD_S) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Least-squares Coulomb + viscous friction per winch.

    Args:
        omega: ``(K, 6)`` haul-in motor speeds of K constant-speed samples [rad/s].
        torque: ``(K, 6)`` friction torques (measured minus gravity and inertia) [N·m].
        omega_eps: the smoothing speed used by :func:`compensation_torques`.

    Returns:
        ``(coulomb (6,) [N·m], viscous (6,) [N·m·s], rms residual (6,) [N·m])``.

    Raises:
        RobocraneError: fewer than two distinct speeds per winch, or both
            directions missing (the Coulomb and viscous terms cannot be told apart).
    """
    w = np.asarray(omega, dtype=np.float64)
    tau = np.asarray(torque, dtype=np.float64)
    if w.shape != tau.shape or w.ndim != 2 or w.shape[1] != 6:
        raise RobocraneError(f"omega and torque must both be (K, 6), got {w.shape}, {tau.shape}")
    coulomb = np.empty(6)
    viscous = np.empty(6)
    rms = np.empty(6)
    for i in range(6):
        wi, ti = w[:, i], tau[:, i]
        ok = np.isfinite(wi) & np.isfinite(ti)
        wi, ti = wi[ok], ti[ok]
        if len(np.unique(np.round(wi, 6))) < 2 or not (np.any(wi > 0) and np.any(wi < 0)):
            raise RobocraneError(
                f"friction fit for winch {i + 1} needs samples at two or more speeds in both "
                "directions"
            )
        a = np.column_stack([np.tanh(wi / omega_eps), wi])
        sol, *_ = np.linalg.lstsq(a, ti, rcond=None)
        coulomb[i], viscous[i] = max(sol[0], 0.0), max(sol[1], 0.0)
        rms[i] = float(np.sqrt(np.mean((a @ sol - ti) ** 2)))
    return coulomb, viscous, rms
