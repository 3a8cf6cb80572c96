"""The demonstration jobs (``robocrane demo``, the README's main command).

``teleop`` (the default): a scripted teleoperation of the simulated large
crane — moves in the base, platform and tool frames, a force-controlled
touch-down on the work table, a lift-off and a stop — run by the real
controller on the MuJoCo plant (:func:`robocrane.simulate`); it prints a
summary and writes ``teleop.png`` (commanded and measured cable lengths,
tensions against their limits, the platform's position, the contact force)
and ``teleop.json``.

``kinematics``: walks the platform of a crane model along a closed path through its
workspace — a lap around the home pose with a lift and a tilt — carrying a
payload, and at every point computes inverse kinematics (cable lengths),
forward kinematics back from those lengths (warm-started from the previous
point, as the controller does every cycle), and the cable tensions with their
margins. Prints a table, and writes ``demo.png`` (lengths, tensions against
their limits, forward-kinematics error) and ``demo.json`` into the output
directory.

Outputs are written atomically (:mod:`robocrane._io`). Earlier outputs in the
directory are kept: the new ones get a dated name (``teleop-20250101-120000.png``)
unless ``force``. ``record`` writes a session log (MCAP) of the teleoperation.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from robocrane import _io
from robocrane.crane import Crane
from robocrane.model import load_crane
from robocrane.poses import pose_error, pose_from_xyzrpy

N_POINTS = 73


def demo_path(crane: Crane, n: int = N_POINTS) -> np.ndarray:
    """A closed lap around home: radius b/6, ±h/10 vertical, ±4° tilt, ±10° yaw (N, 4, 4)."""
    b = float(np.linalg.norm(crane.base_points[0, :2]))
    h = float(crane.home[2, 3])
    s = np.linspace(0.0, 2.0 * math.pi, n)
    r = b / 6.0
    poses = [
        pose_from_xyzrpy(
            r * math.cos(k), r * math.sin(k), h + 0.1 * h * math.sin(2 * k),
            math.radians(4) * math.sin(k), math.radians(4) * math.cos(k),
            math.radians(10) * math.sin(k),
        )
        for k in s
    ]
    return np.array(poses)


def compute_demo(crane: Crane, payload_mass: float) -> dict[str, Any]:
    """IK, FK and tensions along :func:`demo_path`; returns arrays and a summary."""
    poses = demo_path(crane)
    lengths = crane.cable_lengths(poses)
    n = len(poses)
    tensions = np.empty((n, 6))
    margins = np.empty(n)
    limiting = np.empty(n, dtype=int)
    feasible = np.empty(n, dtype=bool)
    fk_err = np.empty((n, 2))
    fk_iter = np.empty(n, dtype=int)
    guess = crane.home
    for k, pose in enumerate(poses):
        fk = crane.forward_kinematics(lengths[k], guess)
        guess = fk.pose
        fk_err[k] = pose_error(fk.pose, pose)
        fk_iter[k] = fk.iterations
        rep = crane.feasibility(pose, payload_mass)
        tensions[k] = rep.tensions
        margins[k] = rep.min_margin
        limiting[k] = rep.limiting_cable
        feasible[k] = rep.feasible
    worst = int(np.argmin(margins))
    summary = {
        "model": crane.name,
        "payload_kg": payload_mass,
        "points": n,
        "all_feasible": bool(feasible.all()),
        "min_margin_n": float(margins[worst]),
        "min_margin_cable": int(limiting[worst]) + 1,
        "max_tension_n": float(tensions.max()),
        "min_tension_n": float(tensions.min()),
        "fk_max_position_error_m": float(fk_err[:, 0].max()),
        "fk_max_rotation_error_rad": float(fk_err[:, 1].max()),
        "fk_max_iterations": int(fk_iter.max()),
    }
    return {
        "poses": poses, "lengths": lengths, "tensions": tensions, "margins": margins,
        "limiting": limiting, "feasible": feasible, "fk_err": fk_err, "fk_iter": fk_iter,
        "summary": summary,
    }


def _table(res: dict[str, Any], every: int = 6) -> str:
    head = (f"{'pt':>3} {'x':>7} {'y':>7} {'z':>7}  " + " ".join(f"L{i + 1:<6}" for i in range(6))
            + "  " + " ".join(f"t{i + 1:<6}" for i in range(6)) + f" {'margin':>7} {'FK err':>8}")
    lines = [head, "-" * len(head)]
    for k in range(0, len(res["poses"]), every):
        p = res["poses"][k][:3, 3]
        lines.append(
            f"{k:3d} {p[0]:7.3f} {p[1]:7.3f} {p[2]:7.3f}  "
            + " ".join(f"{v:7.4f}" for v in res["lengths"][k])
            + "  " + " ".join(f"{v:7.0f}" for v in res["tensions"][k])
            + f" {res['margins'][k]:7.0f} {res['fk_err'][k, 0]:8.1e}"
        )
    return "\n".join(lines)


def _plot(crane: Crane, res: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = np.arange(len(res["poses"]))
    fig, axes = plt.subplots(3, 1, figsize=(9, 10), sharex=True)
    for i in range(6):
        axes[0].plot(k, res["lengths"][:, i], label=f"cable {i + 1}")
        axes[1].plot(k, res["tensions"][:, i], label=f"cable {i + 1}")
    axes[0].set_ylabel("cable length [m]")
    axes[0].legend(ncol=3, fontsize=8)
    axes[0].set_title(f"{crane.name}: lap around home with {res['summary']['payload_kg']:g} kg")
    axes[1].axhline(crane.cables.t_min_n, color="k", ls="--", lw=1, label="t_min")
    axes[1].axhline(crane.cables.t_max_n, color="r", ls="--", lw=1, label="t_max")
    axes[1].set_ylabel("tension [N]")
    axes[1].set_yscale("log")
    axes[1].legend(ncol=4, fontsize=8)
    axes[2].semilogy(k, np.maximum(res["fk_err"][:, 0], 1e-17), label="position error [m]")
    axes[2].semilogy(k, np.maximum(res["fk_err"][:, 1], 1e-17), label="rotation error [rad]")
    axes[2].set_ylabel("FK(IK(T)) error")
    axes[2].set_xlabel("path point")
    axes[2].legend(fontsize=8)
    fig.tight_layout()
    _io.save_figure(fig, path, dpi=100)
    plt.close(fig)


def output_names(out_dir: Path, names: list[str], force: bool) -> list[Path]:
    """Where outputs ``names`` go in ``out_dir``: their own names when none exists (or
    ``force``), else all under one new dated stem (the earlier ones are kept)."""
    plain = [out_dir / n for n in names]
    if force or not any(p.exists() for p in plain):
        return plain
    stamp = _io.dated_path(plain[0]).stem[len(plain[0].stem):]
    return [p.with_name(f"{p.stem}{stamp}{p.suffix}") for p in plain]


def run_demo(model: str, out: str | Path, *, json_output: bool = False,
             payload_mass: float | None = None, kind: str = "teleop",
             record: str | Path | None = None, force: bool = False) -> int:
    """Run a demo on ``model`` and write its outputs into ``out``; returns an exit status."""
    if kind == "teleop":
        return run_teleop_demo(model, out, json_output=json_output, record=record,
                               force=force)
    crane = load_crane(model)
    mass = 0.5 * crane.payload.max_mass_kg if payload_mass is None else payload_mass
    res = compute_demo(crane, mass)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    png, js = output_names(out_dir, ["demo.png", "demo.json"], force)
    _plot(crane, res, png)
    summary = dict(res["summary"], plot=str(png), data=str(js))
    data = dict(summary, lengths_m=res["lengths"].tolist(), tensions_n=res["tensions"].tolist(),
                margins_n=res["margins"].tolist())
    _io.write_text(js, json.dumps(data, indent=1))
    if json_output:
        print(json.dumps(summary))
    else:
        print(_table(res))
        s = summary
        print(
            f"\n{s['points']} poses on {s['model']} with {s['payload_kg']:g} kg: "
            f"{'all tension-feasible' if s['all_feasible'] else 'SOME INFEASIBLE'}; "
            f"smallest margin {s['min_margin_n']:.0f} N (cable {s['min_margin_cable']}), "
            f"tensions {s['min_tension_n']:.0f}..{s['max_tension_n']:.0f} N; "
            f"FK round trip within {s['fk_max_position_error_m']:.1e} m / "
            f"{s['fk_max_rotation_error_rad']:.1e} rad in <= {s['fk_max_iterations']} iterations"
        )
        print(f"plot: {png}\ndata: {js}")
    return 0 if summary["all_feasible"] else 1


#: the teleoperation script: (t [s], kind, value), see robocrane.apps.simulate
TELEOP_START = (0.6, -0.3, 4.72, 0.0, 0.0, 0.0)
TELEOP_SCRIPT: list[tuple[float, str, object]] = [
    (0.0, "button", "servo"),
    (0.0, "button", 3), (0.1, "button", 3), (0.2, "button", 3),  # rate up to 0.8
    (0.5, "input", [-0.8, 0.0, 0.0, 0.0, 0.0, 0.0]),           # base frame: along -X
    (2.5, "input", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
    (3.0, "frame", "platform"),
    (3.0, "input", [0.0, 0.0, 0.0, 0.0, 0.0, 0.8]),           # yaw about the platform origin
    (5.0, "input", [0.0, 0.0, 0.0, 0.0, 0.0, -0.8]),
    (7.0, "frame", "tool:pipe-flange"),
    (7.0, "input", [0.0, 0.0, 0.0, 0.6, 0.0, 0.0]),           # roll about the pipe flange
    (8.5, "input", [0.0, 0.0, 0.0, -0.6, 0.0, 0.0]),
    (10.0, "frame", "base"),
    (10.0, "input", [0.8, 0.0, 0.0, 0.0, 0.0, 0.0]),           # back over the table
    (12.0, "input", [0.0, 0.0, 0.8, 0.0, 0.0, 0.0]),           # down towards the table
    (13.0, "input", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
    (13.5, "button", 6),                                       # force control: touch down
    (20.0, "button", 6),                                       # force control off
    (20.2, "input", [0.0, 0.0, -0.8, 0.0, 0.0, 0.0]),          # lift off (Z is down)
    (21.7, "input", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
    (22.2, "button", "stop"),
]
TELEOP_DURATION_S = 22.5
TELEOP_PAYLOAD_KG = 150.0


def run_teleop_demo(model: str, out: str | Path, *, json_output: bool = False,
                    duration_s: float = TELEOP_DURATION_S, record: str | Path | None = None,
                    force: bool = False) -> int:
    """The simulated teleoperation demo; returns an exit status (0 when all went well)."""
    from robocrane.apps.simulate import simulate
    from robocrane.poses import pose_from_xyzrpy

    crane = load_crane(model)
    start = pose_from_xyzrpy(*TELEOP_START) if crane.name == "nist-large" else None
    script = TELEOP_SCRIPT if crane.tools.get("pipe-flange") is not None else [
        e for e in TELEOP_SCRIPT if not (e[1] == "frame" and str(e[2]).startswith("tool"))]
    if record is not None:
        _io.claim(record, "overwrite" if force else "error")
    tr = simulate(crane, script, duration_s=duration_s, payload_mass=TELEOP_PAYLOAD_KG,
                  start_pose=start, record=record, record_force=force)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    png, js = output_names(out_dir, ["teleop.png", "teleop.json"], force)
    _plot_teleop(crane, tr, png)
    s = tr.summary()
    force_mode = tr.mode == "force"
    # the last 1.5 s of force control
    settled = force_mode & (tr.t > tr.t[force_mode][-1] - 1.5) if force_mode.any() else force_mode
    s.update(
        model=crane.name, payload_kg=TELEOP_PAYLOAD_KG, plot=str(png),
        data=str(js), log=tr.log,
        force_setpoint_n=200.0,
        force_settled_mean_n=float(tr.force_z[settled].mean()) if settled.any() else None,
        modes=sorted(set(tr.mode.tolist())),
        final_mode=str(tr.mode[-1]),
        tensions_within_limits=bool(tr.tensions.min() >= crane.cables.t_min_n
                                    and tr.tensions.max() <= crane.cables.t_max_n),
        events=[f"{t:.2f} s: {e}" for t, e in tr.events],
    )
    _io.write_text(js, json.dumps(s, indent=1))
    ok = s["tensions_within_limits"] and not s["faults"] and s["final_mode"] == "stopped"
    if json_output:
        print(json.dumps(s))
    else:
        print(f"simulated teleoperation of {crane.name} with {TELEOP_PAYLOAD_KG:g} kg, "
              f"{s['duration_s']:.1f} s, {s['cycles']} control cycles")
        for line in s["events"]:
            print("  " + line)
        print(f"cable tensions {s['min_tension_n']:.0f}..{s['max_tension_n']:.0f} N "
              f"(limits {crane.cables.t_min_n:g}..{crane.cables.t_max_n:g} N): "
              f"{'within limits' if s['tensions_within_limits'] else 'LIMIT VIOLATED'}")
        if s["force_settled_mean_n"] is not None:
            print(f"force control: contact force settled at {s['force_settled_mean_n']:.0f} N "
                  f"(set-point {s['force_setpoint_n']:.0f} N)")
        print(f"pose estimate within {s['max_estimate_error_m'] * 1000:.2f} mm of the plant; "
              f"control cycle median {s['cycle_median_us']:.0f} us, p99 {s['cycle_p99_us']:.0f} us")
        print(f"plot: {png}\ndata: {js}")
        if tr.log is not None:
            print(f"session log: {tr.log['path']} ({tr.log['bytes'] / 1e6:.1f} MB)")
    return 0 if ok else 1


def _plot_teleop(crane: Crane, tr: Any, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = tr.t
    fig, axes = plt.subplots(4, 1, figsize=(10, 12), sharex=True)
    for i in range(6):
        line, = axes[0].plot(t, tr.lengths_cmd[:, i], lw=1.2, label=f"cable {i + 1} cmd")
        axes[0].plot(t, tr.lengths_meas[:, i], lw=0.8, ls="--", color=line.get_color())
        axes[1].plot(t, tr.tensions[:, i], lw=1, label=f"cable {i + 1}")
    axes[0].set_ylabel("cable length [m]\n(solid: commanded, dashed: measured)")
    axes[0].legend(ncol=6, fontsize=7)
    axes[0].set_title(f"{crane.name}: simulated teleoperation")
    axes[1].axhline(crane.cables.t_min_n, color="k", ls="--", lw=1)
    axes[1].axhline(crane.cables.t_max_n, color="r", ls="--", lw=1)
    axes[1].set_ylabel("tension [N]")
    axes[1].set_yscale("log")
    for j, name in enumerate("xyz"):
        axes[2].plot(t, tr.pose[:, j, 3], label=f"{name} (plant)")
    axes[2].set_ylabel("platform position [m]")
    axes[2].legend(fontsize=8)
    axes[3].plot(t, tr.force_z, label="contact force Fz")
    axes[3].axhline(200.0, color="k", ls=":", lw=1, label="set-point")
    axes[3].set_ylabel("force sensor [N]")
    axes[3].set_xlabel("time [s]")
    modes = tr.mode
    starts = np.flatnonzero(np.r_[True, modes[1:] != modes[:-1]])
    for k, s0 in enumerate(starts):
        s1 = starts[k + 1] if k + 1 < len(starts) else len(modes) - 1
        if modes[s0] == "force":
            for ax in axes:
                ax.axvspan(t[s0], t[s1], color="orange", alpha=0.12)
    axes[3].legend(fontsize=8)
    fig.tight_layout()
    _io.save_figure(fig, path, dpi=90)
    plt.close(fig)
