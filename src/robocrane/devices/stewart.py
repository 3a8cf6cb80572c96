"""The Stewart-mechanism joystick (the seed's Fig. 3) as an operator input device.

Six spring-loaded linear potentiometers join a small base triangle to the
handle's triangle. :class:`StewartJoystickInput` reads them through the A/D
(:class:`~robocrane.devices.interfaces.AnalogInputs`) every cycle:

1. the six channel voltages [V] (the hardware profile's
   ``analog.joystick_channels``, legs 1..6);
2. plausibility per leg: a NaN (failed channel) or a voltage within
   ``rail_margin_v`` of a supply rail (a dead potentiometer or a broken wiper
   sits at a rail) rejects the reading;
3. a first-order low-pass on the voltages (cut-off ``filter_hz``,
   ``α = 1 − exp(−2π·f_c·Δt)`` with the time since the last reading);
4. calibrated leg lengths ``L = leg_min + (V − offset_v)/volts_per_m`` per leg
   (:class:`LegCalibration`, from :func:`calibrate` with two or more known
   poses, e.g. the neutral pose and a known displacement); a length outside
   the stroke ``[leg_min_m, leg_max_m]`` rejects the reading;
5. forward kinematics with the joystick model
   (:meth:`~robocrane.kinematics.SixLegMechanism.forward_kinematics_into`,
   warm-started from the last pose); lengths no pose can have (no
   convergence, residual above ``fk_tolerance_m``) reject the reading;
6. the displacement from the neutral pose, in the joystick's base frame:
   translation ``p − p₀`` [m] and rotation vector ``log(R·R₀ᵀ)`` [rad];
7. normalised: divided by the model's ``full_scale_m`` / ``full_scale_rad``,
   a dead zone with rescaling per axis (``(|u| − dz)/(1 − dz)``), the
   joystick→crane axis map (``permutation``, ``signs``; identity by default:
   the model's frames are the crane's, Z down), saturated to [-1, 1].

A rejected reading is *stale* (zero axes) and :attr:`StewartJoystickInput.reason`
says why (``"leg 3: potentiometer at a rail (2.4e-05 V): dead or
disconnected"``); the filter and the warm start keep their last good state so
the next good reading continues smoothly. The joystick has no buttons (use the
front panel); ``buttons`` is always empty.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Final

import numpy as np
from numpy.typing import ArrayLike

from robocrane.crane import StewartJoystick
from robocrane.devices.interfaces import N_AXES, AnalogInputs, FloatArray, OperatorInput
from robocrane.errors import ConfigError, RobocraneError
from robocrane.poses import log_so3

__all__ = [
    "CALIBRATION_FORMAT",
    "MIN_CALIBRATION_TRAVEL_M",
    "LegCalibration",
    "StewartInputConfig",
    "StewartJoystickInput",
    "calibrate",
    "calibrate_neutral_and_displacement",
    "load_leg_calibration",
    "save_leg_calibration",
]

CALIBRATION_FORMAT: Final = "robocrane-stewart-calibration/1"
"""The ``format`` field of a Stewart joystick calibration file."""

N_LEGS: Final = 6
MIN_CALIBRATION_TRAVEL_M: Final = 0.002
"""Each leg must change by at least this between calibration poses [m]."""
FK_MAX_ITERATIONS: Final = 20
"""Newton iterations per reading (warm-started, it converges in 2–4)."""
MAX_FILTER_DT_S: Final = 0.1
"""Longest gap the low-pass integrates over; a longer one restarts the filter [s]."""


def _vec6(name: str, value: ArrayLike, *, positive: bool = False) -> FloatArray:
    a = np.array(np.broadcast_to(np.asarray(value, dtype=np.float64), (N_LEGS,)))
    if not np.all(np.isfinite(a)) or (positive and not np.all(a > 0)):
        raise ConfigError("<LegCalibration>", name,
                          f"need 6 finite{' positive' if positive else ''} numbers, got {value!r}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class LegCalibration:
    """Per-leg potentiometer calibration ``V = offset_v + volts_per_m·(L − leg_min_m)``.

    Attributes:
        offset_v: reading at the fully retracted length, per leg [V].
        volts_per_m: gain per leg [V/m] (> 0).
        leg_min_m: the retracted length the offsets refer to [m].
    """

    offset_v: FloatArray
    volts_per_m: FloatArray
    leg_min_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "offset_v", _vec6("offset_v", self.offset_v))
        object.__setattr__(self, "volts_per_m", _vec6("volts_per_m", self.volts_per_m,
                                                      positive=True))

    @classmethod
    def nominal(cls, joystick: StewartJoystick) -> LegCalibration:
        """The model's nominal calibration (every leg alike)."""
        return cls(np.full(N_LEGS, joystick.offset_v), np.full(N_LEGS, joystick.volts_per_m),
                   joystick.leg_min_m)

    def lengths(self, volts: ArrayLike) -> FloatArray:
        """Leg lengths [m] for six voltages [V]."""
        return self.leg_min_m + (np.asarray(volts, dtype=np.float64) - self.offset_v) / (
            self.volts_per_m)

    def volts(self, lengths: ArrayLike) -> FloatArray:
        """The six voltages [V] the legs read at ``lengths`` [m]."""
        return self.offset_v + self.volts_per_m * (np.asarray(lengths, np.float64)
                                                   - self.leg_min_m)


def _mean_volts(samples: ArrayLike, what: str) -> FloatArray:
    a = np.asarray(samples, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != N_LEGS or a.shape[0] == 0:
        raise RobocraneError(f"{what}: need (6,) or (N, 6) voltages, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise RobocraneError(f"{what}: a reading is not finite (a failed channel?)")
    out: FloatArray = a.mean(axis=0)
    return out


def calibrate(joystick: StewartJoystick, readings: Sequence[ArrayLike],
              poses: Sequence[ArrayLike]) -> LegCalibration:
    """Offset and gain per leg from readings at two or more known handle poses.

    Each leg's voltage is fitted to its length (from the model's inverse
    kinematics at the pose) by least squares; with two poses the fit is exact.

    Args:
        joystick: the joystick model.
        readings: per pose the six voltages [V], ``(6,)`` or ``(N, 6)`` samples (averaged).
        poses: the handle poses ``T`` (4×4) at which they were taken.

    Raises:
        RobocraneError: fewer than two poses, a leg that moves less than
            :data:`MIN_CALIBRATION_TRAVEL_M`, or a non-increasing voltage.
    """
    if len(readings) != len(poses) or len(poses) < 2:
        raise RobocraneError("calibration needs readings at two or more known poses")
    volts = np.array([_mean_volts(r, f"calibration reading {k}") for k, r in enumerate(readings)])
    lengths = np.array([joystick.cable_lengths(np.asarray(p, dtype=np.float64)) for p in poses])
    travel = lengths.max(axis=0) - lengths.min(axis=0)
    offset = np.zeros(N_LEGS)
    gain = np.zeros(N_LEGS)
    for i in range(N_LEGS):
        if travel[i] < MIN_CALIBRATION_TRAVEL_M:
            raise RobocraneError(
                f"calibration: leg {i + 1} moves only {travel[i] * 1e3:.2f} mm between the "
                f"poses; use poses that change every leg by >= "
                f"{MIN_CALIBRATION_TRAVEL_M * 1e3:g} mm (e.g. a push along Z)")
        x = lengths[:, i] - joystick.leg_min_m
        k, c = np.polyfit(x, volts[:, i], 1)
        if not k > 0:
            raise RobocraneError(f"calibration: leg {i + 1} voltage does not rise with its "
                                 f"length (gain {k:.3g} V/m); check its wiring")
        gain[i], offset[i] = k, c
    return LegCalibration(offset, gain, joystick.leg_min_m)


def calibrate_neutral_and_displacement(
    joystick: StewartJoystick, neutral: ArrayLike, displaced: ArrayLike,
    displacement: ArrayLike,
) -> LegCalibration:
    """:func:`calibrate` from the neutral pose and one known displacement of it.

    Args:
        joystick: the joystick model.
        neutral: voltages with the handle released (the neutral pose, ``home``) [V].
        displaced: voltages with the handle held at the displacement [V].
        displacement: ``(x, y, z, rx, ry, rz)`` of the held pose from neutral, in
            the joystick's base frame [m, rad]; a push along Z moves every leg.
    """
    from robocrane.poses import pose_from_xyzrpy

    d = np.asarray(displacement, dtype=np.float64)
    if d.shape != (6,) or not np.all(np.isfinite(d)):
        raise RobocraneError(f"displacement must be 6 finite numbers, got {displacement!r}")
    delta = pose_from_xyzrpy(*d)
    held = np.array(joystick.home)
    held[:3, :3] = delta[:3, :3] @ joystick.home[:3, :3]
    held[:3, 3] = joystick.home[:3, 3] + delta[:3, 3]
    return calibrate(joystick, [neutral, displaced], [joystick.home, held])


def _axes6(name: str, value: Sequence[float]) -> tuple[float, ...]:
    vals = tuple(float(v) for v in value)
    if len(vals) != N_AXES or not all(math.isfinite(v) for v in vals):
        raise ConfigError("<StewartInputConfig>", name, f"need 6 finite numbers, got {value!r}")
    return vals


@dataclass(frozen=True)
class StewartInputConfig:
    """How leg voltages become an operator input.

    Attributes:
        dead_zone: fraction of full scale [0, 1) per axis (or one for all)
            below which an axis reads zero; beyond it the axis is rescaled.
        filter_hz: low-pass cut-off on the voltages [Hz] (``inf``: no filter).
        rail_low_v, rail_high_v: the potentiometers' supply rails [V]; None:
            the model's stroke ends (``offset_v`` and ``offset_v + volts_per_m·stroke``).
        rail_margin_v: a voltage this close to a rail (or beyond) is a dead
            potentiometer [V].
        fk_tolerance_m: forward kinematics must match every leg to this [m].
        permutation: crane axis ``i`` takes joystick axis ``permutation[i]``.
        signs: ±1 per crane axis, after the permutation.
    """

    dead_zone: float | tuple[float, ...] = 0.05
    filter_hz: float = 10.0
    rail_low_v: float | None = None
    rail_high_v: float | None = None
    rail_margin_v: float = 0.02
    fk_tolerance_m: float = 1e-6
    permutation: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    signs: tuple[float, ...] = (1.0,) * 6

    def __post_init__(self) -> None:
        where = "<StewartInputConfig>"
        dz = (self.dead_zone,) * 6 if isinstance(self.dead_zone, int | float) else self.dead_zone
        if not all(0.0 <= v < 1.0 for v in _axes6("dead_zone", dz)):
            raise ConfigError(where, "dead_zone", f"must be in [0, 1), got {self.dead_zone!r}")
        if not self.filter_hz > 0:
            raise ConfigError(where, "filter_hz", f"must be > 0 Hz, got {self.filter_hz!r}")
        if not (math.isfinite(self.rail_margin_v) and self.rail_margin_v >= 0):
            raise ConfigError(where, "rail_margin_v", "must be >= 0 V")
        if not (math.isfinite(self.fk_tolerance_m) and self.fk_tolerance_m > 0):
            raise ConfigError(where, "fk_tolerance_m", "must be > 0 m")
        if sorted(self.permutation) != list(range(6)):
            raise ConfigError(where, "permutation", f"must permute 0..5, got {self.permutation!r}")
        if any(s not in (1.0, -1.0) for s in _axes6("signs", self.signs)):
            raise ConfigError(where, "signs", f"each sign must be +1 or -1, got {self.signs!r}")


@dataclass
class _Work:
    """Preallocated per-reading arrays."""

    adc: FloatArray
    volts: FloatArray = field(default_factory=lambda: np.zeros(N_LEGS))
    filtered: FloatArray = field(default_factory=lambda: np.zeros(N_LEGS))
    lengths: FloatArray = field(default_factory=lambda: np.zeros(N_LEGS))
    guess: FloatArray = field(default_factory=lambda: np.eye(4))
    pose: FloatArray = field(default_factory=lambda: np.eye(4))
    disp: FloatArray = field(default_factory=lambda: np.zeros(N_AXES))


class StewartJoystickInput:
    """The Stewart joystick read through the A/D (see the module docstring).

    Args:
        joystick: the joystick model (:func:`robocrane.load_joystick`).
        analog: the A/D converter.
        channels: A/D channels of legs 1..6.
        calibration: per-leg calibration (default: the model's nominal one).
        config: filter, dead zone, plausibility limits and axis map.
        clock: time source [s] (the controller's clock ``now``); readings are
            stamped with it.

    Attributes:
        reason: why the last reading was rejected ("" when it was good).
        pose: the last good handle pose ``T`` (4×4, joystick base frame).
        neutral: the neutral pose the displacement is measured from.
        displacement: last good ``(x, y, z, rx, ry, rz)`` from neutral [m, rad].
        rejected: number of rejected readings so far.
    """

    def __init__(self, joystick: StewartJoystick, analog: AnalogInputs, channels: Sequence[int],
                 *, calibration: LegCalibration | None = None,
                 config: StewartInputConfig | None = None,
                 clock: Callable[[], float] | None = None) -> None:
        ch = tuple(int(c) for c in channels)
        if len(ch) != N_LEGS or len(set(ch)) != N_LEGS or not all(
                0 <= c < analog.n_channels for c in ch):
            raise RobocraneError(f"the Stewart joystick needs 6 distinct A/D channels 0.."
                                 f"{analog.n_channels - 1}, got {list(channels)}")
        if clock is None:
            import time

            clock = time.monotonic
        self.joystick = joystick
        self.analog = analog
        self.channels = np.array(ch, dtype=np.int64)
        self.calibration = calibration or LegCalibration.nominal(joystick)
        self.config = cfg = config or StewartInputConfig()
        self._clock = clock
        stroke_v = joystick.volts_per_m * (joystick.leg_max_m - joystick.leg_min_m)
        self.rail_low_v = joystick.offset_v if cfg.rail_low_v is None else cfg.rail_low_v
        self.rail_high_v = (joystick.offset_v + stroke_v if cfg.rail_high_v is None
                            else cfg.rail_high_v)
        if not self.rail_low_v < self.rail_high_v:
            raise ConfigError("<StewartInputConfig>", "rail_high_v", "must be above rail_low_v")
        dz = (cfg.dead_zone,) * 6 if isinstance(cfg.dead_zone, int | float) else cfg.dead_zone
        self._dz = np.array(dz, dtype=np.float64)
        self._gain = 1.0 / (1.0 - self._dz)
        self._scale = np.array([1.0 / joystick.full_scale_m] * 3
                               + [1.0 / joystick.full_scale_rad] * 3)
        m = np.zeros((N_AXES, N_AXES))
        for i, (j, s) in enumerate(zip(cfg.permutation, cfg.signs, strict=True)):
            m[i, j] = s
        self._map = m
        self._w = _Work(adc=np.zeros(analog.n_channels))
        self._w.guess[:] = joystick.home
        self._w.pose[:] = joystick.home
        self.neutral: FloatArray = np.array(joystick.home)
        self.pose: FloatArray = np.array(joystick.home)
        self.displacement: FloatArray = np.zeros(N_AXES)
        self.reason = "no reading yet"
        self.rejected = 0
        self._t_filter: float | None = None
        self._t_good = -math.inf
        self._axes = np.zeros(N_AXES)

    # ---------------------------------------------------------------- public
    def read(self) -> OperatorInput:
        """Sample the A/D and return the operator input (stale when rejected)."""
        now = float(self._clock())
        w = self._w
        self.analog.read(w.adc)
        np.take(w.adc, self.channels, out=w.volts)
        why = self._check_volts(w.volts)
        if why:
            return self._reject(why)
        self._filter(w.volts, now)
        cal = self.calibration
        np.subtract(w.filtered, cal.offset_v, out=w.lengths)
        w.lengths /= cal.volts_per_m
        w.lengths += cal.leg_min_m
        j = self.joystick
        for i in range(N_LEGS):
            length = float(w.lengths[i])
            if not j.leg_min_m <= length <= j.leg_max_m:
                return self._reject(f"leg {i + 1}: length {length * 1e3:.1f} mm outside the "
                                    f"stroke [{j.leg_min_m * 1e3:g}, {j.leg_max_m * 1e3:g}] mm")
        status, _iters, resid = j.forward_kinematics_into(
            w.lengths, w.guess, w.pose, self.config.fk_tolerance_m * 1e-3, FK_MAX_ITERATIONS)
        if not (resid <= self.config.fk_tolerance_m and np.isfinite(w.pose).all()):
            return self._reject(f"leg lengths fit no pose of the handle (forward kinematics "
                                f"residual {resid:.2e} m, status {status}): a potentiometer "
                                "reads wrong")
        w.guess[:] = w.pose
        self.pose[:] = w.pose
        self._displacement(w.pose, w.disp)
        self.displacement[:] = w.disp
        self._normalise(w.disp, self._axes)
        self.reason = ""
        self._t_good = now
        return OperatorInput(now, self._axes, frozenset(), False)

    def set_neutral(self, pose: ArrayLike | None = None) -> None:
        """Take ``pose`` (default: the last good reading's pose) as the neutral pose."""
        self.neutral[:] = self.pose if pose is None else np.asarray(pose, dtype=np.float64)

    def reset_filter(self) -> None:
        """Forget the filter state (the next reading starts it afresh)."""
        self._t_filter = None

    # ---------------------------------------------------------------- steps
    def _check_volts(self, volts: FloatArray) -> str:
        lo = self.rail_low_v + self.config.rail_margin_v
        hi = self.rail_high_v - self.config.rail_margin_v
        for i in range(N_LEGS):
            v = float(volts[i])
            if not math.isfinite(v):
                return (f"leg {i + 1}: A/D channel {int(self.channels[i])} reads NaN "
                        "(failed channel)")
            if v <= lo or v >= hi:
                return (f"leg {i + 1}: potentiometer at a rail ({v:.3g} V on channel "
                        f"{int(self.channels[i])}): dead or disconnected")
        return ""

    def _filter(self, volts: FloatArray, now: float) -> None:
        w = self._w
        last = self._t_filter
        self._t_filter = now
        fc = self.config.filter_hz
        if last is None or not math.isfinite(fc) or not 0.0 <= now - last <= MAX_FILTER_DT_S:
            w.filtered[:] = volts
            return
        alpha = 1.0 - math.exp(-2.0 * math.pi * fc * (now - last))
        w.filtered += alpha * (volts - w.filtered)

    def _displacement(self, pose: FloatArray, out: FloatArray) -> None:
        n = self.neutral
        out[:3] = pose[:3, 3] - n[:3, 3]
        out[3:] = log_so3(pose[:3, :3] @ n[:3, :3].T)

    def _normalise(self, disp: FloatArray, out: FloatArray) -> None:
        u = disp * self._scale
        a = np.abs(u)
        a -= self._dz
        np.maximum(a, 0.0, out=a)
        a *= self._gain
        np.copysign(a, u, out=a)
        np.dot(self._map, a, out=out)
        np.clip(out, -1.0, 1.0, out=out)

    def _reject(self, why: str) -> OperatorInput:
        self.reason = why
        self.rejected += 1
        t = self._t_good if math.isfinite(self._t_good) else float(self._clock())
        return OperatorInput(t, np.zeros(N_AXES), frozenset(), True)


def save_leg_calibration(path: str, cal: LegCalibration, note: str = "") -> None:
    """Write ``cal`` to ``path`` (JSON, atomically: temp file + rename); the file the
    profile's ``[operator] calibration`` names."""
    import json
    import time

    from robocrane.devices.reference import write_atomic

    data = {"format": CALIBRATION_FORMAT, "offset_v": [float(x) for x in cal.offset_v],
            "volts_per_m": [float(x) for x in cal.volts_per_m], "leg_min_m": cal.leg_min_m,
            "made_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "note": note}
    write_atomic(path, json.dumps(data, indent=1) + "\n")


def load_leg_calibration(path: str) -> LegCalibration:
    """Read a calibration written by :func:`save_leg_calibration`.

    Raises:
        ConfigError: missing, not JSON, another format or a bad field (names file and field).
    """
    import json
    from pathlib import Path

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(path, "", "no such calibration file (make one with `robocrane "
                          "devices calibrate-stewart`)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(path, "", f"not a readable calibration file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != CALIBRATION_FORMAT:
        raise ConfigError(path, "format", f"expected {CALIBRATION_FORMAT!r}")
    try:
        return LegCalibration(np.asarray(data.get("offset_v"), dtype=np.float64),
                              np.asarray(data.get("volts_per_m"), dtype=np.float64),
                              float(data["leg_min_m"]))
    except ConfigError as exc:
        raise ConfigError(path, exc.field, exc.problem) from None
    except (TypeError, ValueError, KeyError) as exc:
        raise ConfigError(path, "offset_v", f"need 6 numbers ({exc})") from None
