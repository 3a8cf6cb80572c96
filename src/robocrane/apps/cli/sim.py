"""``robocrane sim``: run the simulated crane holding a pose and report on it.

A smoke test of a model and a hardware profile together: it builds the plant
at the pose (home by default), lets the emulated boards hold it for
``--duration`` seconds of simulated time, and prints the drift, the tension
error against the statics, and the real-time factor. MuJoCo is imported only
when the verb runs.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

from robocrane.apps.cli import checks
from robocrane.errors import RobocraneError
from robocrane.plausible import POSE


def register(subparsers: Any) -> None:
    """Add the ``sim`` verb to the ``robocrane`` command line."""
    sp = subparsers.add_parser(
        "sim", help="simulate the crane holding a pose (drift, tensions, speed)",
        description="simulate the crane holding a pose and report drift, tension error "
        "against the statics and the real-time factor")
    sp.set_defaults(func=_cmd_sim)
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    sp.add_argument("--model", default="nist-large", help="model file or shipped name")
    sp.add_argument("--profile", default="sim", help="hardware profile (file or shipped name)")
    sp.add_argument("--duration", type=float, default=10.0, metavar="S",
                    help="simulated seconds (default 10)")
    sp.add_argument("--payload", type=float, default=None, metavar="KG",
                    help="payload mass (default: the model's)")
    sp.add_argument("--pose", nargs=6, type=float, default=None,
                    metavar=("X", "Y", "Z", "RX", "RY", "RZ"), help="start pose [m, rad]")


def _cmd_sim(args: argparse.Namespace) -> int:
    from robocrane.hwprofile import load_hw_profile
    from robocrane.model import load_crane
    from robocrane.poses import pose_error, pose_from_xyzrpy
    from robocrane.sim.options import SimOptions
    from robocrane.sim.plant import PROFILE, SimParameterError, SimulatedCrane
    from robocrane.workspace import pose_problem

    checks.duration(args.duration)
    crane = load_crane(args.model)
    checks.payload(crane, args.payload)
    pose = None
    if args.pose is not None:
        pose = pose_from_xyzrpy(*checks.numbers(args.pose, "--pose", POSE))
        problem = pose_problem(crane, pose)
        if problem is not None:
            raise checks.ArgumentError(f"--pose: {problem}")
    profile = load_hw_profile(args.profile)
    if profile.drives.backend != "sim":
        raise RobocraneError(f"{profile.source}: drives.backend: the sim verb needs \"sim\" "
                             f"drives, got {profile.drives.backend!r}")
    try:
        sim = SimulatedCrane(crane, payload_mass=args.payload, pose=pose,
                             options=SimOptions.from_profile(profile))
    except SimParameterError as exc:
        if exc.file == PROFILE:  # (the plant does not know the profile's file)
            raise SimParameterError(profile.source, exc.field, exc.problem) from None
        raise
    start = sim.pose()
    statics = sim.statics_tensions(start)
    steps = profile.physics_steps_per_period()
    periods = max(1, round(args.duration / profile.period_s))
    sim.step(steps)  # load the compiled kernels before timing
    t0 = time.perf_counter()
    for _ in range(periods - 1):
        sim.step(steps)
    wall = time.perf_counter() - t0
    unstable = sim.instability()
    if unstable is not None:
        raise RobocraneError(f"{crane.source} on {profile.source}: {unstable}")
    dp, dr = pose_error(start, sim.pose())
    tens = sim.tensions()
    rel = float(max(abs(a - b) / max(abs(b), 1e-9) for a, b in zip(tens, statics, strict=True)))
    data = {
        "model": crane.name,
        "profile": profile.name,
        "simulated_s": sim.time_s,
        "drift_m": dp,
        "drift_rad": dr,
        "tensions_n": tens.tolist(),
        "statics_tensions_n": statics.tolist(),
        "max_tension_error_rel": rel,
        "real_time_factor": (periods - 1) * profile.period_s / wall if wall > 0 else None,
        "native": sim.native,
    }
    if args.json:
        print(json.dumps(data))
    else:
        rtf = data["real_time_factor"]
        print("\n".join([
            f"{crane.name} on profile {profile.name}: {sim.time_s:.3f} s simulated",
            f"  drift              {dp * 1e3:.4f} mm, {dr * 1e3:.4f} mrad",
            "  tensions [N]       " + " ".join(f"{t:.1f}" for t in tens),
            f"  vs statics         {rel * 100:.4f} % (largest)",
            f"  real-time factor   {rtf:.1f}x" if rtf else "  real-time factor   -",
        ]))
    return 0
