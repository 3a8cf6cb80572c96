"""Where a running controller puts its command socket: a private per-user directory.

A local stand-in for the project's runtime-directory helper (``robocrane.runtime``,
being written beside this): ``$ROBOCRANE_RUNTIME_DIR`` when set, else
``$XDG_RUNTIME_DIR/robocrane`` when that exists, else ``/tmp/robocrane-UID``. The
directory is created with mode 0700 and refused when another user owns it or others
may write into it: the socket in it steers a crane, so whoever can reach it must be
the operator.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from robocrane.errors import RobocraneError

SOCKET_NAME = "servo.sock"
"""The socket of the running controller in :func:`runtime_dir`."""


def runtime_dir(create: bool = True) -> Path:
    """The private runtime directory (see the module docstring).

    Raises:
        RobocraneError: it belongs to another user or others may write into it.
    """
    env = os.environ.get("ROBOCRANE_RUNTIME_DIR")
    if env:
        path = Path(env)
    elif os.environ.get("XDG_RUNTIME_DIR") and os.path.isdir(os.environ["XDG_RUNTIME_DIR"]):
        path = Path(os.environ["XDG_RUNTIME_DIR"]) / "robocrane"
    else:
        path = Path("/tmp") / f"robocrane-{os.getuid()}"
    if create:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
    if path.exists():
        st = path.stat()
        if st.st_uid != os.getuid():
            raise RobocraneError(f"{path}: the runtime directory belongs to uid {st.st_uid}, "
                                 f"not to you (uid {os.getuid()}); set ROBOCRANE_RUNTIME_DIR "
                                 "to a directory of your own")
        if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
            raise RobocraneError(f"{path}: others may write into the runtime directory "
                                 f"(mode {stat.S_IMODE(st.st_mode):o}); chmod 700 it")
    return path


def default_socket_path() -> Path:
    """The command socket of ``robocrane servo`` (and of ``robocrane demo --panel``)."""
    return runtime_dir() / SOCKET_NAME


__all__ = ["SOCKET_NAME", "default_socket_path", "runtime_dir"]
