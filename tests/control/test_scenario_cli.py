"""Scenario files and the controller's command-line verbs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robocrane.apps.cli import main
from robocrane.apps.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[2]
PIPE = ROOT / "examples" / "scenarios" / "pipe_flange_alignment.scenario.toml"


@pytest.mark.slow
def test_scenario_runs_and_meets_its_expectations(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["simulate", str(PIPE), "--out", str(tmp_path), "--json"])
    s = json.loads(capsys.readouterr().out)
    assert code == 0 and s["passed"], s["failed"]
    assert any("frame:tool:pipe-flange" in e for e in s["events"])
    data = np.load(tmp_path / "trace.npz")
    assert data["pose"].shape == (5000, 4, 4)
    assert json.loads((tmp_path / "summary.json").read_text())["cycles"] == 5000


@pytest.mark.slow
def test_failed_expectation_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sc = tmp_path / "s.toml"
    sc.write_text(PIPE.read_text().replace('final_mode = "stopped"', 'final_mode = "force"'))
    assert main(["simulate", str(sc)]) == 1
    assert "expect.final_mode: expected final mode 'force'" in capsys.readouterr().out


@pytest.mark.parametrize("edit, field", [
    (("duration_s = 5.0", "duration_s = -1.0"), "duration_s"),
    (("button = \"servo\"", "button = true"), "events[0].button"),
    (("input = [0.0, 0.6, 0.0, 0.0, 0.0, 0.0]", "input = [0.0, 0.6]"), "events[4].input"),
    (("t_s = 0.2\n", "t_s = 0.2\nbutton = 7\n"), "events[1]"),
    (("seed = 0", "seed = 0\ncolour = 1"), "colour"),
])
def test_malformed_scenarios(tmp_path: Path, edit: tuple[str, str], field: str) -> None:
    sc = tmp_path / "bad.toml"
    text = PIPE.read_text()
    assert edit[0] in text
    sc.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ScenarioError) as info:
        load_scenario(sc)
    assert info.value.field.startswith(field)


def test_scenario_error_is_one_line_exit_2(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    sc = tmp_path / "bad.toml"
    sc.write_text('model = "nist-large"\n')
    assert main(["simulate", str(sc)]) == 2
    err = capsys.readouterr().err
    assert "duration_s: missing required field" in err and len(err.strip().splitlines()) == 1
