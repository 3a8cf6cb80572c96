"""The run-time command channel without a browser: the protocol, the socket server polled
by the host loop, commands applied between cycles with a reply each, bad input refused
with a message and no motion, the shared-memory snapshot."""

from __future__ import annotations

import json
import socket
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robocrane.apps.channel.protocol import MAX_LINE_BYTES, decode_request, encode
from tests.panel.conftest import cycles


@pytest.mark.parametrize(("line", "why"), [
    (b"garbage", "not a JSON request"),
    (b"[1, 2]", "a request is a JSON object"),
    (b'{"op": "launch"}', "unknown op 'launch'"),
    (b'{"op": "command"}', "needs \"name\""),
    (b'{"op": "tune", "name": "smoothness", "value": true}', "a number"),
    (b"\xff\xfe", "not a JSON request"),
    (b'{"op": "status", "pad": "' + b"x" * MAX_LINE_BYTES + b'"}', "longer than"),
])
def test_bad_requests_are_named(line: bytes, why: str) -> None:
    req, msg = decode_request(line)
    assert req is None and why in msg


def test_encode_is_one_json_line_without_nan() -> None:
    line = encode({"a": float("nan"), "b": [1.0, float("inf")]})
    assert line.endswith(b"\n") and line.count(b"\n") == 1
    assert json.loads(line) == {"a": None, "b": [1.0, None]}


class Peer:
    """A raw socket client (the tests also send garbage)."""

    def __init__(self, path: Path) -> None:
        self.s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.s.settimeout(5.0)
        self.s.connect(str(path))
        self.buf = b""

    def send(self, data: bytes) -> None:
        self.s.sendall(data)

    def reply(self, ctl: Any, link: Any) -> dict[str, Any]:
        """Run host-loop cycles until a reply line arrives."""
        self.s.setblocking(False)
        try:
            for _ in range(200):
                cycles(ctl, link, 1)
                try:
                    self.buf += self.s.recv(65536)
                except BlockingIOError:
                    pass
                if b"\n" in self.buf:
                    line, _, self.buf = self.buf.partition(b"\n")
                    out: dict[str, Any] = json.loads(line)
                    return out
        finally:
            self.s.setblocking(True)
        raise AssertionError("no reply")

    def ask(self, ctl: Any, link: Any, **req: Any) -> dict[str, Any]:
        self.send(encode(req))
        return self.reply(ctl, link)


def test_commands_are_applied_by_the_loop_between_cycles(linked: Any) -> None:
    ctl, link = linked
    p = Peer(link.socket_path)
    p.send(encode({"op": "command", "name": "servo", "id": 7}))
    # nothing happens until the host loop polls
    assert ctl.mode.mode.label == "off"
    r = p.reply(ctl, link)
    assert r == {"id": 7, "ok": True, "applied": True, "command": "servo", "mode": "rate"}
    assert ctl.mode.mode.label == "rate"
    r = p.ask(ctl, link, op="command", name="frame:platform")
    assert r["applied"] and ctl.mode.frame == 1


@pytest.mark.parametrize(("name", "reason"), [
    ("rate:7", "rate: 7 is not within [0, 1]"),
    ("force-setpoint:-5", "not within"),
    ("stiffness-gains:0,1", "not within"),
    ("goto:0,0,0.2,0,0,0", "below the upper plane"),        # at the upper structure
    ("goto:3,0,4.5,0,0,0", "below t_min"),                   # far out to the side
    ("goto:0.6,-0.3,5.4,0,0,0", "work-table"),               # inside the work table
    ("frame:tool:nosuch", "the model has no tool 'nosuch'"),
])
def test_bad_values_are_refused_with_the_reason_and_nothing_moves(
        linked: Any, name: str, reason: str) -> None:
    ctl, link = linked
    p = Peer(link.socket_path)
    assert p.ask(ctl, link, op="command", name="servo")["applied"]
    before = np.array(ctl.pose_cmd)
    r = p.ask(ctl, link, op="command", name=name)
    assert r["ok"] and not r["applied"] and reason in r["refusal"], r
    assert ctl.mode.mode.label == "rate"
    cycles(ctl, link, 50)
    assert np.allclose(ctl.pose_cmd, before, atol=1e-9)


def test_wrong_mode_unknown_command_and_garbage(linked: Any) -> None:
    ctl, link = linked
    p = Peer(link.socket_path)
    r = p.ask(ctl, link, op="command", name="goto:0.1,0,4.7,0,0,0")  # drives off
    assert not r["applied"] and "goto: not from off" in r["refusal"]
    assert p.ask(ctl, link, op="command", name="stop")["applied"]
    r = p.ask(ctl, link, op="command", name="servo")
    assert not r["applied"] and "only reset leaves stopped" in r["refusal"]
    r = p.ask(ctl, link, op="command", name="launch-missiles")
    assert r["ok"] is False and "unknown or malformed command" in r["error"]
    p.send(b"this is not json\n")
    assert "not a JSON request" in p.reply(ctl, link)["error"]
    p.send(b'"just a string"\n')
    assert "JSON object" in p.reply(ctl, link)["error"]
    # the connection still serves well-formed requests, and the mode did not change
    assert p.ask(ctl, link, op="status")["status"]["mode"] == "stopped"
    assert p.ask(ctl, link, op="command", name="reset")["applied"]
    assert ctl.mode.mode.label == "off"


def test_an_endless_line_closes_that_client_only(linked: Any) -> None:
    ctl, link = linked
    bad, good = Peer(link.socket_path), Peer(link.socket_path)
    bad.send(b"x" * (MAX_LINE_BYTES + 10))
    assert "longer than" in bad.reply(ctl, link)["error"]
    assert good.ask(ctl, link, op="status")["ok"]


def test_hello_and_status_carry_what_clients_need(linked: Any) -> None:
    ctl, link = linked
    p = Peer(link.socket_path)
    info = p.ask(ctl, link, op="hello", client="test")["info"]
    assert info["model"] == "nist-large" and info["dt_s"] == ctl.dt
    assert Path(info["snapshot"]["path"]).exists()
    assert set(info["tunable"]) >= {"smoothness", "tracking_vx"}
    assert info["t_min_n"] < info["t_alarm_n"] <= info["t_max_n"]
    cycles(ctl, link, 30)
    st = p.ask(ctl, link, op="status")["status"]
    assert st["mode"] == "off" and len(st["pose_estimate_xyzrpy"]) == 6
    from robocrane.apps.channel.host import status_timing

    timing = status_timing(st, ctl.dt)
    assert timing["cycles"] >= 30 and "period_p99_us" in timing
    assert any(c.startswith("test-") for c in st["channel"]["clients"])


def test_tune_changes_objective_weights_only_within_range(linked: Any) -> None:
    ctl, link = linked
    p = Peer(link.socket_path)
    r = p.ask(ctl, link, op="tune", name="smoothness", value=0.2)
    assert r["applied"] and ctl.cycle.qp_params["smoothness"] == 0.2
    r = p.ask(ctl, link, op="tune", name="tracking_wz", value=9.0)
    assert r["applied"] and ctl.cycle.weights[5] == 9.0
    r = p.ask(ctl, link, op="tune", name="smoothness", value=-1.0)
    assert not r["applied"] and "not within" in r["refusal"]
    r = p.ask(ctl, link, op="tune", name="t_hi_n", value=1e9)  # a limit: never
    assert r["ok"] is False and "not tunable" in r["error"]
    assert ctl.cycle.qp_params["smoothness"] == 0.2


def test_snapshot_mirrors_the_controller(linked: Any) -> None:
    from robocrane.apps.channel.snapshot import SnapshotReader

    ctl, link = linked
    reader = SnapshotReader(link.snapshot_path, ctl.dt)
    link.apply("servo")
    ctl.auto_twist = np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
    cycles(ctl, link, 400)
    row = reader.latest()
    assert row is not None
    assert row["mode"] == int(ctl.mode.mode) and row["cycle"] <= ctl.number
    # (the newest row is at most `every` cycles old)
    assert ctl.number - row["cycle"] <= link.snapshot.every
    assert np.allclose(row["pose_cmd"].reshape(4, 4)[:3, 3], ctl.pose_cmd[:3, 3], atol=1e-3)
    rows, n = reader.rows_since(0)
    assert n == len(rows) == reader.rows_written
    assert np.all(np.diff(rows[:, reader.layout["t_s"].offset]) > 0)
    stats = reader.timing_stats()
    assert stats["cycles"] == 400 and stats["step_median_us"] > 0
    ctl.command("stop")
    cycles(ctl, link, 30)
    assert any("stop" in e for _t, e in reader.text()["events"])
    reader.close()


def test_a_live_socket_is_not_taken_over(linked: Any) -> None:
    from robocrane.apps.channel import HostLink
    from robocrane.apps.channel.protocol import ChannelError

    ctl, link = linked
    with pytest.raises(ChannelError, match="already listening"):
        HostLink(ctl, socket_path=link.socket_path)
    assert (link.socket_path.stat().st_mode & 0o777) == 0o600
    plain = link.socket_path.with_name("notes.txt")
    plain.write_text("mine")
    with pytest.raises(ChannelError, match="not a socket"):
        HostLink(ctl, socket_path=plain)
    assert plain.read_text() == "mine"


def test_ctl_verb(linked: Any, capsys: pytest.CaptureFixture[str]) -> None:
    from robocrane.apps.cli import main

    ctl, link = linked
    stop = threading.Event()

    def loop() -> None:  # the host loop (a thread only in this test)
        while not stop.is_set():
            cycles(ctl, link, 1)

    t = threading.Thread(target=loop, daemon=True)
    t.start()
    try:
        sock = str(link.socket_path)
        assert main(["ctl", "--socket", sock, "servo", "frame:platform", "rate:0.3"]) == 0
        out = capsys.readouterr().out
        assert "servo: applied (mode rate)" in out and "rate:0.3: applied" in out
        assert main(["ctl", "--socket", sock, "rate:7"]) == 1
        assert "refused: rate: 7 is not within [0, 1]" in capsys.readouterr().out
        assert main(["ctl", "--socket", sock, "warp-drive"]) == 2
        assert "unknown or malformed command 'warp-drive'" in capsys.readouterr().err
        assert main(["ctl", "--socket", sock, "status", "--json"]) == 0
        st = json.loads(capsys.readouterr().out)
        assert st["mode"] == "rate" and st["frame"] == "platform" and st["rate"] == 0.3
        assert main(["ctl", "--socket", sock, "status"]) == 0
        assert "mode rate  frame platform  rate 0.30" in capsys.readouterr().out
    finally:
        stop.set()
        t.join()
    assert main(["ctl", "--socket", str(link.socket_path) + ".none", "status"]) == 2
    assert "no controller is listening" in capsys.readouterr().err


def test_servo_hooks_run_every_cycle_and_the_channel_in_servo(runtime_dir: Path) -> None:
    from robocrane.apps.cli import main

    assert main(["servo", "--hw", "sim", "--duration", "0.05", "--no-record",
                 "--servo-on"]) == 0
    assert not (runtime_dir / "servo.sock").exists()  # removed at the end
    assert not list(runtime_dir.glob("snapshot-*"))


def test_panel_refuses_a_remote_address_without_the_flag(
        runtime_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from robocrane.apps.cli import main

    assert main(["servo", "--hw", "sim", "--duration", "0.05", "--no-record", "--panel",
                 "--panel-host", "0.0.0.0"]) == 2
    err = capsys.readouterr().err
    assert "no authentication" in err and "ssh -L" in err
    assert main(["servo", "--no-record", "--panel", "--no-socket"]) == 2
    assert main(["demo", "--panel", "--kind", "kinematics"]) == 2


def test_channel_commands_are_logged_with_their_source(runtime_dir: Path,
                                                       tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    from robocrane.apps.channel import HostLink
    from robocrane.apps.log.reader import read_log
    from robocrane.apps.log.recorder import RecordedController, SessionRecorder
    from robocrane.apps.servo import open_controller
    from robocrane.control.solvers import DEFAULT_SOLVER

    _crane, _profile, ctl = open_controller("nist-large", "sim", 0.0, DEFAULT_SOLVER)
    ctl.start()
    path = tmp_path / "s.mcap"
    rec = SessionRecorder(path, ctl, kind="servo")
    run_ctl = RecordedController(ctl, rec, source="servo")
    link = HostLink(run_ctl, socket_path=runtime_dir / "servo.sock", recorder=rec,
                    raw_ctl=ctl, poll_every_s=0.001)
    try:
        p = Peer(link.socket_path)

        def loop_cycles(n: int) -> None:
            for _ in range(n):
                st = run_ctl.step()
                link(run_ctl, st)
                ctl.devices.clock.sleep_until(ctl.devices.clock.now() + ctl.dt)

        p.send(encode({"op": "command", "name": "servo", "source": "ctl"}))
        p.send(encode({"op": "command", "name": "rate:9", "source": "panel:browser-2"}))
        loop_cycles(20)
    finally:
        link.close()
        rec.close()
    cmds = read_log(path).messages["/operator/command"]
    assert [(c["name"], c["source"], c["accepted"]) for c in cmds] == [
        ("servo", "ctl", True), ("rate:9", "panel:browser-2", False)]
