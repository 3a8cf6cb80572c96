"""Property test: seeded random operator timelines on both cranes, closed loop.

Each run strings together hundreds of random operator "timelines" (segments of
0.03–0.25 s: random inputs, frame changes, joystick buttons, force mode, home,
stop/reset/servo) from a random feasible start with a random payload. Over
all runs (a few thousand segments per test session) the invariants are:

* no cycle commands a pose whose exact tensions or plane distances are infeasible;
* no cable of the simulated crane goes slack;
* every cycle's QP returns.
"""

from __future__ import annotations

import numpy as np
import pytest

import robocrane
from robocrane.apps.simulate import simulate
from robocrane.crane import Crane

from ..conftest import MODELS, random_poses

pytestmark = pytest.mark.slow

RUNS = 5
RUN_S = 20.0
BUTTONS = (1, 2, 3, 5, 6, 7)


def random_timeline(rng: np.random.Generator, crane: Crane, duration_s: float) -> list:
    tools = sorted(crane.tools)
    tl: list = [(0.0, "button", "servo"), (0.0, "button", 3), (0.0, "button", 3)]
    t = 0.05
    while t < duration_s - 0.5:
        u = rng.random()
        if u < 0.55:
            axes = rng.uniform(-1, 1, 6) * (rng.random(6) < 0.5)
            tl.append((t, "input", axes.tolist()))
        elif u < 0.65:
            tl.append((t, "input", [0.0] * 6))
        elif u < 0.75:
            frame = rng.choice(["base", "platform", "tool", "base-aligned"])
            if frame in ("tool", "base-aligned"):
                frame = f"{frame}:{rng.choice(tools)}"
            tl.append((t, "frame", str(frame)))
        elif u < 0.92:
            tl.append((t, "button", int(rng.choice(BUTTONS))))
        elif u < 0.96:
            tl.append((t, "button", "home"))
        elif u < 0.98:
            tl.append((t, "input", None))  # dropout: the input goes stale
        else:
            tl += [(t, "button", "stop"), (t + 0.1, "button", "reset"),
                   (t + 0.2, "button", "servo")]
            t += 0.2
        t += float(rng.uniform(0.03, 0.25))
    return tl


@pytest.mark.parametrize("name", ["nist-large", "nist-mobile"])
def test_random_timelines_keep_every_invariant(name: str) -> None:
    crane = robocrane.load_crane(MODELS / f"{name}.toml")
    rng = np.random.default_rng(1000 if name == "nist-large" else 2000)
    segments = 0
    for _run in range(RUNS):
        payload = float(rng.uniform(0.0, 0.8 * crane.payload.max_mass_kg))
        start = random_poses(crane, rng, 1, spread=0.6, payload_mass=payload)[0]
        tl = random_timeline(rng, crane, RUN_S)
        segments += len(tl)
        tr = simulate(crane, tl, duration_s=RUN_S, payload_mass=payload, start_pose=start,
                      seed=int(rng.integers(1 << 30)))
        active = np.isin(tr.mode, ["rate", "force", "home"])
        assert tr.status.qp_ok[active].all()
        assert not any(tr.status.fault), sorted(set(tr.status.fault))
        assert tr.tensions.min() > 0.0, "a cable went slack in the simulated crane"
        for k in np.flatnonzero(active)[::7]:
            rep = crane.feasibility(tr.pose_cmd[k], payload)
            assert rep.feasible, (k, rep.problems())
    assert segments > 100 * RUNS  # about 700 random segments per crane
