"""One line on stderr when a command first compiles robocrane's kernels.

The first run after an install or an edit of a kernel module compiles numba
kernels for up to a minute or so (then they load from the cache,
:mod:`robocrane._numba_cache`); without a word the command looks hung. The
``robocrane`` command installs :func:`announce_first_compile`, a listener on
numba's ``numba:compile`` event (:mod:`numba.core.event`): the first time in the
process numba starts compiling a robocrane function — never when kernels load
from the cache — it prints which one and roughly how long compiling takes. The
listener runs only inside numba's compiler, so it costs nothing in the control
cycle or any other hot path.
"""

from __future__ import annotations

import sys
from typing import Any, TextIO

from numba.core import event

ESTIMATE = "up to about a minute"
"""How long a job's first compilation takes (measured on two shared cores: 32 s for the
demo, 17 s for a workspace study, 43 s for ``robocrane cache warm``, which compiles what
the main jobs use)."""


class FirstCompileNotice(event.Listener):
    """Prints one line when the first robocrane function starts compiling."""

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = stream
        self.announced: str | None = None
        """The function the line named (None until then)."""

    def on_start(self, ev: Any) -> None:
        if self.announced is not None:
            return
        func = getattr((ev.data or {}).get("dispatcher"), "py_func", None)
        module = getattr(func, "__module__", None) or ""
        if module != "robocrane" and not module.startswith("robocrane."):
            return
        self.announced = f"{module}.{getattr(func, '__qualname__', '?')}"
        stream = self.stream if self.stream is not None else sys.stderr
        try:
            stream.write(f"robocrane: compiling numba kernels for this environment, starting "
                         f"with {self.announced} ({ESTIMATE}, once; then they load from the "
                         f"cache; 'robocrane cache warm' compiles them ahead)\n")
            stream.flush()
        except (OSError, ValueError):  # a closed stream: say nothing
            pass

    def on_end(self, ev: Any) -> None:
        pass


_LISTENER: FirstCompileNotice | None = None


def already_said(what: str) -> None:
    """Mark the notice as given (for a job that announces its compiling itself)."""
    announce_first_compile().announced = what


def announce_first_compile(stream: TextIO | None = None) -> FirstCompileNotice:
    """Install the notice for this process (once; later calls return the same one)."""
    global _LISTENER
    if _LISTENER is None:
        _LISTENER = FirstCompileNotice(stream)
        event.register("numba:compile", _LISTENER)
    return _LISTENER
