"""The private per-user runtime directory: emulator links, sockets, MuJoCo's log.

A fixed shared path such as ``/tmp/robocrane-spaceball`` lets another user of the same
host create it first and feed the crane operator input through it. Whatever robocrane
puts where another process finds it by name (the Spaceball emulator's pty link, a
daemon's socket, MuJoCo's log file) goes into one directory per user instead:

* ``$XDG_RUNTIME_DIR/robocrane`` when ``XDG_RUNTIME_DIR`` names a directory that
  belongs to this user (systemd's ``/run/user/UID``, mode 0700);
* else ``/tmp/robocrane-UID`` (``tempfile.gettempdir()``, so ``$TMPDIR`` moves it);
* ``$ROBOCRANE_RUNTIME_DIR`` overrides both.

The directory is created with mode 0700 and, whether new or found, refused unless it
is a real directory (not a symbolic link) owned by this user with no permissions for
group or others (:class:`RuntimeDirError`). Files name a path inside it symbolically as
``@runtime/NAME`` (:func:`expand`), e.g. ``port = "@runtime/spaceball"`` in a hardware
profile.
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from robocrane.errors import RobocraneError

ENV = "ROBOCRANE_RUNTIME_DIR"
"""Environment variable naming the runtime directory explicitly."""
PREFIX = "@runtime/"
"""How a file names a path inside the runtime directory."""


class RuntimeDirError(RobocraneError):
    """The runtime directory is unsafe (someone else's, a link, or open to others)."""


def candidate() -> Path:
    """Where this user's runtime directory is (not created, not checked)."""
    explicit = os.environ.get(ENV, "").strip()
    if explicit:
        return Path(explicit).expanduser()
    xdg = os.environ.get("XDG_RUNTIME_DIR", "").strip()
    if xdg and os.path.isabs(xdg):
        try:
            st = os.stat(xdg)
        except OSError:
            st = None
        if st is not None and stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid():
            return Path(xdg) / "robocrane"
    return Path(tempfile.gettempdir()) / f"robocrane-{os.getuid()}"


def check(path: Path) -> Path:
    """``path`` if it is a safe runtime directory, else :class:`RuntimeDirError`."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        raise RuntimeDirError(f"{path}: the runtime directory does not exist") from None
    except OSError as exc:
        raise RuntimeDirError(f"{path}: cannot inspect the runtime directory ({exc})") from None
    if stat.S_ISLNK(st.st_mode):
        raise RuntimeDirError(f"{path}: the runtime directory is a symbolic link; remove it "
                              "(someone may be redirecting robocrane's devices)")
    if not stat.S_ISDIR(st.st_mode):
        raise RuntimeDirError(f"{path}: exists and is not a directory")
    if st.st_uid != os.getuid():
        raise RuntimeDirError(f"{path}: belongs to user id {st.st_uid}, not to you "
                              f"({os.getuid()}); someone else created it: remove it or set "
                              f"${ENV}")
    if st.st_mode & 0o077:
        raise RuntimeDirError(f"{path}: permissions {stat.S_IMODE(st.st_mode):o} let others in; "
                              f"it must be 700 (chmod 700 {path})")
    return path


def runtime_dir(create: bool = True) -> Path:
    """This user's private runtime directory, created (mode 0700) when ``create``.

    Raises:
        RuntimeDirError: it is not a directory of this user's alone.
    """
    path = candidate()
    if create:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            os.mkdir(path, 0o700)
        except FileExistsError:
            pass
        except OSError as exc:
            raise RuntimeDirError(f"{path}: cannot create the runtime directory ({exc})") \
                from None
        else:
            os.chmod(path, 0o700)  # (the umask may not have made it 0700)
    return check(path)


def runtime_path(name: str, create: bool = True) -> Path:
    """``name`` inside the runtime directory (no sub-directories, no ``..``)."""
    if not name or "/" in name or name in (".", "..") or "\x00" in name:
        raise RuntimeDirError(f"{PREFIX}{name}: give one file name inside the runtime directory")
    return runtime_dir(create) / name


def is_symbolic(value: str) -> bool:
    """Whether ``value`` names a runtime path symbolically (``@runtime/NAME``)."""
    return value.startswith(PREFIX)


def expand(value: str, create: bool = True) -> str:
    """``@runtime/NAME`` → the path inside the runtime directory; anything else unchanged."""
    if not is_symbolic(value):
        return value
    return str(runtime_path(value[len(PREFIX):], create))


__all__ = ["ENV", "PREFIX", "RuntimeDirError", "candidate", "check", "expand", "is_symbolic",
           "runtime_dir", "runtime_path"]
