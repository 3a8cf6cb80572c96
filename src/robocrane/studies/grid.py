"""Regular grids of poses: three swept coordinates of ``(x, y, z, φx, φy, φz)``.

A :class:`PoseGrid` sweeps three of the six pose coordinates over cell centres
and holds the other three fixed. The translation workspace sweeps ``x, y, z``
at a fixed orientation; the orientation workspace sweeps ``φx, φy, φz`` at a
fixed position. Poses are produced for any flat index range, so a worker can
build its own chunk from the (small) grid description.

Cell-centred sampling: cell ``i`` of an axis ``[lo, hi]`` with ``n`` cells is
``lo + (i + ½)·(hi − lo)/n``, so the feasible volume estimate
``count·cell_volume`` is the midpoint rule and converges as the grid is refined.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

COORDINATES = ("x", "y", "z", "rx", "ry", "rz")
UNITS = {"x": "m", "y": "m", "z": "m", "rx": "rad", "ry": "rad", "rz": "rad"}
TRANSLATION = (0, 1, 2)
ORIENTATION = (3, 4, 5)


@dataclass(frozen=True)
class PoseGrid:
    """Three swept pose coordinates on cell centres, the other three fixed.

    Attributes:
        axes: indices (into ``x, y, z, φx, φy, φz``) of the swept coordinates, in order.
        lows, highs: the swept ranges [m or rad].
        cells: number of cells per swept axis.
        fixed: the full 6-vector; the swept entries are ignored.
    """

    axes: tuple[int, int, int]
    lows: tuple[float, float, float]
    highs: tuple[float, float, float]
    cells: tuple[int, int, int]
    fixed: tuple[float, float, float, float, float, float]

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.cells

    @property
    def size(self) -> int:
        return int(np.prod(self.cells))

    @property
    def steps(self) -> FloatArray:
        """Cell size per swept axis [m or rad]."""
        return (np.array(self.highs) - np.array(self.lows)) / np.array(self.cells)

    @property
    def cell_volume(self) -> float:
        """Volume of one cell [m³ or rad³]."""
        return float(np.prod(self.steps))

    @property
    def box_volume(self) -> float:
        """Volume of the swept box [m³ or rad³]."""
        return float(np.prod(np.array(self.highs) - np.array(self.lows)))

    def centres(self, axis: int) -> FloatArray:
        """Cell centres along swept axis ``axis`` (0, 1 or 2)."""
        n = self.cells[axis]
        return self.lows[axis] + (np.arange(n) + 0.5) * self.steps[axis]

    def names(self) -> tuple[str, str, str]:
        """The swept coordinates' names (``x``, ``rz``, ...)."""
        return tuple(COORDINATES[a] for a in self.axes)  # type: ignore[return-value]

    def poses(self, start: int = 0, stop: int | None = None,
              out: FloatArray | None = None) -> FloatArray:
        """The ``(stop − start, 6)`` xyzrpy poses of flat (C-order) cells ``[start, stop)``
        (written into ``out`` when given: C-contiguous, of that shape)."""
        stop = self.size if stop is None else stop
        q = np.empty((max(0, stop - start), 6)) if out is None else out
        _fill(np.array(self.fixed, dtype=np.float64), np.array(self.axes, dtype=np.int64),
              np.array(self.cells, dtype=np.int64),
              self.centres(0), self.centres(1), self.centres(2), int(start), q)
        return q

    def with_fixed(self, fixed: tuple[float, ...]) -> PoseGrid:
        """The same sweep about other fixed coordinates."""
        return PoseGrid(self.axes, self.lows, self.highs, self.cells, tuple(fixed))  # type: ignore[arg-type]


@njit(cache=True)
def _fill(fixed, axes, cells, c0, c1, c2, start, out):  # pragma: no cover - compiled
    """Poses of the flat cells ``start …`` into ``out``: the fixed coordinates, then the
    three swept ones from their cell centres ``c0, c1, c2`` (C order, last fastest)."""
    n1 = cells[1]
    n2 = cells[2]
    for k in range(out.shape[0]):
        f = start + k
        i2 = f % n2
        i1 = (f // n2) % n1
        i0 = f // (n1 * n2)
        for j in range(6):
            out[k, j] = fixed[j]
        out[k, axes[0]] = c0[i0]
        out[k, axes[1]] = c1[i1]
        out[k, axes[2]] = c2[i2]
