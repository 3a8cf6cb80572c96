"""Command-line verbs on session logs and scenario suites.

* ``robocrane log info FILE.mcap [--json]``
* ``robocrane log export FILE.mcap (--csv DIR | --npz FILE) [--force]``
* ``robocrane replay FILE.mcap [--set NAME=VALUE]… [--pose-tol-m M] [--rot-tol-rad R]
  [--length-tol-m M] [--tension-tol-n N] [--record OUT.mcap] [--json]``
* ``robocrane scenario test DIR [--jobs N] [--update-golden] [--json]``
* ``robocrane scenario from-log FILE.mcap [-o OUT.scenario.toml] [--force]``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from robocrane.apps.cli import checks
from robocrane.errors import RobocraneError
from robocrane.plausible import Range

TOLERANCE = Range(0.0, 1e9)


def _log_file(path: str) -> str:
    """A session log to read: a regular file (a FIFO or a device is refused unopened)."""
    if Path(path).exists() or not Path(path + ".part").exists():
        checks.input_file(path, "log", limit=None)
    return path


def _cmd_log_info(args: argparse.Namespace) -> int:
    from robocrane.apps.log.tools import info_text, log_info

    d = log_info(_log_file(args.file))
    print(json.dumps(d) if args.json else info_text(d))
    return 0


def _cmd_log_export(args: argparse.Namespace) -> int:
    from robocrane.apps.log.tools import export_csv, export_npz

    if (args.csv is None) == (args.npz is None):
        raise RobocraneError("log export: give --csv DIR or --npz FILE")
    _log_file(args.file)
    if args.csv is not None:
        checks.output_dir(args.csv, "--csv")
    else:
        checks.output_file(args.npz, "--npz")
    if args.csv is not None:
        files = [str(p) for p in export_csv(args.file, args.csv, force=args.force)]
    else:
        files = [str(export_npz(args.file, args.npz, force=args.force))]
    if args.json:
        print(json.dumps({"files": files}))
    else:
        print(f"{len(files)} file(s): " + ", ".join(files))
    return 0


def _parse_set(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise RobocraneError(f"--set {item}: write NAME=VALUE")
        name, text = item.split("=", 1)
        try:
            value = json.loads(text)
        except ValueError:
            value = text
        if isinstance(value, list):
            value = tuple(value)
        out[name.strip()] = value
    return out


def _cmd_replay(args: argparse.Namespace) -> int:
    from robocrane.apps.replay import Tolerances, replay

    for name in ("pose_tol_m", "rot_tol_rad", "length_tol_m", "tension_tol_n"):
        checks.number(getattr(args, name), "--" + name.replace("_", "-"), TOLERANCE)
    _log_file(args.file)
    if args.record is not None:
        checks.output_file(args.record, "--record")
    tol = Tolerances(args.pose_tol_m, args.rot_tol_rad, args.length_tol_m, args.tension_tol_n)
    report, _trace = replay(args.file, overrides=_parse_set(args.set or []), tolerances=tol,
                            record=args.record, record_force=args.force)
    d = report.as_dict()
    if args.json:
        print(json.dumps(d))
    else:
        print(f"{args.file}: replayed {report.cycles} cycles against the current controller"
              + (f" with {', '.join(f'{k}={v}' for k, v in report.settings_changed.items())}"
                 if report.settings_changed else ""))
        for k, v in report.max_diff.items():
            first = report.first_exceeded_s[k]
            print(f"  {k:<20s} max difference {v:.3g} (tolerance {report.tolerance[k]:g})"
                  + (f"  EXCEEDED from {first:.3f} s" if first is not None else ""))
        print("replay matches the recording" if report.passed
              else "REPLAY DIFFERS from the recording beyond the tolerances")
    return 0 if report.passed else 1


def _cmd_scenario_test(args: argparse.Namespace) -> int:
    from robocrane.apps.scenario_suite import exit_status, find_scenarios, run_suite, table

    if args.jobs is not None and args.jobs < 1:
        raise checks.ArgumentError(f"--jobs: must be at least 1, got {args.jobs}")
    paths = find_scenarios(args.dir)
    if not paths:
        raise RobocraneError(f"{args.dir}: no *.scenario.toml files")
    results = run_suite(paths, args.jobs, args.update_golden)
    if args.json:
        print(json.dumps({"results": [r.as_dict() for r in results],
                          "passed": exit_status(results) == 0}))
    else:
        print(table(results, Path(args.dir)))
        for r in results:
            for n in r.notes:
                print(n)
    return exit_status(results)


def _cmd_scenario_from_log(args: argparse.Namespace) -> int:
    from robocrane import _io
    from robocrane.apps.scenario_from_log import scenario_from_log

    out = Path(args.output) if args.output else Path(Path(args.file).name.split(".")[0]
                                                       + ".scenario.toml")
    checks.output_file(out, "--output")
    text = scenario_from_log(_log_file(args.file))
    target = _io.claim(out, "overwrite" if args.force else "error")
    _io.write_text(target, text)
    if args.json:
        print(json.dumps({"scenario": str(target)}))
    else:
        print(f"scenario written: {target} (run it: robocrane simulate {target})")
    return 0


def register(sub: Any) -> None:
    """Add ``log``, ``replay`` and ``scenario`` to the ``robocrane`` command line."""
    lp = sub.add_parser("log", help="session logs (MCAP): info, export",
                        description="session logs (MCAP): info, export")
    lsub = lp.add_subparsers(dest="log_command", required=True, parser_class=type(lp))
    sp = lsub.add_parser("info", help="duration, channels, faults, tension range",
                         description="duration, channels, faults, tension range of a log")
    sp.add_argument("file")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=_cmd_log_info)
    sp = lsub.add_parser("export", help="channels as CSV files or one npz",
                         description="export a log's channels as CSV files or one npz")
    sp.add_argument("file")
    sp.add_argument("--csv", default=None, metavar="DIR")
    sp.add_argument("--npz", default=None, metavar="FILE")
    sp.add_argument("--force", action="store_true", help="replace existing files")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=_cmd_log_export)

    sp = sub.add_parser("replay", help="replay a session log against the current controller",
                        description="re-run a session log's operator input, buttons and "
                                    "commands against the current controller on the "
                                    "simulated crane and compare")
    sp.add_argument("file")
    sp.add_argument("--set", action="append", metavar="NAME=VALUE",
                    help="change a controller setting (qp.NAME for a QP weight); repeatable")
    sp.add_argument("--pose-tol-m", type=float, default=1e-6)
    sp.add_argument("--rot-tol-rad", type=float, default=1e-6)
    sp.add_argument("--length-tol-m", type=float, default=1e-6)
    sp.add_argument("--tension-tol-n", type=float, default=1e-2)
    sp.add_argument("--record", default=None, metavar="OUT.mcap", help="log the replay too")
    sp.add_argument("--force", action="store_true", help="replace an existing --record file")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=_cmd_replay)

    scp = sub.add_parser("scenario", help="scenario suites: test a directory, convert a log",
                         description="scenario suites: test a directory, convert a log")
    ssub = scp.add_subparsers(dest="scenario_command", required=True, parser_class=type(scp))
    sp = ssub.add_parser("test", help="run every *.scenario.toml of a directory",
                         description="run every *.scenario.toml under DIR in parallel; a "
                                     "pass/fail table; non-zero exit on any failure")
    sp.add_argument("dir")
    sp.add_argument("--jobs", type=int, default=None, metavar="N",
                    help="scenarios at once (default: the machine's cores)")
    sp.add_argument("--update-golden", action="store_true",
                    help="rewrite the golden traces instead of comparing")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=_cmd_scenario_test)
    sp = ssub.add_parser("from-log", help="turn a session log into a scenario file",
                         description="turn a session log into a scenario file")
    sp.add_argument("file")
    sp.add_argument("-o", "--output", default=None, metavar="OUT.scenario.toml")
    sp.add_argument("--force", action="store_true")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=_cmd_scenario_from_log)


__all__ = ["register"]
