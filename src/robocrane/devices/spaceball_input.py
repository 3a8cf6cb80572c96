"""Spaceball operator-input mapping: configuration, counts → axes, throttle.

The part of the Spaceball driver that does not touch the serial line, so that
other code (hardware profiles, the Stewart joystick, tests) can use it without
pyserial: :class:`SpaceballConfig` (dead zone, full scale, device→crane axis
map, timeout, throttle settings), :class:`SpaceballMapper` (raw counts →
normalised crane-frame 6-vector) and :class:`RateThrottle` (the seed's cp on
buttons 1/2/3). :mod:`robocrane.devices.spaceball` re-exports every name.

Axes: raw counts → divided by ``full_scale_counts`` → dead zone with rescaling
(per device axis) → device→crane 6×6 map (permutation + signs, or a matrix) →
per-axis scale → saturated to [-1, 1]. Order (vx, vy, vz, wx, wy, wz).

Axis map (the default): the ball's frame is +X right, +Y up, +Z toward the
user; the crane's base frame has Z down, so crane (x, y, z) = device
(x, z, −y), the same for rotations. A push to the right (+Tx) is +X of the
crane's base frame; pushing the ball down (−Ty) lowers the platform (+Z).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from robocrane.errors import ConfigError

__all__ = [
    "MODELS",
    "ZERO_AXES",
    "RateThrottle",
    "SpaceballConfig",
    "SpaceballMapper",
]

MODELS: Final = ("2003", "3003", "4000FLX")
"""Spaceball models (protocol families) a :class:`SpaceballConfig` may name."""


def _vec6(name: str, value: float | Sequence[float]) -> tuple[float, ...]:
    vals = (float(value),) * 6 if isinstance(value, int | float) else tuple(map(float, value))
    if len(vals) != 6 or not all(math.isfinite(v) for v in vals):
        raise ConfigError("<SpaceballConfig>", name, f"need 6 finite numbers, got {value!r}")
    return vals


@dataclass(frozen=True)
class SpaceballConfig:
    """How ball counts become an operator input, and the link timeout.

    Attributes:
        dead_zone: per device axis, fraction of full scale [0, 1) below which the
            axis reads zero; beyond it the axis is rescaled so it still reaches 1.
        full_scale_counts: counts that read as 1.0 per device axis (Tx..Rz);
            defaults are the kernel's practical ranges ±8000 / ±1600.
        permutation: crane axis i takes device axis ``permutation[i]``.
        signs: ±1 per crane axis, applied after the permutation.
        matrix: optional 6×6 device→crane map replacing permutation and signs.
        scales: per crane axis gain (≥ 0) applied before saturation.
        timeout_s: no byte within this [s] means stale input (zero, no buttons).
        rate_step: throttle step per button 2/3 press [rate units].
        rate_max: throttle upper bound [rate units]; the lower bound is 0.
        rate_initial: throttle value at start.
        model: ``"2003"``, ``"3003"``, ``"4000FLX"`` to skip detection, or None.

    The default map is a proper rotation from the device frame (+X right, +Y up,
    +Z toward the user) to a crane frame with Z down: crane (x, y, z) = device
    (x, z, −y), the same for rotations — pushing the ball down lowers the platform.
    """

    dead_zone: float | tuple[float, ...] = 0.05
    full_scale_counts: tuple[float, ...] = (8000.0, 8000.0, 8000.0, 1600.0, 1600.0, 1600.0)
    permutation: tuple[int, ...] = (0, 2, 1, 3, 5, 4)
    signs: tuple[float, ...] = (1.0, 1.0, -1.0, 1.0, 1.0, -1.0)
    matrix: tuple[tuple[float, ...], ...] | None = None
    scales: tuple[float, ...] = (1.0,) * 6
    timeout_s: float = 0.5
    rate_step: float = 0.1
    rate_max: float = 1.0
    rate_initial: float = 0.0
    model: str | None = None

    def __post_init__(self) -> None:
        where = "<SpaceballConfig>"
        dz = _vec6("dead_zone", self.dead_zone)
        if not all(0.0 <= v < 1.0 for v in dz):
            raise ConfigError(where, "dead_zone", f"must be in [0, 1), got {self.dead_zone!r}")
        if not all(v > 0 for v in _vec6("full_scale_counts", self.full_scale_counts)):
            raise ConfigError(where, "full_scale_counts", "every entry must be > 0")
        if not all(v >= 0 for v in _vec6("scales", self.scales)):
            raise ConfigError(where, "scales", "every entry must be >= 0 (use signs to flip)")
        if sorted(self.permutation) != list(range(6)):
            raise ConfigError(where, "permutation", f"must permute 0..5, got {self.permutation!r}")
        if any(s not in (1.0, -1.0) for s in _vec6("signs", self.signs)):
            raise ConfigError(where, "signs", f"each sign must be +1 or -1, got {self.signs!r}")
        if self.matrix is not None:
            m = np.asarray(self.matrix, dtype=float)
            if m.shape != (6, 6) or not np.isfinite(m).all():
                raise ConfigError(where, "matrix", "must be 6x6 and finite")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ConfigError(where, "timeout_s", f"must be > 0 s, got {self.timeout_s!r}")
        if not (math.isfinite(self.rate_step) and self.rate_step > 0):
            raise ConfigError(where, "rate_step", f"must be > 0, got {self.rate_step!r}")
        if not (math.isfinite(self.rate_max) and self.rate_max >= 0):
            raise ConfigError(where, "rate_max", f"must be >= 0, got {self.rate_max!r}")
        if not 0 <= self.rate_initial <= self.rate_max:
            raise ConfigError(where, "rate_initial", "must lie in [0, rate_max]")
        if self.model is not None and self.model not in MODELS:
            raise ConfigError(where, "model", f"must be one of {MODELS} or None")

    def device_to_crane(self) -> np.ndarray:
        """The 6×6 map from device axes to crane axes (signs included, scales not)."""
        if self.matrix is not None:
            return np.array(self.matrix, dtype=float)
        m = np.zeros((6, 6))
        for i, (j, s) in enumerate(zip(self.permutation, self.signs, strict=True)):
            m[i, j] = s
        return m


ZERO_AXES: Final = np.zeros(6)
ZERO_AXES.flags.writeable = False


class SpaceballMapper:
    """Counts → normalised crane-frame 6-vector; built once, then allocation-light."""

    def __init__(self, config: SpaceballConfig) -> None:
        self._inv_fs = 1.0 / np.array(_vec6("full_scale_counts", config.full_scale_counts))
        self._dz = np.array(_vec6("dead_zone", config.dead_zone))
        self._gain = 1.0 / (1.0 - self._dz)
        self._m = config.device_to_crane() * np.array(config.scales)[:, None]
        self._u = np.zeros(6)
        self._a = np.zeros(6)

    def map(self, counts: Sequence[int] | np.ndarray) -> np.ndarray:
        """Map (Tx, Ty, Tz, Rx, Ry, Rz) counts to a new read-only (6,) array in [-1, 1]."""
        u, a = self._u, self._a
        np.multiply(counts, self._inv_fs, out=u)
        np.abs(u, out=a)
        a -= self._dz
        np.maximum(a, 0.0, out=a)
        a *= self._gain
        np.copysign(a, u, out=a)
        out = self._m @ a
        np.clip(out, -1.0, 1.0, out=out)
        out.flags.writeable = False
        return out


class RateThrottle:
    """The seed's cp: button 1 → 0, 2 → −step, 3 → +step, on press edges, in [0, max]."""

    def __init__(self, step: float, rate_max: float, initial: float = 0.0) -> None:
        self.step = float(step)
        self.rate_max = float(rate_max)
        self.rate = min(max(float(initial), 0.0), self.rate_max)
        self._prev: frozenset[int] = frozenset()

    def rebase(self, pressed: frozenset[int]) -> None:
        """Take ``pressed`` as the current state without acting on it."""
        self._prev = pressed

    def update(self, pressed: frozenset[int]) -> float:
        """Act on the buttons newly pressed since the last call; return the rate."""
        edges = pressed - self._prev
        self._prev = pressed
        if 2 in edges:
            self.rate = round(max(self.rate - self.step, 0.0), 12)
        if 3 in edges:
            self.rate = round(min(self.rate + self.step, self.rate_max), 12)
        if 1 in edges:  # zero wins over a simultaneous 2/3
            self.rate = 0.0
        return self.rate
