"""The command line: each verb, --json output, one-line user errors with status 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import robocrane
from robocrane.apps.cli import main

from .conftest import MODELS

POSE = ["0.3", "-0.2", "3.1", "0", "0", "0.087"]


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_check(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "check", "nist-large")
    assert code == 0 and "is valid" in out and "feasible" in out
    code, out, _ = _run(capsys, "check", str(MODELS / "stewart-joystick.toml"), "--json")
    data = json.loads(out)
    assert code == 0 and data["kind"] == "joystick" and len(data["home_lengths_m"]) == 6


def test_ik_fk_round_trip(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "ik", "nist-large", "--pose", *POSE, "--json")
    lengths = json.loads(out)["lengths_m"]
    crane = robocrane.load_crane(MODELS / "nist-large.toml")
    np.testing.assert_allclose(lengths, crane.cable_lengths(
        robocrane.pose_from_xyzrpy(*map(float, POSE))), atol=1e-12)
    code, out, _ = _run(capsys, "fk", "nist-large", "--lengths", *map(repr, lengths), "--json")
    data = json.loads(out)
    assert code == 0 and data["converged"]
    np.testing.assert_allclose(data["pose_xyzrpy"], list(map(float, POSE)), atol=1e-9)
    code, out, _ = _run(capsys, "fk", "nist-large", "--lengths", *map(repr, lengths),
                        "--guess", *POSE)
    assert code == 0 and "iterations: " in out


def test_tensions(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "tensions", "nist-large", "--pose", *POSE, "--payload", "400",
                        "--json")
    data = json.loads(out)
    crane = robocrane.load_crane(MODELS / "nist-large.toml")
    want = crane.tensions(robocrane.pose_from_xyzrpy(*map(float, POSE)), 400.0)
    assert code == 0 and data["feasible"] and data["payload_kg"] == 400.0
    np.testing.assert_allclose(data["tensions_n"], want, rtol=1e-12)
    code, out, _ = _run(capsys, "tensions", "nist-large", "--pose", "2.2", "0", "3", "0", "0", "0",
                        "--strict")
    assert code == 1 and "INFEASIBLE" in out and "below t_min" in out


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["check", "models/nope.toml"], "file not found"),
        (["ik", "nist-large", "--pose", "nan", "0", "3", "0", "0", "0"], "--pose"),
        (["fk", "nist-large", "--lengths", "1", "1", "4", "4", "4", "4"], "did not converge"),
        (["tensions", "stewart-joystick", "--pose", *POSE], "joystick"),
        (["tensions", "nist-large", "--pose", *POSE, "--payload", "-3"], "--payload"),
        (["ik", "nist-large", "--pose", "1", "2"], "--pose"),
        (["bench", "nosuch"], "unknown benchmark suite"),
    ],
)
def test_user_errors_exit_2_one_line(capsys: pytest.CaptureFixture[str], argv: list[str],
                                     needle: str) -> None:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse errors
        code = int(exc.code or 0)
    err = capsys.readouterr().err
    assert code == 2
    assert needle in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_bad_model_field_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text((MODELS / "nist-large.toml").read_text().replace("t_min_n = 50.0",
                                                                     "t_min_n = -50.0"))
    code, _, err = _run(capsys, "check", str(bad))
    assert code == 2 and f"{bad}: cables.t_min_n: must not be negative" in err


def test_installed_script_runs() -> None:
    """The console script (or ``python -m robocrane.apps.cli``) works in a fresh process."""
    r = subprocess.run([sys.executable, "-m", "robocrane.apps.cli", "ik", "nist-large", "--pose",
                        *POSE], capture_output=True, text=True, cwd=MODELS.parent)
    assert r.returncode == 0 and r.stdout.count("cable ") == 6, r.stderr


@pytest.mark.slow
def test_kinematics_demo_writes_outputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "demo", "--kind", "kinematics", "--out", str(tmp_path), "--json")
    summary = json.loads(out)
    assert code == 0 and summary["all_feasible"]
    assert summary["fk_max_position_error_m"] < 1e-9
    png = tmp_path / "demo.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    data = json.loads((tmp_path / "demo.json").read_text())
    assert len(data["tensions_n"]) == summary["points"]
    assert min(map(min, data["tensions_n"])) == pytest.approx(summary["min_tension_n"])


@pytest.mark.slow
def test_teleop_demo(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The README's main job: moves in each frame, a force-controlled touch-down, a stop."""
    code, out, _ = _run(capsys, "demo", "--out", str(tmp_path), "--json")
    s = json.loads(out)
    assert code == 0, s
    assert s["tensions_within_limits"] and not s["faults"] and s["final_mode"] == "stopped"
    assert {"rate", "force", "stopped"} <= set(s["modes"])
    assert abs(s["force_settled_mean_n"] - s["force_setpoint_n"]) < 0.05 * s["force_setpoint_n"]
    png = tmp_path / "teleop.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert json.loads((tmp_path / "teleop.json").read_text())["cycles"] == s["cycles"]


def test_bench_quick_runs(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "bench", "kinematics", "--quick", "--json")
    rows = json.loads(out)["kinematics"]
    names = [r["name"] for r in rows]
    assert code == 0 and any("FK warm" in n for n in names) and any("IK batch" in n for n in names)
    assert all(r["median"] > 0 for r in rows)


def test_readme_command_lines_parse() -> None:
    """Every ``robocrane …`` line in the README's shell blocks is a valid command line."""
    import re
    import shlex

    from robocrane.apps.cli import build_parser

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    lines = [ln.split("#", 1)[0].strip()
             for block in re.findall(r"```sh\n(.*?)```", text, re.S) for ln in block.splitlines()]
    commands = [ln for ln in lines if ln.startswith("robocrane ")]
    assert len(commands) >= 10
    parser = build_parser()
    for line in commands:
        words = shlex.split(re.sub(r"\[[^\]]*\]", "", line))[1:]  # drop [optional] parts
        try:
            parser.parse_args(words)
        except SystemExit as exc:  # argparse's way of rejecting a line
            raise AssertionError(f"README: {line!r} does not parse") from exc
