"""Kinematics and statics of the large NIST crane, step by step.

Run: ``python examples/kinematics_and_tensions.py`` (from the repository root).

1. load the model, 2. inverse kinematics at a pose, 3. forward kinematics back
from the lengths, 4. tensions with a payload and the feasibility report,
5. move the platform in each command frame and show what stays fixed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import robocrane
from robocrane.poses import compose_increment

MODELS = Path(__file__).resolve().parents[1] / "models"


def main() -> None:
    crane = robocrane.load_crane(MODELS / "nist-large.toml")
    pose = robocrane.pose_from_xyzrpy(0.4, 0.2, 3.3, math.radians(3), 0.0, math.radians(10))

    lengths = crane.cable_lengths(pose)
    print("cable lengths [m]:", np.round(lengths, 4))

    fk = crane.forward_kinematics(lengths)
    print(f"forward kinematics: {fk.iterations} iterations, residual {fk.residual:.1e} m")

    report = crane.feasibility(pose, payload_mass=600.0, payload_com=(0.0, 0.0, 0.5))
    print("tensions [N]:", np.round(report.tensions, 1))
    print(f"smallest margin {report.min_margin:.0f} N on cable {report.limiting_cable + 1};",
          "feasible" if report.feasible else "infeasible: " + "; ".join(report.problems()))

    k = crane.stiffness(pose, 600.0, (0.0, 0.0, 0.5))
    print("translational stiffness diagonal [N/m]:", np.round(np.diag(k)[:3]))

    flange = crane.tool("pipe-flange")
    twist = [0.0, 0.0, 0.0, 0.0, 0.0, math.radians(5)]  # 5 deg about Z
    for frame in ("base", "platform", "tool", "base-aligned"):
        new = compose_increment(pose, twist, frame, flange)
        moved_origin = np.linalg.norm(new[:3, 3] - pose[:3, 3])
        moved_tool = np.linalg.norm((new @ flange)[:3, 3] - (pose @ flange)[:3, 3])
        print(f"{frame:>12}: platform origin moves {moved_origin * 1000:6.1f} mm, "
              f"flange moves {moved_tool * 1000:6.1f} mm")


if __name__ == "__main__":
    main()
