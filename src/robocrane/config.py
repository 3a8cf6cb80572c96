"""Validated reading of TOML configuration files (models, profiles, studies).

A :class:`Table` wraps one TOML table and hands out typed, checked values;
every error names the file, the dotted field and what is wrong, and
:meth:`Table.finish` rejects keys nobody asked for (typos must not be silently
ignored on a machine that lifts people's loads).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robocrane.errors import ConfigError

_MISSING: Any = object()


def read_toml(path: str | Path, error: type[ConfigError] = ConfigError) -> dict[str, Any]:
    """Parse a TOML file, turning I/O and syntax errors into ``error``."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise error(str(p), "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(str(p), "", f"cannot read file ({exc})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(str(p), "", f"invalid TOML: {exc}") from None


def _type_name(v: object) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "array",
            dict: "table"}.get(type(v), type(v).__name__)


class Table:
    """One TOML table with the file and dotted path it came from."""

    def __init__(
        self,
        data: dict[str, Any],
        file: str,
        path: str = "",
        error: type[ConfigError] = ConfigError,
    ) -> None:
        self.data = data
        self.file = file
        self.path = path
        self.error = error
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
        x = float(v)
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
    ) -> NDArray[np.float64]:
        """A read-only float array of exactly ``shape`` (a scalar broadcasts if allowed)."""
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
        out.setflags(write=False)
        return out

    def _to_array(self, key: str, v: Any, shape: tuple[int, ...]) -> NDArray[np.float64]:
        def walk(x: Any, depth: int) -> Any:
            if depth == len(shape):
                if isinstance(x, bool) or not isinstance(x, int | float):
                    raise self.fail(key, f"entries must be numbers, got {_type_name(x)} {x!r}")
                return float(x)
            if not isinstance(x, list | tuple) or len(x) != shape[depth]:
                want = " x ".join(str(s) for s in shape)
                raise self.fail(key, f"must be an array of shape {want}, got {x!r}")
            return [walk(e, depth + 1) for e in x]

        out = np.array(walk(v, 0), dtype=np.float64).reshape(shape)
        if not np.all(np.isfinite(out)):
            raise self.fail(key, "entries must be finite")
        return out

    # -- nesting ------------------------------------------------------------
    def table(self, key: str, *, required: bool = True) -> Table:
        v = self.raw(key, _MISSING if required else {})
        if not isinstance(v, dict):
            raise self.fail(key, f"must be a table, got {_type_name(v)}")
        return Table(v, self.file, self.field(key), self.error)

    def tables(self, key: str) -> list[Table]:
        """An array of tables (``[[key]]``); empty when absent."""
        v = self.raw(key, [])
        if not isinstance(v, list) or not all(isinstance(e, dict) for e in v):
            raise self.fail(key, "must be an array of tables ([[...]] sections)")
        return [Table(e, self.file, f"{self.field(key)}[{i}]", self.error) for i, e in enumerate(v)]

    def finish(self) -> None:
        """Reject keys that were never read (typos, unsupported options)."""
        unknown = sorted(set(self.data) - self._used)
        if unknown:
            raise self.fail(unknown[0], "unknown field (check the spelling; see models/README.md)")
