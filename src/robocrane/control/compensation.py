"""Gravity-friction compensation (the seed's Tcomp) and the friction fit.

Motor torque per winch (positive hauls cable in; DESIGN §3 and
:mod:`robocrane.devices.interfaces`)::

    τ_i = (r_i / N_i)·t_i + τ_c,i·σ(ω_i) + b_i·ω_i + J_i·ω̇_i,    ω_i = −N_i·L̇_i / r_i

with t_i the tension the cable must carry, ω_i the haul-in motor speed and
``σ`` a smoothed sign (``tanh(ω/ω_ε)``) so that the Coulomb term does not
chatter at rest. The friction experiment measures τ at several constant
speeds, subtracts the gravity part ``(r/N)·t`` and fits ``τ_c`` and ``b`` per
winch by least squares (:func:`fit_friction`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from robocrane.errors import RobocraneError

FloatArray = NDArray[np.float64]

OMEGA_EPS_RAD_S = 0.5
"""Speed below which the Coulomb term is smoothed (motor shaft) [rad/s]."""


@njit(cache=True)
def compensation_torques(tensions, lspeed, laccel, radius, ratio, inertia, coulomb, viscous,
                         omega_eps, limit, out):  # pragma: no cover - compiled
    """Fill ``out (6,)`` with Tcomp for cable tensions, speeds and accelerations, saturated."""
    for i in range(6):
        k = ratio[i] / radius[i]
        w = -k * lspeed[i]
        wd = -k * laccel[i]
        tau = tensions[i] / k + coulomb[i] * math.tanh(w / omega_eps) + viscous[i] * w
        tau += inertia[i] * wd
        if tau > limit[i]:
            tau = limit[i]
        elif tau < -limit[i]:
            tau = -limit[i]
        out[i] = tau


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
