"""Progress bars for long runs (tqdm), on stderr and only when it is a terminal.

A bar never goes to stdout, so ``--json`` output and piped tables stay clean; a
command that prints one JSON object passes ``enabled=False``. Off a terminal (CI
logs, pipes, tests) the bar is disabled and costs nothing but the counting.
"""

from __future__ import annotations

import sys
from typing import Any, Protocol, TextIO

from tqdm import tqdm


class Progress(Protocol):
    """What the runners call on a bar (a :class:`tqdm.tqdm` satisfies it)."""

    def update(self, n: float = 1) -> Any: ...

    def close(self) -> None: ...


def _is_terminal(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or closed
        return False


def progress_bar(total: float, *, unit: str, desc: str | None = None,
                 enabled: bool | None = None, stream: TextIO | None = None,
                 leave: bool = True) -> Any:
    """A :class:`tqdm.tqdm` over ``total`` units on ``stream`` (stderr).

    Args:
        total: units of work.
        unit: what a unit is (``"poses"``, ``"suite"``).
        desc: the label in front of the bar.
        enabled: draw at all; None: only when ``stream`` is a terminal.
        stream: where to draw (stderr).
        leave: keep the finished bar on the screen.
    """
    out = sys.stderr if stream is None else stream
    on = _is_terminal(out) if enabled is None else enabled
    return tqdm(total=total, unit=unit, desc=desc, file=out, disable=not on, leave=leave,
                unit_scale=unit != "suite", dynamic_ncols=True, mininterval=0.1)
