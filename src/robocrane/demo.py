"""The demonstration job (``robocrane demo``, the README's main command).

Walks the platform of a crane model along a closed path through its
workspace — a lap around the home pose with a lift and a tilt — carrying a
payload, and at every point computes inverse kinematics (cable lengths),
forward kinematics back from those lengths (warm-started from the previous
point, as the controller does every cycle), and the cable tensions with their
margins. Prints a table, and writes ``demo.png`` (lengths, tensions against
their limits, forward-kinematics error) and ``demo.json`` into the output
directory.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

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
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run_demo(model: str, out: str | Path, *, json_output: bool = False,
             payload_mass: float | None = None) -> int:
    """Run the demo on ``model`` and write its outputs into ``out``; returns an exit status."""
    crane = load_crane(model)
    mass = 0.5 * crane.payload.max_mass_kg if payload_mass is None else payload_mass
    res = compute_demo(crane, mass)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    png = out_dir / "demo.png"
    _plot(crane, res, png)
    summary = dict(res["summary"], plot=str(png), data=str(out_dir / "demo.json"))
    data = dict(summary, lengths_m=res["lengths"].tolist(), tensions_n=res["tensions"].tolist(),
                margins_n=res["margins"].tolist())
    (out_dir / "demo.json").write_text(json.dumps(data, indent=1))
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
        print(f"plot: {png}\ndata: {out_dir / 'demo.json'}")
    return 0 if summary["all_feasible"] else 1
