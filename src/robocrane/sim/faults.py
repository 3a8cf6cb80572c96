"""Fault injection for tests: what breaks, and how it shows on the interfaces.

=================  ==============  ===============================================
kind               index           effect (and what the interfaces show)
=================  ==============  ===============================================
``encoder-stuck``  cable 0..5      the roller stops counting: the counter freezes
                                   (``read_counts`` constant while the cable
                                   moves; the board's loop is blind too). When
                                   cleared it counts on from the frozen value —
                                   the counts are lost, as with a slipped roller.
``encoder-jump``   cable 0..5      the counter jumps by ``counts`` (a glitch): the
                                   reading jumps at once; the board's loop then
                                   moves the winch to its target on the wrong count.
``encoder-drift``  cable 0..5      the counter runs away by ``counts`` per servo-board
                                   step (a roller spinning on a cable end, a noisy
                                   line): the measured length leaves the real one
                                   steadily, each step below the jump check; soon no
                                   pose has the six measured lengths and the
                                   estimate's forward kinematics fails.
``drive-fault``    drive 0..5      amplifier fault: motor torque off, brake
                                   applied, ``DriveFault.AMPLIFIER`` with code
                                   0x2310 latched in ``status()``; while the
                                   condition lasts ``reset_faults`` cannot clear it.
``cable-slack``    cable 0..5      the cable carries no tension (broken, off its
                                   sheave): the platform sags onto five cables,
                                   the load cell reads its offset.
``sensor-nan``     A/D channel     the channel reads NaN.
=================  ==============  ===============================================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, get_args

import numpy as np

from robocrane.devices.interfaces import N_ANALOG_CHANNELS, N_DRIVES
from robocrane.errors import RobocraneError
from robocrane.sim import kernel as k

if TYPE_CHECKING:
    from robocrane.sim.plant import SimulatedCrane

FaultKind = Literal["encoder-stuck", "encoder-jump", "encoder-drift", "drive-fault",
                    "cable-slack", "sensor-nan"]
FAULT_KINDS: tuple[FaultKind, ...] = get_args(FaultKind)


@dataclass(frozen=True)
class Fault:
    """An injected fault: its kind, what it hits (0-based) and, for a jump, by how much."""

    kind: FaultKind
    index: int
    counts: int = 0

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise RobocraneError(f"unknown fault kind {self.kind!r} (one of "
                                 f"{', '.join(FAULT_KINDS)})")
        limit = N_ANALOG_CHANNELS if self.kind == "sensor-nan" else N_DRIVES
        if not 0 <= self.index < limit:
            raise RobocraneError(f"{self.kind}: index must be 0..{limit - 1}, got {self.index}")
        if self.kind in ("encoder-jump", "encoder-drift") and self.counts == 0:
            raise RobocraneError(f"{self.kind} needs a non-zero counts")


def inject(plant: SimulatedCrane, fault: Fault) -> bool:
    """Apply ``fault`` to the plant's state; False for an instantaneous one (a jump)."""
    ist, i = plant.istate, fault.index
    if fault.kind == "encoder-stuck":
        ist[k.I_STUCK, i] = 1
    elif fault.kind == "encoder-jump":
        ist[k.I_OFFSET, i] += fault.counts
        ist[k.I_COUNT, i] += fault.counts
        return False
    elif fault.kind == "encoder-drift":
        ist[k.I_DRIFT, i] = fault.counts
    elif fault.kind == "drive-fault":
        ist[k.I_AMPCOND, i] = 1
    elif fault.kind == "cable-slack":
        ist[k.I_CUT, i] = 1
    else:
        plant.analog.set_nan(i, True)
    return True


def clear(plant: SimulatedCrane, kind: FaultKind, index: int) -> None:
    """End the condition of an injected fault (nothing if it is not in effect)."""
    ist, i = plant.istate, index
    if kind == "encoder-stuck" and ist[k.I_STUCK, i]:
        # the roller counts on from where it stuck: the counts in between are lost
        true = int(np.floor(plant.params[k.P_CPM, i] * plant.state[k.S_ENC, i] + 0.5))
        ist[k.I_OFFSET, i] = ist[k.I_COUNT, i] - true
        ist[k.I_STUCK, i] = 0
    elif kind == "encoder-drift":
        ist[k.I_DRIFT, i] = 0
    elif kind == "drive-fault":
        ist[k.I_AMPCOND, i] = 0
    elif kind == "cable-slack":
        ist[k.I_CUT, i] = 0
    elif kind == "sensor-nan":
        plant.analog.set_nan(i, False)
