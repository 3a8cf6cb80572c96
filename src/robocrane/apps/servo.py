"""Drop-in servo mode: the controller on the devices a hardware profile names, in a
host loop paced by the devices' clock (``robocrane servo``).

:func:`open_controller` builds the model, the devices and the controller from a
profile; :func:`run_servo` runs the loop until a duration ends or Ctrl-C, printing a
status line now and then; :func:`stop_servo` is its end in every case: the stop
command, the six drives brought to rest together, then disabled.

Real time (:class:`RealtimeOptions`, ``robocrane servo --rt-priority N --cpu K
--lock-memory``): the loop thread can ask for ``SCHED_FIFO`` at a priority, be
pinned to one CPU, and lock the process's memory (``mlockall``) so no page fault
stalls it; each is reported as applied or, where the system refuses (no
``CAP_SYS_NICE`` / ``rtprio`` limit, no ``CAP_IPC_LOCK`` / ``memlock`` limit), with
what to change — the loop then runs without it. Every run keeps
:class:`LoopStats`: the period histogram (start to start), the overrun counter
(cycles whose work ended after the next cycle's start), cycles late by more
than a period, and the periods skipped: a loop that falls more than a period
behind resumes on its period grid rather than running the missed cycles back
to back (each cycle acts on the present, a burst of stale ones helps nothing).
All are reported in the status lines and at exit. Status times are seconds
since the loop started.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

from robocrane.errors import RobocraneError

HIST_BIN_S: Final = 10e-6
"""Width of a period-histogram bin [s]."""
HIST_MAX_S: Final = 0.1
"""Periods beyond this land in the last bin [s] (the maximum is kept exactly)."""
DISABLE_CONFIRM_S: Final = 0.5
""":func:`stop_servo` waits this long for drives that confirm their state (CANopen)
to report disabled, re-sending the command meanwhile."""
MCL_CURRENT: Final = 1
MCL_FUTURE: Final = 2


@dataclass(frozen=True)
class RealtimeOptions:
    """What the loop thread asks the operating system for.

    Attributes:
        priority: ``SCHED_FIFO`` priority 1..99 of the loop thread, or None.
        cpu: the CPU to pin the loop thread to, or None.
        lock_memory: ``mlockall(MCL_CURRENT | MCL_FUTURE)``.
    """

    priority: int | None = None
    cpu: int | None = None
    lock_memory: bool = False

    def __post_init__(self) -> None:
        if self.priority is not None and not 1 <= self.priority <= 99:
            raise RobocraneError(f"--rt-priority must be 1..99, got {self.priority}")
        if self.cpu is not None and not 0 <= self.cpu < (os.cpu_count() or 1):
            raise RobocraneError(f"--cpu must be 0..{(os.cpu_count() or 1) - 1}, got {self.cpu}")

    @property
    def any(self) -> bool:
        return self.priority is not None or self.cpu is not None or self.lock_memory


def keep_off_loop_cpu(opts: RealtimeOptions) -> str | None:
    """Move the calling thread, and so every process it starts from now on (the panel,
    the session writer), off the CPU the loop will be pinned to (``opts.cpu``), so that
    the loop has that CPU to itself — the configuration the panel's benchmark measures.
    Call it before starting them; :func:`apply_realtime` then pins the loop thread to its
    CPU. Returns a line saying what was done, or None when the loop is not pinned."""
    if opts.cpu is None:
        return None
    rest = set(os.sched_getaffinity(0)) - {opts.cpu}
    if not rest:
        return f"CPU {opts.cpu} is the only one this process may use: the loop shares it"
    try:
        os.sched_setaffinity(0, rest)
    except OSError as exc:
        return f"the other processes not kept off CPU {opts.cpu}: {exc.strerror}"
    on = ",".join(str(c) for c in sorted(rest))
    return f"the other processes kept off CPU {opts.cpu} (on {on})"


def apply_realtime(opts: RealtimeOptions) -> list[str]:
    """Apply ``opts`` to the calling thread and process; one line per request saying
    what was applied, or why not and how to allow it (never raises for a refusal)."""
    out: list[str] = []
    if opts.cpu is not None:
        try:
            os.sched_setaffinity(0, {opts.cpu})
            out.append(f"pinned to CPU {opts.cpu}")
        except OSError as exc:
            out.append(f"not pinned to CPU {opts.cpu}: {exc.strerror} (is it online and in this "
                       "process's cpuset?)")
    if opts.priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(opts.priority))
            out.append(f"SCHED_FIFO priority {opts.priority}")
        except (OSError, AttributeError) as exc:
            why = getattr(exc, "strerror", None) or str(exc)
            out.append(f"no SCHED_FIFO priority {opts.priority}: {why}; allow it with "
                       "CAP_SYS_NICE (setcap cap_sys_nice+ep on the interpreter) or an "
                       "'rtprio' limit in /etc/security/limits.conf")
    if opts.lock_memory:
        name = ctypes.util.find_library("c") or "libc.so.6"
        try:
            libc = ctypes.CDLL(name, use_errno=True)
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                err = ctypes.get_errno()
                raise OSError(err, os.strerror(err))
            out.append("memory locked (mlockall)")
        except (OSError, AttributeError) as exc:
            why = getattr(exc, "strerror", None) or str(exc)
            out.append(f"memory not locked: {why}; allow it with CAP_IPC_LOCK or a 'memlock' "
                       "limit (ulimit -l unlimited)")
    return out


@dataclass
class LoopStats:
    """Timing of the host loop, kept without allocating in the loop.

    Attributes:
        period_s: the nominal period [s].
        cycles: periods measured (start to start).
        overruns: cycles whose work ended after the next cycle's scheduled start.
        late: periods longer than twice the nominal one (a cycle late by more than a period).
        skipped: periods the loop dropped after falling more than a period behind (it
            resumes on the period grid instead of running the missed cycles back to back).
        max_s: the longest period [s]; ``max_at_s``: when it ended [s since the start].
        hist: period histogram, bins of :data:`HIST_BIN_S` up to :data:`HIST_MAX_S`.
    """

    period_s: float
    cycles: int = 0
    overruns: int = 0
    late: int = 0
    skipped: int = 0
    max_s: float = 0.0
    max_at_s: float = 0.0
    t0_s: float = 0.0
    hist: list[int] = field(default_factory=lambda: [0] * (int(HIST_MAX_S / HIST_BIN_S) + 1))
    _last: float = -math.inf

    def record(self, t_start: float, t_done: float, t_next: float) -> None:
        """One cycle: it started at ``t_start``, ended its work at ``t_done`` and the next
        is due at ``t_next`` [s]."""
        if t_done > t_next:
            self.overruns += 1
        last = self._last
        self._last = t_start
        if last == -math.inf:
            return
        p = t_start - last
        self.cycles += 1
        if p > self.max_s:
            self.max_s = p
            self.max_at_s = t_start - self.t0_s
        if p > 2.0 * self.period_s:
            self.late += 1
        k = int(p / HIST_BIN_S)
        hist = self.hist
        hist[k if k < len(hist) else len(hist) - 1] += 1

    def percentile_s(self, q: float) -> float:
        """The ``q``-th percentile (0..100) of the period, to :data:`HIST_BIN_S` [s]."""
        if self.cycles == 0:
            return math.nan
        want = q / 100.0 * self.cycles
        acc = 0
        for k, n in enumerate(self.hist):
            acc += n
            if acc >= want and n:
                return min((k + 0.5) * HIST_BIN_S, self.max_s)
        return self.max_s

    def summary(self) -> dict[str, float | int]:
        """The figures of the run [ms]."""
        return {"cycles": self.cycles, "overruns": self.overruns, "late": self.late,
                "skipped": self.skipped,
                "period_median_ms": round(self.percentile_s(50) * 1e3, 3),
                "period_p99_ms": round(self.percentile_s(99) * 1e3, 3),
                "period_p999_ms": round(self.percentile_s(99.9) * 1e3, 3),
                "period_max_ms": round(self.max_s * 1e3, 3),
                "period_max_at_s": round(self.max_at_s, 3)}

    def histogram(self, bin_ms: float = 0.1) -> list[tuple[float, int]]:
        """``(bin start [ms], count)`` of the non-empty bins, coarsened to ``bin_ms``."""
        step = max(1, round(bin_ms * 1e-3 / HIST_BIN_S))
        out = []
        for k in range(0, len(self.hist), step):
            n = sum(self.hist[k:k + step])
            if n:
                out.append((round(k * HIST_BIN_S * 1e3, 3), n))
        return out


CycleHook = Callable[[Any, Any], None]
"""Called as ``hook(ctl, status)`` once per cycle, right after the step and before the
loop sleeps (the command channel: it drains commands and publishes a snapshot); it must
not raise and must return quickly."""


def freeze_heap() -> None:
    """Collect once, then exempt everything allocated so far from the collector.

    Start-up leaves a large heap (numba, MuJoCo, canopen, numpy objects); a
    full collection traverses all of it and stalls every thread for 60-150 ms
    on the project's machine, longer than a drive's heartbeat timeout. Frozen,
    those objects are never traversed again: collections only see what the
    loop itself allocates, which is little. Call it once the devices are open
    and the controller has started, before the real-time loop.
    """
    gc.collect()
    gc.freeze()


def open_controller(model: str, hw: str, payload_kg: float, solver: str, *,
                    can_interface: str | None = None, can_channel: str | None = None
                    ) -> tuple[Any, Any, Any]:
    """``(crane, profile, controller)`` for a model, a hardware profile (name or path), the
    payload the controller is told of, and a solver profile; ``can_interface`` /
    ``can_channel`` override the profile's ``[drives]`` bus (a run's own group)."""
    from robocrane.control.controller import Controller
    from robocrane.control.settings import settings_from_profile
    from robocrane.devices.open import open_devices
    from robocrane.model import load_crane

    crane = load_crane(model)
    profile = load_profile(hw, can_interface, can_channel)
    devices = open_devices(profile, crane, payload_mass=payload_kg)
    try:
        settings = settings_from_profile(profile, crane)
        ctl = Controller(crane, devices, solver, settings, payload_kg)
    except BaseException:
        devices.close()
        raise
    return crane, profile, ctl


def load_profile(hw: str, can_interface: str | None = None,
                 can_channel: str | None = None) -> Any:
    """A hardware profile, with its CAN bus overridden if asked."""
    from dataclasses import replace

    from robocrane.hwprofile import HardwareProfileError, load_hw_profile

    profile = load_hw_profile(hw)
    if can_interface is None and can_channel is None:
        return profile
    co = profile.drives.canopen
    if co is None:
        raise HardwareProfileError(profile.source, "drives.backend",
                                   "--can-interface/--can-channel need canopen drives")
    co = replace(co, interface=can_interface or co.interface, channel=can_channel or co.channel)
    return replace(profile, drives=replace(profile.drives, canopen=co))


def run_servo(ctl: Any, profile: Any, *, duration_s: float | None = None, servo_on: bool = False,
              print_every_s: float = 1.0, json_lines: bool = False,
              realtime: RealtimeOptions | None = None,
              on_cycle: Callable[[float], None] | None = None,
              stats_out: list[LoopStats] | None = None, warmup_s: float = 0.0,
              hooks: Sequence[CycleHook] = ()) -> int:
    """The host loop: one :meth:`~robocrane.control.Controller.step` per period on the
    devices' clock until ``duration_s`` (None: until Ctrl-C), then :func:`stop_servo`.

    Args:
        realtime: scheduling, CPU and memory locking for the loop thread.
        on_cycle: called with the time since the start before each step (benchmarks).
        stats_out: the run's :class:`LoopStats` is appended to it.
        warmup_s: cycles in the ``warmup_s`` seconds after the first cycle are not
            counted, nor is the first (benchmarks: the first cycle loads the compiled
            kernels, or compiles them after a change to the control code).
        hooks: each is called after every step (:data:`CycleHook`: the command
            channel).

    Raises:
        RobocraneError: ``servo_on`` while the drives have no valid position
            reference (the message says how to make one); the devices are closed.
    """
    clock = ctl.devices.clock
    problem = getattr(ctl.devices, "reference_problem", "")
    if problem:
        if servo_on:
            _close(ctl)
            raise RobocraneError(f"servo-on refused: {problem}")
        print(f"robocrane servo: servo-on will be refused: {problem}", file=sys.stderr)
    ctl.start()
    notes = apply_realtime(realtime) if realtime is not None and realtime.any else []
    freeze_heap()
    if servo_on:
        ctl.command("servo")
    dt = ctl.dt
    stats = LoopStats(dt)
    if stats_out is not None:
        stats_out.append(stats)
    t0 = t_next = clock.now()
    stats.t0_s = t0
    t_end = None if duration_s is None else t_next + duration_s
    last_print = -math.inf
    seen = -math.inf
    counted_from: float | None = None
    print(f"robocrane servo: {profile.name} ({profile.source}), period {dt * 1000:.1f} ms; "
          "Ctrl-C stops (zero commands, drives disabled)", file=sys.stderr)
    for line in notes:
        print(f"robocrane servo: real time: {line}", file=sys.stderr)
    try:
        while t_end is None or t_next < t_end:
            t_start = clock.now()
            if on_cycle is not None:
                on_cycle(t_start - t0)
            st = ctl.step()
            for hook in hooks:
                hook(ctl, st)
            now = clock.now()
            if now - last_print >= print_every_s:
                last_print = now
                _print_status(ctl, st, now - t0, stats, json_lines)
                seen = _print_notices(ctl.devices.operator, seen)
            t_next += dt
            t_done = clock.now()
            if counted_from is None:
                counted_from = t_done + warmup_s if warmup_s > 0 else t_start
            counted = t_start >= counted_from
            if counted:
                stats.record(t_start, t_done, t_next)
            if t_done > t_next + dt:  # more than a period behind: resume on the grid
                missed = int((t_done - t_next) / dt)
                t_next += missed * dt
                stats.skipped += missed if counted else 0
            clock.sleep_until(t_next)
    except KeyboardInterrupt:
        pass
    finally:
        stop_servo(ctl, t_next)
        summary = stats.summary()
        hist = stats.histogram(0.5)
        if json_lines:
            print(json.dumps({"loop": summary, "period_histogram_ms": hist}), flush=True)
        print("robocrane servo: loop " + ", ".join(f"{k} {v}" for k, v in summary.items()),
              file=sys.stderr)
        print("robocrane servo: period histogram (ms from: cycles) "
              + ", ".join(f"{ms:g}: {n}" for ms, n in hist), file=sys.stderr)
    return 0


def _print_status(ctl: Any, st: Any, t_rel: float, stats: LoopStats, json_lines: bool) -> None:
    xyz = ctl.pose_est[:3, 3]
    if json_lines:
        row = {k: v for k, v in st.as_dict().items() if k != "timings_us"}
        row["t_s"] = round(t_rel, 3)
        row["position_m"] = [round(float(v), 5) for v in xyz]
        row["overruns"] = stats.overruns
        row["period_max_ms"] = round(stats.max_s * 1e3, 3)
        print(json.dumps(row), flush=True)
    else:
        print(f"{t_rel:9.2f} s  {st.mode.name.lower():9s} rate {st.rate:.1f}  at "
              f"({xyz[0]:+.3f}, {xyz[1]:+.3f}, {xyz[2]:+.3f}) m  margin "
              f"{st.min_margin_n:8.0f} N{'  STALE' if st.stale_input else ''}  "
              f"overruns {stats.overruns}  {st.fault}", flush=True)


def _print_notices(operator: Any, last_t: float) -> float:
    """The operator device's notices newer than ``last_t`` (a daemon not running, a ball
    lost) to stderr; returns the newest one's time."""
    for n in list(getattr(operator, "notices", ())):
        t = float(getattr(n, "t_s", -math.inf))
        if t > last_t:
            print(f"robocrane servo: operator: {n.kind}: {n.detail}", file=sys.stderr)
            last_t = t
    return last_t


def _close(ctl: Any) -> None:
    close = getattr(ctl.devices, "close", None)
    if close is not None:
        close()


def stop_servo(ctl: Any, t_next: float) -> None:
    """The servo command's end: the stop command, then cycles until the controller has
    brought the platform to rest under control, the six drives to rest together and
    disabled them (each within ``STOP_TIMEOUT_S`` at the latest; after a latched fault,
    which ignores the stop, until the fault's halt has brought them to rest), then the
    drives disabled once more whatever happened, so that the command never leaves a
    drive enabled — and never removes torque from a drum still turning before the
    timeout. ``t_next``: the
    next cycle's start on the devices' clock."""
    from robocrane.control.controller import STOP_TIMEOUT_S

    clock = ctl.devices.clock
    dt = ctl.dt
    ctl.command("stop")
    deadline = clock.now() + 2.0 * STOP_TIMEOUT_S + 0.5  # (to rest, then the halt)
    try:
        ctl.step()  # (a fresh drive status)
        while (ctl.disable_pending or not ctl.drives_at_rest) and clock.now() < deadline:
            ctl.step()
            t_next += dt
            clock.sleep_until(t_next)
    finally:
        drives = ctl.devices.drives
        drives.disable()
        confirm = getattr(drives, "wait_disabled", None)
        if confirm is not None:  # CANopen: until every drive says it is disabled
            confirm(DISABLE_CONFIRM_S)
