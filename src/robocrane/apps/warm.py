"""``robocrane cache warm``: compile what the main jobs use, ahead of their first run.

Rather than a list of kernel functions (they move as the code does), it runs small
versions of the jobs themselves, so whatever they compile is compiled here and
lands in numba's cache (:mod:`robocrane._numba_cache`):

* :func:`robocrane.simulate` on each shipped crane model with each output path
  (position, velocity, torque): servo on, a move in the base and tool frames, force
  control, the stiffness mode, home and stop; the plant steps natively and through
  its public-API fallback;
* a tiny study of each kind (workspace, orientation, design) and a batched
  :func:`~robocrane.studies.evaluate` (the general and the paired kernels).

Run by the set-up (``make``'s ``$(STAMP)`` rule), so ``make demo`` and a first study
start without a minute of silence; a second run only loads the cache (seconds).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, Literal, TextIO

import numpy as np
from numba.core import event

CRANE_MODELS = ("nist-large", "nist-mobile")
OUTPUTS: tuple[Literal["position", "velocity", "torque"], ...] = (
    "position", "velocity", "torque")
WARM_S = 0.3
"""Simulated time of each short run [s] (long enough for every event of the timeline)."""

TIMELINE: list[tuple[float, str, Any]] = [
    (0.0, "button", "servo"),
    (0.0, "input", [0.4, 0.0, 0.2, 0.0, 0.0, 0.2]),
    (0.05, "frame", "tool"),
    (0.08, "button", "force"),
    (0.12, "button", "force"),
    (0.14, "button", "stiffness"),
    (0.18, "button", "stiffness"),
    (0.2, "button", "home"),
    (0.27, "button", "stop"),
]
"""One short run through the modes the controller has (rate in two frames, force,
stiffness, home, stop)."""


def _simulations(model: str) -> None:
    from robocrane.apps.simulate import settings_from_profile, simulate
    from robocrane.hwprofile import load_hw_profile
    from robocrane.model import load_crane
    from robocrane.sim.options import SimOptions
    from robocrane.sim.plant import SimulatedCrane

    crane = load_crane(model)
    base = settings_from_profile(load_hw_profile(), crane)
    for output in OUTPUTS:
        simulate(crane, TIMELINE, duration_s=WARM_S, payload_mass=0.0, seed=0,
                 settings=replace(base, output=output))
    for native in (None, False):  # the compiled batch loop and the Python-loop fallback
        SimulatedCrane(crane, options=SimOptions(native=native)).step(3)


def _studies(model: str) -> None:
    from robocrane.model import load_crane
    from robocrane.studies import evaluate, load_study_data, run_study

    grid = {"x_m": [-1.0, 1.0], "y_m": [-1.0, 1.0], "z_m": [1.0, 4.0], "cells": 3}
    studies: list[dict[str, Any]] = [
        {"study": {"name": "warm-ws", "kind": "workspace", "model": model}, "grid": grid,
         "payload": {"mass_kg": [0.0, 100.0]}, "output": {"plots": False}},
        {"study": {"name": "warm-or", "kind": "orientation", "model": model},
         "grid": {"rx_rad": [-0.1, 0.1], "ry_rad": [-0.1, 0.1], "rz_rad": [-0.2, 0.2],
                  "cells": 3}, "output": {"plots": False}},
        {"study": {"name": "warm-design", "kind": "design", "model": model}, "grid": grid,
         "design": {"upper_half_side_m": [2.5, 3.0], "exit_offset_m": [0.0, 0.25]},
         "output": {"plots": False}},
    ]
    for data in studies:
        run_study(load_study_data(data, f"<warm-up {data['study']['kind']} study>"))
    crane = load_crane(model)
    rng = np.random.default_rng(0)
    h = float(crane.home[2, 3])
    poses = np.column_stack([rng.uniform(-0.5, 0.5, (64, 2)), rng.uniform(0.5, 1.5, 64) * h,
                             rng.uniform(-0.1, 0.1, (64, 3))])
    evaluate(crane, poses, 100.0, (0.0, 0.0, 0.3), exact_condition=True, lengths=True)


JOBS: tuple[tuple[str, Callable[[str], None]], ...] = (
    ("simulate", _simulations), ("studies", _studies))


class _CompileCounter(event.Listener):
    """Counts the robocrane functions numba compiles (cache loads are not compiles)."""

    def __init__(self) -> None:
        self.count = 0

    def on_start(self, ev: Any) -> None:
        module = getattr(getattr((ev.data or {}).get("dispatcher"), "py_func", None),
                         "__module__", "") or ""
        if module == "robocrane" or module.startswith("robocrane."):
            self.count += 1

    def on_end(self, ev: Any) -> None:
        pass


def warm(stream: TextIO | None = None) -> dict[str, Any]:
    """Run the warm-up jobs, one line before and one after on ``stream`` (stdout);
    returns what ran and how long it took."""
    from robocrane._numba_cache import current
    from robocrane.apps.compile_notice import already_said

    already_said("robocrane cache warm")
    out = sys.stdout if stream is None else stream
    print("compiling robocrane's kernels for this environment, about a minute…", file=out,
          flush=True)
    counter = _CompileCounter()
    t0 = time.perf_counter()
    times: dict[str, float] = {}
    with event.install_listener("numba:compile", counter):
        for model in CRANE_MODELS:
            for name, job in JOBS:
                t = time.perf_counter()
                job(model)
                times[f"{name} {model}"] = time.perf_counter() - t
    total = time.perf_counter() - t0
    where = current().directory
    done = (f"compiled {counter.count} robocrane functions" if counter.count
            else "every kernel was cached already")
    print(f"{done} in {total:.0f} s (cache: {where})", file=out, flush=True)
    return {"seconds": total, "compiled": counter.count, "jobs_s": times,
            "directory": str(where)}

