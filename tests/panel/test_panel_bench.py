"""The panel's timing benchmark (``python -m robocrane.apps.panel.bench``): both
configurations run, the real-time options reach the loop in both, and the panel process
never inherits the loop's real-time priority."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading

import pytest


def _fifo_allowed() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (AttributeError, OSError):
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler") or not _fifo_allowed(),
                    reason="SCHED_FIFO is not allowed here")
def test_a_panel_started_from_a_real_time_thread_runs_at_the_lowest_priority() -> None:
    from robocrane.apps.panel.process import PANEL_NICE, _lower_priority

    seen: dict[str, int] = {}

    def spawn() -> None:  # (a thread of its own: the policy is per thread)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(5)"],
                                 preexec_fn=_lower_priority)
        try:
            seen["policy"] = os.sched_getscheduler(child.pid)
            seen["nice"] = os.getpriority(os.PRIO_PROCESS, child.pid)
        finally:
            child.kill()
            child.wait()

    t = threading.Thread(target=spawn)
    t.start()
    t.join()
    assert seen == {"policy": os.SCHED_OTHER, "nice": PANEL_NICE}


@pytest.mark.slow
def test_the_benchmark_measures_both_configurations(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("mujoco")
    from robocrane.apps.panel.bench import main

    assert main(["--duration", "1.5", "--warmup", "0.5", "--rounds", "1", "--no-browser",
                 "--rt-priority", "10", "--lock-memory", "--port", "8391", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = out["runs"]
    assert set(rows) == {"without panel", "with panel"}
    for row in rows.values():
        assert row["cycles"] >= 1000  # ~1.5 s at 1 ms
        assert 900.0 < row["period_median_us"] < 1100.0
        assert len(row["overruns_by_round"]) == 1
    assert out["p99_ratio"] > 0.0
    # the loop's thread is back to ordinary scheduling after the runs
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
