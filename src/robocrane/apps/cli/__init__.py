"""The ``robocrane`` command line.

Every verb that computes something takes ``--json`` and prints one JSON
object. User errors (a bad file, field or value; a bad argument; an output that
cannot be written; a special or oversized input file; a payload over the rating; a
pose outside the workspace; a result that is not finite) exit with status 2 and one
line naming the file, the field and the problem — never a traceback; with
``--json`` that line is a JSON object on stdout, ``{"error": "...", "exit": 2}``.
Arguments and outputs are checked before anything is computed
(:mod:`robocrane.apps.cli.checks`). ``robocrane --allow-path DIR`` lets files name
paths under DIR (:mod:`robocrane.paths`).

The verbs of each area live in a module of this package (:data:`EXTENSIONS`), each
with a ``register(subparsers)`` function that adds its parsers and sets
``func`` on them (a callable taking the parsed namespace, returning an exit
status).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import sys
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import Any, NoReturn

import numpy as np

from robocrane.apps.cli import checks
from robocrane.errors import RobocraneError
from robocrane.plausible import BODY, POSE, WRENCH, Range

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2

#: modules that add sub-commands (``register(subparsers)``); missing optional ones are skipped
EXTENSIONS: tuple[str, ...] = (
    "robocrane.apps.cli.studies",
    "robocrane.apps.cli.sim",
    "robocrane.apps.cli.devices",
    "robocrane.apps.cli.control",
    "robocrane.apps.cli.cache",
    "robocrane.apps.cli.logs",
    "robocrane.apps.cli.soak",
    "robocrane.apps.cli.ctl",
)


class UsageError(checks.ArgumentError):
    """Bad command-line input (reported on one line, exit status 2)."""


class _ParseError(Exception):
    """argparse's complaint, reported by :func:`main` like every other user error."""

    def __init__(self, prog: str, message: str) -> None:
        self.prog = prog
        super().__init__(message)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, status 2, as other user errors
        raise _ParseError(self.prog, message)


LENGTH = Range(0.0, 2000.0, "m", lo_open=True)
"""A cable length given on the command line [m]."""


def _finite(values: Sequence[float], what: str) -> list[float]:
    return checks.numbers(values, what)


def _emit(args: argparse.Namespace, data: dict[str, Any], text: str) -> None:
    if args.json:
        print(json.dumps(data, allow_nan=False, default=_json_default))
    else:
        print(text)


def _all_finite(values: Any, what: str) -> None:
    """Refuse a result that is not finite (an overflow is never reported as an answer)."""
    a = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise UsageError(f"{what} is not finite ({a.tolist()}): the input is beyond what "
                         "the computation can represent")


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _fmt(v: Sequence[float] | np.ndarray, digits: int = 6) -> str:
    return " ".join(f"{x:.{digits}f}" for x in v)


# -- verbs ------------------------------------------------------------------
def _cmd_check(args: argparse.Namespace) -> int:
    from robocrane.crane import Crane
    from robocrane.model import load_model, resolve_model_path

    m = load_model(resolve_model_path(args.model))
    lengths = m.cable_lengths(m.home)
    cond = float(np.linalg.cond(m.structure_matrix(m.home)))
    _all_finite([*lengths, cond], "the home pose's lengths and condition")
    data: dict[str, Any] = {
        "file": str(args.model),
        "name": getattr(m, "name", ""),
        "kind": "crane" if isinstance(m, Crane) else "joystick",
        "home_xyzrpy": _xyzrpy(m.home),
        "home_lengths_m": lengths.tolist(),
        "home_condition": cond,
    }
    lines = [
        f"{args.model}: {data['name']} ({data['kind']}) is valid",
        f"  home pose xyzrpy   {_fmt(data['home_xyzrpy'], 4)}",
        f"  home lengths [m]   {_fmt(lengths, 4)}",
        f"  cond(W) at home    {cond:.3f}",
    ]
    if isinstance(m, Crane):
        rep = m.feasibility(m.home, payload_mass=None)
        full = m.feasibility(m.home, m.payload.max_mass_kg, m.payload.com_m)
        _all_finite([*rep.tensions, *full.tensions], "the home tensions")
        data.update(
            platform_mass_kg=m.platform.mass_kg,
            payload_max_kg=m.payload.max_mass_kg,
            t_min_n=m.cables.t_min_n,
            t_max_n=m.cables.t_max_n,
            home_tensions_n=rep.tensions.tolist(),
            home_feasible=rep.feasible,
            home_feasible_max_payload=full.feasible,
            tools=sorted(m.tools),
            obstacles=[o.name for o in m.obstacles],
        )
        warnings: list[str] = []
        if m.winches is not None:
            from robocrane.crane import DYNAMIC_TORQUE_MARGIN

            margin = m.winches.holding_margin(m.cables.t_max_n)
            data["winch_torque_margin"] = margin.tolist()
            weak = [i for i in range(6) if margin[i] < DYNAMIC_TORQUE_MARGIN]
            if weak:
                warnings.append(
                    f"winch {weak[0] + 1}: torque_limit_nm leaves {margin[weak[0]]:.0%} beyond "
                    f"holding t_max (r/N·t_max + Coulomb friction); at least "
                    f"{DYNAMIC_TORQUE_MARGIN:.0%} is needed for the dynamics, or the drive "
                    "saturates while it holds the rated tension")
        data["warnings"] = warnings
        lines += [
            f"  platform mass      {m.platform.mass_kg:g} kg, rated payload "
            f"{m.payload.max_mass_kg:g} kg",
            f"  tension limits     [{m.cables.t_min_n:g}, {m.cables.t_max_n:g}] N",
            f"  home tensions [N]  {_fmt(rep.tensions, 1)} "
            f"({'feasible' if rep.feasible else 'INFEASIBLE'})",
            f"  at rated payload   {'feasible' if full.feasible else 'INFEASIBLE: '}"
            + ("" if full.feasible else "; ".join(full.problems())),
            f"  tools              {', '.join(sorted(m.tools)) or '-'}",
            f"  obstacles          {', '.join(o.name for o in m.obstacles) or '-'}",
        ]
        lines += [f"  WARNING: {w}" for w in warnings]
    _emit(args, data, "\n".join(lines))
    return EXIT_OK


def _xyzrpy(pose: Any) -> list[float]:
    from robocrane.poses import xyzrpy_from_pose

    return [float(v) for v in xyzrpy_from_pose(pose)]


def _pose_arg(values: Sequence[float], what: str = "--pose") -> Any:
    from robocrane.poses import pose_from_xyzrpy

    return pose_from_xyzrpy(*checks.numbers(values, what, POSE))


def _workspace(mech: Any, pose: Any, args: argparse.Namespace, what: str = "--pose") -> None:
    """Refuse a pose outside the crane's workspace side unless ``--any-pose``."""
    from robocrane.workspace import pose_problem

    if getattr(args, "any_pose", False):
        return
    problem = pose_problem(mech, pose)
    if problem is not None:
        raise UsageError(f"{what}: {problem} (pass --any-pose to compute it anyway)")


def _cmd_ik(args: argparse.Namespace) -> int:
    from robocrane.model import load_model, resolve_model_path

    m = load_model(resolve_model_path(args.model))
    pose = _pose_arg(args.pose)
    _workspace(m, pose, args)
    with np.errstate(all="ignore"):
        lengths = m.cable_lengths(pose)
    _all_finite(lengths, "the cable lengths")
    data = {"pose_xyzrpy": list(args.pose), "lengths_m": lengths.tolist()}
    text = "\n".join(f"cable {i + 1}: {L:.6f} m" for i, L in enumerate(lengths))
    _emit(args, data, text)
    return EXIT_OK


def _cmd_fk(args: argparse.Namespace) -> int:
    from robocrane.model import load_model, resolve_model_path

    m = load_model(resolve_model_path(args.model))
    lengths = np.array(checks.numbers(args.lengths, "--lengths", LENGTH))
    guess = None if args.guess is None else _pose_arg(args.guess, "--guess")
    res = m.forward_kinematics(lengths, guess)  # ForwardKinematicsError -> one line, status 2
    _all_finite(res.pose, "the pose found")
    if not args.any_pose:
        from robocrane.workspace import pose_problem

        problem = pose_problem(m, res.pose)
        if problem is not None:
            raise UsageError(f"--lengths: the pose they fit is outside the workspace side "
                             f"({problem}); give a --guess below the exit plane, or pass "
                             "--any-pose to accept it")
    xyz = _xyzrpy(res.pose)
    data = {"converged": True, "pose_xyzrpy": xyz, "pose": res.pose.tolist(),
            "iterations": res.iterations, "residual_m": res.residual}
    text = (
        f"pose xyzrpy: {_fmt(xyz, 9)}\n"
        f"iterations: {res.iterations}, residual: {res.residual:.3e} m"
    )
    _emit(args, data, text)
    return EXIT_OK


def _cmd_tensions(args: argparse.Namespace) -> int:
    from robocrane.model import load_crane

    crane = load_crane(args.model)
    pose = _pose_arg(args.pose)
    _workspace(crane, pose, args)
    payload = checks.payload(crane, args.payload)
    com = checks.numbers(args.payload_com, "--payload-com", BODY)
    wrench = None if args.wrench is None else checks.numbers(args.wrench, "--wrench", WRENCH)
    rep = crane.feasibility(pose, 0.0 if payload is None else payload, com, wrench)
    _all_finite(rep.tensions, "the tensions")
    data = rep.as_dict()
    data["payload_kg"] = 0.0 if payload is None else payload
    lines = [f"cable {i + 1}: {t:10.1f} N   margin {mg:9.1f} N   below plane {d:.3f} m"
             for i, (t, mg, d) in enumerate(zip(rep.tensions, rep.margins,
                                                rep.plane_distances, strict=True))]
    lines.append(f"cond(W) = {rep.condition:.3f}")
    lines.append("feasible" if rep.feasible else "INFEASIBLE: " + "; ".join(rep.problems()))
    if args.json:
        print(json.dumps(data, default=_json_default).replace("NaN", "null")
              .replace("-Infinity", "null").replace("Infinity", "null"))
    else:
        print("\n".join(lines))
    return EXIT_OK if rep.feasible or not args.strict else EXIT_FAILURE


def _cmd_demo(args: argparse.Namespace) -> int:
    from robocrane.apps.demo import run_demo

    checks.output_dir(args.out)  # (before the run, not after it)
    if args.record is not None:
        checks.output_file(args.record, "--record")
    if args.panel:
        from robocrane.apps.panel.live import run_live_demo
        from robocrane.apps.panel.process import check_panel_host

        if args.kind != "teleop":
            raise UsageError("--panel plays the teleoperation demo (--kind teleop)")
        check_panel_host(args.panel_host, args.panel_allow_remote)
        return run_live_demo(args.model, port=args.port, host=args.panel_host,
                             allow_remote=args.panel_allow_remote, socket_path=args.socket,
                             record=args.record, force=args.force, duration_s=args.duration)
    return run_demo(args.model, args.out, json_output=args.json, kind=args.kind,
                    record=args.record, force=args.force)


def _cmd_bench(args: argparse.Namespace) -> int:
    from robocrane.apps.bench import run_benchmarks

    return run_benchmarks(args.suite, quick=args.quick, json_output=args.json, model=args.model)


# -- parser -----------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="robocrane", description=__doc__.split("\n")[0] if __doc__ else None)
    p.add_argument("--version", action="version", version=_version())
    p.add_argument("--allow-path", action="append", default=[], metavar="DIR",
                   help="let model, scenario, study and profile files name paths under DIR "
                        "(repeatable; see robocrane.paths)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def verb(name: str, func: Callable[[argparse.Namespace], int], help_: str) -> Any:
        sp = sub.add_parser(name, help=help_, description=help_)
        sp.set_defaults(func=func)
        sp.add_argument("--json", action="store_true", help="print one JSON object")
        return sp

    def exact(sp: Any) -> None:  # a computation whose overflow is an error, not a warning
        sp.set_defaults(strict_numerics=True)

    sp = verb("check", _cmd_check, "validate a model file and summarise it")
    sp.add_argument("model", help="model file (or shipped name, e.g. nist-large)")
    exact(sp)

    any_pose = ("compute even for a pose outside the workspace side (above or in the exit "
                "plane, upside down)")
    sp = verb("ik", _cmd_ik, "inverse kinematics: cable lengths at a pose")
    sp.add_argument("model")
    sp.add_argument("--pose", nargs=6, type=float, required=True,
                    metavar=("X", "Y", "Z", "RX", "RY", "RZ"), help="[m, rad]")
    sp.add_argument("--any-pose", action="store_true", help=any_pose)
    exact(sp)

    sp = verb("fk", _cmd_fk, "forward kinematics: pose from six cable lengths")
    sp.add_argument("model")
    sp.add_argument("--lengths", nargs=6, type=float, required=True,
                    metavar=("L1", "L2", "L3", "L4", "L5", "L6"), help="[m]")
    sp.add_argument("--guess", nargs=6, type=float, default=None,
                    metavar=("X", "Y", "Z", "RX", "RY", "RZ"), help="warm start [m, rad]")
    sp.add_argument("--any-pose", action="store_true",
                    help="accept a pose found outside the workspace side (the mirror image "
                         "above the exit plane)")
    exact(sp)

    sp = verb("tensions", _cmd_tensions, "cable tensions and feasibility at a pose")
    sp.add_argument("model")
    sp.add_argument("--pose", nargs=6, type=float, required=True,
                    metavar=("X", "Y", "Z", "RX", "RY", "RZ"), help="[m, rad]")
    sp.add_argument("--payload", type=float, default=None, metavar="KG")
    sp.add_argument("--payload-com", nargs=3, type=float, default=(0.0, 0.0, 0.0),
                    metavar=("CX", "CY", "CZ"), help="payload centre of mass in {P} [m]")
    sp.add_argument("--wrench", nargs=6, type=float, default=None,
                    metavar=("FX", "FY", "FZ", "MX", "MY", "MZ"),
                    help="extra wrench on the platform about its origin, base frame [N, N·m]")
    sp.add_argument("--strict", action="store_true", help="exit 1 when the pose is infeasible")
    sp.add_argument("--any-pose", action="store_true", help=any_pose)
    exact(sp)

    sp = verb("demo", _cmd_demo, "run the demonstration job on a crane model")
    sp.add_argument("--model", default="nist-large")
    sp.add_argument("--out", default="out/demo", help="directory for the plot and data")
    sp.add_argument("--kind", choices=("teleop", "kinematics"), default="teleop",
                    help="teleop: simulated teleoperation (default); kinematics: IK/FK/tensions")
    sp.add_argument("--record", default=None, metavar="FILE.mcap",
                    help="write a session log of the teleoperation (MCAP)")
    sp.add_argument("--force", action="store_true",
                    help="replace earlier outputs (else new ones get a dated name)")
    from robocrane.apps.cli.control import add_channel_arguments

    add_channel_arguments(sp)
    sp.add_argument("--duration", type=float, default=None, metavar="S",
                    help="with --panel: end after this long (default: until Ctrl-C)")

    sp = verb("bench", _cmd_bench, "run the benchmark suite (medians, p99, ratios)")
    sp.add_argument("suite", nargs="*", default=[], help="suites to run (default: all)")
    sp.add_argument("--quick", action="store_true", help="fewer repetitions (smoke run)")
    sp.add_argument("--model", default="nist-large")

    for mod in EXTENSIONS:
        try:
            ext = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name is not None and mod.startswith(exc.name):
                continue  # optional part not present
            raise
        ext.register(sub)
    return p


def _version() -> str:
    from robocrane import __version__

    return f"robocrane {__version__}"


def _command(args: argparse.Namespace) -> str:
    """The verb as typed: ``study evaluate``, ``log info``, ``check``."""
    subs = [getattr(args, k) for k in ("study_command", "log_command", "scenario_command",
                                       "cache_command", "devices_verb")
            if isinstance(getattr(args, k, None), str)]
    return " ".join([args.command, *subs])


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _fail(command: str, message: str, json_output: bool) -> int:
    """Report a user error: one line on stderr, or one JSON object on stdout."""
    message = _one_line(message)
    if json_output:
        print(json.dumps({"error": message, "exit": EXIT_USAGE, "command": command}))
    else:
        print(f"robocrane {command}: {message}" if command else f"robocrane: {message}",
              file=sys.stderr)
    return EXIT_USAGE


@contextlib.contextmanager
def _numerics(args: argparse.Namespace) -> Iterator[None]:
    """For the verbs that only compute (``check``, ``ik``, ``fk``, ``tensions``, ``study
    evaluate``): a floating-point overflow or invalid operation is an error of the input,
    reported on one line, never a numpy warning printed before an answer."""
    if not getattr(args, "strict_numerics", False):
        yield
        return
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        yield


def main(argv: Sequence[str] | None = None) -> int:
    """Run a verb; ``argv`` None means the process's own arguments, i.e. ``main`` runs as
    the ``robocrane`` command, which then also says when it first compiles kernels
    (:mod:`robocrane.apps.compile_notice`; not when called with arguments from Python).

    Every user error ends here: exit status 2 and one line (:func:`_fail`)."""
    raw = list(sys.argv[1:] if argv is None else argv)
    json_output = "--json" in raw
    parser = build_parser()
    try:
        args = parser.parse_args(raw)
    except _ParseError as exc:
        prog = exc.prog.removeprefix("robocrane").strip()
        return _fail(prog, f"error: {exc}", json_output)
    json_output = bool(getattr(args, "json", False)) or json_output
    if argv is None:
        from robocrane.apps.compile_notice import announce_first_compile

        announce_first_compile()
    try:
        if args.allow_path:
            from robocrane.paths import allow

            allow(args.allow_path)
        with _numerics(args):
            return int(args.func(args))
    except RobocraneError as exc:
        return _fail(_command(args), str(exc), json_output)
    except RuntimeWarning as exc:
        return _fail(_command(args), f"the computation overflowed ({exc}); the input is "
                     "beyond what it can represent", json_output)
    except OSError as exc:  # a write the checks could not foresee (disk full, a lost mount)
        where = f"{exc.filename}: " if exc.filename else ""
        return _fail(_command(args), f"{where}{exc.strerror or exc}", json_output)
    except KeyboardInterrupt:
        return 130
