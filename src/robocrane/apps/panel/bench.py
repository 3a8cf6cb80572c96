"""Does the panel slow the control cycle? ``python -m robocrane.apps.panel.bench``.

Two runs of the servo host loop on the simulated crane paced in real time (1 ms period),
its joystick moving the platform to and fro: **without** the panel (the loop alone), and
**with** it — the command channel and snapshot hook in the loop, the panel process, and a
headless Chromium on the page (software WebGL) refreshing scopes and 3-D view, while a
client polls ``status`` twice a second. A probe hook records when each cycle ended;
from it: the control period (from the end of one cycle to the end of the next, the
rhythm the drives see) median, p99 and maximum, the step time, and the overruns (a cycle
that ended more than a period after its place on the loop's grid).

The browser runs under ``SCHED_IDLE`` (it gets the processor only when nothing else
wants it): on a crane it runs on the operator's own machine or behind an SSH tunnel, and
here, rendering WebGL in software on two shared cores, it would otherwise measure the
renderer rather than the panel. The panel process itself runs as it always does
(``nice`` 19, :mod:`robocrane.apps.panel.process`).

    python -m robocrane.apps.panel.bench --duration 600 --rt-priority 80 --lock-memory --cpu 1
                                                              # the README's 10-minute table
    python -m robocrane.apps.panel.bench --duration 20       # a quick look
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu",
                  "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--no-first-run", "--disable-quic", "--use-gl=angle",
                  "--use-angle=swiftshader", "--enable-unsafe-swiftshader")
"""Headless Chromium on this machine: no sandbox as root, no network chatter, software
WebGL (SwiftShader)."""


class Probe:
    """A hook that records, for every cycle, when it ended and how long its step took."""

    def __init__(self, n: int, dt: float) -> None:
        self.t_end = np.zeros(n)
        self.step = np.zeros(n)
        self.n = 0
        self.dt = dt
        self._perf = time.perf_counter

    def __call__(self, ctl: Any, st: Any) -> None:
        k = self.n
        if k < len(self.t_end):
            self.t_end[k] = self._perf()
            self.step[k] = st.timings_s[-1]
            self.n = k + 1

    def samples(self, warmup_s: float = 3.0) -> dict[str, Any]:
        """Periods and step times [µs] after the warm-up, and the overruns: cycles that
        ended more than a period after their place on the loop's grid (the grid aligned
        with the earliest cycle so far)."""
        k0 = min(self.n - 2, round(warmup_s / self.dt))
        t = self.t_end[k0:self.n]
        late = t - (t[0] + np.arange(len(t)) * self.dt)
        return {"period_us": np.diff(t) * 1e6, "step_us": self.step[k0:self.n] * 1e6,
                "overruns": int(np.sum(late - np.minimum.accumulate(late) > self.dt))}


def summarise(parts: list[dict[str, Any]]) -> dict[str, Any]:
    period = np.concatenate([p["period_us"] for p in parts])
    step = np.concatenate([p["step_us"] for p in parts])
    return {"cycles": len(step), "period_median_us": float(np.median(period)),
            "period_p99_us": float(np.percentile(period, 99)),
            "period_max_us": float(period.max()),
            "step_median_us": float(np.median(step)),
            "step_p99_us": float(np.percentile(step, 99)),
            "overruns": sum(p["overruns"] for p in parts),
            "overruns_by_round": [p["overruns"] for p in parts],
            "skipped": sum(p.get("skipped", 0) for p in parts)}


def motion_script(duration_s: float) -> list[tuple[float, str, Any]]:
    """Servo on, then the joystick to and fro along X and Y, two seconds each way."""
    out: list[tuple[float, str, Any]] = [(0.0, "button", "servo")]
    t = 0.5
    k = 0
    axes = ([0.4, 0, 0, 0, 0, 0], [0, 0.4, 0, 0, 0, 0.2], [-0.4, 0, 0, 0, 0, 0],
            [0, -0.4, 0, 0, 0, -0.2])
    while t < duration_s:
        out.append((t, "input", list(axes[k % 4])))
        t += 2.0
        k += 1
    return out


def watch(url: str, socket_path: str, seconds: float) -> int:
    """The browser and the status poll, in a process of their own (``SCHED_IDLE``): a
    thread of the loop's process would take the interpreter lock from it."""
    from playwright.sync_api import sync_playwright

    from robocrane.apps.channel import ChannelClient

    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        os.nice(19)
    t_end = time.monotonic() + seconds
    if not url:
        with ChannelClient(socket_path) as c:
            while time.monotonic() < t_end:
                c.status()
                time.sleep(0.5)
        return 0
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_FLAGS))
        page = browser.new_page(viewport={"width": 1600, "height": 1000})
        for _ in range(60):
            try:
                page.goto(url)
                break
            except Exception:
                time.sleep(1.0)
        page.wait_for_selector("#rc-status", timeout=120000)
        print("robocrane bench: browser connected", file=sys.stderr, flush=True)
        with ChannelClient(socket_path) as c:
            while time.monotonic() < t_end:
                c.status()
                page.wait_for_timeout(500)
        browser.close()
    return 0


def _ordinary_scheduling() -> None:
    """This thread back to ``SCHED_OTHER`` on every CPU: the loop's real-time options
    stay with the thread that ran it, and the next run (its panel, its browser) must not
    inherit them."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
    except (AttributeError, OSError):
        pass


def run(duration_s: float, panel: bool, port: int, warmup_s: float,
        browser: bool = True, cpu: int | None = None, priority: int | None = None,
        lock_memory: bool = False) -> dict[str, Any]:
    """One run (see the module docstring): its samples after ``warmup_s``. ``cpu``: the
    loop pinned to that CPU (``robocrane servo --cpu``), the panel and the browser kept
    off it; ``priority``, ``lock_memory``: the loop's ``SCHED_FIFO`` priority and
    ``mlockall`` (``robocrane servo --rt-priority --lock-memory``), the same in both
    configurations."""
    from robocrane.apps.channel import HostLink
    from robocrane.apps.panel.live import realtime_controller, restart_script_clock
    from robocrane.apps.panel.process import PanelProcess
    from robocrane.apps.servo import LoopStats, RealtimeOptions, keep_off_loop_cpu, run_servo
    from robocrane.model import load_crane

    crane = load_crane("nist-large")
    total = duration_s + warmup_s
    script = motion_script(total + 30.0)
    ctl, sim, clock, scripted, _op, _commands, profile = realtime_controller(
        crane, script, 100.0)
    probe = Probe(round((total + 10.0) / ctl.dt), ctl.dt)
    hooks: list[Any] = []
    link = proc = watcher = None
    rundir = tempfile.mkdtemp(prefix="robocrane-bench-")
    os.environ["ROBOCRANE_RUNTIME_DIR"] = rundir
    ctl.command("servo")
    rt = RealtimeOptions(priority=priority, cpu=cpu, lock_memory=lock_memory)
    try:
        keep_off_loop_cpu(rt)  # (the panel and the browser inherit it, as robocrane servo's)
        if panel:
            link = HostLink(ctl, socket_path=Path(rundir) / "servo.sock")
            hooks.append(link)
            proc = PanelProcess(link.socket_path or "", "127.0.0.1", port,
                                stdout=2)  # (to our standard error: stdout is the table's)
            watcher = subprocess.Popen(
                [sys.executable, "-m", "robocrane.apps.panel.bench", "--watch",
                 f"http://127.0.0.1:{port}/" if browser else "", "--socket",
                 str(link.socket_path), "--duration", str(total + 60.0)])
        hooks.append(probe)
        restart_script_clock(clock, sim, scripted)
        stats: list[LoopStats] = []
        with contextlib.redirect_stdout(sys.stderr):  # (its status lines: stdout is ours)
            run_servo(ctl, profile, duration_s=total, print_every_s=1e9, hooks=hooks,
                      realtime=rt, stats_out=stats, warmup_s=warmup_s)
    finally:
        ended = None if watcher is None else watcher.poll()
        if watcher is not None:
            watcher.kill()
            watcher.wait()
        if proc is not None:
            proc.close()
        if link is not None:
            link.close()
        _ordinary_scheduling()  # (the next run starts as this one did)
    if ended is not None:  # (it runs past the loop: ended early, the run is not what it says)
        raise SystemExit(f"robocrane bench: the browser/status client ended early (exit "
                         f"{ended}); the run with the panel is void")
    out = probe.samples(warmup_s)
    # (the loop's own count: it resumes on its period grid after falling behind, which a
    # grid fitted to the cycle index would count as every later cycle late)
    out["overruns"] = stats[0].overruns if stats else out["overruns"]
    out["skipped"] = stats[0].skipped if stats else 0
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m robocrane.apps.panel.bench",
                                description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--duration", type=float, default=60.0, metavar="S",
                   help="measured time of each configuration [s] (the issue's table: 600)")
    p.add_argument("--rounds", type=int, default=None,
                   help="alternate the two configurations this many times (default: one "
                        "round per 2 minutes), so that the machine's other load falls on both")
    p.add_argument("--warmup", type=float, default=20.0, metavar="S",
                   help="left out at the start of each run (panel and browser starting) [s]")
    p.add_argument("--port", type=int, default=8097)
    p.add_argument("--cpu", type=int, default=None,
                   help="pin the control loop to this CPU and keep the panel and the browser "
                        "off it (as robocrane servo --cpu on a crane's PC)")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="run the control loop under SCHED_FIFO at this priority, in both "
                        "configurations (as robocrane servo --rt-priority on a crane's PC)")
    p.add_argument("--lock-memory", action="store_true",
                   help="lock the loop's memory (robocrane servo --lock-memory)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-browser", action="store_true",
                   help="the panel without a browser (what the panel process itself costs)")
    p.add_argument("--watch", default=None, help=argparse.SUPPRESS)
    p.add_argument("--socket", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.watch is not None:
        return watch(args.watch, args.socket, args.duration)
    if not args.no_browser and not os.access(CHROMIUM, os.X_OK):
        print(f"robocrane bench: no browser at {CHROMIUM} (apt-get install chromium, as "
              "make test does), or --no-browser", file=sys.stderr)
        return 2
    rounds = args.rounds or max(1, round(args.duration / 120.0))
    each = args.duration / rounds
    second = "with panel" if args.no_browser else "with panel + browser"
    parts: dict[str, list[dict[str, Any]]] = {"without panel": [], second: []}
    loads = []
    for r in range(rounds):
        for name, with_panel in (("without panel", False), (second, True)):
            print(f"round {r + 1}/{rounds}: {name}, {each:g} s …", file=sys.stderr, flush=True)
            parts[name].append(run(each, with_panel, args.port, args.warmup,
                                   browser=not args.no_browser, cpu=args.cpu,
                                   priority=args.rt_priority,
                                   lock_memory=args.lock_memory))
            loads.append(os.getloadavg()[0])
    rows = {name: summarise(v) for name, v in parts.items()}
    base = rows["without panel"]
    pan = rows[second]
    ratio = pan["period_p99_us"] / base["period_p99_us"]
    if args.json:
        print(json.dumps({"runs": rows, "p99_ratio": ratio, "load_1min": loads}))
        return 0
    head = (f"{'run':22s} {'cycles':>8s} {'period med':>10s} {'p99':>9s} {'max':>10s} "
            f"{'step med':>9s} {'step p99':>9s} {'overruns':>9s} {'skipped':>8s}")
    print(head)
    print("-" * len(head))
    for name, row in rows.items():
        print(f"{name:22s} {row['cycles']:8d} {row['period_median_us']:8.0f}us "
              f"{row['period_p99_us']:7.0f}us {row['period_max_us']:8.0f}us "
              f"{row['step_median_us']:7.0f}us {row['step_p99_us']:7.0f}us "
              f"{row['overruns']:9d} {row['skipped']:8d}")
    print(f"period p99 with / without the panel: {ratio:.2f} (target <= 1.2); overruns "
          f"added: {pan['overruns'] - base['overruns']}; {rounds} rounds alternated; 1-min "
          f"load average {min(loads):.1f}..{max(loads):.1f}")
    # (the machine's own stalls make overruns in both: each round's count shows their spread)
    for name, row in rows.items():
        print(f"overruns by round, {name}: {row['overruns_by_round']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
