"""Operator input → the desired platform twist in base coordinates.

The operator's normalised 6-vector ``a ∈ [−1, 1]⁶`` (three translations, then
three rotations, in the selected command frame) is scaled by the rate
parameter cp ∈ [0, 1] (the seed's throttle) and by the model's platform speed
limits, then expressed as the twist ``ξ = (v, ω)`` of the platform origin in
{B} that realises the seed's composition rule for that frame over one cycle:

* ``base`` (``T⁺ = ΔT·T``): ``ω = ω_B``, ``v = u̇_B + ω × p`` — rotation about
  the base origin;
* ``platform`` (``T⁺ = T·ΔT``): ``ω = R·ω_P``, ``v = R·u̇_P``;
* ``tool`` (``T⁺ = T·X·ΔT·X⁻¹``): with the tool point ``q = p + R·x``,
  ``ω = R·R_X·ω_X``, ``v_q = R·R_X·u̇_X`` and ``v = v_q − ω × (R·x)``;
* ``base-aligned`` (base axes through the tool point): ``ω = ω_B``,
  ``v = u̇_B − ω × (R·x)``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

FRAME_BASE = 0
FRAME_PLATFORM = 1
FRAME_TOOL = 2
FRAME_BASE_ALIGNED = 3
FRAME_NAMES = ("base", "platform", "tool", "base-aligned")


@njit(cache=True)
def operator_twist(axes, rate, v_max, w_max, frame, pose, tool, out):  # pragma: no cover
    """Fill ``out (6,)`` with the base-frame twist for operator ``axes`` (module docstring).

    Args:
        axes: (6,) normalised input, each in [−1, 1] (clipped here).
        rate: throttle cp in [0, 1].
        v_max, w_max: full-scale linear [m/s] and angular [rad/s] speeds.
        frame: one of the ``FRAME_*`` codes.
        pose: (4, 4) current commanded pose T_BP.
        tool: (4, 4) tool frame X = T_PX (ignored for base/platform).
    """
    ud = np.empty(3)
    wd = np.empty(3)
    for i in range(3):
        a = min(1.0, max(-1.0, axes[i]))
        b = min(1.0, max(-1.0, axes[3 + i]))
        ud[i] = a * rate * v_max
        wd[i] = b * rate * w_max
    if frame == FRAME_BASE:
        px = pose[0, 3]
        py = pose[1, 3]
        pz = pose[2, 3]
        out[3] = wd[0]
        out[4] = wd[1]
        out[5] = wd[2]
        out[0] = ud[0] + wd[1] * pz - wd[2] * py
        out[1] = ud[1] + wd[2] * px - wd[0] * pz
        out[2] = ud[2] + wd[0] * py - wd[1] * px
        return
    if frame == FRAME_PLATFORM:
        for i in range(3):
            out[i] = pose[i, 0] * ud[0] + pose[i, 1] * ud[1] + pose[i, 2] * ud[2]
            out[3 + i] = pose[i, 0] * wd[0] + pose[i, 1] * wd[1] + pose[i, 2] * wd[2]
        return
    # tool point offset in base coordinates: R·x
    rxv = np.empty(3)
    for i in range(3):
        rxv[i] = pose[i, 0] * tool[0, 3] + pose[i, 1] * tool[1, 3] + pose[i, 2] * tool[2, 3]
    vq = np.empty(3)
    w = np.empty(3)
    if frame == FRAME_TOOL:
        # R_BX = R·R_X
        for i in range(3):
            acc_v = 0.0
            acc_w = 0.0
            for j in range(3):
                rbx = pose[i, 0] * tool[0, j] + pose[i, 1] * tool[1, j] + pose[i, 2] * tool[2, j]
                acc_v += rbx * ud[j]
                acc_w += rbx * wd[j]
            vq[i] = acc_v
            w[i] = acc_w
    else:
        for i in range(3):
            vq[i] = ud[i]
            w[i] = wd[i]
    out[3] = w[0]
    out[4] = w[1]
    out[5] = w[2]
    out[0] = vq[0] - (w[1] * rxv[2] - w[2] * rxv[1])
    out[1] = vq[1] - (w[2] * rxv[0] - w[0] * rxv[2])
    out[2] = vq[2] - (w[0] * rxv[1] - w[1] * rxv[0])
