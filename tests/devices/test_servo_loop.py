"""The servo host loop: its timing statistics, the real-time options (applied or
refused with a message), status times from the start, and servo-on refused without
a position reference."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import textwrap
import uuid
from contextlib import redirect_stderr
from pathlib import Path

import pytest

from robocrane.apps.servo import HIST_BIN_S, LoopStats, RealtimeOptions
from robocrane.errors import RobocraneError


def test_loop_stats_percentiles_overruns_and_late_cycles() -> None:
    s = LoopStats(0.001)
    t = 0.0
    for k in range(1000):
        p = 0.0035 if k % 100 == 99 else 0.001  # 1 % of the periods are 3.5 ms
        s.record(t, t + (0.0012 if k % 100 == 99 else 0.0004), t + 0.001)
        t += p
    assert s.cycles == 999 and s.late == 9  # (the first cycle has no period yet)
    assert s.overruns == 10  # the work of those cycles ended after the next start
    assert abs(s.percentile_s(50) - 0.001) <= HIST_BIN_S
    assert abs(s.percentile_s(99.5) - 0.0035) <= HIST_BIN_S
    summary = s.summary()
    assert summary["period_max_ms"] == pytest.approx(3.5, abs=1e-6)
    assert sum(n for _, n in s.histogram(0.5)) == 999


def test_realtime_options_are_validated() -> None:
    with pytest.raises(RobocraneError, match="--rt-priority"):
        RealtimeOptions(priority=0)
    with pytest.raises(RobocraneError, match="--cpu"):
        RealtimeOptions(cpu=4096)


def test_realtime_options_applied_or_explained() -> None:
    # in a child process: SCHED_FIFO and locked memory must not stay on the test process
    code = textwrap.dedent("""
        import os
        from robocrane.apps.servo import RealtimeOptions, apply_realtime
        cpu = sorted(os.sched_getaffinity(0))[-1]
        for line in apply_realtime(RealtimeOptions(priority=10, cpu=cpu, lock_memory=True)):
            print(line)
        print("affinity", sorted(os.sched_getaffinity(0)) == [cpu])
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 4 and lines[-1] == "affinity True"
    assert lines[1] == "SCHED_FIFO priority 10" or "CAP_SYS_NICE" in lines[1]
    assert lines[2] == "memory locked (mlockall)" or "memlock" in lines[2]


@pytest.mark.slow
def test_servo_reports_loop_timing_and_times_from_the_start() -> None:
    pytest.importorskip("mujoco")
    r = subprocess.run([sys.executable, "-m", "robocrane.apps.cli", "servo", "--hw", "sim",
                        "--duration", "0.5", "--servo-on", "--json", "--print-every", "0.1",
                        "--rt-priority", "10", "--lock-memory"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = [json.loads(line) for line in r.stdout.splitlines()]
    loop = rows[-1]["loop"]
    assert loop["cycles"] >= 450 and {"overruns", "period_p999_ms", "period_max_ms"} <= set(loop)
    status = rows[:-1]
    assert 0.0 <= status[0]["t_s"] < 0.05 and status[-1]["t_s"] < 0.6  # from the start
    assert all("overruns" in row for row in status)
    assert "real time: " in r.stderr and "robocrane servo: loop cycles" in r.stderr


@pytest.mark.slow
def test_servo_on_is_refused_without_a_reference(tmp_path: Path) -> None:
    pytest.importorskip("canopen")
    pytest.importorskip("mujoco")
    from robocrane.apps.cli import main
    from robocrane.devices.drive_emulator import DriveEmulator

    channel = f"robocrane-servo-{uuid.uuid4().hex[:8]}"
    text = textwrap.dedent(f"""
        name = "lab"
        [control]
        period_s = 0.004
        [clock]
        backend = "monotonic"
        [drives]
        backend = "canopen"
        interface = "virtual"
        channel = "{channel}"
        node_ids = [1, 2, 3, 4, 5, 6]
        sync_period_s = 0.01
        [torque]
        backend = "canopen"
        rated_torque_nm = 1.0
        [analog]
        backend = "none"
        [operator]
        backend = "none"
    """)
    hw = tmp_path / "lab.toml"
    hw.write_text(text)
    with DriveEmulator(range(1, 7), interface="virtual", channel=channel):
        err = io.StringIO()
        with redirect_stderr(err):
            code = main(["servo", "--hw", str(hw), "--servo-on", "--duration", "1",
                         "--no-record"])
    assert code == 2
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and "servo-on refused" in lines[0], lines
    assert f"robocrane home --hw {hw} --at-home" in lines[0]
