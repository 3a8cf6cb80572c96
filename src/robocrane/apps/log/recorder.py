"""The cycle side of session logging: a few µs per cycle, never blocking.

:class:`SessionRecorder` copies what one cycle decided and saw into a row of a
ring buffer shared with a writer *process* (:mod:`robocrane.apps.log.writer`):
the controller's state fields in one gather from its state buffer, the
:class:`~robocrane.control.controller.StepStatus` fields (every dataclass field,
so fields added later are logged without an edit here), the operator device's
reading, and in simulation the plant's true pose and tensions. Rare things — panel
commands, mode-change texts, fault texts, simulator events — go to the writer as
JSON lines on a non-blocking pipe.

A process, not a thread: serialising a dozen JSON messages per cycle holds the
interpreter lock, and a writer thread holding it would delay the control loop by
up to the interpreter's switch interval (5 ms). The writer runs on its own core.

Nothing here blocks. When the ring is full (the writer fell ``capacity`` rows
behind) the row is dropped and counted (``on_full="drop"``, the servo loop's
choice); a simulated run, whose clock waits for nobody, may instead wait for room
(``on_full="wait"``). Events that find the pipe full are dropped and counted.
Both counts are written into the log (``/log/stats``) and returned by
:meth:`SessionRecorder.close`.

Killed: the writer sees the pipe close and finishes the file. Killed with it, the
file (``NAME.mcap.part`` until closed) holds everything up to its last periodic
flush (every ``flush_s``, default 0.5 s) and every log verb reads it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import json
import math
import mmap
import os
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from operator import attrgetter
from pathlib import Path
from typing import Any

import numpy as np

from robocrane import _io
from robocrane.apps.log.layout import (
    H_DROPPED,
    H_DROPPED_EVENTS,
    H_READ,
    H_READY,
    H_WRITTEN,
    HEADER_SLOTS,
    Layout,
)
from robocrane.errors import RobocraneError

DEFAULT_CAPACITY = 8192
"""Rows in the ring (8 s at 1 kHz)."""
FLUSH_S = 0.5
"""The writer closes a chunk and flushes the file this often [s] (wall time)."""
WRITER_START_TIMEOUT_S = 20.0
MAX_EVENT_BYTES = 4000
"""Events are written to the pipe whole or not at all (below PIPE_BUF)."""

_perf = time.perf_counter


class LogError(RobocraneError):
    """A session log cannot be written or read."""


#: controller state recorded every cycle: (row field, attribute path on the Controller)
STATE_FIELDS: tuple[tuple[str, str], ...] = (
    ("encoders.raw_counts", "cycle.raw_counts"),
    ("encoders.counts", "cycle.counts"),
    ("lengths.measured", "lengths_meas"),
    ("lengths.speed_measured", "lspeed_meas"),
    ("lengths.setpoint", "lengths_cmd"),
    ("tensions.load_cells", "t_meas"),
    ("tensions.model", "cycle.tensions_cmd"),
    ("tensions.next", "cycle.tensions_next"),
    ("pose.estimate", "pose_est"),
    ("pose.command", "pose_cmd"),
    ("twist.desired", "xi_des"),
    ("twist.chosen", "cycle.xi"),
    ("operator.normalised", "axes"),
)


def _resolve(obj: Any, path: str) -> Any:
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


class OperatorTap:
    """Wraps the controller's operator device and keeps its last reading (and, where the
    device has one, its raw reading) for the recorder; otherwise it is the device."""

    def __init__(self, inner: Any) -> None:
        from robocrane.devices.interfaces import OperatorInput

        self.inner = inner
        self.last = OperatorInput.idle(-math.inf)
        self.raw_size, self.raw = _raw_source(inner)

    def read(self) -> Any:
        r = self.inner.read()
        self.last = r
        return r

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def _raw_source(dev: Any) -> tuple[int, Callable[[], Any] | None]:
    """What a device shows before normalisation: the Stewart joystick's handle
    displacement, the Spaceball's ball counts (the driver keeps them privately)."""
    disp = getattr(dev, "displacement", None)
    if isinstance(disp, np.ndarray) and disp.shape == (6,):
        return 6, lambda: disp
    if isinstance(getattr(dev, "_counts", None), tuple):
        return 6, lambda: dev._counts
    return 0, None


@dataclasses.dataclass
class RecorderReport:
    """What a closed recorder reports."""

    path: str
    cycles: int
    dropped_rows: int
    dropped_events: int
    bytes: int
    messages: dict[str, int]
    writer_wall_s: float

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class SessionRecorder:
    """Records a session of ``ctl`` into an MCAP file (see the module docstring).

    Args:
        path: the ``.mcap`` file (written as ``path.part`` and renamed when closed).
        ctl: the :class:`~robocrane.control.controller.Controller` (its operator device
            is wrapped by an :class:`OperatorTap`).
        kind: ``servo``, ``simulate``, ``demo``, ``replay``.
        metadata: JSON-ready records for the file's metadata section (``session``,
            ``model``, ``hardware_profile``, ``settings``, …).
        plant: the simulated crane (its true pose and tensions are logged).
        on_full: ``"drop"`` or ``"wait"`` when the ring is full.
        force: replace an existing ``path``.
    """

    def __init__(self, path: str | Path, ctl: Any, *, kind: str,
                 metadata: dict[str, Any] | None = None, plant: Any = None,
                 on_full: str = "drop", capacity: int = DEFAULT_CAPACITY,
                 flush_s: float = FLUSH_S, force: bool = False) -> None:
        from robocrane.control.controller import StepStatus

        self.path = _io.claim(path, "overwrite" if force else "error")
        self.part = self.path.with_name(self.path.name + ".part")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.ctl = ctl
        self.on_full = on_full
        self.capacity = cap = int(capacity)
        self.clock = ctl.devices.clock
        self.n = 0
        self.dropped = 0
        self.dropped_events = 0
        self._closed = False
        self._report: RecorderReport | None = None
        # -- the operator device's tap
        dev = ctl.devices.operator
        self.tap = dev if isinstance(dev, OperatorTap) else OperatorTap(dev)
        ctl.devices.operator = self.tap
        # -- the row
        lay = Layout()
        lay.add("cycle", 1, "n")
        lay.add("wall_s", 1)
        lay.add("log_cost_s", 1)
        self._views: list[tuple[str, np.ndarray]] = []
        for name, attr in STATE_FIELDS:
            try:
                v = np.asarray(_resolve(ctl, attr))
            except AttributeError:
                continue  # (a controller without it)
            self._views.append((name, v))
        g0 = lay.width
        for name, v in self._views:
            lay.add(name, v.size, "i" if v.dtype == np.int64 else "f")
        self._gather = (g0, lay.width)
        self._idx = self._gather_index(ctl)
        proto = StepStatus()
        self._scalar_names: list[str] = []
        self._str_names: list[str] = []
        self._array_names: list[str] = []
        for f in dataclasses.fields(StepStatus):
            v = getattr(proto, f.name)
            if isinstance(v, str):
                self._str_names.append(f.name)
            elif isinstance(v, np.ndarray):
                self._array_names.append(f.name)
            elif isinstance(v, bool | int | float | enum.Enum):
                self._scalar_names.append(f.name)
        s0 = lay.width
        for name in self._scalar_names:
            lay.add(f"status.{name}", 1, "n" if isinstance(getattr(proto, name), int) else "f")
        self._scalars = (s0, lay.width)
        self._get_scalars = attrgetter(*self._scalar_names)
        self._str_slots = [lay.add(f"status.{n}", 1, "s").offset for n in self._str_names]
        self._array_slots = [(n, lay.add(f"status.{n}", np.asarray(getattr(proto, n)).size))
                             for n in self._array_names]
        self._op_axes = lay.add("operator.axes", 6).offset
        self._op_t = lay.add("operator.packet_t_s", 1).offset
        self._op_stale = lay.add("operator.stale", 1, "n").offset
        self._op_buttons = lay.add("operator.buttons", 1, "n").offset
        self._op_raw = lay.add("operator.raw", self.tap.raw_size).offset \
            if self.tap.raw_size else -1
        self.plant = plant
        self._true_pose = lay.add("sim.pose", 16).offset if plant is not None else -1
        self._true_tensions = lay.add("sim.tensions", 6).offset if plant is not None else -1
        self.layout = lay
        self.width = w = lay.width
        # -- the ring (a file mapping the writer maps too, then unlinks)
        shm = "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) \
            else None
        fd, ring_path = tempfile.mkstemp(prefix="robocrane-log-", suffix=".ring", dir=shm)
        size = 8 * (HEADER_SLOTS + cap * w)
        try:
            os.ftruncate(fd, size)
            self._mm = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        self._hdr = memoryview(self._mm).cast("B")[: 8 * HEADER_SLOTS].cast("q")
        self._mv = memoryview(self._mm).cast("B")[8 * HEADER_SLOTS:].cast("d")
        self.rows = np.frombuffer(self._mm, np.float64, cap * w, 8 * HEADER_SLOTS).reshape(cap, w)
        self.rows[:] = -1.0  # (touch every page now: no page fault in the cycle)
        self._gviews = [self.rows[i, g0:self._gather[1]] for i in range(cap)]
        self._flat = self._state_flat(ctl)
        self._row_bytes0 = 8 * HEADER_SLOTS
        s0, s1 = self._scalars
        self._scalars_b = 8 * s0
        self._pack_scalars = struct.Struct(f"={s1 - s0}d").pack_into
        assert lay["operator.stale"].offset == self._op_t + 1 \
            and lay["operator.buttons"].offset == self._op_t + 2
        self._pack_op = struct.Struct("=3d").pack_into
        self._pack_head = struct.Struct("=3d").pack_into  # cycle, wall_s, log_cost_s
        self._array_cache: list[tuple[Any, Any]] = [(None, None)] * len(self._array_slots)
        self._last_reading: Any = None
        self._axes_src: Any = None
        self._last_fault: Any = None
        self._last_fault_id = 0.0
        self._strings: dict[str, int] = {"": 0}
        self._buttons_mask = 0.0
        self._mode_events_seen = len(ctl.mode.events)
        self._last_cost = 0.0
        # -- the writer
        self.epoch_ns = time.time_ns()
        self.clock_t0_s = float(self.clock.now())
        crane = ctl.crane
        header = {
            "ring": ring_path, "capacity": cap, "width": w, "layout": lay.as_json(),
            "part": str(self.part), "path": str(self.path), "flush_s": float(flush_s),
            "epoch_ns": self.epoch_ns, "clock_t0_s": self.clock_t0_s, "dt_s": ctl.dt,
            "kind": kind, "metadata": _jsonable(metadata or {}),
            "geometry": {"base_points": crane.base_points.tolist(),
                         "platform_points": crane.platform_points.tolist(),
                         "t_min_n": crane.cables.t_min_n, "t_max_n": crane.cables.t_max_n,
                         "obstacles": [{"name": o.name, "shape": o.shape,
                                        "pose": np.asarray(o.pose).tolist(),
                                        "half_extents_m": np.asarray(o.half_extents_m).tolist()}
                                       for o in crane.obstacles]},
        }
        env = dict(os.environ)
        src = str(Path(__file__).resolve().parents[3])
        env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH")
                                   else "")
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "robocrane.apps.log.writer"], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, env=env, close_fds=True)
        assert self._proc.stdin is not None
        self._fd = self._proc.stdin.fileno()
        data = (json.dumps(header) + "\n").encode()
        try:
            os.write(self._fd, data) if len(data) < 65536 else self._proc.stdin.write(data)
            self._proc.stdin.flush()
        except BrokenPipeError:
            pass
        os.set_blocking(self._fd, False)
        deadline = time.monotonic() + WRITER_START_TIMEOUT_S
        while self._hdr[H_READY] == 0:
            if self._proc.poll() is not None or time.monotonic() > deadline:
                with contextlib.suppress(OSError):
                    os.unlink(ring_path)
                self._proc.kill()
                raise LogError(f"{self.path}: the log writer did not start")
            time.sleep(0.002)

    # -- set-up helpers ------------------------------------------------------------------
    def _state_flat(self, ctl: Any) -> np.ndarray | None:
        try:
            arr = ctl.cycle.pack.array
        except AttributeError:
            return None
        return arr.view(np.float64) if arr.dtype.itemsize % 8 == 0 else None

    def _gather_index(self, ctl: Any) -> np.ndarray | None:
        """Slots of the recorded fields in the controller's state buffer, or None when
        a field is not a contiguous 8-byte view of it (then each is copied)."""
        flat = self._state_flat(ctl)
        if flat is None:
            return None
        base = flat.__array_interface__["data"][0]
        idx = []
        for _name, v in self._views:
            addr = v.__array_interface__["data"][0]
            off, rem = divmod(addr - base, 8)
            if (rem or v.itemsize != 8 or not v.flags.c_contiguous or off < 0
                    or off + v.size > flat.size):
                return None
            idx.append(np.arange(off, off + v.size))
        return np.concatenate(idx) if idx else np.zeros(0, np.int64)

    # -- the cycle side -------------------------------------------------------------------
    def record(self, st: Any, true_pose: Any = None, true_tensions: Any = None) -> None:
        """Log the cycle whose status is ``st`` (call right after ``ctl.step()``)."""
        t0 = _perf()
        n = self.n
        hdr = self._hdr
        cap = self.capacity
        if n - hdr[H_READ] >= cap:
            if self.on_full != "wait" or not self._wait_for_room(n):
                self.dropped += 1
                hdr[H_DROPPED] = self.dropped
                self.n = n + 1
                return
        k = n % cap
        base = k * self.width
        mv = self._mv
        mm = self._mm
        rb = self._row_bytes0 + 8 * base
        flat, idx = self._flat, self._idx
        if idx is not None and flat is not None:
            np.take(flat, idx, out=self._gviews[k], mode="clip")
        else:
            self._copy_views(k)
        self._pack_scalars(mm, rb + self._scalars_b, *self._get_scalars(st))
        for slot, name in zip(self._str_slots, self._str_names, strict=True):
            text = getattr(st, name)
            if text is not self._last_fault:
                self._last_fault = text
                self._last_fault_id = float(self._intern(text))
            mv[base + slot] = self._last_fault_id
        for i, (name, f) in enumerate(self._array_slots):
            a = getattr(st, name)
            src = self._array_cache[i]
            if src[0] is not a:
                src = self._array_cache[i] = (a, _as_source(a))
            if src[1] is not None:
                mv[base + f.offset:base + f.offset + f.size] = src[1]
            else:
                self.rows[k, f.offset:f.offset + f.size] = np.ravel(a)
        r = self.tap.last
        if r is not self._last_reading:
            self._last_reading = r
            self._axes_src = r.axes.data
            b = r.buttons
            self._buttons_mask = float(sum(1 << (i - 1) for i in b if 1 <= i <= 52))
        mv[base + self._op_axes:base + self._op_axes + 6] = self._axes_src
        self._pack_op(mm, rb + 8 * self._op_t, r.t_s, r.stale, self._buttons_mask)
        if self._op_raw >= 0 and self.tap.raw is not None:
            self.rows[k, self._op_raw:self._op_raw + 6] = self.tap.raw()
        if self._true_pose >= 0:
            if true_pose is None:
                true_pose = self.plant.pose()
            if true_tensions is None:
                true_tensions = self.plant.tensions()
            self.rows[k, self._true_pose:self._true_pose + 16] = np.ravel(true_pose)
            self.rows[k, self._true_tensions:self._true_tensions + 6] = true_tensions
        events = self.ctl.mode.events
        if len(events) != self._mode_events_seen:
            for t, text in events[self._mode_events_seen:]:
                self._send({"e": "mode", "cycle": n, "t_s": t, "text": str(text)})
            self._mode_events_seen = len(events)
        self._pack_head(mm, rb, n, t0, self._last_cost)
        hdr[H_WRITTEN] = n + 1
        self.n = n + 1
        self._last_cost = _perf() - t0

    def _copy_views(self, k: int) -> None:
        g0 = self._gather[0]
        row = self.rows[k]
        for name, v in self._views:
            f = self.layout[name]
            row[f.offset:f.offset + f.size] = (v.reshape(-1).view(np.float64)
                                               if v.dtype == np.int64 else v.reshape(-1))
        del g0

    def _wait_for_room(self, n: int) -> bool:
        while n - self._hdr[H_READ] >= self.capacity:
            if self._proc.poll() is not None:
                return False
            time.sleep(0.001)
        return True

    def _intern(self, text: str) -> int:
        sid = self._strings.get(text)
        if sid is None:
            sid = self._strings[text] = len(self._strings)
            self._send({"e": "string", "id": sid, "text": text[:MAX_EVENT_BYTES // 2]})
        return sid

    def _send(self, event: dict[str, Any]) -> bool:
        data = (json.dumps(event, default=_json_default) + "\n").encode()
        if len(data) > MAX_EVENT_BYTES:
            data = (json.dumps({"e": "truncated", "kind": event.get("e", "")}) + "\n").encode()
        try:
            os.write(self._fd, data)
            return True
        except (BlockingIOError, BrokenPipeError, OSError):
            self.dropped_events += 1
            self._hdr[H_DROPPED_EVENTS] = self.dropped_events
            return False

    def command(self, name: str, accepted: bool, source: str = "panel") -> None:
        """Log a command applied to the controller now (before the next cycle's step)."""
        self._send({"e": "command", "cycle": self.n, "t_s": float(self.clock.now()),
                    "name": str(name), "accepted": bool(accepted), "source": source})

    def sim_event(self, kind: str, value: Any) -> None:
        """Log something done to the simulated crane (a fault injected, a wrench)."""
        self._send({"e": "sim", "cycle": self.n, "t_s": float(self.clock.now()),
                    "kind": kind, "value": value})

    # -- the end ------------------------------------------------------------------------
    def close(self, timeout_s: float | None = None) -> RecorderReport:
        """Let the writer finish the file; returns its report (the file is then at
        :attr:`path`)."""
        if self._report is not None:
            return self._report
        self._closed = True
        os.set_blocking(self._fd, True)
        with contextlib.suppress(OSError):
            os.write(self._fd, (json.dumps({"e": "end", "cycle": self.n}) + "\n").encode())
        assert self._proc.stdin is not None
        with contextlib.suppress(OSError):
            self._proc.stdin.close()
        self._proc.stdin = None
        behind = self.n - int(self._hdr[H_READ])
        limit = timeout_s if timeout_s is not None else 60.0 + behind * 1e-3
        try:
            out, _ = self._proc.communicate(timeout=limit)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            out, _ = self._proc.communicate()
        info: dict[str, Any] = {}
        for line in out.decode(errors="replace").splitlines():
            with contextlib.suppress(ValueError):
                info = json.loads(line)
        self._release()
        if self._proc.returncode != 0 or not info:
            raise LogError(f"{self.path}: the log writer failed (status "
                           f"{self._proc.returncode}); what it wrote is in {self.part}")
        self._report = RecorderReport(
            path=str(self.path), cycles=self.n, dropped_rows=self.dropped,
            dropped_events=self.dropped_events + int(info.get("dropped_events", 0)),
            bytes=int(info.get("bytes", 0)), messages=dict(info.get("messages", {})),
            writer_wall_s=float(info.get("wall_s", 0.0)))
        return self._report

    def _release(self) -> None:
        self._gviews = []
        del self.rows
        self._hdr.release()
        self._mv.release()
        with contextlib.suppress(BufferError):
            self._mm.close()

    def __enter__(self) -> SessionRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RecordedController:
    """A controller whose steps and commands are logged: it is ``ctl`` in every other
    respect (the servo loop runs it unchanged)."""

    def __init__(self, ctl: Any, recorder: SessionRecorder, source: str = "panel") -> None:
        self.__dict__["_ctl"] = ctl
        self.__dict__["_rec"] = recorder
        self.__dict__["_source"] = source

    def step(self) -> Any:
        st = self._ctl.step()
        self._rec.record(st)
        return st

    def command(self, name: str) -> bool:
        ok = self._ctl.command(name)
        self._rec.command(name, ok, self._source)
        return bool(ok)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._ctl, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self._ctl, name, value)


def _as_source(a: Any) -> Any:
    """A memoryview to copy ``a`` from (a contiguous float64 vector), else None."""
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 1 \
            and a.flags.c_contiguous:
        return a.data
    return None


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, frozenset | set | tuple):
        return sorted(o) if isinstance(o, frozenset | set) else list(o)
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return dataclasses.asdict(o)
    return str(o)


def _jsonable(data: Any) -> Any:
    return json.loads(json.dumps(data, default=_json_default))


__all__ = ["LogError", "OperatorTap", "RecordedController", "RecorderReport",
           "SessionRecorder"]
