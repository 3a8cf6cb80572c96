"""Reading session logs, whole or cut short.

:func:`read_log` reads an MCAP file record by record (``mcap``'s stream reader),
so a file without its summary section — a session killed before it closed, a
``NAME.mcap.part`` — is read up to its last complete chunk; :attr:`SessionLog.complete`
says whether the file ended properly.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robocrane.apps.log.recorder import LogError


@dataclass
class SessionLog:
    """A session log's metadata and messages (decoded JSON), by topic."""

    path: str
    metadata: dict[str, dict[str, Any]] = field(default_factory=dict)
    messages: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    log_ns: dict[str, list[int]] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)
    complete: bool = False
    problem: str = ""

    @property
    def session(self) -> dict[str, Any]:
        return self.metadata.get("session", {})

    def record(self, name: str) -> Any:
        """A metadata record stored as one JSON value (``model``, ``settings``, …)."""
        m = self.metadata.get(name)
        if m is None:
            return None
        return m.get("json", m)

    def count(self, topic: str) -> int:
        return len(self.messages.get(topic, []))

    def series(self, topic: str, key: str, dtype: Any = np.float64) -> np.ndarray:
        """One field of every message on ``topic`` as an array (``None`` → NaN)."""
        msgs = self.messages.get(topic, [])
        vals = [_get(m, key) for m in msgs]
        if vals and isinstance(vals[0], list):
            vals = [[np.nan if x is None else x for x in v] if v is not None
                    else [np.nan] * len(vals[0]) for v in vals]
        else:
            vals = [np.nan if v is None else v for v in vals]
        return np.asarray(vals, dtype=dtype)

    @property
    def cycles(self) -> int:
        return self.count("/controller/status")

    @property
    def duration_s(self) -> float:
        t = self.series("/controller/status", "t_s")
        return float(t[-1] - t[0]) if len(t) else 0.0


def _get(m: dict[str, Any], key: str) -> Any:
    v: Any = m
    for part in key.split("."):
        v = v.get(part) if isinstance(v, dict) else None
    return v


def read_log(path: str | Path, topics: Iterable[str] | None = None) -> SessionLog:
    """Read a session log (see the module docstring); ``topics`` limits what is decoded.

    Raises:
        LogError: not an MCAP file, or no such file.
    """
    from mcap.records import Channel, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    p = Path(path)
    if not p.exists():
        part = p.with_name(p.name + ".part")
        if part.exists():
            p = part
        else:
            raise LogError(f"{path}: file not found")
    want = None if topics is None else set(topics)
    log = SessionLog(str(p))
    channels: dict[int, str] = {}
    schema_names: dict[int, str] = {}
    with open(p, "rb") as f:
        head = f.read(8)
        if not head.startswith(b"\x89MCAP"):
            raise LogError(f"{p}: not an MCAP file")
        f.seek(0)
        try:
            for rec in StreamReader(f).records:
                if isinstance(rec, Schema):
                    schema_names[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                    log.schemas[rec.topic] = schema_names.get(rec.schema_id, "")
                    log.messages.setdefault(rec.topic, [])
                    log.log_ns.setdefault(rec.topic, [])
                elif isinstance(rec, Message):
                    topic = channels.get(rec.channel_id, "")
                    if want is not None and topic not in want:
                        continue
                    log.messages[topic].append(json.loads(rec.data))
                    log.log_ns[topic].append(rec.log_time)
                elif isinstance(rec, Metadata):
                    log.metadata[rec.name] = _decode_metadata(rec.name, rec.metadata)
                elif isinstance(rec, Footer):
                    log.complete = True
        except Exception as exc:  # a file cut short: keep what was whole
            log.problem = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    if not log.messages and not log.metadata:
        raise LogError(f"{p}: no readable session data ({log.problem or 'empty'})")
    return log


def _decode_metadata(name: str, data: dict[str, str]) -> dict[str, Any]:
    if set(data) == {"json"}:
        return {"json": json.loads(data["json"])}
    out: dict[str, Any] = {}
    for k, v in data.items():
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


__all__ = ["SessionLog", "read_log"]
