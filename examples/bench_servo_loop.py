"""Servo-loop timing: ``robocrane servo``'s host loop on the simulated crane, paced in
real time, with a CPU-bound background load on the other core — without and with the
real-time options (SCHED_FIFO priority, a CPU of its own, locked memory), in one run.

Each configuration runs in a fresh process (scheduling settings belong to a thread,
locked memory to a process): the controller at 1 kHz in servo mode, the platform
moved to and fro by a slow automatic twist, for ``--duration`` seconds after a 2 s
warm-up. The table
gives the period (start to start) median, p99, p99.9 and maximum, the overruns
(cycles whose work ended after the next cycle's start) and the cycles late by more
than a period, and what the operating system granted.

    python examples/bench_servo_loop.py                  # a 2 s smoke run (what CI runs)
    python examples/bench_servo_loop.py --duration 600   # the 10-minute benchmark

A benchmark is a program, not a test: nothing here fails on a figure.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import tomllib
from typing import Any

WARMUP_S = 2.0
"""Seconds at the start not counted: the first cycles load the compiled kernels (from
the cache; compiling them afresh, after a change to the control code, takes longer)."""
CONFIGS = {
    "default": [],
    "realtime": ["--rt-priority", "80", "--cpu", "{servo_cpu}", "--lock-memory"],
}


def child(args: argparse.Namespace) -> int:
    """One configuration: build the controller on the simulated crane and run the loop."""
    import math

    import numpy as np

    from robocrane.apps.servo import LoopStats, RealtimeOptions, run_servo
    from robocrane.control.controller import Controller
    from robocrane.control.settings import settings_from_profile
    from robocrane.control.solvers import DEFAULT_SOLVER
    from robocrane.devices.open import open_devices
    from robocrane.hwprofile import HW_DIR, load_hw_profile_data
    from robocrane.model import load_crane

    data = tomllib.loads((HW_DIR / "sim-spaceball.toml").read_text())
    data["operator"] = {"backend": "none"}
    profile = load_hw_profile_data(data, str(HW_DIR / "sim-spaceball.toml"))
    crane = load_crane("nist-large")
    devices = open_devices(profile, crane)
    ctl = Controller(crane, devices, DEFAULT_SOLVER, settings_from_profile(profile, crane))
    twist = np.zeros(6)

    def on_cycle(t_s: float) -> None:  # to and fro along X, 20 s period, 2 cm/s
        twist[0] = 0.02 * math.sin(2.0 * math.pi * t_s / 20.0)

    ctl.auto_twist = twist
    stats: list[LoopStats] = []
    rt = RealtimeOptions(args.rt_priority, args.cpu, args.lock_memory)
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        run_servo(ctl, profile, duration_s=args.duration + WARMUP_S, servo_on=True,
                  print_every_s=1e9, realtime=rt, on_cycle=on_cycle, stats_out=stats,
                  warmup_s=WARMUP_S)
    devices.close()
    granted = [line.split("real time: ", 1)[1] for line in err.getvalue().splitlines()
               if "real time: " in line]
    coarse = [(ms, n) for ms, n in stats[0].histogram(0.5)]
    print(json.dumps({"summary": stats[0].summary(), "granted": granted,
                      "fault": ctl.status.fault, "histogram": coarse}))
    return 0


def load(cpu: int) -> subprocess.Popen[bytes]:
    """A CPU-bound process pinned to ``cpu`` (a busy loop)."""
    code = (f"import os\nos.sched_setaffinity(0, {{{cpu}}})\nx = 0\n"
            "while True:\n    x += 1\n")
    return subprocess.Popen([sys.executable, "-c", code])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("--duration", type=float, default=2.0, help="seconds per configuration")
    ap.add_argument("--no-load", action="store_true", help="no background load")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--rt-priority", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--cpu", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--lock-memory", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args)
    cpus = sorted(os.sched_getaffinity(0))
    load_cpu, servo_cpu = cpus[0], cpus[-1]
    results: dict[str, Any] = {}
    for name, extra in CONFIGS.items():
        hog = None if args.no_load or len(cpus) < 2 else load(load_cpu)
        try:
            cmd = [sys.executable, __file__, "--child", "--duration", str(args.duration),
                   *(a.format(servo_cpu=servo_cpu) for a in extra)]
            t0 = time.monotonic()
            r = subprocess.run(cmd, capture_output=True, text=True,
                               timeout=args.duration * 3 + 300)
        finally:
            if hog is not None:
                hog.kill()
                hog.wait()
        if r.returncode != 0:
            print(r.stdout[-2000:] + r.stderr[-2000:], file=sys.stderr)
            return 1
        results[name] = json.loads(r.stdout.strip().splitlines()[-1])
        results[name]["wall_s"] = round(time.monotonic() - t0, 1)
    if args.json:
        print(json.dumps(results))
        return 0
    print(f"servo loop, 1 ms period, simulated crane, {args.duration:g} s per configuration, "
          f"background load {'none' if args.no_load else f'on CPU {load_cpu}'}")
    head = (f"{'configuration':<10} {'median':>8} {'p99':>8} {'p99.9':>8} {'max':>9} "
            f"{'overruns':>9} {'late>1p':>8} {'skipped':>8}  granted")
    print(head)
    print("-" * len(head))
    for name, res in results.items():
        s = res["summary"]
        print(f"{name:<10} {s['period_median_ms']:8.3f} {s['period_p99_ms']:8.3f} "
              f"{s['period_p999_ms']:8.3f} {s['period_max_ms']:9.3f} {s['overruns']:9d} "
              f"{s['late']:8d} {s['skipped']:8d}  {'; '.join(res['granted']) or '-'}")
    print("(periods in ms, start to start, over all cycles; overruns: work ended after the "
          "next start; late>1p: periods above 2 ms; skipped: periods dropped to get back on "
          "the grid)")
    for name, res in results.items():
        s = res["summary"]
        print(f"{name}: {s['cycles']} cycles, longest period at {s['period_max_at_s']:.1f} s; "
              f"histogram (ms: count) {res['histogram']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
