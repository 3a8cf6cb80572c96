"""The pytest plugin collects *.scenario.toml files (run under pytester), the suite runner
runs a directory in parallel, and expectation errors name the file and the field."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robocrane.apps.cli import main
from robocrane.apps.scenario import ScenarioError, load_scenario

pytest_plugins = ("pytester",)


@pytest.fixture(autouse=True)
def _loaded_once() -> None:
    """pytester's in-process runs drop the modules a run imported; importing ruckig's
    extension a second time aborts the interpreter, so load the simulator here first."""
    import robocrane.apps.simulate
    import robocrane.devices.scripted
    import robocrane.sim.plant  # noqa: F401

BASE = """model = "nist-large"
duration_s = 0.4
payload_mass_kg = 100.0
{extra}
[[events]]
t_s = 0.0
button = "servo"

[[events]]
t_s = 0.05
input = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]

[expect]
{expect}
"""
PASSING = BASE.format(extra="", expect='final_mode = "rate"\nno_faults = true')
FAILING = BASE.format(extra="", expect='final_mode = "force"')
XFAIL = BASE.format(extra='xfail = "force control is not on"', expect='final_mode = "force"')
XPASS = BASE.format(extra='xfail = "was broken"', expect='final_mode = "rate"')
MALFORMED = BASE.format(extra="", expect="final_mode = 3")


@pytest.mark.slow
def test_plugin_collects_and_runs_a_scenario_directory(pytester: pytest.Pytester) -> None:
    d = pytester.mkdir("suite")
    for name, text in (("ok", PASSING), ("bad", FAILING), ("known", XFAIL), ("fixed", XPASS),
                       ("broken", MALFORMED)):
        (d / f"{name}.scenario.toml").write_text(text)
    (d / "notes.toml").write_text(PASSING)  # not a *.scenario.toml: not collected
    result = pytester.runpytest("suite", "-rxX", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=2, xfailed=1, xpassed=1)
    out = result.stdout.str()
    assert "expect.final_mode: expected final mode 'force', got 'rate'" in out
    assert "bad.scenario.toml" in out and "force control is not on" in out
    assert "final_mode: must be a string, got integer 3" in out  # one line: file and field


@pytest.mark.slow
def test_golden_trace_update_compare_and_fail(pytester: pytest.Pytester) -> None:
    text = BASE.format(extra="", expect='[expect.golden]\nfile = "g.golden.npz"\n'
                       'tolerance = { pose = 1e-9, tensions = 1e-6 }')
    sc = pytester.path / "g.scenario.toml"
    sc.write_text(text)
    missing = pytester.runpytest("g.scenario.toml", "-p", "no:cacheprovider")
    missing.assert_outcomes(failed=1)
    assert "--update-golden" in missing.stdout.str()
    up = pytester.runpytest("g.scenario.toml", "--update-golden", "-p", "no:cacheprovider")
    up.assert_outcomes(passed=1)
    assert "golden trace rewritten" in up.stdout.str()
    pytester.runpytest("g.scenario.toml", "-p", "no:cacheprovider").assert_outcomes(passed=1)
    golden = pytester.path / "g.golden.npz"
    with np.load(golden) as z:
        data = dict(z)
    data["tensions"][200, 3] += 1.0
    np.savez(golden, **data)
    bad = pytester.runpytest("g.scenario.toml", "-p", "no:cacheprovider")
    bad.assert_outcomes(failed=1)
    assert "expect.golden.tolerance.tensions: differs from g.golden.npz by 1 at 0.200 s" \
        in bad.stdout.str()


@pytest.mark.slow
def test_scenario_test_runs_a_directory_and_prints_a_table(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "a.scenario.toml").write_text(PASSING)
    (tmp_path / "b.scenario.toml").write_text(XFAIL)
    assert main(["scenario", "test", str(tmp_path), "--jobs", "2"]) == 0
    out = capsys.readouterr().out
    assert "a.scenario.toml" in out and "PASS" in out and "XFAIL" in out
    (tmp_path / "c.scenario.toml").write_text(FAILING)
    assert main(["scenario", "test", str(tmp_path), "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert [r["status"] for r in d["results"]] == ["PASS", "XFAIL", "FAIL"]
    (tmp_path / "d.scenario.toml").write_text(MALFORMED)
    assert main(["scenario", "test", str(tmp_path)]) == 2


@pytest.mark.parametrize("expect, field", [
    ('[expect.final_pose]\nxyzrpy = [0.0, 0.0]\ntol_m = 0.01', "expect.final_pose.xyzrpy"),
    ('[expect.final_pose]\nxyzrpy = [0, 0, 3, 0, 0, 0]', "expect.final_pose.tol_m"),
    ('[[expect.tracking]]\nfrom_s = 2.0\nto_s = 1.0\nmax_error_m = 0.01',
     "expect.tracking[0].to_s"),
    ('[[expect.contact_force]]\nat_s = 1.0\ntol_n = 1.0\ntol_pct = 2.0',
     "expect.contact_force[0].tol_pct"),
    ('[expect.fault]\nkind = "gremlins"\nwithin_s = 0.1', "expect.fault.kind"),
    ('[expect.golden]\nfile = "x.npz"\ntolerance = { colour = 1.0 }',
     "expect.golden.tolerance.colour"),
    ('[[expect.tool_point]]\ntool = "pipe-flange"\nfrom_s = 0.0\nto_s = 1.0\ntol_m = 0.01\n'
     'extra = 1', "expect.tool_point[0].extra"),
    ('colour = 1', "expect.colour"),
])
def test_malformed_expectations_name_the_field(tmp_path: Path, expect: str, field: str) -> None:
    p = tmp_path / "bad.scenario.toml"
    p.write_text(BASE.format(extra="", expect=expect))
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    assert info.value.field == field and info.value.file == str(p)


def test_malformed_expectation_is_one_line_exit_2(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "bad.scenario.toml"
    p.write_text(BASE.format(extra='xfail = ""', expect=""))
    assert main(["simulate", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{p}: xfail:" in err


def test_every_shipped_scenario_loads() -> None:
    root = Path(__file__).resolve().parents[2] / "examples" / "scenarios"
    files = sorted(root.glob("*.scenario.toml"))
    assert len(files) >= 13
    names = {p.name.split(".")[0] for p in files}
    assert {"drill_cable_slack", "drill_encoder_stuck", "drill_drive_fault",
            "drill_sensor_nan", "drill_stale_input", "ibeam_grinding",
            "pipe_flange_alignment"} <= names
    for p in files:
        load_scenario(p)
