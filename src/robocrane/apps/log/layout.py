"""The row a control cycle leaves for the log writer: named fields of float64 slots.

The cycle side (:mod:`robocrane.apps.log.recorder`) and the writer process
(:mod:`robocrane.apps.log.writer`) share one description of a row, built once
per session and sent to the writer as JSON: a list of :class:`Field` —
name, first slot, size and kind. Kinds: ``f`` float, ``i`` int64 stored as its
bit pattern (gathered straight from the controller's state buffer), ``n`` a
small integer or bool stored as a float, ``s`` an interned string (its id; the
text travels once on the event pipe).

Ring-buffer header (int64 slots at the start of the shared mapping):
:data:`H_WRITTEN` rows written by the cycle, :data:`H_READ` rows consumed by the
writer, :data:`H_DROPPED` rows the cycle dropped because the ring was full,
:data:`H_READY` set by the writer once it has mapped the ring.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

H_WRITTEN, H_DROPPED, H_DROPPED_EVENTS, H_READY = range(4)
H_READ = 8
"""(The writer's counter sits on its own cache line: no line bounces between the cycle's
stores and the writer's.)"""
HEADER_SLOTS = 16
"""int64 header slots before the rows (the rest spare)."""


@dataclass(frozen=True)
class Field:
    """One named run of slots in a row."""

    name: str
    offset: int
    size: int
    kind: str  # f | i | n | s


class Layout:
    """Fields added in order; :attr:`width` is the row's length in slots."""

    def __init__(self) -> None:
        self.fields: list[Field] = []
        self.width = 0

    def add(self, name: str, size: int, kind: str = "f") -> Field:
        f = Field(name, self.width, int(size), kind)
        self.fields.append(f)
        self.width += int(size)
        return f

    def __getitem__(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(name)

    def __contains__(self, name: str) -> bool:
        return any(f.name == name for f in self.fields)

    def as_json(self) -> list[dict[str, Any]]:
        return [asdict(f) for f in self.fields]

    @classmethod
    def from_json(cls, data: list[dict[str, Any]]) -> Layout:
        lay = cls()
        for d in data:
            f = Field(str(d["name"]), int(d["offset"]), int(d["size"]), str(d["kind"]))
            lay.fields.append(f)
            lay.width = max(lay.width, f.offset + f.size)
        return lay

    def decode(self, row: np.ndarray) -> dict[str, Any]:
        """A row as ``{name: value}``: arrays for sizes > 1, Python scalars otherwise."""
        out: dict[str, Any] = {}
        for f in self.fields:
            v = row[f.offset:f.offset + f.size]
            if f.kind == "i":
                v = v.view(np.int64)
            if f.size == 1:
                x = v[0]
                out[f.name] = (int(x) if f.kind in ("i", "s") else
                               int(x) if f.kind == "n" else float(x))
            else:
                out[f.name] = v.copy() if f.kind != "n" else v.astype(np.int64)
        return out


__all__ = ["HEADER_SLOTS", "H_DROPPED", "H_DROPPED_EVENTS", "H_READ", "H_READY", "H_WRITTEN",
           "Field", "Layout"]
