"""Validated reading of TOML configuration files (models, profiles, studies).

A :class:`Table` wraps one TOML table and hands out typed, checked values;
every error names the file, the dotted field and what is wrong, and
:meth:`Table.finish` rejects keys nobody asked for (typos must not be silently
ignored on a machine that lifts people's loads).
"""

from __future__ import annotations

import math
import os
import stat
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robocrane.errors import ConfigError
from robocrane.plausible import Range, Ranges, Spec, array_problem, entry_range, lookup

_MISSING: Any = object()

MAX_TOML_BYTES = 16 * 2**20
"""The largest configuration file read [bytes] (16 MiB; the shipped ones are a few KiB)."""

_SPECIAL = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
            (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"),
            (stat.S_ISDIR, "a directory"))


def not_regular(mode: int) -> str | None:
    """What a file of ``mode`` (``os.stat``) is when it is not a regular file, or None."""
    for test, name in _SPECIAL:
        if test(mode):
            return name
    return None if stat.S_ISREG(mode) else "not a regular file"


def read_file_bytes(path: str | Path, error: type[ConfigError] = ConfigError,
                    limit: int = MAX_TOML_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes, else ``error``.

    A FIFO, a device, a socket or a directory is refused before it is opened for
    reading (``os.stat``), so ``/dev/zero`` cannot fill the memory and a FIFO cannot
    hang the command; the file is then opened without blocking and checked once more
    (``os.fstat``), in case it was swapped in between, and read up to ``limit``.
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise error(str(p), "", "file not found") from None
    except OSError as exc:
        raise error(str(p), "", f"cannot read file ({exc.strerror or exc})") from None
    special = not_regular(st.st_mode)
    if special is not None:
        raise error(str(p), "", f"is {special}, not a regular file; refusing to read it")
    if st.st_size > limit:
        raise error(str(p), "", f"is {st.st_size:,} bytes, more than the {limit:,} a "
                    "configuration file may have")
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        raise error(str(p), "", f"cannot read file ({exc.strerror or exc})") from None
    try:
        special = not_regular(os.fstat(fd).st_mode)
        if special is not None:
            raise error(str(p), "", f"is {special}, not a regular file; refusing to read it")
        chunks: list[bytes] = []
        size = 0
        while size <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise error(str(p), "", f"cannot read file ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    if size > limit:
        raise error(str(p), "", f"is more than the {limit:,} bytes a configuration file "
                    "may have")
    return b"".join(chunks)


def read_toml(path: str | Path, error: type[ConfigError] = ConfigError) -> dict[str, Any]:
    """Parse a TOML file, turning I/O and syntax errors into ``error`` (special files and
    files over :data:`MAX_TOML_BYTES` are refused unread: :func:`read_file_bytes`)."""
    p = Path(path)
    try:
        text = read_file_bytes(p, error).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(str(p), "", f"cannot read file (not UTF-8 text: {exc.reason} at byte "
                    f"{exc.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(str(p), "", f"invalid TOML: {exc}") from None


def as_float(v: int | float) -> float:
    """``float(v)``; an integer too large for a float (TOML integers are unbounded in
    tomllib) becomes infinity, which the finiteness checks then refuse."""
    try:
        return float(v)
    except OverflowError:
        return math.inf if v > 0 else -math.inf


def _type_name(v: object) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "array",
            dict: "table"}.get(type(v), type(v).__name__)


class Table:
    """One TOML table with the file and dotted path it came from.

    ``ranges`` (:mod:`robocrane.plausible`) gives the plausible range of fields by their
    dotted path; :meth:`number`, :meth:`integer` and :meth:`array` check every value
    they hand out against it, nested tables inherit it.
    """

    def __init__(
        self,
        data: dict[str, Any],
        file: str,
        path: str = "",
        error: type[ConfigError] = ConfigError,
        ranges: Ranges | None = None,
    ) -> None:
        self.data = data
        self.file = file
        self.path = path
        self.error = error
        self.ranges = ranges
        self._used: set[str] = set()

    # -- helpers ------------------------------------------------------------
    def field(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def fail(self, key: str, problem: str) -> ConfigError:
        return self.error(self.file, self.field(key) if key else self.path, problem)

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self._used.add(key)
        if key not in self.data:
            if default is _MISSING:
                raise self.fail(key, "missing required field")
            return default
        return self.data[key]

    def range_of(self, key: str) -> Spec | None:
        """The plausible range of ``key`` in this table's ``ranges``, if any."""
        return lookup(self.ranges, self.field(key))

    def check_range(self, key: str, values: Any, spec: Spec | None = None) -> None:
        """Refuse ``values`` (a number or an array of numbers) outside ``key``'s range
        (``spec``, or the table's entry for ``key``)."""
        spec = self.range_of(key) if spec is None else spec
        if spec is None:
            return
        problem = array_problem(spec, values)
        if problem is not None:
            raise self.fail(key, problem)

    def path_value(self, key: str, kind: Any = None, default: Any = _MISSING) -> str:
        """A path (or shipped name of ``kind``) this file names, resolved to where it may
        lead (:func:`robocrane.paths.resolve_named`; relative to this file's directory)."""
        from robocrane.paths import PathRefused, resolve_named

        v = self.string(key, default)
        if not v.strip():
            raise self.fail(key, "must name a file (or a shipped name)")
        base = Path(self.file).parent if self.file and not self.file.startswith("<") \
            else Path.cwd()
        try:
            return str(resolve_named(v, base, kind))
        except PathRefused as exc:
            raise self.fail(key, str(exc)) from None

    # -- scalars ------------------------------------------------------------
    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        positive: bool = False,
        nonnegative: bool = False,
    ) -> float:
        v = self.raw(key, default)
        return self._check_number(key, v, minimum, maximum, positive, nonnegative)

    def _check_number(
        self,
        key: str,
        v: Any,
        minimum: float | None,
        maximum: float | None,
        positive: bool,
        nonnegative: bool,
    ) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(key, f"must be a number, got {_type_name(v)} {v!r}")
        x = as_float(v)
        if not math.isfinite(x):
            raise self.fail(key, f"must be finite, got {x}")
        if positive and not x > 0.0:
            raise self.fail(key, f"must be positive, got {x:g}")
        if nonnegative and x < 0.0:
            raise self.fail(key, f"must not be negative, got {x:g}")
        if minimum is not None and x < minimum:
            raise self.fail(key, f"must be at least {minimum:g}, got {x:g}")
        if maximum is not None and x > maximum:
            raise self.fail(key, f"must be at most {maximum:g}, got {x:g}")
        spec = self.range_of(key)
        if spec is not None:
            r = entry_range(spec, 0)
            if not r.contains(x):
                raise self.fail(key, r.problem(x))
        return x

    def integer(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        minimum: int | None = None,
        maximum: int | None = None,
    ) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, f"must be an integer, got {_type_name(v)} {v!r}")
        if minimum is not None and v < minimum:
            raise self.fail(key, f"must be at least {minimum}, got {v}")
        if maximum is not None and v > maximum:
            raise self.fail(key, f"must be at most {maximum}, got {v}")
        spec = self.range_of(key)
        if spec is not None:
            r: Range = entry_range(spec, 0)
            if not r.contains(as_float(v)):
                raise self.fail(key, r.problem(as_float(v)))
        return int(v)

    def string(self, key: str, default: Any = _MISSING, *, choices: Sequence[str] = ()) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise self.fail(key, f"must be a string, got {_type_name(v)} {v!r}")
        if choices and v not in choices:
            raise self.fail(key, f"must be one of {', '.join(map(repr, choices))}, got {v!r}")
        return v

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.fail(key, f"must be true or false, got {_type_name(v)} {v!r}")
        return v

    # -- arrays -------------------------------------------------------------
    def array(
        self,
        key: str,
        shape: tuple[int, ...],
        default: Any = _MISSING,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        broadcast_scalar: bool = False,
        ranged: bool = True,
    ) -> NDArray[np.float64]:
        """A read-only float array of exactly ``shape`` (a scalar broadcasts if allowed);
        every entry is checked against the field's plausible range unless ``ranged`` is
        False (the caller checks something derived, e.g. an inertia's principal moments)."""
        v = self.raw(key, default)
        if broadcast_scalar and isinstance(v, int | float) and not isinstance(v, bool):
            x = self._check_number(key, v, None, None, positive, nonnegative)
            out = np.full(shape, x)
        else:
            out = self._to_array(key, v, shape)
            if positive and np.any(out <= 0.0):
                raise self.fail(key, f"all entries must be positive, got {out.tolist()}")
            if nonnegative and np.any(out < 0.0):
                raise self.fail(key, f"no entry may be negative, got {out.tolist()}")
        if ranged:
            self.check_range(key, out)
        out.setflags(write=False)
        return out

    def _to_array(self, key: str, v: Any, shape: tuple[int, ...]) -> NDArray[np.float64]:
        def walk(x: Any, depth: int) -> Any:
            if depth == len(shape):
                if isinstance(x, bool) or not isinstance(x, int | float):
                    raise self.fail(key, f"entries must be numbers, got {_type_name(x)} {x!r}")
                return as_float(x)
            if not isinstance(x, list | tuple) or len(x) != shape[depth]:
                want = " x ".join(str(s) for s in shape)
                raise self.fail(key, f"must be an array of shape {want}, got {x!r}")
            return [walk(e, depth + 1) for e in x]

        out = np.array(walk(v, 0), dtype=np.float64).reshape(shape)
        if not np.all(np.isfinite(out)):
            bad = out[~np.isfinite(out)].flat[0]
            raise self.fail(key, f"entries must be finite, got {bad}")
        return out

    # -- nesting ------------------------------------------------------------
    def table(self, key: str, *, required: bool = True) -> Table:
        v = self.raw(key, _MISSING if required else {})
        if not isinstance(v, dict):
            raise self.fail(key, f"must be a table, got {_type_name(v)}")
        return Table(v, self.file, self.field(key), self.error, self.ranges)

    def tables(self, key: str) -> list[Table]:
        """An array of tables (``[[key]]``); empty when absent."""
        v = self.raw(key, [])
        if not isinstance(v, list) or not all(isinstance(e, dict) for e in v):
            raise self.fail(key, "must be an array of tables ([[...]] sections)")
        return [Table(e, self.file, f"{self.field(key)}[{i}]", self.error, self.ranges)
                for i, e in enumerate(v)]

    def finish(self) -> None:
        """Reject keys that were never read (typos, unsupported options)."""
        unknown = sorted(set(self.data) - self._used)
        if unknown:
            raise self.fail(unknown[0], "unknown field (check the spelling; see models/README.md)")
