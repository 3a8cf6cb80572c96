"""Property test and fault drills on the simulated crane's ground truth (the runs of
``robocrane soak``, :mod:`robocrane.apps.soak`).

Each property run strings together random operator commands (inputs in every frame,
buttons, run-time rate and force set-point, force, stiffness, home, go-to moves,
dropouts, stop/reset/servo) from a random start the controller keeps, with a random
payload up to the rating, and checks the plant's true tensions every cycle against
``[t_min, t_max]``, the set-points against the commanded pose's cable lengths, that no
fault latches, that every commanded pose is exactly feasible, and that the true platform
keeps its distance from the upper plane and the obstacles. A drill injects one
fault class while the platform moves with its rated payload and checks the detection,
its latency, what the platform did after it and that no drive is left enabled.
"""

from __future__ import annotations

import json

import pytest

from robocrane.apps import soak
from robocrane.apps.cli import main

pytestmark = pytest.mark.slow

SEEDS = range(10, 18)  # four runs per crane (the crane alternates with the seed)


@pytest.mark.parametrize("seed", SEEDS)
def test_a_random_timeline_keeps_every_invariant_on_the_true_crane(seed: int) -> None:
    r = soak.run_property(seed)
    assert r.cycles == int(soak.RUN_S * 1000)
    assert not r.violations, r.violations
    assert r.commands >= 10  # a real timeline, not an idle run
    assert {"rate"} <= set(r.modes)
    assert 1.0 <= r.min_tension_ratio and r.max_tension_ratio <= 1.0
    assert r.plane_margin_m >= -soak.TRUE_POSE_TOL_M
    assert r.clearance_margin_m >= -soak.TRUE_POSE_TOL_M


#: soak runs (6 s, ``robocrane soak --only SEED --duration 6``) that once broke an
#: invariant, each for a reason fixed since: a stiffness hand-over braked at a corner of
#: the acceleration box (100502, 100929); the stiffness spring's anchor ran away from a
#: light platform (100579, 101441); a hand-over faster than the speed limit was cut to it
#: in one cycle (101302, 100847); the stiffness mode kept its tensions above t_min but
#: not the margin, and a hand-over's swing took them below (101847); the force law's
#: speed stepped at the hand-over (100179); a base-frame rotation moved the stiffness
#: mode's anchor at twice the platform speed limit (101008); the stiffness mode's
#: tension loop wound its integrator up against the band's edge (101017); the stiffness
#: mode's anchor, pushed towards the crate, took the true platform 20 mm into the
#: clearance the controller keeps (100465, 100903)
REGRESSION_SEEDS = (100502, 100929, 100579, 101441, 101302, 100847, 101847, 100179,
                    101008, 101017, 100465, 100903)


@pytest.mark.parametrize("seed", REGRESSION_SEEDS)
def test_a_timeline_that_once_broke_an_invariant_keeps_them_now(seed: int) -> None:
    r = soak.run_property(seed, duration_s=6.0)
    assert not r.violations, r.violations
    assert 1.0 <= r.min_tension_ratio and r.max_tension_ratio <= 1.0


def test_a_run_that_drives_at_the_crate_keeps_its_clearance_on_the_true_crane() -> None:
    # (a long push in rate mode towards the crate: the true platform comes within a
    # fraction of a millimetre of the 50 mm the controller keeps, and stays outside it)
    r = soak.run_property(100093, duration_s=6.0)
    assert not r.violations, r.violations
    assert 0.0 <= r.clearance_margin_m < soak.TRUE_POSE_TOL_M, r.clearance_margin_m
    assert r.plane_margin_m > 0.0


#: how late each drilled fault may be noticed [s]: the supervision's debounce times (the
#: stale input: ``operator_timeout_s`` plus a cycle)
LATENCY_S = {"cable-slack": 0.1, "encoder-stuck": 0.1, "encoder-jump": 0.01,
             "encoder-drift": 0.05, "drive-fault": 0.01, "load-cell-nan": 0.01,
             "over-tension": 0.0011, "stale-input": 0.26}
"""(an over-tension: from the first true tension above ``t_max``, within one cycle)"""


@pytest.mark.parametrize("kind", soak.FAULT_KINDS)
def test_every_fault_class_is_noticed_and_leaves_the_crane_safe(kind: str) -> None:
    for seed in (1, 2):  # one drill on each crane (rated payload, moving)
        r = soak.run_drill(seed, kind)
        assert r.detected, f"{kind} on {r.crane} went unnoticed"
        assert r.latency_s <= LATENCY_S[kind], (r.crane, r.latency_s, r.reason)
        if kind in ("encoder-stuck", "encoder-jump"):
            # a loop that cannot see its drum cannot hold a position: all six brake
            assert r.drives_enabled_at_end == 0, (r.crane, r.reason)
        if kind not in ("cable-slack", "over-tension"):
            # (a broken cable leaves the platform swinging on five; the drilled pull
            # keeps pulling after the stop: neither is the controller's to bound)
            assert r.max_tension_after_n <= r.t_max_n, (r.crane, r.max_tension_after_n)
            assert r.travel_after_m < 0.01, (r.crane, r.travel_after_m)


def test_the_soak_command_prints_its_tables_and_writes_every_figure(tmp_path, capsys) -> None:
    out = tmp_path / "soak.json"
    code = main(["soak", "2", "--seed", "20", "--duration", "3", "--jobs", "1",
                 "--json", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "nist-large" in text and "nist-mobile" in text and "ok: 2 runs" in text
    data = json.loads(out.read_text())
    assert [r["seed"] for r in data["runs"]] == [20, 21] and data["drills"] == []
    assert main(["soak", "--duration", "nan"]) == 2
