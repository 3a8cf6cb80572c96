"""``robocrane ctl``: commands to a running ``robocrane servo`` (or ``demo --panel``) over
its local socket.

    robocrane ctl servo frame:platform rate:0.3     # applied in order; stops at a refusal
    robocrane ctl goto:0.5,-0.2,4.6,0,0,0           # the go-to move [m, rad]
    robocrane ctl status [--json]                   # the controller's status

Exit status: 0 when every command was applied, 1 when the controller refused one
(the reason is printed: ``Controller.refusal``), 2 for a command it does not know or
no controller listening.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any


def _fmt_status(st: dict[str, Any]) -> str:
    pose = st["pose_estimate_xyzrpy"]
    tm = st.get("timing", {})
    frame = st["frame"]
    if frame in ("tool", "base-aligned"):
        frame += ":" + st["tool"]
    one_axis = "  one axis" if st["translate_only"] else ""
    lines = [
        f"mode {st['mode']}  frame {frame}  rate {st['rate']:.2f}{one_axis}",
        "pose  x {:+.4f} y {:+.4f} z {:+.4f} m  rx {:+.2f} ry {:+.2f} rz {:+.2f} deg".format(
            *pose[:3], *(math.degrees(v) for v in pose[3:])),
        f"tension margin {st['min_margin_n']:.0f} N (cable {st['limiting_cable']})  "
        f"Fz {st['force_z_n']:.1f} N (set-point {st['force_setpoint_n']:.0f} N)",
        f"input {'STALE' if st['stale_input'] else 'live'}  fault: {st['fault'] or 'none'}",
    ]
    if "period_p99_us" in tm:
        lines.append(f"cycle step median {tm['step_median_us']:.0f} us, p99 "
                     f"{tm['step_p99_us']:.0f} us; period p99 {tm['period_p99_us']:.0f} us, "
                     f"max {tm['period_max_us']:.0f} us; overruns {tm['overruns']}")
    if st.get("last_refusal"):
        lines.append(f"last refusal: {st['last_refusal']}")
    return "\n".join(lines)


def _cmd_ctl(args: argparse.Namespace) -> int:
    from robocrane.apps.channel import ChannelClient, default_socket_path
    from robocrane.apps.cli import EXIT_FAILURE, EXIT_OK, EXIT_USAGE, UsageError
    from robocrane.control.modes import describe_commands, valid_command

    names = list(args.commands)
    if names == ["status"]:
        with ChannelClient(args.socket or default_socket_path()) as c:
            st = c.status(timing=True)
        print(json.dumps(st) if args.json else _fmt_status(st))
        return EXIT_OK
    bad = [n for n in names if not valid_command(n)]
    if bad:
        raise UsageError(f"unknown or malformed command {bad[0]!r} (commands: "
                         f"{describe_commands()}, or status)")
    results = []
    code = EXIT_OK
    with ChannelClient(args.socket or default_socket_path()) as c:
        for name in names:
            reply = c.command(name, source="ctl")
            results.append(reply)
            if not reply.get("ok"):
                code = EXIT_USAGE
                break
            if not reply.get("applied"):
                code = EXIT_FAILURE
                break
    if args.json:
        print(json.dumps({"results": results, "applied": code == EXIT_OK}))
    else:
        for r in results:
            if not r.get("ok"):
                print(f"{r.get('command', '?')}: error: {r.get('error')}")
            elif r.get("applied"):
                print(f"{r['command']}: applied (mode {r['mode']})")
            else:
                print(f"{r['command']}: refused: {r.get('refusal')}")
    return code


def register(sub: Any) -> None:
    """Add ``robocrane ctl``."""
    sp = sub.add_parser("ctl", help="send commands to a running robocrane servo",
                        description=(__doc__ or "").split("\n\n")[0])
    sp.add_argument("commands", nargs="+", metavar="COMMAND",
                    help="controller commands (servo, frame:platform, rate:0.3, "
                         "goto:X,Y,Z,RX,RY,RZ, ...) in order, or status")
    sp.add_argument("--socket", default=None, metavar="PATH",
                    help="the controller's socket (default: servo.sock in the private "
                         "runtime directory)")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=_cmd_ctl)


__all__ = ["register"]
