"""Replay, log info/export and scenario from-log on a recorded session."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robocrane.apps.cli import main
from robocrane.apps.replay import replay


def test_replay_of_the_unchanged_controller_is_exact(session: tuple[Path, object]) -> None:
    path, _tr = session
    report, trace = replay(path)
    assert report.passed and report.cycles == 1000
    assert set(report.max_diff) >= {"pose_estimate_m", "pose_true_m", "length_setpoint_m",
                                     "tension_n"}
    assert all(v == 0.0 for v in report.max_diff.values()), report.max_diff
    assert "drive fault" in trace.status.fault[-1]


def test_replay_of_a_changed_setting_reports_the_difference_and_fails(
        session: tuple[Path, object], capsys: pytest.CaptureFixture[str]) -> None:
    path, _tr = session
    assert main(["replay", str(path), "--set", "qp.smoothness=0.5", "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert not d["passed"] and d["settings_changed"] == {"qp.smoothness": 0.5}
    assert d["max_diff"]["pose_true_m"] > 1e-6
    assert d["first_exceeded_s"]["pose_true_m"] is not None
    assert main(["replay", str(path), "--set", "no_such_setting=1"]) == 2


def test_log_info_and_export(session: tuple[Path, object], tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    path, tr = session
    assert main(["log", "info", str(path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["cycles"] == 1000 and d["complete"] and abs(d["duration_s"] - 0.999) < 1e-9
    assert d["tension_source"] == "true_n"
    assert d["tension_range_n"][0] == pytest.approx(float(tr.tensions.min()))  # type: ignore[attr-defined]
    assert "drive fault" in d["faults"][0]["fault"] and d["final_mode"] == "fault"
    assert main(["log", "export", str(path), "--csv", str(tmp_path / "csv")]) == 0
    lengths = (tmp_path / "csv" / "crane_lengths.csv").read_text().splitlines()
    assert len(lengths) == 1001 and "setpoint_m_6" in lengths[0]
    assert main(["log", "export", str(path), "--csv", str(tmp_path / "csv")]) == 2  # exists
    assert main(["log", "export", str(path), "--npz", str(tmp_path / "s.npz")]) == 0
    with np.load(tmp_path / "s.npz") as z:
        assert z["crane_tensions.true_n"].shape == (1000, 6)
        assert z["controller_status.mode"][-1] == "fault"
    assert "/tf" not in (tmp_path / "csv").name
    assert not (tmp_path / "csv" / "tf.csv").exists()


def test_scenario_from_log_is_a_valid_scenario(session: tuple[Path, object],
                                               tmp_path: Path) -> None:
    from robocrane.apps.scenario import load_scenario, run_scenario

    path, _tr = session
    out = tmp_path / "s.scenario.toml"
    assert main(["scenario", "from-log", str(path), "-o", str(out)]) == 0
    sc = load_scenario(out)
    kinds = [k for _t, k, _v in sc.events]
    assert {"button", "fault", "frame", "input"} <= set(kinds)
    assert ("input", None) in [(k, v) for _t, k, v in sc.events]  # the dropout
    assert sc.duration_s == pytest.approx(1.0) and sc.payload_mass_kg == 200.0
    _trace, _summary, failed = run_scenario(sc)
    assert not failed  # final mode, final pose within 5 mm
    assert main(["scenario", "from-log", str(path), "-o", str(out)]) == 2  # exists


def test_servo_records_its_session(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from robocrane.apps.log.reader import read_log

    monkeypatch.setenv("ROBOCRANE_SESSION_DIR", str(tmp_path / "sessions"))
    assert main(["servo", "--hw", "sim", "--duration", "0.3", "--servo-on",
                 "--print-every", "10"]) == 0
    files = list((tmp_path / "sessions").glob("servo-*.mcap"))
    assert len(files) == 1
    log = read_log(files[0])
    assert log.session["kind"] == "servo" and log.cycles >= 300
    names = [(m["name"], m["source"]) for m in log.messages["/operator/command"]]
    assert names[0] == ("servo", "servo") and ("stop", "servo") in names
    assert main(["servo", "--hw", "sim", "--duration", "0.05", "--no-record",
                 "--print-every", "10"]) == 0
    assert len(list((tmp_path / "sessions").glob("*.mcap"))) == 1
