"""A dependency-free progress bar on stderr (shown only on a terminal)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``[#####.....]  52%  1.2e+07/2.3e+07 poses  3.1 s`` on one line, redrawn in place.

    Args:
        total: units of work (poses).
        enabled: draw at all (off for ``--json`` and when stderr is not a terminal).
        stream: where to draw (stderr).
    """

    WIDTH = 30
    MIN_INTERVAL_S = 0.1

    def __init__(self, total: int, enabled: bool | None = None, stream: TextIO | None = None):
        self.stream = sys.stderr if stream is None else stream
        self.total = max(1, int(total))
        self.done = 0
        self.enabled = (self.stream.isatty() if enabled is None else enabled)
        self._t0 = time.monotonic()
        self._last = -1.0

    def update(self, n: int) -> None:
        """Add ``n`` finished units."""
        self.done += int(n)
        now = time.monotonic()
        if self.enabled and (now - self._last >= self.MIN_INTERVAL_S or self.done >= self.total):
            self._last = now
            frac = min(1.0, self.done / self.total)
            bar = "#" * int(frac * self.WIDTH)
            self.stream.write(f"\r[{bar:<{self.WIDTH}}] {100 * frac:3.0f}%  "
                              f"{self.done:.3g}/{self.total:.3g} poses  {now - self._t0:.1f} s")
            self.stream.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
