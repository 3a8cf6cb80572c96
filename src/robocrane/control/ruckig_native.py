"""ruckig called from C: the native build of the winch profile generator.

ruckig's Python binding costs the control cycle more than its calculation
needs: every cycle the targets go in as Python lists and the set-points come
out as lists. ``ruckig_shim.cpp`` (beside this module) is a six-DOF generator
with a C interface, bound once to the controller's target arrays and
set-point state: a cycle is one call with one argument. It is compiled from
the **installed ruckig version's own sources** (its sdist, fetched by pip),
so the arithmetic is ruckig's, and the tests check it against the Python
binding bit for bit (compiled without floating-point contraction).

``robocrane native build`` (run by the README's set-up) compiles it into
``<sys.prefix>/lib/robocrane-native/`` (or ``$ROBOCRANE_NATIVE_DIR``). The
file name carries the ruckig version, a digest of the shim's source, the
compiler flags and the processor (the build is for this machine's
instruction set), so an upgraded ruckig, an edited shim or a copied
environment never loads a stale or foreign library: the controller then runs
ruckig's Python binding (``profile_backend="auto"``) until it is built again.

The library is loaded with :class:`ctypes.PyDLL`: the call keeps the GIL, as
the Python binding does. Releasing it for the 20–40 µs of a calculation would
let another thread (a CAN listener, the front panel) take the interpreter and
hold it for up to its switch interval (5 ms) before the cycle could go on.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tarfile
import tempfile
from importlib import metadata
from pathlib import Path

from robocrane.errors import RobocraneError

SOURCE = Path(__file__).with_name("ruckig_shim.cpp")
"""The shim's C++ source."""

ABI_VERSION = 1
"""``rc_abi_version()`` of the shim this module speaks to."""

CXX_FLAGS = ("-std=c++20", "-O3", "-march=native", "-ffp-contract=off", "-fPIC", "-shared",
             "-fvisibility=hidden")
"""Compiler flags. ``-ffp-contract=off``: no fused multiply-adds, so the results are the
Python binding's to the bit; ``-march=native``: about 10 % off the calculation."""

RUCKIG_SOURCES = ("brake", "position_first_step1", "position_first_step2",
                  "position_second_step1", "position_second_step2", "position_third_step1",
                  "position_third_step2", "velocity_second_step1", "velocity_second_step2",
                  "velocity_third_step1", "velocity_third_step2")
"""ruckig's translation units (``src/ruckig/*.cpp``; its cloud client is left out)."""


def ruckig_version() -> str:
    """The installed ruckig's version."""
    return metadata.version("ruckig")


def _cpu_signature() -> str:
    """The processor's model and instruction-set flags (what ``-march=native`` depends on)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.machine() + platform.processor()
    keep = [line for line in text.splitlines()
            if line.startswith(("model name", "flags", "Features", "CPU part"))]
    return "\n".join(dict.fromkeys(keep)) + platform.machine()


def native_dir() -> Path:
    """Where built libraries live: ``$ROBOCRANE_NATIVE_DIR``, else
    ``<sys.prefix>/lib/robocrane-native``."""
    env = os.environ.get("ROBOCRANE_NATIVE_DIR")
    return Path(env) if env else Path(sys.prefix) / "lib" / "robocrane-native"


def library_path() -> Path:
    """The library for this ruckig version, shim source, flags and processor."""
    h = hashlib.sha256()
    h.update(SOURCE.read_bytes())
    h.update(" ".join(CXX_FLAGS).encode())
    h.update(_cpu_signature().encode())
    return native_dir() / f"ruckig_shim-{ruckig_version()}-{h.hexdigest()[:16]}.so"


def _fetch_sources(version: str, into: Path) -> Path:
    """Download and unpack ruckig ``version``'s sdist; returns its top directory."""
    cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--no-binary",
           ":all:", "--dest", str(into), f"ruckig=={version}"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    archives = sorted(into.glob("ruckig-*.tar.gz"))
    if res.returncode != 0 or not archives:
        raise RobocraneError(f"could not fetch ruckig {version}'s sources with pip: "
                             + (res.stderr.strip().splitlines() or ["no sdist"])[-1])
    with tarfile.open(archives[0]) as tar:
        tar.extractall(into, filter="data")
    tops = [p for p in into.iterdir() if p.is_dir() and (p / "include" / "ruckig").is_dir()]
    if not tops:
        raise RobocraneError(f"ruckig {version}'s sdist has no include/ruckig")
    return tops[0]


def build(*, force: bool = False, sources: Path | None = None, verbose: bool = False) -> Path:
    """Compile the shim for the installed ruckig (unless already built); returns its path.

    Args:
        force: rebuild even if the library exists.
        sources: an unpacked ruckig source tree of the installed version (default:
            fetched with pip).
        verbose: print what is done.

    Raises:
        RobocraneError: no compiler, sources not available, or the compilation failed
            (with the compiler's last lines).
    """
    target = library_path()
    if target.exists() and not force:
        return target
    cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    if not cxx:
        raise RobocraneError("no C++ compiler (g++) found to build the native ruckig shim")
    version = ruckig_version()
    with tempfile.TemporaryDirectory(prefix="robocrane-native-") as tmp:
        work = Path(tmp)
        root = sources if sources is not None else _fetch_sources(version, work)
        files = [root / "src" / "ruckig" / f"{name}.cpp" for name in RUCKIG_SOURCES]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise RobocraneError(f"ruckig sources incomplete: {missing[0]} is missing")
        out = work / target.name
        cmd = [cxx, *CXX_FLAGS, f"-I{root / 'include'}", str(SOURCE), *map(str, files),
               "-o", str(out)]
        if verbose:
            print(f"compiling the ruckig {version} shim ({len(files) + 1} files) ...", flush=True)
        try:
            res = subprocess.run(cmd, capture_output=True, text=True, timeout=1800, check=False)
        except OSError as exc:
            raise RobocraneError(f"could not run the C++ compiler {cxx}: {exc}") from exc
        if res.returncode != 0:
            tail = "\n".join(res.stderr.strip().splitlines()[-8:])
            raise RobocraneError(f"compiling the native ruckig shim failed:\n{tail}")
        target.parent.mkdir(parents=True, exist_ok=True)
        partial = target.with_suffix(f".{os.getpid()}.part")
        shutil.copyfile(out, partial)
        os.replace(partial, target)  # (atomic: a concurrent loader sees all or nothing)
    if verbose:
        print(f"built {target}")
    return target


class NativeLibrary:
    """The loaded shim (its four C functions, typed)."""

    def __init__(self, path: Path) -> None:
        try:
            lib = ctypes.PyDLL(str(path))
        except OSError as exc:
            raise RobocraneError(f"could not load the native ruckig shim {path}: {exc}") from exc
        lib.rc_abi_version.restype = ctypes.c_int
        lib.rc_abi_version.argtypes = []
        if lib.rc_abi_version() != ABI_VERSION:
            raise RobocraneError(f"{path} speaks shim ABI {lib.rc_abi_version()}, "
                                 f"not {ABI_VERSION}: rebuild it (robocrane native build)")
        p = ctypes.c_void_p
        lib.rc_create.restype = p
        lib.rc_create.argtypes = [ctypes.c_double, p, p, p, p]
        lib.rc_destroy.restype = None
        lib.rc_destroy.argtypes = [p]
        lib.rc_reset.restype = None
        lib.rc_reset.argtypes = [p]
        lib.rc_update.restype = ctypes.c_int
        lib.rc_update.argtypes = [p]
        self.path = path
        self.create = lib.rc_create
        self.destroy = lib.rc_destroy
        self.reset = lib.rc_reset
        self.update = lib.rc_update
        self.update_address = int(ctypes.cast(lib.rc_update, ctypes.c_void_p).value or 0)
        self._lib = lib


_loaded: dict[Path, NativeLibrary] = {}


def load() -> NativeLibrary | None:
    """The shim for this environment, or None when it is not built."""
    path = library_path()
    lib = _loaded.get(path)
    if lib is None:
        if not path.exists():
            return None
        lib = _loaded[path] = NativeLibrary(path)
    return lib
