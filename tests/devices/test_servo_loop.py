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

from robocrane.apps.servo import HIST_BIN_S, LoopStats, RealtimeOptions, keep_off_loop_cpu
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


def test_the_processes_a_pinned_servo_starts_stay_off_the_loops_cpu() -> None:
    # in a child process, as robocrane servo: kept off first, then a process started
    # (the panel, the session writer), then the loop pinned
    code = textwrap.dedent("""
        import os, subprocess, sys
        from robocrane.apps.servo import RealtimeOptions, apply_realtime, keep_off_loop_cpu
        cpus = sorted(os.sched_getaffinity(0))
        opts = RealtimeOptions(cpu=cpus[-1])
        print(keep_off_loop_cpu(opts))
        child = subprocess.run([sys.executable, "-c",
                                "import os; print(sorted(os.sched_getaffinity(0)))"],
                               capture_output=True, text=True, check=True).stdout.strip()
        apply_realtime(opts)
        print(cpus, child, sorted(os.sched_getaffinity(0)))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    note, sets = r.stdout.splitlines()
    if note.endswith("the loop shares it"):  # (a one-CPU machine: nothing to keep off)
        return
    cpus, child, loop = (json.loads(x) for x in sets.replace("] [", "]|[").split("|"))
    assert note.startswith(f"the other processes kept off CPU {cpus[-1]}")
    assert child == cpus[:-1] and loop == [cpus[-1]]
    assert keep_off_loop_cpu(RealtimeOptions()) is None  # (not pinned: nothing moves)


@pytest.mark.slow
def test_a_pinned_servo_keeps_its_panel_and_session_writer_off_the_loops_cpu(
        tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    pytest.importorskip("viser")
    import os
    import signal
    import socket
    import time

    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        pytest.skip("one CPU: nothing to keep off the loop's")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, ROBOCRANE_RUNTIME_DIR=str(tmp_path))
    servo = subprocess.Popen(
        [sys.executable, "-m", "robocrane.apps.cli", "servo", "--hw", "sim",
         "--duration", "120", "--cpu", str(cpus[-1]), "--record", str(tmp_path / "s.mcap"),
         "--panel", "--port", str(port)], env=env, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, text=True)

    def allowed(pid: int) -> list[int]:  # (of the process's main thread)
        return sorted(os.sched_getaffinity(pid))

    def children() -> dict[int, str]:
        out = {}
        for d in Path("/proc").iterdir():
            try:
                stat = (d / "stat").read_text()
                if d.name.isdigit() and int(stat.rsplit(")", 1)[1].split()[1]) == servo.pid:
                    out[int(d.name)] = (d / "cmdline").read_bytes().decode(errors="replace")
            except (OSError, ValueError, IndexError):
                continue
        return out

    try:
        t_end = time.monotonic() + 240.0
        kids: dict[int, str] = {}
        while time.monotonic() < t_end and servo.poll() is None:
            kids = children()
            if allowed(servo.pid) == [cpus[-1]] and any("panel" in c for c in kids.values()):
                break  # the loop is pinned and the panel runs
            time.sleep(0.2)
        assert servo.poll() is None, servo.stderr.read() if servo.stderr else ""
        from robocrane.apps.channel import ChannelClient

        with ChannelClient(tmp_path / "servo.sock", timeout_s=60.0) as c:
            assert c.status()  # (the loop answers it between two cycles: it runs)
        assert allowed(servo.pid) == [cpus[-1]]  # the loop thread (the main one) pinned
        assert any("panel" in c for c in kids.values()), kids
        for pid in kids:
            assert cpus[-1] not in allowed(pid), (pid, kids[pid])
    finally:
        servo.send_signal(signal.SIGINT)
        try:
            _out, err = servo.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            servo.kill()
            _out, err = servo.communicate()
    assert servo.returncode == 0, err[-2000:]
    assert f"the other processes kept off CPU {cpus[-1]}" in err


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
