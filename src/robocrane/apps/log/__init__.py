"""Session logs (MCAP): recording, reading, and the tools on them.

* :mod:`~robocrane.apps.log.recorder` — :class:`SessionRecorder`, the cycle side
  (a ring buffer shared with a writer process; a few µs per cycle);
* :mod:`~robocrane.apps.log.writer` — the writer process (rows → JSON messages →
  MCAP, chunks flushed every 0.5 s);
* :mod:`~robocrane.apps.log.channels` — the channel table and message builders;
* :mod:`~robocrane.apps.log.reader` — :func:`read_log`, also of files cut short;
* :mod:`~robocrane.apps.log.tools` — ``robocrane log info`` / ``export``;
* :mod:`~robocrane.apps.log.meta` — the metadata a log carries (model, hardware
  profile, settings, the session's parameters) and settings back from it.

Servo sessions are recorded by default into :data:`SESSION_DIR`
(``out/sessions/servo-YYYYmmdd-HHMMSS.mcap``; ``ROBOCRANE_SESSION_DIR`` moves it).
"""

from __future__ import annotations

import os
from pathlib import Path


def session_dir() -> Path:
    """Where servo sessions are recorded by default: ``$ROBOCRANE_SESSION_DIR``, else
    ``out/sessions`` under the working directory."""
    return Path(os.environ.get("ROBOCRANE_SESSION_DIR", "out/sessions"))


SESSION_DIR = "out/sessions"

__all__ = ["SESSION_DIR", "session_dir"]
