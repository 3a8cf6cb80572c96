"""The benchmark program and the ``robocrane sim`` verb (structure, not speed)."""

from __future__ import annotations

import argparse
import json

import pytest

pytest.importorskip("mujoco")


def test_bench_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    from robocrane.apps.bench import sim as bench

    monkeypatch.setattr(bench, "PERIOD_S", 0.001)
    rows = bench.run(quick=True)
    names = [r["name"] for r in rows]
    assert names == ["sim.rtf.hanging", "sim.rtf.moving", "sim.rtf.mobile", "sim.build_s"]
    for r in rows[:3]:
        assert r["value"] > 0 and r["unit"] == "x real time"
        assert r["median_us_per_period"] <= r["p99_us_per_period"] <= r["max_us_per_period"]
    assert "sim.rtf.moving" in bench.format_rows(rows)


def _parse(argv: list[str]) -> argparse.Namespace:
    """The verb as ``robocrane`` registers it (robocrane.apps.cli calls the same register)."""
    from robocrane.apps.cli.sim import register

    parser = argparse.ArgumentParser(prog="robocrane")
    register(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def test_sim_verb(capsys: pytest.CaptureFixture[str]) -> None:
    args = _parse(["sim", "--model", "nist-mobile", "--duration", "1", "--json"])
    assert args.func(args) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["drift_m"] < 1e-6 and data["max_tension_error_rel"] < 1e-6
    assert data["simulated_s"] == pytest.approx(1.0)
    args = _parse(["sim", "--duration", "0.1"])
    assert args.func(args) == 0
    assert "real-time factor" in capsys.readouterr().out


def test_sim_verb_user_errors() -> None:
    """User errors are RobocraneErrors (robocrane.apps.cli turns them into one line, status 2)."""
    from robocrane.errors import RobocraneError

    for argv, match in ((["sim", "--pose", "3", "0", "0.1", "0", "0", "0"], "cannot hold"),
                        (["sim", "--duration", "-1"], "--duration"),
                        (["sim", "--profile", "no-such-profile"], "file not found")):
        args = _parse(argv)
        with pytest.raises(RobocraneError, match=match):
            args.func(args)
