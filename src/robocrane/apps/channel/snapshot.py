"""The controller's picture for the panel: a shared-memory ring the cycle writes into and
another process reads, so that nothing the panel does can make a cycle wait.

One file mapping (in the private runtime directory), in four parts:

* a header of int64 slots (:data:`H_ROWS` rows written, :data:`H_CYCLES` cycles timed,
  :data:`H_OVERRUNS` overruns counted, the text block's sequence number and length…);
* a text block: JSON of what changes rarely (the fault's text, the tool, the last mode
  events), written under a sequence lock only when it changed;
* the snapshot rows: :data:`SNAPSHOT_FIELDS` of the controller's state, one row every
  ``every`` cycles (by default 50 per second);
* the timing ring: every cycle's start-to-start period and step time, so the reader
  computes exact medians, p99 and maxima over any window it likes.

The cycle side (:class:`SnapshotWriter`) stores a few floats per cycle and copies one row
per publication; a reader (:class:`SnapshotReader`) copies what it wants out of the
mapping and never writes to it.
"""

from __future__ import annotations

import json
import mmap
import os
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np

from robocrane.apps.log.layout import Layout

MAGIC = 0x52434E50  # "RCNP"
(H_MAGIC, H_WIDTH, H_CAPACITY, H_TIMING_CAPACITY, H_ROWS, H_CYCLES, H_OVERRUNS,
 H_TEXT_SEQ, H_TEXT_LEN, H_HEARTBEAT_NS, H_CLOSED) = range(11)
HEADER_SLOTS = 16
TEXT_BYTES = 16384
DEFAULT_CAPACITY = 4096
"""Snapshot rows in the ring (82 s at 50 per second)."""
DEFAULT_TIMING_CAPACITY = 65536
"""Cycles in the timing ring (65 s at 1 kHz)."""

#: the row: (name, size); scalars first (one struct store), then the arrays
SNAPSHOT_SCALARS: tuple[str, ...] = (
    "cycle", "t_s", "wall_s", "mode", "frame", "rate", "force_setpoint_n", "stiffness_n_m",
    "stiffness_nm_rad", "force_z_n", "min_margin_n", "limiting_cable", "stale_input",
    "active", "step_fraction", "qp_ok", "translate_only", "translate_axis", "fault")
SNAPSHOT_ARRAYS: tuple[tuple[str, str, int], ...] = (
    # (row field, attribute path on the Controller, size)
    ("pose_est", "pose_est", 16),
    ("pose_cmd", "pose_cmd", 16),
    ("lengths_cmd", "lengths_cmd", 6),
    ("lengths_meas", "lengths_meas", 6),
    ("t_meas", "t_meas", 6),
    ("tensions_cmd", "cycle.tensions_cmd", 6),
    ("twist", "cycle.xi", 6),
)
SNAPSHOT_FIELDS = SNAPSHOT_SCALARS + tuple(name for name, _a, _n in SNAPSHOT_ARRAYS)


def snapshot_layout() -> Layout:
    """The row's layout (:data:`SNAPSHOT_SCALARS`, then :data:`SNAPSHOT_ARRAYS`)."""
    lay = Layout()
    for name in SNAPSHOT_SCALARS:
        lay.add(name, 1)
    for name, _attr, n in SNAPSHOT_ARRAYS:
        lay.add(name, n)
    return lay


def _resolve(obj: Any, path: str) -> Any:
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def _sizes(capacity: int, width: int, timing_capacity: int) -> tuple[int, int, int, int]:
    text0 = 8 * HEADER_SLOTS
    rows0 = text0 + TEXT_BYTES
    timing0 = rows0 + 8 * capacity * width
    return text0, rows0, timing0, timing0 + 16 * timing_capacity


class SnapshotWriter:
    """The cycle's side (see the module docstring).

    Args:
        path: the mapping's file (created, replaced).
        ctl: the controller whose views are copied.
        every: a snapshot row every this many cycles.
        capacity, timing_capacity: rows and timed cycles kept.
    """

    def __init__(self, path: str | Path, ctl: Any, *, every: int = 20,
                 capacity: int = DEFAULT_CAPACITY,
                 timing_capacity: int = DEFAULT_TIMING_CAPACITY) -> None:
        self.path = Path(path)
        self.every = max(1, int(every))
        self.layout = lay = snapshot_layout()
        self.width = w = lay.width
        self.capacity = cap = int(capacity)
        self.timing_capacity = tcap = int(timing_capacity)
        text0, rows0, timing0, size = _sizes(cap, w, tcap)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.ftruncate(fd, size)
            self._mm = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        self._hdr = memoryview(self._mm).cast("B")[: 8 * HEADER_SLOTS].cast("q")
        self._text0 = text0
        self._rows = np.frombuffer(self._mm, np.float64, cap * w, rows0).reshape(cap, w)
        self._timing = memoryview(self._mm).cast("B")[timing0:size].cast("d")
        self._rows[:] = 0.0  # (every page touched now, not in a cycle)
        self._timing[:] = np.zeros(2 * tcap).data
        hdr = self._hdr
        hdr[H_WIDTH], hdr[H_CAPACITY], hdr[H_TIMING_CAPACITY] = w, cap, tcap
        self._pack = struct.Struct(f"={len(SNAPSHOT_SCALARS)}d").pack_into
        self._rows0 = rows0
        self._arrays = [(lay[name].offset, np.asarray(_resolve(ctl, attr)).reshape(-1))
                        for name, attr, _n in SNAPSHOT_ARRAYS]
        self._row_views = [[self._rows[k, off:off + a.size] for off, a in self._arrays]
                           for k in range(cap)]
        self.ctl = ctl
        self.dt = float(ctl.dt)
        self._clock = ctl.devices.clock
        self._perf = time.perf_counter
        self._timings: memoryview | None = None
        self._n_rows = 0
        self._n_cycles = 0
        self._countdown = 0
        self._last_perf = 0.0
        self._grid0 = 0.0
        self.overruns = 0
        self._events_seen = -1
        self._fault_seen: object = None
        self._extra: dict[str, Any] = {}
        self._extra_changed = True
        hdr[H_MAGIC] = MAGIC

    # -- the cycle's call ------------------------------------------------------------------
    def cycle(self, st: Any) -> None:
        """Time this cycle; every ``every`` cycles publish a row (call after the step)."""
        now = self._perf()
        k = self._n_cycles
        tm = self._timing
        i = 2 * (k % self.timing_capacity)
        if self._timings is None:
            self._timings = st.timings_s.data.cast("B").cast("d")
        tm[i] = now - self._last_perf if k else 0.0
        tm[i + 1] = self._timings[len(self._timings) - 1]
        self._last_perf = now
        # an overrun: the cycle ended after the next one should have started
        t = self._clock.now()
        if k == 0:
            self._grid0 = t
        else:
            late = t - (self._grid0 + k * self.dt)
            if late > self.dt:
                self.overruns += 1
                self._hdr[H_OVERRUNS] = self.overruns
                if late > 2.0 * self.dt:  # (the loop resumed on a later grid)
                    self._grid0 = t - k * self.dt
        self._n_cycles = k + 1
        self._hdr[H_CYCLES] = k + 1
        self._countdown -= 1
        if self._countdown <= 0:
            self._countdown = self.every
            self._publish(st)

    def _publish(self, st: Any) -> None:
        ctl = self.ctl
        ms = ctl.mode
        n = self._n_rows
        k = n % self.capacity
        self._pack(self._mm, self._rows0 + 8 * k * self.width,
                   float(ctl.number), st.t_s, self._perf(), float(st.mode), float(st.frame),
                   st.rate, ms.force_setpoint_n, ms.stiffness_n_m, ms.stiffness_nm_rad,
                   st.force_z_n, st.min_margin_n, float(st.limiting_cable),
                   float(st.stale_input), float(st.active), st.step_fraction,
                   float(st.qp_ok), float(ms.translate_only), float(ms.translate_axis),
                   1.0 if st.fault else 0.0)
        for view, (_off, a) in zip(self._row_views[k], self._arrays, strict=True):
            view[:] = a
        self._n_rows = n + 1
        self._hdr[H_ROWS] = n + 1
        self._hdr[H_HEARTBEAT_NS] = time.monotonic_ns()
        events = ms.events
        if len(events) != self._events_seen or st.fault is not self._fault_seen \
                or self._extra_changed:
            self._events_seen = len(events)
            self._fault_seen = st.fault
            self._extra_changed = False
            self.write_text({"fault": st.fault, "tool": ms.tool,
                             "events": [[t, e] for t, e in events[-12:]], **self._extra})

    def set_extra(self, **fields: Any) -> None:
        """Fields added to the text block (the demo's script state, the channel's
        clients); written at the next publication."""
        self._extra.update(fields)
        self._extra_changed = True

    def write_text(self, data: dict[str, Any]) -> None:
        """The text block (a sequence lock: odd while writing)."""
        raw = json.dumps(data, default=str).encode()[:TEXT_BYTES]
        hdr = self._hdr
        hdr[H_TEXT_SEQ] += 1
        self._mm[self._text0:self._text0 + len(raw)] = raw
        hdr[H_TEXT_LEN] = len(raw)
        hdr[H_TEXT_SEQ] += 1

    # -- statistics for `ctl status` ---------------------------------------------------------
    def timing_stats(self, window_s: float = 10.0) -> dict[str, Any]:
        return timing_stats(self._timing, self._n_cycles, self.timing_capacity, self.dt,
                            window_s, self.overruns)

    def close(self) -> None:
        """Mark the mapping closed and remove its file (readers keep their mapping)."""
        try:
            self._hdr[H_CLOSED] = 1
        except ValueError:
            return
        self._row_views = []
        del self._rows
        self._hdr.release()
        self._timing.release()
        self._timings = None
        try:
            self._mm.close()
        except BufferError:
            pass
        try:
            self.path.unlink()
        except OSError:
            pass


def timing_stats(timing: Any, n_cycles: int, capacity: int, dt: float, window_s: float,
                 overruns: int) -> dict[str, Any]:
    """Median, p99 and maximum of the control period and of the step time over the last
    ``window_s`` of a timing ring [µs], and the overruns."""
    n = min(n_cycles - 1, capacity, max(1, round(window_s / dt)))
    out: dict[str, Any] = {"cycles": n_cycles, "overruns": overruns, "window_cycles": max(n, 0)}
    if n <= 0:
        return out
    arr = np.frombuffer(timing, np.float64).reshape(-1, 2)
    idx = (np.arange(n_cycles - n, n_cycles)) % capacity
    sel = arr[idx]
    for j, name in enumerate(("period", "step")):
        v = sel[:, j] * 1e6
        out[f"{name}_median_us"] = float(np.median(v))
        out[f"{name}_p99_us"] = float(np.percentile(v, 99))
        out[f"{name}_max_us"] = float(v.max())
    return out


class SnapshotReader:
    """A reader of a :class:`SnapshotWriter`'s mapping (another process)."""

    def __init__(self, path: str | Path, dt: float) -> None:
        self.path = Path(path)
        fd = os.open(self.path, os.O_RDONLY)
        try:
            size = os.fstat(fd).st_size
            self._mm = mmap.mmap(fd, size, prot=mmap.PROT_READ)
        finally:
            os.close(fd)
        hdr = np.frombuffer(self._mm, np.int64, HEADER_SLOTS, 0)
        self._hdr = hdr
        if int(hdr[H_MAGIC]) != MAGIC:
            raise ValueError(f"{self.path}: not a robocrane snapshot")
        self.width = w = int(hdr[H_WIDTH])
        self.capacity = cap = int(hdr[H_CAPACITY])
        self.timing_capacity = tcap = int(hdr[H_TIMING_CAPACITY])
        text0, rows0, timing0, size = _sizes(cap, w, tcap)
        self._text0 = text0
        self._rows = np.frombuffer(self._mm, np.float64, cap * w, rows0).reshape(cap, w)
        self._timing = np.frombuffer(self._mm, np.float64, 2 * tcap, timing0)
        self.layout = snapshot_layout()
        self.dt = float(dt)
        self._text_cache: tuple[int, dict[str, Any]] = (-1, {})

    @property
    def rows_written(self) -> int:
        return int(self._hdr[H_ROWS])

    @property
    def closed(self) -> bool:
        return bool(self._hdr[H_CLOSED])

    @property
    def heartbeat_age_s(self) -> float:
        """Seconds since the cycle last published (inf before the first row)."""
        ns = int(self._hdr[H_HEARTBEAT_NS])
        return (time.monotonic_ns() - ns) * 1e-9 if ns else float("inf")

    def rows_since(self, n0: int, limit: int | None = None) -> tuple[np.ndarray, int]:
        """Copies of the rows written since row ``n0`` (at most ``limit``, the newest),
        and the count written; rows the ring has already overwritten are skipped."""
        n1 = self.rows_written
        lo = max(n0, n1 - self.capacity + 8)
        if limit is not None:
            lo = max(lo, n1 - limit)
        if lo >= n1:
            return np.zeros((0, self.width)), n1
        idx = np.arange(lo, n1) % self.capacity
        out = self._rows[idx].copy()
        # (a row overwritten while copied belongs to a ring lapped: drop those)
        n2 = self.rows_written
        lapped = n2 - self.capacity + 8 - lo
        if lapped > 0:
            out = out[lapped:]
        return out, n1

    def latest(self) -> dict[str, Any] | None:
        """The newest row decoded (None before the first)."""
        rows, _n = self.rows_since(self.rows_written - 1)
        return self.layout.decode(rows[-1]) if len(rows) else None

    def text(self) -> dict[str, Any]:
        """The text block (the last good copy if it is being written)."""
        for _ in range(5):
            s0 = int(self._hdr[H_TEXT_SEQ])
            if s0 == self._text_cache[0]:
                return self._text_cache[1]
            if s0 % 2:
                time.sleep(0.0005)
                continue
            n = int(self._hdr[H_TEXT_LEN])
            raw = bytes(self._mm[self._text0:self._text0 + n])
            if int(self._hdr[H_TEXT_SEQ]) == s0:
                try:
                    data = json.loads(raw)
                except ValueError:
                    continue
                self._text_cache = (s0, data)
                return dict(data)
        return self._text_cache[1]

    def timing_stats(self, window_s: float = 10.0) -> dict[str, Any]:
        return timing_stats(self._timing, int(self._hdr[H_CYCLES]), self.timing_capacity,
                            self.dt, window_s, int(self._hdr[H_OVERRUNS]))

    def close(self) -> None:
        del self._rows, self._timing, self._hdr
        try:
            self._mm.close()
        except BufferError:
            pass


__all__ = ["SNAPSHOT_FIELDS", "SnapshotReader", "SnapshotWriter", "snapshot_layout",
           "timing_stats"]
