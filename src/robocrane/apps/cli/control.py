"""Command-line verbs of the controller: ``simulate``, ``servo`` and ``friction``.

``friction --write`` writes the identified calibration into a copy of the profile the
user names with ``--out FILE`` (never into a shipped profile; an existing FILE is kept
as ``FILE.bak``): :func:`robocrane.apps.identification.write_calibration`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from robocrane.apps.cli import checks
from robocrane.errors import RobocraneError
from robocrane.plausible import Range


def _solver(value: str) -> str:
    """``--solver``: a shipped profile name, or a profile file where files may be named
    (here: under the current directory, the shipped data or an allowed root)."""
    from robocrane.paths import is_shipped_name, resolve_named
    from robocrane.resources import shipped_file

    if is_shipped_name(value) and shipped_file("solvers", value) is not None \
            and not Path(value).exists():
        return value
    try:
        return str(resolve_named(value, Path.cwd(), "solvers"))
    except RobocraneError as exc:
        raise checks.ArgumentError(f"--solver: {exc}") from None


def _controller_args(args: argparse.Namespace) -> tuple[Any, str]:
    """Check ``--payload`` against the model's rating and ``--solver``'s path before any
    device is opened; returns ``(crane, solver)``."""
    from robocrane.model import load_crane

    crane = load_crane(args.model)
    checks.payload(crane, args.payload)
    return crane, _solver(args.solver)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from robocrane import _io
    from robocrane.apps.scenario import load_scenario, run_scenario, save_trace

    sc = load_scenario(args.scenario)
    out = Path(args.out) if args.out else None
    if out is not None:  # (refused before the run, not after)
        checks.output_dir(out)
        _io.claim_all([out / "trace.npz", out / "summary.json"], args.force)
    if args.record is not None:
        checks.output_file(args.record, "--record")
        _io.claim(args.record, "overwrite" if args.force else "error")
    tr, summary, failed = run_scenario(sc, update_golden=args.update_golden, record=args.record,
                                       record_force=args.force)
    if out is not None:
        save_trace(tr, out / "trace.npz")
        summary["trace"] = str(out / "trace.npz")
        _io.write_text(out / "summary.json", json.dumps(summary, indent=1))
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
        for note in summary.get("notes", []):
            print(note)
        if summary.get("log"):
            lg = summary["log"]
            print(f"session log: {lg['path']} ({lg['bytes'] / 1e6:.2f} MB, dropped rows "
                  f"{lg['dropped_rows']}, events {lg['dropped_events']})")
        for f in failed:
            print(f"FAILED: {f}")
        if not failed and sc.expect:
            print("all expectations met")
        if sc.xfail:
            print(f"(expected to fail today: {sc.xfail})")
    return 1 if failed else 0


def _cmd_servo(args: argparse.Namespace) -> int:
    """Drop-in servo mode: the controller runs on whatever devices the profile names;
    the session is recorded (``--record FILE``, by default a dated file under
    :func:`robocrane.apps.log.session_dir`; ``--no-record`` turns it off); commands reach
    it at run time over its socket (``robocrane ctl``) and from the panel (``--panel``)."""
    import sys

    from robocrane import _io
    from robocrane.apps.servo import RealtimeOptions, keep_off_loop_cpu, open_controller, run_servo

    checks.duration(args.duration)
    checks.number(args.print_every, "--print-every", Range(0.0, 3600.0, "s", lo_open=True))
    _crane, solver = _controller_args(args)
    if args.panel:
        from robocrane.apps.panel.process import check_panel_host

        if args.no_socket:
            from robocrane.apps.cli import UsageError

            raise UsageError("--panel needs the command socket (drop --no-socket)")
        check_panel_host(args.panel_host, args.panel_allow_remote)
    path = None
    if not args.no_record:
        from robocrane.apps.log import session_dir

        path = Path(args.record) if args.record else _io.dated_path(session_dir() /
                                                                    "servo.mcap")
        checks.output_file(path, "--record")
        _io.claim(path, "overwrite" if args.force else "error")
    realtime = RealtimeOptions(args.rt_priority, args.cpu, args.lock_memory)
    kept_off = keep_off_loop_cpu(realtime)  # (before the session writer and the panel start)
    if kept_off:
        print(f"robocrane servo: real time: {kept_off}", file=sys.stderr)
    crane, profile, ctl = open_controller(args.model, args.hw, args.payload, solver,
                                          can_interface=args.can_interface,
                                          can_channel=args.can_channel)
    rec = None
    run_ctl: Any = ctl
    link = panel = None
    hooks: list[Any] = []
    try:
        if path is not None:
            from robocrane.apps.log.meta import session_metadata
            from robocrane.apps.log.recorder import RecordedController, SessionRecorder

            meta = session_metadata(kind="servo", crane=crane, profile=profile,
                                    settings=ctl.settings, payload_mass=args.payload,
                                    payload_com=(0.0, 0.0, 0.0), solver=solver,
                                    duration_s=args.duration)
            rec = SessionRecorder(path, ctl, kind="servo", metadata=meta, force=args.force)
            run_ctl = RecordedController(ctl, rec, source="servo")
            print(f"robocrane servo: recording the session to {path}", file=sys.stderr)
        problem = getattr(ctl.devices, "reference_problem", "")
        if problem and args.servo_on:  # (one line, before the channel opens)
            raise RobocraneError(f"servo-on refused: {problem}")
        if not args.no_socket:
            from robocrane.apps.channel import HostLink

            link = HostLink(run_ctl, socket_path=args.socket, recorder=rec, raw_ctl=ctl)
            hooks.append(link)
            print(f"robocrane servo: commands on {link.socket_path} (robocrane ctl)",
                  file=sys.stderr)
        if args.panel and link is not None:
            from robocrane.apps.panel.process import PanelProcess

            panel = PanelProcess(link.socket_path or "", args.panel_host, args.port,
                                 args.panel_allow_remote)
        return run_servo(run_ctl, profile, duration_s=args.duration, servo_on=args.servo_on,
                         print_every_s=args.print_every, json_lines=args.json,
                         realtime=realtime, hooks=hooks)
    finally:
        if panel is not None:
            panel.close()
        if link is not None:
            link.close()
        if rec is not None:
            r = rec.close()
            print(f"robocrane servo: session log {r.path}: {r.cycles} cycles, "
                  f"{r.bytes / 1e6:.1f} MB, dropped {r.dropped_rows} rows and "
                  f"{r.dropped_events} events", file=sys.stderr)
        ctl.devices.close()


def _cmd_home(args: argparse.Namespace) -> int:
    """Make the drives' position reference (see robocrane.devices.reference)."""
    from robocrane.apps.servo import load_profile
    from robocrane.devices.home import make_home_reference
    from robocrane.model import load_crane

    profile = load_profile(args.hw, args.can_interface, args.can_channel)
    crane = load_crane(args.model)
    record, path = make_home_reference(profile, crane, at_home=args.at_home,
                                       progress=None if args.json else print)
    data = {"reference": path, "method": record.method, "node_ids": list(record.node_ids),
            "reference_units": list(record.reference_units),
            "reference_lengths_m": list(record.reference_lengths_m)}
    if args.json:
        print(json.dumps(data))
    else:
        print(f"reference written to {path} ({record.method}): drives at "
              f"{list(record.reference_units)} drive units = cable lengths "
              f"{[round(x, 4) for x in record.reference_lengths_m]} m")
    return 0


def _cmd_friction(args: argparse.Namespace) -> int:
    from robocrane.apps.identification import (
        calibration_target,
        run_friction_experiment,
        write_calibration,
    )
    from robocrane.apps.servo import freeze_heap, open_controller
    from robocrane.hwprofile import load_hw_profile

    note = args.note or "friction experiment"
    _crane, solver = _controller_args(args)
    target = None
    if args.write:  # (refused before the experiment, not after it)
        if args.out is None:
            raise checks.ArgumentError(
                "--write needs --out FILE: the calibrated profile is written to a file you "
                "name (a copy of --hw's; shipped profiles are never rewritten)")
        target = calibration_target(load_hw_profile(args.hw).source, args.out, note)
        checks.output_file(target, "--out")
    elif args.out is not None:
        raise checks.ArgumentError("--out: give --write too (--out names where --write "
                                   "writes the calibrated profile)")
    _crane, profile, ctl = open_controller(args.model, args.hw, args.payload, solver)
    ctl.start()
    freeze_heap()
    t0 = time.perf_counter()
    res = run_friction_experiment(ctl)
    data = res.as_dict()
    data["wall_s"] = time.perf_counter() - t0
    if target is not None:
        written = write_calibration(profile.source, res, note, out=target)
        data["written_to"] = str(written.path)
        data["backup"] = None if written.backup is None else str(written.backup)
    if args.json:
        print(json.dumps(data))
    else:
        for i in range(6):
            print(f"winch {i + 1}: Coulomb {res.coulomb_nm[i]:.4f} N·m, viscous "
                  f"{res.viscous_nm_s[i]:.5f} N·m·s (rms {res.rms_nm[i]:.4f} N·m)")
        if target is not None:
            print(f"calibration written to {data['written_to']}"
                  + (f" (the previous version kept as {data['backup']})"
                     if data["backup"] else ""))
    return 0


def add_channel_arguments(sp: Any, socket: bool = True) -> None:
    """The run-time command channel's and the panel's options (servo, demo)."""
    from robocrane.apps.panel.process import DEFAULT_PORT

    if socket:
        sp.add_argument("--socket", default=None, metavar="PATH",
                        help="the command socket (default: servo.sock in the private "
                             "runtime directory; robocrane ctl talks to it)")
        sp.add_argument("--no-socket", action="store_true",
                        help="no run-time command channel")
    sp.add_argument("--panel", action="store_true",
                    help="serve the operator's front panel (a web page, viser)")
    sp.add_argument("--port", type=int, default=DEFAULT_PORT,
                    help=f"the panel's port (default {DEFAULT_PORT})")
    sp.add_argument("--panel-host", default="127.0.0.1", metavar="ADDR",
                    help="the panel's address (default 127.0.0.1; use an SSH tunnel)")
    sp.add_argument("--panel-allow-remote", action="store_true",
                    help="let --panel-host be another address than loopback (the panel "
                         "has no authentication: anyone who reaches it can steer the crane)")


def register(sub: Any) -> None:
    """Add the controller's verbs to the ``robocrane`` command line."""
    from robocrane.control.solvers import DEFAULT_SOLVER

    sp = sub.add_parser("simulate", help="run a scenario file on the simulated crane",
                        description="run a scenario file (TOML) on the simulated crane")
    sp.add_argument("scenario")
    sp.add_argument("--out", default=None, help="directory for trace.npz and summary.json")
    sp.add_argument("--record", default=None, metavar="FILE.mcap",
                    help="write a session log of the run (MCAP)")
    sp.add_argument("--update-golden", action="store_true",
                    help="rewrite the scenario's golden trace instead of comparing with it")
    sp.add_argument("--force", action="store_true",
                    help="replace existing outputs (--out files, --record file)")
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
        sp.add_argument("--solver", default=DEFAULT_SOLVER,
                        help="QP solver profile: a shipped name, or a file under the current "
                             "directory (or an --allow-path root)")
        sp.add_argument("--json", action="store_true")
        sp.set_defaults(func=func)
        if name == "servo":
            _bus_options(sp)
            sp.add_argument("--duration", type=float, default=None, metavar="S",
                            help="stop after this long (default: until Ctrl-C)")
            sp.add_argument("--rt-priority", type=int, default=None, metavar="N",
                            help="run the loop thread SCHED_FIFO at priority N (1..99)")
            sp.add_argument("--cpu", type=int, default=None, metavar="K",
                            help="pin the loop thread to CPU K")
            sp.add_argument("--lock-memory", action="store_true",
                            help="lock the process's memory (mlockall): no page faults")
            sp.add_argument("--servo-on", action="store_true",
                            help="turn the servo on at start (else wait for the operator)")
            sp.add_argument("--print-every", type=float, default=1.0, metavar="S",
                            help="status line period (default 1 s)")
            sp.add_argument("--record", default=None, metavar="FILE.mcap",
                            help="session log file (default: out/sessions/servo-DATE.mcap, "
                                 "or under $ROBOCRANE_SESSION_DIR)")
            sp.add_argument("--no-record", action="store_true",
                            help="do not record the session")
            sp.add_argument("--force", action="store_true",
                            help="replace an existing --record file")
            add_channel_arguments(sp)
        else:
            sp.add_argument("--write", action="store_true",
                            help="write the profile with the identified [calibration] to "
                                 "--out FILE")
            sp.add_argument("--out", default=None, metavar="FILE",
                            help="where --write writes the calibrated profile (a copy of "
                                 "--hw's; an existing FILE is kept as FILE.bak; never a "
                                 "shipped profile)")
            sp.add_argument("--note", default="", help="note stored with the calibration "
                                                       "(one line)")

    sp = sub.add_parser("home", help="make the drives' position reference (CiA 402 homing, or "
                        "at the home pose)",
                        description="Make the position reference of the winch drives and "
                        "write it to the profile's reference file: with [reference] method = "
                        "\"at-home\" the crane must stand at the model's home pose (confirm "
                        "with --at-home); with \"homing\" each drive runs its CiA 402 homing "
                        "method (the platform supported, the cables free to move).")
    sp.add_argument("--hw", required=True, help="hardware profile (hw/NAME.toml or a path)")
    sp.add_argument("--model", default="nist-large")
    sp.add_argument("--at-home", action="store_true",
                    help="confirm that the platform stands at the model's home pose")
    sp.add_argument("--json", action="store_true")
    _bus_options(sp)
    sp.set_defaults(func=_cmd_home)


def _bus_options(sp: Any) -> None:
    sp.add_argument("--can-interface", default=None,
                    help="override [drives] interface (e.g. udp_multicast)")
    sp.add_argument("--can-channel", default=None,
                    help="override [drives] channel (e.g. the group the drive emulator printed)")


__all__ = ["register"]
