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
* ``robocrane devices drive-emulator --interface udp_multicast --channel auto``:
  CiA 402 drives (and ``--analog-node``: a CiA 401 A/D) on a CAN bus
  (:mod:`robocrane.devices.drive_emulator`), for trying
  ``hw/nist-large-canopen.toml`` without hardware (``vcan0`` where the kernel
  has the vcan module);
* ``robocrane devices spacenavd-emulator``: spacenavd's socket protocol on a
  Unix socket (:mod:`robocrane.devices.spacenav_emulator`), for
  ``hw/sim-spacenav.toml``;
* ``robocrane devices calibrate-stewart --hw PROFILE --pose ... --pose ...``:
  the Stewart joystick's leg calibration from readings at known handle poses,
  written to the file ``[operator] calibration`` names.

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

    from robocrane.devices import spacenav_emulator

    sp = sub.add_parser("spacenavd-emulator", help="spacenavd on a Unix socket",
                        description="Emulate spacenavd (its Unix-socket protocol) for a "
                        "SpaceMouse client; hw/sim-spacenav.toml names the default socket.")
    spacenav_emulator.add_arguments(sp)
    sp.set_defaults(func=_cmd_spacenavd_emulator)

    sp = sub.add_parser("calibrate-stewart", help="calibrate the Stewart joystick's legs",
                        description="Fit each leg's potentiometer (offset and gain) from "
                        "readings at two or more known handle poses and write the "
                        "calibration file [operator] calibration names. Readings come from "
                        "the profile's A/D (you are asked to hold each pose) or --readings.")
    sp.add_argument("--hw", required=True, help="hardware profile with the Stewart joystick")
    sp.add_argument("--pose", action="append", nargs=6, type=float, required=True,
                    metavar=("X", "Y", "Z", "RX", "RY", "RZ"),
                    help="a known handle pose [m, rad], in the joystick's base frame; "
                    "give two or more (the first is usually the neutral pose)")
    sp.add_argument("--readings", default=None, metavar="FILE",
                    help="JSON: per pose a list of six voltages (or of samples of six)")
    sp.add_argument("--samples", type=int, default=50, help="A/D samples averaged per pose")
    sp.add_argument("--out", default=None, help="calibration file (default: the profile's)")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=_cmd_calibrate_stewart)


def _cmd_spacenavd_emulator(args: argparse.Namespace) -> int:
    from robocrane.devices.spacenav_emulator import run

    return run(args)


def _cmd_calibrate_stewart(args: argparse.Namespace) -> int:
    import numpy as np

    from robocrane.devices.stewart import calibrate, save_leg_calibration
    from robocrane.errors import RobocraneError
    from robocrane.hwprofile import HardwareProfileError, load_hw_profile
    from robocrane.model import load_joystick
    from robocrane.poses import pose_from_xyzrpy

    profile = load_hw_profile(args.hw)
    op = profile.operator
    if op.backend != "stewart-joystick":
        raise HardwareProfileError(profile.source, "operator.backend",
                                   "calibrate-stewart needs backend = \"stewart-joystick\"")
    out = args.out or op.calibration
    if not out:
        raise HardwareProfileError(profile.source, "operator.calibration",
                                   "name the calibration file to write (or give --out)")
    joystick = load_joystick(op.joystick_model)
    poses = [pose_from_xyzrpy(*p) for p in args.pose]
    if len(poses) < 2:
        raise RobocraneError("--pose: give two or more known poses")
    if args.readings is not None:
        readings = _readings_file(args.readings, len(poses))
    else:
        readings = _live_readings(profile, args.pose, max(1, args.samples))
    cal = calibrate(joystick, readings, poses)
    save_leg_calibration(out, cal, note=f"{len(poses)} poses")
    resid = [float(np.max(np.abs(cal.volts(joystick.cable_lengths(T))
                                 - np.mean(np.atleast_2d(r), axis=0))))
             for T, r in zip(poses, readings, strict=True)]
    data = {"calibration": out, "offset_v": [round(float(x), 6) for x in cal.offset_v],
            "volts_per_m": [round(float(x), 4) for x in cal.volts_per_m],
            "max_residual_v": round(max(resid), 6)}
    if args.json:
        print(json.dumps(data))
    else:
        print(f"calibration written to {out}: offsets {data['offset_v']} V, gains "
              f"{data['volts_per_m']} V/m, largest residual {data['max_residual_v']} V")
    return 0


def _readings_file(path: str, n: int) -> list[Any]:
    from robocrane.errors import ConfigError

    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(path, "", f"cannot read the readings ({exc})") from None
    if not isinstance(data, list) or len(data) != n:
        raise ConfigError(path, "", f"need a list of {n} readings (one per --pose)")
    return data


def _live_readings(profile: Any, poses: list[list[float]], samples: int) -> list[Any]:
    """Average ``samples`` A/D readings of the joystick's legs at each pose, asking first."""
    import numpy as np

    from robocrane.devices.open import open_devices
    from robocrane.errors import RobocraneError
    from robocrane.model import load_crane

    chans = list(profile.analog.joystick_channels)
    with open_devices(profile, load_crane("nist-large")) as devices:
        if devices.analog is None:
            raise RobocraneError("the profile has no A/D to read the joystick's legs from")
        buf = np.zeros(devices.analog.n_channels)
        out = []
        for k, p in enumerate(poses, start=1):
            input(f"hold the handle at pose {k} {p} and press Enter: ")
            rows = []
            for _ in range(samples):
                devices.analog.read(buf)
                rows.append(buf[chans].copy())
                time.sleep(0.005)
            out.append(np.array(rows))
        return out


def _cmd_spaceball_emulator(args: argparse.Namespace) -> int:
    from robocrane.devices.spaceball_emulator import run

    checks.duration(args.duration)
    checks.number(args.boot_delay, "--boot-delay", Range(0.0, 60.0, "s"))
    return run(args)


def _cmd_drive_emulator(args: argparse.Namespace) -> int:
    from robocrane.devices.drive_emulator import parse_nodes, parse_volts, run

    checks.duration(args.duration)
    return run(parse_nodes(args.nodes), args.interface, args.channel, args.bitrate,
               args.duration, analog_node=args.analog_node,
               analog_volts=parse_volts(args.analog), eds=args.eds, probe=not args.no_probe)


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
