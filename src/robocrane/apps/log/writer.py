"""The log writer process: rows from the ring buffer and events from the pipe → MCAP.

Started by :class:`~robocrane.apps.log.recorder.SessionRecorder` as
``python -m robocrane.apps.log.writer``; its standard input carries one JSON
header line (the ring file, the row layout, the metadata, the crane's geometry),
then event lines; its end (EOF) means the session is over. It ignores Ctrl-C
(the session's own end closes the pipe), writes ``NAME.mcap.part`` in chunks
closed and flushed every ``flush_s`` of wall time, and at the end writes the
summary section and renames the file to ``NAME.mcap``. It prints one JSON line
of counts on exit.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import json
import mmap
import os
import signal
import sys
import time
from collections import deque
from typing import Any

import numpy as np

from robocrane.apps.log.channels import (
    CHANNELS,
    SCENE_EVERY,
    STATS_EVERY,
    TF_EVERY,
    WORLD_TO_BASE,
    build_cycle,
    frame_transform,
    scene_update,
)
from robocrane.apps.log.layout import (
    H_DROPPED,
    H_DROPPED_EVENTS,
    H_READ,
    H_READY,
    H_WRITTEN,
    HEADER_SLOTS,
    Layout,
)
from robocrane.apps.log.schemas import WELL_KNOWN, infer_schema

BATCH_ROWS = 200
WRITER_NICE = 10
"""The writer runs at a lower priority than the session it records."""
IDLE_SLEEP_S = 0.004


class McapSession:
    """The MCAP file of one session (channels registered on first use)."""

    def __init__(self, cfg: dict[str, Any]) -> None:
        from mcap.writer import CompressionType, Writer

        self.cfg = cfg
        self.part = cfg["part"]
        self.path = cfg["path"]
        self.f = open(self.part, "wb")
        self.w = Writer(self.f, chunk_size=16 * 1024 * 1024, compression=CompressionType.ZSTD)
        self.w.start(profile="", library="robocrane")
        self.sim = any(fl["name"] == "sim.pose" for fl in cfg["layout"])
        self.channels = {c.topic: c for c in CHANNELS if self.sim or not c.sim_only}
        self.ids: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.schemas: dict[str, int] = {}
        for name, data in _metadata(cfg).items():
            self.w.add_metadata(name, data)
        self.epoch_ns = int(cfg["epoch_ns"])
        self.t0 = float(cfg["clock_t0_s"])
        self.last_flush = time.monotonic()
        self.flushes = 0

    def log_ns(self, t_s: float) -> int:
        return max(0, self.epoch_ns + round((t_s - self.t0) * 1e9))

    def add(self, topic: str, message: dict[str, Any], log_ns: int) -> None:
        cid = self.ids.get(topic)
        if cid is None:
            ch = self.channels[topic]
            schema = WELL_KNOWN.get(ch.schema) or infer_schema(ch.schema, message)
            sid = self.schemas.get(ch.schema)
            if sid is None:
                sid = self.schemas[ch.schema] = self.w.register_schema(
                    ch.schema, "jsonschema", json.dumps(schema).encode())
            cid = self.ids[topic] = self.w.register_channel(
                topic, "json", sid, {"description": ch.description, "every": str(ch.every)})
        data = json.dumps(message, allow_nan=False).encode()
        self.w.add_message(cid, log_ns, data, log_ns, self.counts.get(topic, 0))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def maybe_flush(self, flush_s: float) -> None:
        now = time.monotonic()
        if now - self.last_flush >= flush_s:
            self.flush()
            self.last_flush = now

    def flush(self) -> None:
        self.w.flush()
        self.f.flush()
        with contextlib.suppress(OSError):
            os.fsync(self.f.fileno())
        self.flushes += 1

    def finish(self) -> int:
        self.w.finish()
        self.f.flush()
        with contextlib.suppress(OSError):
            os.fsync(self.f.fileno())
        size = self.f.tell()
        self.f.close()
        os.replace(self.part, self.path)
        from pathlib import Path

        from robocrane._io import fsync_dir

        fsync_dir(Path(self.path).parent)
        return int(size)


def _metadata(cfg: dict[str, Any]) -> dict[str, dict[str, str]]:
    meta = dict(cfg.get("metadata", {}))
    session = dict(meta.pop("session", {}))
    session.update(kind=cfg["kind"], dt_s=cfg["dt_s"], epoch_ns=cfg["epoch_ns"],
                   clock_t0_s=cfg["clock_t0_s"])
    out = {"session": {k: json.dumps(v) for k, v in session.items()}}
    for name, value in meta.items():
        if isinstance(value, dict) and all(isinstance(v, str) for v in value.values()):
            out[name] = value
        else:
            out[name] = {"json": json.dumps(value)}
    out["geometry"] = {"json": json.dumps(cfg["geometry"])}
    return out


class StatusDecoder:
    """Rebuilds the controller's :class:`StepStatus` from a row and calls its
    ``as_dict()`` — the status channel is whatever that method says."""

    def __init__(self) -> None:
        from robocrane.control.controller import StepStatus

        self.cls = StepStatus
        proto = StepStatus()
        self.fields = []
        for f in dataclasses.fields(StepStatus):
            v = getattr(proto, f.name)
            self.fields.append((f.name, f"status.{f.name}", v))

    def __call__(self, d: dict[str, Any], strings: dict[int, str]) -> dict[str, Any]:
        st = self.cls()
        for name, key, proto in self.fields:
            if key not in d:
                continue
            v = d[key]
            if isinstance(proto, str):
                v = strings.get(int(v), f"<string {int(v)}>")
            elif isinstance(proto, enum.Enum):
                v = type(proto)(int(v))
            elif isinstance(proto, bool):
                v = bool(v)
            elif isinstance(proto, int):
                v = int(v)
            elif isinstance(proto, float):
                v = float(v)
            setattr(st, name, v)
        out = st.as_dict()
        return dict(_clean(out))


def _clean(o: Any) -> Any:
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_clean(v) for v in o]
    if isinstance(o, float) and not np.isfinite(o):
        return None
    if isinstance(o, np.generic):
        return _clean(o.item())
    return o


class Session:
    """Turns rows and events into messages, in cycle order."""

    def __init__(self, cfg: dict[str, Any]) -> None:
        self.cfg = cfg
        self.layout = Layout.from_json(cfg["layout"])
        self.out = McapSession(cfg)
        self.status = StatusDecoder()
        self.strings: dict[int, str] = {0: ""}
        self.pending: deque[dict[str, Any]] = deque()
        self.geometry = cfg["geometry"]
        self.rows = 0
        self.last: dict[str, Any] = {}
        self.dropped_events = 0
        self.first_scene = True
        self.prev_fault = ""
        self.prev_mode: tuple[Any, ...] | None = None

    def event(self, e: dict[str, Any]) -> None:
        kind = e.get("e")
        if kind == "string":
            self.strings[int(e["id"])] = str(e["text"])
        elif kind in ("command", "mode", "sim", "truncated"):
            self.pending.append(e)

    def _emit_events(self, upto: int | None, kinds: tuple[str, ...] = ()) -> bool:
        """Write the pending events of cycles up to ``upto`` (of ``kinds``; all when
        empty); returns whether a mode text was among them."""
        mode_text = False
        keep: deque[dict[str, Any]] = deque()
        while self.pending and (upto is None or int(self.pending[0].get("cycle", 0)) <= upto):
            e = self.pending.popleft()
            if kinds and e["e"] not in kinds:
                keep.append(e)
                continue
            t = float(e.get("t_s", self.out.t0))
            ns = self.out.log_ns(t)
            if e["e"] == "command":
                self.out.add("/operator/command", {
                    "cycle": int(e["cycle"]), "t_s": t, "name": e["name"],
                    "accepted": bool(e["accepted"]), "source": e["source"]}, ns)
            elif e["e"] == "mode":
                mode_text = True
                self.out.add("/controller/mode", {
                    "cycle": int(e["cycle"]), "t_s": t, "text": e["text"],
                    "mode": self.last.get("mode", ""), "frame": self.last.get("frame", ""),
                    "rate": self.last.get("rate", 0.0)}, ns)
            elif e["e"] == "sim" and self.out.sim:
                self.out.add("/sim/events", {"cycle": int(e["cycle"]), "t_s": t,
                                             "kind": e["kind"], "value": e["value"]}, ns)
            else:
                self.dropped_events += 1
        self.pending.extendleft(reversed(keep))
        return mode_text

    def row(self, row: np.ndarray) -> None:
        d = self.layout.decode(row)
        c = int(d["cycle"])
        self._emit_events(c, ("command", "sim", "truncated"))
        status = self.status(d, self.strings)
        t = float(status["t_s"])
        ns = self.out.log_ns(t)
        add = self.out.add
        for topic, msg in build_cycle(d, status, self.out.sim).items():
            add(topic, msg, ns)
        fault = status.get("fault") or ""
        if fault != self.prev_fault:
            add("/controller/faults", {"cycle": c, "t_s": t, "fault": fault,
                                       "latched": bool(fault), "previous": self.prev_fault}, ns)
            self.prev_fault = fault
        key = (status.get("mode"), status.get("frame"), status.get("rate"))
        self.last = {"mode": key[0], "frame": key[1], "rate": key[2]}
        texts = self._emit_events(c, ("mode",))
        if key != self.prev_mode:
            if self.prev_mode is not None and not texts:
                add("/controller/mode", {"cycle": c, "t_s": t, "text": "", "mode": key[0],
                                         "frame": key[1], "rate": key[2]}, ns)
            self.prev_mode = key
        if c % TF_EVERY == 0:
            if c % (TF_EVERY * 100) == 0:
                add("/tf", frame_transform(ns, "world", "base", WORLD_TO_BASE), ns)
            add("/tf", frame_transform(ns, "base", "platform",
                                       d["pose.estimate"].reshape(4, 4)), ns)
            if self.out.sim:
                add("/tf", frame_transform(ns, "base", "platform_true",
                                           d["sim.pose"].reshape(4, 4)), ns)
        if c % SCENE_EVERY == 0:
            tens: Any = (d["sim.tensions"] if self.out.sim else
                         d["tensions.load_cells"] if "tensions.load_cells" in d
                         and np.isfinite(d["tensions.load_cells"]).all() else
                         d.get("tensions.model", np.full(6, np.nan)))
            add("/scene", scene_update(ns, self.geometry, d["pose.estimate"].reshape(4, 4),
                                       [float(x) if np.isfinite(x) else None for x in tens],
                                       d["sim.pose"].reshape(4, 4) if self.out.sim else None,
                                       str(status.get("mode", "")), self.first_scene), ns)
            self.first_scene = False
        self.rows += 1

    def stats(self, hdr: np.ndarray, t_s: float) -> None:
        self.out.add("/log/stats", {
            "t_s": t_s, "rows": self.rows, "dropped_rows": int(hdr[H_DROPPED]),
            "dropped_events": int(hdr[H_DROPPED_EVENTS]) + self.dropped_events,
            "behind_rows": int(hdr[H_WRITTEN] - hdr[H_READ])}, self.out.log_ns(t_s))


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(OSError):
        os.nice(WRITER_NICE)  # the control loop wins when the cores are busy
    started = time.monotonic()
    stdin = sys.stdin.buffer
    cfg = json.loads(stdin.readline())
    cap, width = int(cfg["capacity"]), int(cfg["width"])
    fd = os.open(cfg["ring"], os.O_RDWR)
    try:
        mm = mmap.mmap(fd, 8 * (HEADER_SLOTS + cap * width))
    finally:
        os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(cfg["ring"])
    hdr = np.frombuffer(mm, np.int64, HEADER_SLOTS)
    rows = np.frombuffer(mm, np.float64, cap * width, 8 * HEADER_SLOTS).reshape(cap, width)
    session = Session(cfg)
    hdr[H_READY] = 1
    in_fd = stdin.fileno()
    os.set_blocking(in_fd, False)
    buf = b""
    eof = False
    flush_s = float(cfg.get("flush_s", 0.5))
    last_t = float(cfg["clock_t0_s"])
    stats_every = STATS_EVERY
    while True:
        written = int(hdr[H_WRITTEN])
        # events first: every string a row up to `written` refers to is in the pipe by now
        while not eof:
            try:
                chunk = os.read(in_fd, 65536)
            except BlockingIOError:
                break
            if not chunk:
                eof = True
                break
            buf += chunk
        if b"\n" in buf:
            *lines, buf = buf.split(b"\n")
            for line in lines:
                if line.strip():
                    with contextlib.suppress(ValueError):
                        session.event(json.loads(line))
        read = int(hdr[H_READ])
        if read < written:
            upto = min(written, read + BATCH_ROWS)
            for n in range(read, upto):
                row = rows[n % cap]
                if int(row[0]) != n:  # (a dropped row left an older one here)
                    continue
                session.row(row)
                last_t = float(row[session.layout["status.t_s"].offset]) \
                    if "status.t_s" in session.layout else last_t
                if session.rows % stats_every == 0:
                    session.stats(hdr, last_t)
            hdr[H_READ] = upto
        elif eof:
            break
        else:
            time.sleep(IDLE_SLEEP_S)
        session.out.maybe_flush(flush_s)
    session._emit_events(None)
    session.stats(hdr, last_t)
    size = session.out.finish()
    print(json.dumps({"bytes": size, "rows": session.rows, "messages": session.out.counts,
                      "dropped_rows": int(hdr[H_DROPPED]),
                      "dropped_events": session.dropped_events,
                      "flushes": session.out.flushes, "wall_s": time.monotonic() - started}))
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
