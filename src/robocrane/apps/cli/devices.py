"""``robocrane devices …``: try and check the operator input and drive hardware.

* ``robocrane devices spaceball-emulator``: a Spaceball on a pseudo-terminal
  (:mod:`robocrane.devices.spaceball_emulator`); by default its port is
  ``spaceball`` in the private per-user runtime directory (:mod:`robocrane.runtime`),
  the port ``hw/sim-spaceball.toml`` names as ``@runtime/spaceball``, so
  ``robocrane servo --hw sim-spaceball`` in another terminal drives the simulated
  crane from it (``--demo`` pushes the ball to and fro along X).
* ``robocrane devices spaceball-monitor --port PORT``: open a Spaceball (a real
  one or the emulator), report the detected model and print the operator input
  (axes, buttons, stale flag, throttle) ten times a second.
* ``robocrane devices drive-emulator --channel vcan0 --nodes 1..6``: CiA 402
  drives on a CAN bus (:mod:`robocrane.devices.drive_emulator`), for trying
  ``hw/nist-large-canopen.toml`` on a virtual SocketCAN interface.

The device modules are imported only when a verb runs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

from robocrane.apps.cli import checks
from robocrane.plausible import Range

__all__ = ["register", "serial_port"]


def register(subparsers: Any) -> None:
    """Add the ``devices`` verb and its sub-verbs to the ``robocrane`` command line."""
    from robocrane.devices import drive_emulator, spaceball_emulator

    dp = subparsers.add_parser(
        "devices", help="operator input and drive tools (emulators, monitor)",
        description="Try and check the operator input and drive hardware: emulators of the "
        "Spaceball and of CiA 402 drives, and a Spaceball monitor.")
    sub = dp.add_subparsers(dest="devices_verb", metavar="VERB", required=True)

    sp = sub.add_parser("spaceball-emulator", help="a Spaceball on a pseudo-terminal",
                        description="Emulate a serial Spaceball on a pseudo-terminal; "
                        "open the printed path (hw/sim-spaceball.toml names the default).")
    spaceball_emulator.add_arguments(sp, link_dir=spaceball_emulator.DEFAULT_LINK_DIR)
    sp.set_defaults(func=_cmd_spaceball_emulator)

    sp = sub.add_parser("spaceball-monitor", help="print what a Spaceball sends",
                        description="Open a Spaceball, initialise it and print the "
                        "operator input ten times a second.")
    sp.add_argument("--port", default=f"{spaceball_emulator.DEFAULT_LINK_DIR}/spaceball",
                    help="serial port or pyserial URL (default: the emulator's, "
                         "@runtime/spaceball in the private runtime directory)")
    sp.add_argument("--duration", type=float, default=None, metavar="S",
                    help="stop after this long (default: until Ctrl-C)")
    sp.add_argument("--json", action="store_true", help="one JSON object per line")
    sp.set_defaults(func=_cmd_spaceball_monitor)

    sp = sub.add_parser("drive-emulator", help="CiA 402 servo drives on a CAN bus",
                        description="Emulate CiA 402 servo drives on a CAN bus.")
    drive_emulator.add_arguments(sp)
    sp.set_defaults(func=_cmd_drive_emulator)


def _cmd_spaceball_emulator(args: argparse.Namespace) -> int:
    from robocrane.devices.spaceball_emulator import run

    checks.duration(args.duration)
    checks.number(args.boot_delay, "--boot-delay", Range(0.0, 60.0, "s"))
    return run(args)


def _cmd_drive_emulator(args: argparse.Namespace) -> int:
    from robocrane.devices.drive_emulator import parse_nodes, run

    checks.duration(args.duration)
    return run(parse_nodes(args.nodes), args.interface, args.channel, args.bitrate,
               args.duration, analog_node=args.analog_node)


def serial_port(port: str) -> str:
    """A port to open: a pyserial URL as it is; ``@runtime/NAME`` in the runtime
    directory; else a path that must exist and be a character device (a serial line or
    a pty, possibly through a symbolic link) that is a terminal — the driver would retry
    a missing one forever and report nothing but "disconnected"."""
    import os
    import stat

    from robocrane import runtime

    if "://" in port:
        return port
    try:
        path = runtime.expand(port)
    except runtime.RuntimeDirError as exc:
        raise checks.ArgumentError(f"--port {port}: {exc}") from None
    try:
        st = os.stat(path)
    except FileNotFoundError:
        hint = (" (start robocrane devices spaceball-emulator first)"
                if runtime.is_symbolic(port) else "")
        raise checks.ArgumentError(f"--port {path}: no such port{hint}") from None
    except OSError as exc:
        raise checks.ArgumentError(f"--port {path}: {exc.strerror or exc}") from None
    if not stat.S_ISCHR(st.st_mode):
        raise checks.ArgumentError(f"--port {path}: not a serial port (not a character "
                                   "device)")
    try:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as exc:
        raise checks.ArgumentError(f"--port {path}: {exc.strerror or exc}") from None
    try:
        if not os.isatty(fd):
            raise checks.ArgumentError(f"--port {path}: not a serial port (not a terminal "
                                       "device)")
    finally:
        os.close(fd)
    return path


def _cmd_spaceball_monitor(args: argparse.Namespace) -> int:
    from robocrane.devices.spaceball import SpaceballDriver

    checks.duration(args.duration)
    port = serial_port(args.port)
    t0 = time.monotonic()
    t_end = math.inf if args.duration is None else t0 + args.duration
    driver = SpaceballDriver(port)
    model: str | None = None
    try:
        while (now := time.monotonic()) < t_end:
            deadline = now + 0.1
            while time.monotonic() < deadline:  # poll often: the driver is non-blocking
                inp = driver.poll()
                time.sleep(0.005)
            if driver.model != model:
                model = driver.model
                print(f"# {port}: model {model}, firmware {driver.firmware}",
                      file=sys.stderr, flush=True)
            axes = [round(float(a), 4) for a in inp.axes]
            buttons = sorted(inp.buttons)
            if args.json:
                print(json.dumps({"t_s": round(now - t0, 3), "state": driver.state,
                                  "axes": axes, "buttons": buttons, "stale": inp.stale,
                                  "rate": driver.rate}), flush=True)
            else:
                text = " ".join(f"{a:+.3f}" for a in axes)
                print(f"{now - t0:8.2f} s  {driver.state:12s} {text}  buttons {buttons}  "
                      f"rate {driver.rate:.1f}{'  STALE' if inp.stale else ''}", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        driver.close()
    return 0
