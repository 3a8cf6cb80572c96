"""Output: cable-length set-points → the drives' raw counter values (DESIGN §4, step 6).

The set-points are the cable lengths of the verified commanded pose (``cmd.lengths``,
:mod:`robocrane.control.core.check`). Position output sends these counts to the
drives' trapezoid-profile position mode; velocity output scales the commanded cable
speeds by ``counts_per_m`` (in the controller); the torque path is
:mod:`robocrane.control.torque`.
"""

from __future__ import annotations

import numpy as np

from robocrane._jit import kernel


@kernel(error_model="python")
def setpoint_counts(lengths, home_lengths, cpm, bits, out):  # pragma: no cover - compiled
    """Cable-length set-points → raw counter values (rounded, wrapped to ``bits``)."""
    mask = (1 << bits) - 1 if bits < 64 else -1
    for i in range(6):
        c = np.int64(round((lengths[i] - home_lengths[i]) * cpm[i]))
        out[i] = c & mask if bits < 64 else c


@kernel(error_model="python")
def output_stage(state):  # pragma: no cover - compiled
    """The set-points (the commanded pose's cable lengths) → raw counts into
    ``out.counts``."""
    s = state[0]
    setpoint_counts(s.cmd.lengths, s.model.home_lengths, s.model.counts_per_m,
                    s.model.counter_bits, s.out.counts)
