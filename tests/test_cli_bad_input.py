"""One error path for every verb: each case the bad-input audit found, exit 2 and one line
(or one JSON object), before anything is computed."""

from __future__ import annotations

import json
import os
import threading
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import robocrane
from robocrane.apps.cli import main

from .conftest import MODELS, ROOT

STUDY = ROOT / "examples" / "studies" / "workspace_nist_large.toml"


def _run(capsys: pytest.CaptureFixture[str], *argv: str, timeout: float = 60.0
         ) -> tuple[int, str, str]:
    """``main(argv)`` in a thread, so that a hang fails the test instead of the run."""
    box: dict[str, Any] = {}

    def go() -> None:
        try:
            box["code"] = main(list(argv))
        except SystemExit as exc:
            box["code"] = int(exc.code or 0)
        except BaseException as exc:
            box["exc"] = exc

    t = threading.Thread(target=go, daemon=True)
    t.start()
    t.join(timeout)
    assert not t.is_alive(), f"robocrane {' '.join(argv)} hangs"
    if "exc" in box:
        raise box["exc"]
    out = capsys.readouterr()
    return box["code"], out.out, out.err


def _one_error(code: int, out: str, err: str, *needles: str) -> str:
    assert code == 2, (code, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "Warning" not in err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


# -- input files -----------------------------------------------------------------------------
def test_check_refuses_devices_fifos_and_huge_files(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    _one_error(*_run(capsys, "check", "/dev/zero"), "character device")
    fifo = tmp_path / "model.toml"
    os.mkfifo(fifo)
    _one_error(*_run(capsys, "check", str(fifo), timeout=20), "FIFO")
    big = tmp_path / "big.toml"
    with open(big, "wb") as f:
        f.truncate(17 * 2**20)
    _one_error(*_run(capsys, "check", str(big)), "more than the 16,777,216")
    _one_error(*_run(capsys, "check", str(tmp_path)), "directory")


def test_data_files_are_checked_before_they_are_opened(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    fifo = tmp_path / "poses.csv"
    os.mkfifo(fifo)
    _one_error(*_run(capsys, "study", "evaluate", "nist-large", "--poses", str(fifo),
                     timeout=20), "FIFO")
    _one_error(*_run(capsys, "log", "info", str(fifo), timeout=20), "FIFO")


# -- outputs checked before the computation --------------------------------------------------------
@pytest.fixture
def no_compute(monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(*_a: Any, **_k: Any) -> Any:
        raise AssertionError("the computation ran before the output was checked")

    import robocrane.apps.demo
    import robocrane.studies.runner

    monkeypatch.setattr(robocrane.studies.runner, "run_study", boom)
    monkeypatch.setattr(robocrane.apps.demo, "run_demo", boom)


@pytest.mark.usefixtures("no_compute")
def test_study_and_demo_check_out_before_computing(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    afile = tmp_path / "afile"
    afile.write_text("x")
    _one_error(*_run(capsys, "study", "run", str(STUDY), "--out", str(afile)),
               "not a directory")
    _one_error(*_run(capsys, "study", "run", str(STUDY), "--out", str(afile / "sub")),
               "not a directory")
    _one_error(*_run(capsys, "study", "run", str(STUDY), "--out", "/proc/robocrane-out"),
               "--out /proc/robocrane-out")
    _one_error(*_run(capsys, "demo", "--out", str(afile)), "not a directory")
    assert afile.read_text() == "x"


@pytest.mark.skipif(os.getuid() == 0, reason="root writes into a read-only directory")
@pytest.mark.usefixtures("no_compute")
def test_an_unwritable_out_is_refused_before_the_study(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    _one_error(*_run(capsys, "study", "run", str(STUDY), "--out", str(ro)), "cannot write")


# -- arguments -----------------------------------------------------------------------------------
POSE = ["0.3", "-0.2", "3.1", "0", "0", "0.087"]


@pytest.mark.parametrize("pose, needle", [
    (["0", "0", "-1", "0", "0", "0"], "above the plane"),
    (["0", "0", "0", "0", "0", "0"], "the plane of the exit points"),
    (["0", "0", "3", "3.1", "0", "0"], "upside down"),
    (["0", "0", "1e300", "0", "0", "0"], "plausible range"),
    (["0", "0", "inf", "0", "0", "0"], "finite"),
])
def test_ik_refuses_poses_outside_the_workspace(pose: list[str], needle: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    _one_error(*_run(capsys, "ik", "nist-large", "--pose", *pose), "--pose", needle)


def test_ik_any_pose_asks_for_the_lengths_anyway(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "ik", "nist-large", "--pose", "0", "0", "-1", "0", "0", "0",
                        "--any-pose", "--json")
    assert code == 0 and len(json.loads(out)["lengths_m"]) == 6


def test_fk_refuses_the_mirror_solution_above_the_plane(capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    crane = robocrane.load_crane("nist-large")
    lengths = crane.cable_lengths(robocrane.pose_from_xyzrpy(0.2, 0.1, -2.5, 0.0, 0.0, 0.1))
    args = ["fk", "nist-large", "--lengths", *map(repr, lengths.tolist()),
            "--guess", "0.2", "0.1", "-2.4", "0", "0", "0.1"]
    _one_error(*_run(capsys, *args), "outside the workspace side")
    code, out, _ = _run(capsys, *args, "--any-pose", "--json")
    assert code == 0 and json.loads(out)["pose_xyzrpy"][2] == pytest.approx(-2.5)


@pytest.mark.parametrize("argv, needle", [
    (["tensions", "nist-large", "--pose", *POSE, "--payload", "1e308"], "--payload"),
    (["tensions", "nist-large", "--pose", *POSE, "--payload", "900"], "above the rating"),
    (["tensions", "nist-large", "--pose", *POSE, "--payload-com", "0", "0", "1e300"],
     "--payload-com"),
    (["study", "evaluate", "nist-large", "--pose", *POSE, "--payload", "1e308"], "--payload"),
    (["study", "evaluate", "nist-large", "--pose", *POSE, "--payload", "856"], "rating"),
    (["sim", "--duration", "nan"], "--duration"),
    (["sim", "--payload", "1000"], "rating"),
    (["sim", "--pose", "0", "0", "-1", "0", "0", "0"], "above the plane"),
    (["servo", "--duration", "nan"], "--duration"),
    (["servo", "--duration", "-1"], "--duration"),
    (["servo", "--payload", "1000", "--servo-on", "--duration", "1"], "rating"),
    (["servo", "--print-every", "0"], "--print-every"),
    (["devices", "spaceball-monitor", "--port", "/nonexistent"], "no such port"),
    (["devices", "spaceball-monitor", "--port", "/dev/null"], "not a serial port"),
    (["devices", "spaceball-monitor", "--port", "/etc/hostname"], "not a serial port"),
    (["devices", "spaceball-monitor", "--duration", "nan"], "--duration"),
    (["replay", "x.mcap", "--pose-tol-m", "nan"], "--pose-tol-m"),
    (["scenario", "test", ".", "--jobs", "0"], "--jobs"),
])
def test_bad_arguments_exit_2_with_one_line(argv: list[str], needle: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    _one_error(*_run(capsys, *argv), needle)


def test_servo_checks_its_arguments_before_opening_devices(monkeypatch: pytest.MonkeyPatch,
                                                           capsys: pytest.CaptureFixture[str]
                                                           ) -> None:
    import robocrane.apps.servo

    def boom(*_a: Any) -> Any:
        raise AssertionError("devices opened before the arguments were checked")

    monkeypatch.setattr(robocrane.apps.servo, "open_controller", boom)
    _one_error(*_run(capsys, "servo", "--duration", "nan", "--no-record"), "--duration")
    _one_error(*_run(capsys, "servo", "--payload", "1000", "--no-record"), "rating")


# -- JSON errors, numpy warnings -------------------------------------------------------------------
def test_with_json_an_error_is_one_json_object_on_stdout(capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    for argv in (["check", "models/nope.toml", "--json"],
                 ["ik", "nist-large", "--pose", "1", "2", "--json"],
                 ["ik", "nist-large", "--pose", "0", "0", "-1", "0", "0", "0", "--json"],
                 ["study", "evaluate", "nist-large", "--pose", *POSE, "--payload", "1e308",
                  "--json"]):
        code, out, err = _run(capsys, *argv)
        assert code == 2 and err == "", (argv, err)
        lines = out.strip().splitlines()
        assert len(lines) == 1
        d = json.loads(lines[0])
        assert d["exit"] == 2 and d["error"] and "\n" not in d["error"]


def test_an_overflow_is_an_error_not_a_printed_warning(monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    import robocrane.model

    real = robocrane.model.load_model

    def overflowing(path: Any) -> Any:
        _ = np.float64(1e308) * np.float64(10.0)  # a computation that overflows
        return real(path)

    monkeypatch.setattr(robocrane.model, "load_model", overflowing)
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        code, out, err = _run(capsys, "check", "nist-large")
    line = _one_error(code, out, err, "overflow")
    assert "RuntimeWarning" not in line


def test_non_finite_tensions_are_never_feasible() -> None:
    """(The statics and the batched evaluator, behind the CLI's own refusal.)"""
    from robocrane.studies.evaluate import NOT_FINITE, evaluate

    crane = robocrane.load_crane("nist-large")
    rep = crane.feasibility(crane.home, 1e308)
    assert not rep.feasible and "not finite" in "; ".join(rep.problems())
    r = evaluate(crane, np.array([[0.0, 0.0, 3.0, 0.0, 0.0, 0.0]] * 2), 1e308)
    assert not r.feasible.any() and np.all(r.status & NOT_FINITE)
    with pytest.raises(robocrane.RobocraneError, match="not finite"):
        crane.tensions(crane.home, 1e308)  # not "the structure matrix is singular"


# -- scenario messages ----------------------------------------------------------------------------
SC = """model = "nist-large"
duration_s = 0.05
{top}
[[events]]
t_s = 0.0
button = "servo"

[[events]]
t_s = 0.01
{event}
"""


@pytest.mark.parametrize("top, event, field, needle", [
    ("", 'button = "fly"', "events[1].button", "unknown command"),
    ("", "button = 40", "events[1].button", "1..32"),
    ("", 'frame = "tool:nope"', "events[1].frame", "no tool"),
    ("", 'frame = "sideways"', "events[1].frame", "unknown frame"),
    ("", "input = [2.0, 0, 0, 0, 0, 0]", "events[1].input", "plausible range"),
    ("", 'fault = ["encoder-stuck", 9]', "events[1].fault", "0..5"),
    ("", 'fault = ["meteor", 1]', "events[1].fault", "unknown fault kind"),
    ("payload_com_m = [1e300, 1e300, 1e300]", "input = [0, 0, 0, 0, 0, 0]", "payload_com_m",
     "plausible range"),
    ("payload_mass_kg = 900.0", "input = [0, 0, 0, 0, 0, 0]", "payload_mass_kg", "rating"),
    ("start_xyzrpy = [0, 0, -1, 0, 0, 0]", "input = [0, 0, 0, 0, 0, 0]", "start_xyzrpy",
     "above the plane"),
    ("start_xyzrpy = [2.4, 0, 0.5, 0, 0, 0]", "input = [0, 0, 0, 0, 0, 0]", "start_xyzrpy",
     "cannot hold"),
    ("payload_mass_kg = 300.0\npayload_com_m = [-1.5, 0.0, 0.5]", "input = [0, 0, 0, 0, 0, 0]",
     "payload_com_m", "cannot hold"),
])
def test_scenario_errors_name_the_file_and_the_field(tmp_path: Path, top: str, event: str,
                                                     field: str, needle: str,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    sc = tmp_path / "bad.scenario.toml"
    sc.write_text(SC.format(top=top, event=event))
    line = _one_error(*_run(capsys, "simulate", str(sc)), needle)
    assert f"{sc}: {field}:" in line, line


# -- the simulator ------------------------------------------------------------------------------
def test_sim_refuses_a_damping_its_step_cannot_integrate(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    model = tmp_path / "damped.toml"
    model.write_text((MODELS / "nist-large.toml").read_text().replace(
        "damping_ratio = 0.05", "damping_ratio = 9.5"))
    line = _one_error(*_run(capsys, "sim", "--model", str(model), "--duration", "0.05"))
    assert f"{model}: cables.damping_ratio: 9.5 makes" in line and "largest stable" in line


def test_sim_writes_no_mujoco_log_into_the_working_directory(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from robocrane.sim import SimulatedCrane

    monkeypatch.chdir(tmp_path)
    sim = SimulatedCrane(robocrane.load_crane("nist-large"))
    sim.qpos_view[0] = np.nan  # an unstable state: MuJoCo warns
    sim.step(5)
    assert sim.instability() is not None and "MuJoCo's log" in sim.instability()  # type: ignore[operator]
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert sim.mujoco_log.parent != tmp_path and sim.mujoco_log.exists()
