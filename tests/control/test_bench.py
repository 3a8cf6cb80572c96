"""``robocrane bench control``: the rows it prints (structure and consistency, not speed)."""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")


@pytest.mark.slow
def test_control_bench_rows() -> None:
    from robocrane.apps.bench import control as bench
    from robocrane.control.controller import STAGES
    from robocrane.control.solvers import BACKENDS

    rows = bench.run(quick=True, seconds=0.8)
    by_name = {r["name"]: r for r in rows}
    stages = [f"control cycle stage: {s}" for s in STAGES if s != "total"]
    assert [r["name"] for r in rows[: len(stages)]] == stages
    total = by_name["control cycle total (gi)"]
    assert total["baseline"] > 0 and total["ratio"] == pytest.approx(
        total["baseline"] / total["median"])
    assert by_name["control cycle stage: qp"]["baseline"] > 0
    for r in rows:
        assert 0 < r["median"] <= r["p99"], r
    near = by_name["near obstacles: control cycle total"]
    share = float(near["note"].split("table: ")[1].split("%")[0])
    assert share > 20  # the platform did come close: the tracked clearance was exercised
    assert "near obstacles: stage qp (with the clearance)" in by_name
    solvers = [r for r in rows if r["name"].startswith("QP solve")]
    assert len(solvers) == len(BACKENDS)
    for r in solvers:
        assert r["failures"] == 0 and r["max_violation"] < 1e-6 and r["max_objective_gap"] < 1e-6
