"""Controller settings: what the hardware profile and the operator may tune.

Built from a hardware profile (:func:`settings_from_profile`) or directly; validated
once in :meth:`ControllerSettings.validate`, before the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from robocrane.control.modes import DEFAULT_BUTTONS, describe_commands, valid_command
from robocrane.errors import RobocraneError

OutputMode = Literal["position", "velocity", "torque"]

FORCE_BANDWIDTH_RAD_S = 12.0
"""The force loop's crossover by default (the admittance gain times the sensor's
stiffness): a quarter of the 8 Hz servo's, for its phase margin [rad/s]."""


@dataclass(frozen=True)
class QPWeights:
    """Objective weights and limit gains.

    Attributes:
        tracking: per-axis weights on ``ξ − ξ_des`` (v in (m/s)⁻², ω in (rad/s)⁻²).
        smoothness: μ on ``‖ξ − ξ_prev‖²``.
        slack: ρ on the acceleration slacks.
        regularisation: ε on ``‖ξ‖²`` (keeps H positive definite when a weight is 0).
        damper_gain: γ ∈ (0, 1], the fraction of the distance to a limit that one
            cycle may close; None (the default): ``dt / T_stop`` with ``T_stop`` the
            platform's time to stop from full speed at its acceleration limits
            (:attr:`robocrane.crane.MotionLimits.stopping_time_s`), so that a limit
            approached at full speed slows the platform no harder than those limits
            allow (a faster damper stops it in a few cycles, and the jolt overshoots
            the limit on the real crane).
        direction_weight: w⊥ / w∥, the cost of leaving the commanded direction
            relative to slowing down along it.
    """

    tracking: tuple[float, float, float, float, float, float] = (1.0, 1.0, 1.0, 4.0, 4.0, 4.0)
    smoothness: float = 0.05
    slack: float = 1e4
    regularisation: float = 1e-6
    damper_gain: float | None = None
    direction_weight: float = 100.0


@dataclass(frozen=True)
class SupervisionSettings:
    """Thresholds of the sensor-against-model checks (:mod:`robocrane.control.core.
    supervise`); None: derived from the model, as each says.

    Attributes:
        slack_n: a load cell below this reads a slack cable (None: half of ``t_min``) [N].
        slack_expect_n: ...when the model expects at least this (None: twice ``t_min``
            plus ``slack_n``) [N].
        slack_s: for this long [s].
        stuck_counts: a cable's set-point moving this many encoder counts without its
            encoder counting once, while its load cell is ``stuck_tension_n`` off the
            model's tension (a drum that turned unseen), is a stuck or slipping roller
            [counts]. Winch friction holds a drum for a few counts while its set-point
            creeps, and the platform's own acceleration moves the load cells off the
            statics meanwhile: in 300 fault-free soak runs with the check off such
            stalls reached 12.5 counts (p99 11.2), and four of 2 000 runs latched a
            false alarm at 18.5 when the limit was 12, so the default is above that.
        stuck_counts_blind: the same without the tension evidence (a profile without
            load cells, or W singular at the estimate) [counts].
        stuck_tension_n: see ``stuck_counts`` (None: 2 % of ``t_max``) [N].
        divergence_m, divergence_s: a measured cable length this far off its set-point
            for this long [m, s].
        disagree_rel, disagree_abs_n, disagree_s: a load cell and the model's tension at
            the estimate apart by more than ``rel·t + abs`` for this long (None: 5 % of
            ``t_max``) [-, N, s].
        payload_tol_kg: the payload the load cells carry may differ from the one the
            controller was told by this much at servo-on, twice as much while moving
            (None: a tenth of the rated payload, at least 10 kg) [kg].
        payload_check_s: when after servo-on the payload is checked [s].
        payload_s: how long a payload beyond twice the tolerance while moving faults [s].
        saturation_s: a drive's torque at its limit this long faults [s].
        oscillation_n: a cable's tension swinging beyond this about its mean (None: 5 %
            of ``t_max``) for ``oscillation_half_cycles`` half-periods within about
            ``oscillation_window_s`` is a sustained oscillation [N, -, s].
    """

    slack_n: float | None = None
    slack_expect_n: float | None = None
    slack_s: float = 0.01
    stuck_counts: float = 20.0
    stuck_counts_blind: float = 48.0
    stuck_tension_n: float | None = None
    divergence_m: float = 0.015
    divergence_s: float = 0.02
    disagree_rel: float = 0.25
    disagree_abs_n: float | None = None
    disagree_s: float = 0.05
    payload_tol_kg: float | None = None
    payload_check_s: float = 0.03
    payload_s: float = 0.1
    saturation_s: float = 0.02
    oscillation_n: float | None = None
    oscillation_half_cycles: float = 10.0
    oscillation_window_s: float = 3.0

    def record_values(self, crane: Any, period_s: float) -> dict[str, float | int]:
        """The supervision settings record's fields (:data:`robocrane.control.core.
        state.SUPERVISION_SETTINGS`) for ``crane`` at control period ``period_s``."""
        t_min, t_max = crane.cables.t_min_n, crane.cables.t_max_n
        slack = 0.5 * t_min if self.slack_n is None else self.slack_n
        cycles = lambda s: max(1, round(s / period_s))  # noqa: E731
        rated = crane.payload.max_mass_kg
        return {
            "dt_s": period_s,
            "slack_n": slack,
            "slack_expect_n": (2.0 * t_min + slack if self.slack_expect_n is None
                               else self.slack_expect_n),
            "slack_cycles": cycles(self.slack_s),
            "stuck_counts": self.stuck_counts,
            "stuck_counts_blind": self.stuck_counts_blind,
            "stuck_tension_n": 0.02 * t_max if self.stuck_tension_n is None
            else self.stuck_tension_n,
            "divergence_m": self.divergence_m,
            "divergence_cycles": cycles(self.divergence_s),
            "disagree_rel": self.disagree_rel,
            "disagree_abs_n": 0.05 * t_max if self.disagree_abs_n is None
            else self.disagree_abs_n,
            "disagree_cycles": cycles(self.disagree_s),
            "payload_tol_kg": (max(0.1 * rated, 10.0) if self.payload_tol_kg is None
                               else self.payload_tol_kg),
            "payload_filter_s": 0.01,
            "payload_check_cycles": cycles(self.payload_check_s),
            "payload_cycles": cycles(self.payload_s),
            "saturation_cycles": cycles(self.saturation_s),
            "oscillation_n": 0.05 * t_max if self.oscillation_n is None
            else self.oscillation_n,
            "oscillation_half_cycles": self.oscillation_half_cycles,
            "oscillation_filter_s": 1.0,
            "oscillation_window_s": self.oscillation_window_s,
        }


@dataclass(frozen=True)
class ControllerSettings:
    """Everything the cycle needs besides the model and the devices.

    Attributes:
        period_s: control period dt [s] (DESIGN default 1 ms).
        output: how set-points reach the drives in rate/force/home modes:
            ``position`` (trapezoid-profile position, the seed's servo boards),
            ``velocity`` (velocity profiling) or ``torque`` (the D/A path with
            gravity-friction compensation and a joint-space PD on the set-points).
        operator_timeout_s: input older than this is treated as zero (stale).
        buttons: joystick button number → command name (the seed's map by default).
        rate: initial throttle cp in [0, 1]; ``rate_step`` its increment.
        qp: QP weights and the limit damper gain.
        force_setpoint_n: contact force the force mode regulates to [N] (the operator may
            change it: ``force-setpoint:N``).
        force_gain_m_s_per_n: admittance gain: platform-Z speed per newton of force error
            (None: ``FORCE_BANDWIDTH_RAD_S`` over the force sensor's stiffness, so the
            force loop's crossover stays well below the servo's whatever the sensor).
        force_integral_s: the admittance's integral time [s].
        force_approach_speed_m_s: the guarded approach's speed at rate 1 (it scales with
            the rate; at rate 0 the platform stands) [m/s].
        force_contact_n: the contact force that ends the approach (None: 5 % of the
            set-point, at least 2 N) [N].
        force_speed_m_s: cap on the admittance's speed away from the contact [m/s].
        stiffness_n_m, stiffness_nm_rad: Cartesian stiffness of the stiffness mode
            (translation, rotation; diagonal in the base frame).
        damping_ratio: of the stiffness mode's Cartesian damper.
        home_gain_1_s: proportional gain of the home move (speed per metre / radian).
        encoder_jump_m: a cable-length change larger than this in one cycle is an
            encoder fault [m].
        force_range_n: a contact-force reading outside ``(−range, range)`` is a
            sensor fault [N].
        tension_alarm_n: a load-cell tension above this halts motion that would raise
            it further (None: ``t_max`` less the model's tension margin; a reading above
            the rating ``t_max`` trips the supervision) [N].
        supervision: the sensor-against-model checks' thresholds.
        fk_max_residual_m: forward kinematics residual above this is a fault [m].
        clearance_every: each close body–obstacle pair's distance is recomputed
            about every this many cycles, the pairs spread over the cycles (in
            between they are predicted from their gradients).
        clearance_m: clearance the QP keeps from obstacles [m]; in force mode the
            force-sensor plate may touch (the clearance of the platform body
            itself is then ``force_clearance_m``).
        friction_coulomb_nm, friction_viscous_nm_s: per-winch friction used for
            compensation (the hardware profile's calibration; model values when None).
        max_halvings: step halvings the exact check tries before holding still.
        torque_integral_1_s: integral gain of the torque output's cable-space PD
            (0 = PD only; the friction experiment turns it on).
        torque_bandwidth_hz, torque_damping_ratio: the cable-space PD of the torque
            output (set-point tracking in torque control).
    """

    period_s: float = 0.001
    output: OutputMode = "position"
    operator_timeout_s: float = 0.25
    buttons: dict[int, str] = field(default_factory=lambda: dict(DEFAULT_BUTTONS))
    rate: float = 0.5
    rate_step: float = 0.1
    qp: QPWeights = field(default_factory=QPWeights)
    force_setpoint_n: float = 200.0
    force_gain_m_s_per_n: float | None = None
    force_integral_s: float = 0.3
    force_approach_speed_m_s: float = 0.02
    force_contact_n: float | None = None
    force_speed_m_s: float = 0.03
    stiffness_n_m: float = 2.0e4
    stiffness_nm_rad: float = 2.0e4
    damping_ratio: float = 0.7
    home_gain_1_s: float = 1.0
    encoder_jump_m: float = 0.05
    force_range_n: float = 1.0e5
    tension_alarm_n: float | None = None
    supervision: SupervisionSettings = field(default_factory=SupervisionSettings)
    fk_max_residual_m: float = 1e-6
    clearance_every: int = 10
    clearance_m: float = 0.05
    force_clearance_m: float = -0.05
    friction_coulomb_nm: tuple[float, ...] | None = None
    friction_viscous_nm_s: tuple[float, ...] | None = None
    max_halvings: int = 8
    torque_integral_1_s: float = 0.0
    torque_bandwidth_hz: float = 4.0
    torque_damping_ratio: float = 0.9

    def force_gain(self, crane: Any) -> float:
        """The admittance's gain [m/s per N] (the setting, or the default of its doc)."""
        if self.force_gain_m_s_per_n is not None:
            return self.force_gain_m_s_per_n
        fs = crane.force_sensor
        return FORCE_BANDWIDTH_RAD_S / fs.stiffness_n_m if fs is not None else 0.0

    def contact_force_n(self, setpoint_n: float) -> float:
        """The contact force that ends the force mode's guarded approach [N]."""
        if self.force_contact_n is not None:
            return self.force_contact_n
        return max(0.05 * setpoint_n, 2.0)

    def validate(self) -> None:
        """Raise :class:`RobocraneError` naming the first bad setting."""
        def bad(name: str, why: str) -> RobocraneError:
            return RobocraneError(f"controller setting {name}: {why}")

        for name in ("period_s", "operator_timeout_s",
                     "force_integral_s", "force_approach_speed_m_s",
                     "force_speed_m_s", "stiffness_n_m", "stiffness_nm_rad", "home_gain_1_s",
                     "encoder_jump_m", "force_range_n", "fk_max_residual_m", "rate_step",
                     "torque_bandwidth_hz", "torque_damping_ratio"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise bad(name, f"must be a positive number, got {v!r}")
        if self.force_gain_m_s_per_n is not None and not (
                isinstance(self.force_gain_m_s_per_n, int | float)
                and math.isfinite(self.force_gain_m_s_per_n) and self.force_gain_m_s_per_n > 0):
            raise bad("force_gain_m_s_per_n",
                      f"must be a positive number, got {self.force_gain_m_s_per_n!r}")
        if self.output not in ("position", "velocity", "torque"):
            raise bad("output", f"must be position, velocity or torque, got {self.output!r}")
        if not 0.0 <= self.rate <= 1.0:
            raise bad("rate", f"must be within [0, 1], got {self.rate}")
        if self.period_s > 0.1:
            raise bad("period_s", f"{self.period_s} s is too slow for rate control (<= 0.1 s)")
        for k, v in self.buttons.items():
            if not (isinstance(k, int) and 1 <= k <= 32) or not valid_command(v):
                raise bad("buttons", f"button {k!r} -> {v!r} is not a valid mapping "
                          f"(buttons 1..32, commands: {describe_commands()})")
        if self.qp.damper_gain is not None and not 0.0 < self.qp.damper_gain <= 1.0:
            raise bad("qp.damper_gain", f"must be in (0, 1], got {self.qp.damper_gain}")
        if min(self.qp.tracking) < 0 or self.qp.smoothness < 0 or self.qp.slack <= 0:
            raise bad("qp", "weights must not be negative (slack weight positive)")
        if self.clearance_every < 1 or self.max_halvings < 0:
            raise bad("clearance_every", "must be at least 1 (and max_halvings >= 0)")
        for name in ("friction_coulomb_nm", "friction_viscous_nm_s"):
            v = getattr(self, name)
            if v is not None and (len(v) != 6 or not np.all(np.isfinite(v)) or min(v) < 0):
                raise bad(name, "must be 6 finite, non-negative numbers")


def settings_from_profile(profile: Any, crane: Any = None) -> ControllerSettings:
    """Controller settings from a hardware profile (:class:`~robocrane.hwprofile.
    HardwareProfile`): the period, the operator timeout, the button map and the
    friction calibration; the rest at their defaults."""
    cal = profile.calibration
    return ControllerSettings(
        period_s=float(profile.period_s),
        operator_timeout_s=float(profile.timeouts.operator_timeout_s),
        buttons={int(k): str(v) for k, v in profile.buttons.items()},
        friction_coulomb_nm=None if cal is None else tuple(float(x) for x in cal.coulomb_nm),
        friction_viscous_nm_s=None if cal is None else tuple(float(x) for x in cal.viscous_nm_s),
    )
