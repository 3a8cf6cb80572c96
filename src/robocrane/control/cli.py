"""Command-line verbs of the controller: ``simulate``, ``servo`` and ``friction``."""

from __future__ import annotations

import argparse
import gc
import json
import sys
import time
from pathlib import Path
from typing import Any

from robocrane.errors import RobocraneError


def _cmd_simulate(args: argparse.Namespace) -> int:
    from robocrane.control.scenario import load_scenario, run_scenario, save_trace

    sc = load_scenario(args.scenario)
    tr, summary, failed = run_scenario(sc)
    out = Path(args.out) if args.out else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        save_trace(tr, out / "trace.npz")
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        summary["trace"] = str(out / "trace.npz")
    summary["passed"] = not failed
    summary["failed"] = failed
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{sc.source}: {summary['cycles']} cycles, {summary['duration_s']:.2f} s simulated")
        for e in summary["events"]:
            print("  " + e)
        print(f"tensions {summary['min_tension_n']:.0f}..{summary['max_tension_n']:.0f} N, "
              f"smallest margin {summary['min_margin_n']:.0f} N, final mode "
              f"{summary['final_mode']}, cycle median {summary['cycle_median_us']:.0f} us")
        for f in failed:
            print(f"FAILED: {f}")
        if not failed and sc.expect:
            print("all expectations met")
    return 1 if failed else 0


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


def _open(args: argparse.Namespace) -> tuple[Any, Any, Any]:
    from robocrane.control.controller import Controller
    from robocrane.control.simulate import settings_from_profile
    from robocrane.devices.open import open_devices
    from robocrane.hwprofile import load_hw_profile
    from robocrane.model import load_crane

    crane = load_crane(args.model)
    profile = load_hw_profile(args.hw)
    devices = open_devices(profile, crane, payload_mass=args.payload)
    settings = settings_from_profile(profile, crane)
    ctl = Controller(crane, devices, args.solver, settings, args.payload)
    return crane, profile, ctl


def _cmd_servo(args: argparse.Namespace) -> int:
    """Drop-in servo mode: the controller runs on whatever devices the profile names."""
    _crane, profile, ctl = _open(args)
    clock = ctl.devices.clock
    ctl.start()
    freeze_heap()
    if args.servo_on:
        ctl.command("servo")
    dt = ctl.dt
    t_next = clock.now()
    t_end = None if args.duration is None else t_next + args.duration
    last_print = -1.0
    print(f"robocrane servo: {profile.name} ({profile.source}), period {dt * 1000:.1f} ms; "
          "Ctrl-C stops (zero commands, drives disabled)", file=sys.stderr)
    try:
        while t_end is None or t_next < t_end:
            st = ctl.step()
            now = clock.now()
            if now - last_print >= args.print_every:
                last_print = now
                xyz = ctl.pose_est[:3, 3]
                if args.json:
                    row = {k: v for k, v in st.as_dict().items() if k != "timings_us"}
                    row["position_m"] = [round(float(v), 5) for v in xyz]
                    print(json.dumps(row), flush=True)
                else:
                    print(f"{now:9.2f} s  {st.mode.name.lower():9s} rate {st.rate:.1f}  at "
                          f"({xyz[0]:+.3f}, {xyz[1]:+.3f}, {xyz[2]:+.3f}) m  margin "
                          f"{st.min_margin_n:8.0f} N{'  STALE' if st.stale_input else ''}  "
                          f"{st.fault}", flush=True)
            t_next += dt
            clock.sleep_until(t_next)
    except KeyboardInterrupt:
        pass
    finally:
        stop_servo(ctl, t_next)
    return 0


def stop_servo(ctl: Any, t_next: float) -> None:
    """The servo command's end: the stop command, then cycles until the controller has
    brought the six drives to rest together and disabled them (it does so at
    ``STOP_TIMEOUT_S`` at the latest; after a latched fault, which ignores the stop,
    until the fault's halt has brought them to rest), then the drives disabled once
    more whatever happened, so that the command never leaves a drive enabled — and
    never removes torque from a drum still turning before the timeout. ``t_next``: the
    next cycle's start on the devices' clock."""
    from robocrane.control.controller import STOP_TIMEOUT_S

    clock = ctl.devices.clock
    dt = ctl.dt
    ctl.command("stop")
    deadline = clock.now() + STOP_TIMEOUT_S + 0.5
    try:
        ctl.step()  # (a fresh drive status)
        while (ctl.disable_pending or not ctl.drives_at_rest) and clock.now() < deadline:
            ctl.step()
            t_next += dt
            clock.sleep_until(t_next)
    finally:
        ctl.devices.drives.disable()


def _cmd_friction(args: argparse.Namespace) -> int:
    from robocrane.control.identification import run_friction_experiment, write_calibration

    _crane, profile, ctl = _open(args)
    ctl.start()
    freeze_heap()
    t0 = time.perf_counter()
    res = run_friction_experiment(ctl)
    data = res.as_dict()
    data["wall_s"] = time.perf_counter() - t0
    if args.write:
        write_calibration(profile.source, res, args.note)
        data["written_to"] = profile.source
    if args.json:
        print(json.dumps(data))
    else:
        for i in range(6):
            print(f"winch {i + 1}: Coulomb {res.coulomb_nm[i]:.4f} N·m, viscous "
                  f"{res.viscous_nm_s[i]:.5f} N·m·s (rms {res.rms_nm[i]:.4f} N·m)")
        if args.write:
            print(f"calibration written to {profile.source}")
    return 0


def _cmd_native(args: argparse.Namespace) -> int:
    from robocrane.control import ruckig_native

    if args.action == "path":
        path = ruckig_native.library_path()
        built = path.exists()
        if args.json:
            print(json.dumps({"path": str(path), "built": built}))
        else:
            print(f"{path} ({'built' if built else 'not built'})")
        return 0
    path = ruckig_native.build(force=args.force, verbose=not args.json)
    if args.json:
        print(json.dumps({"path": str(path), "built": True}))
    return 0


def register(sub: Any) -> None:
    """Add the controller's verbs to the ``robocrane`` command line."""
    from robocrane.control.solvers import DEFAULT_SOLVER

    sp = sub.add_parser("simulate", help="run a scenario file on the simulated crane",
                        description="run a scenario file (TOML) on the simulated crane")
    sp.add_argument("scenario")
    sp.add_argument("--out", default=None, help="directory for trace.npz and summary.json")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=_cmd_simulate)

    for name, func, help_ in (
        ("servo", _cmd_servo, "drop-in servo mode: run the controller on the profile's devices"),
        ("friction", _cmd_friction, "run the automatic friction experiment"),
    ):
        sp = sub.add_parser(name, help=help_, description=help_)
        sp.add_argument("--hw", default="sim", help="hardware profile (hw/NAME.toml or a path)")
        sp.add_argument("--model", default="nist-large")
        sp.add_argument("--payload", type=float, default=0.0, metavar="KG")
        sp.add_argument("--solver", default=DEFAULT_SOLVER)
        sp.add_argument("--json", action="store_true")
        sp.set_defaults(func=func)
        if name == "servo":
            sp.add_argument("--duration", type=float, default=None, metavar="S",
                            help="stop after this long (default: until Ctrl-C)")
            sp.add_argument("--servo-on", action="store_true",
                            help="turn the servo on at start (else wait for the operator)")
            sp.add_argument("--print-every", type=float, default=1.0, metavar="S",
                            help="status line period (default 1 s)")
        else:
            sp.add_argument("--write", action="store_true",
                            help="write the result into the profile's [calibration]")
            sp.add_argument("--note", default="", help="note stored with the calibration")

    help_ = "build (or locate) the native ruckig shim of the profile generator"
    sp = sub.add_parser("native", help=help_, description=help_ + " (needs g++ and pip's "
                        "access to ruckig's source package)")
    sp.add_argument("action", choices=("build", "path"))
    sp.add_argument("--force", action="store_true", help="rebuild even if it is built")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=_cmd_native)


__all__ = ["RobocraneError", "freeze_heap", "register"]
