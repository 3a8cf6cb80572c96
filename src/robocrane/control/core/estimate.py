"""Estimate: the platform pose by forward kinematics of the measured cable lengths,
warm-started from the last accepted estimate (DESIGN §4, step 2).

The damped Newton iteration is :func:`robocrane._kernels.fk_newton` (the library's,
behind :meth:`robocrane.crane.Crane.forward_kinematics`, which is its readable use);
this stage only keeps the warm start: the guess moves to the estimate when the
iteration converged or its residual is acceptable.
"""

from __future__ import annotations

from robocrane._jit import kernel
from robocrane._kernels import fk_newton

FK_INFO_STATUS = 0
"""``est.fk_info[0]``: fk_newton's status (0 converged)."""
FK_INFO_ITERATIONS = 1
"""``est.fk_info[1]``: its iterations."""
FK_INFO_RESIDUAL = 2
"""``est.fk_info[2]``: its final residual [m]."""


@kernel(error_model="python")
def estimate_into(model, settings, meas, est):  # pragma: no cover - compiled
    """Forward kinematics of ``meas.lengths`` from ``est.guess`` into ``est.pose``
    (``est.fk_info``: status, iterations, residual); returns whether it was accepted."""
    info = est.fk_info
    fk_newton(model.base_points, model.platform_points, meas.lengths, est.guess,
              settings.fk_tol_m, settings.fk_max_iterations, est.pose, info, est.fk_ws)
    if int(info[FK_INFO_STATUS]) == 0 or float(info[FK_INFO_RESIDUAL]) <= \
            settings.fk_max_residual_m:
        for i in range(4):
            for j in range(4):
                est.guess[i, j] = est.pose[i, j]
        return True
    return False


@kernel(error_model="python")
def estimate_stage(state):  # pragma: no cover - compiled
    """:func:`estimate_into` on the packed state."""
    s = state[0]
    return estimate_into(s.model, s.settings, s.meas, s.est)
