"""``friction --write``: the calibration is written by a TOML writer, validated before it
replaces anything, renamed into place, never into a shipped profile, the previous
version kept."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robocrane.apps.cli import main
from robocrane.apps.identification import FrictionResult, calibration_text, write_calibration
from robocrane.errors import RobocraneError
from robocrane.hwprofile import load_hw_profile

from .conftest import ROOT

SIM = ROOT / "hw" / "sim.toml"


def _result(c: float = 0.3) -> FrictionResult:
    z = np.zeros((2, 6))
    return FrictionResult(np.full(6, c), np.full(6, 0.004), np.zeros(6), z, z)


@pytest.fixture
def profile(tmp_path: Path) -> Path:
    p = tmp_path / "lab.toml"
    p.write_bytes(SIM.read_bytes())
    return p


@pytest.mark.parametrize("note", [
    'run of "today"', "back\\slash", "brackets ] [calibration] x = 1",
    '"\n[buttons]\n1 = "home"\n#',  # a crafted note: would add a button map if pasted
    "ünïcødé ✓",
])
def test_a_note_cannot_corrupt_the_profile_or_add_tables(profile: Path, note: str) -> None:
    before = tomllib.loads(profile.read_text())
    if "\n" in note:  # one line only: refused before anything is written
        with pytest.raises(RobocraneError, match="one line"):
            write_calibration(profile, _result(), note)
        assert tomllib.loads(profile.read_text()) == before
        return
    write_calibration(profile, _result(), note)
    after = tomllib.loads(profile.read_text())
    assert after["calibration"]["note"] == note
    assert {k: v for k, v in after.items() if k != "calibration"} == before
    assert load_hw_profile(profile).buttons == load_hw_profile(SIM).buttons


def test_the_text_writer_keeps_comments_only_when_provably_equal() -> None:
    text = SIM.read_text()
    cal = {"coulomb_nm": [0.1] * 6, "viscous_nm_s": [0.0] * 6, "note": 'a "quoted" note'}
    out = calibration_text(text, cal)
    assert "# robocrane hardware profile" in out  # the comments kept
    assert tomllib.loads(out)["calibration"] == cal
    # a profile whose calibration is written inline cannot be spliced: re-serialised, exact
    inline = text.replace("[buttons]", 'calibration = { coulomb_nm = 1.0, viscous_nm_s = 0.0 }'
                          "\n[buttons]", 1)
    out = calibration_text(inline, cal)
    d = tomllib.loads(out)
    assert d["calibration"] == cal and d["buttons"] == tomllib.loads(text)["buttons"]


def test_the_previous_version_is_kept_and_rewrites_replace(profile: Path) -> None:
    original = profile.read_bytes()
    w = write_calibration(profile, _result(0.3), "first")
    assert w.path == profile and w.backup == profile.with_name("lab.toml.bak")
    assert w.backup.read_bytes() == original
    write_calibration(profile, _result(0.4), "second")
    assert profile.read_text().count("[calibration]") == 1
    assert tomllib.loads(profile.with_name("lab.toml.bak").read_text())["calibration"][
        "note"] == "first"
    assert load_hw_profile(profile).calibration.coulomb_nm[0] == pytest.approx(0.4)  # type: ignore[union-attr]


def test_nothing_is_written_when_the_result_would_not_validate(profile: Path) -> None:
    original = profile.read_bytes()
    bad = FrictionResult(np.full(6, 1e300), np.zeros(6), np.zeros(6), np.zeros((2, 6)),
                         np.zeros((2, 6)))
    with pytest.raises(RobocraneError, match="plausible range"):
        write_calibration(profile, bad, "implausible")
    assert profile.read_bytes() == original
    assert not profile.with_name("lab.toml.bak").exists()
    assert not list(profile.parent.glob(".lab.part-*"))
    nan = FrictionResult(np.full(6, np.nan), np.zeros(6), np.zeros(6), np.zeros((2, 6)),
                         np.zeros((2, 6)))
    with pytest.raises(RobocraneError, match="non-finite"):
        write_calibration(profile, nan)
    assert profile.read_bytes() == original


def test_a_shipped_profile_is_never_the_target(tmp_path: Path) -> None:
    before = SIM.read_bytes()
    with pytest.raises(RobocraneError, match="shipped profile"):
        write_calibration(SIM, _result())
    with pytest.raises(RobocraneError, match="shipped profile"):
        write_calibration(tmp_path / "x.toml", _result(), out=SIM)
    out = tmp_path / "mine.toml"
    w = write_calibration(SIM, _result(), "a copy", out=out)
    assert w.path == out and w.backup is None
    assert SIM.read_bytes() == before
    assert load_hw_profile(out).calibration is not None


def test_friction_write_needs_out_and_checks_it_first(monkeypatch: pytest.MonkeyPatch,
                                                      tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    import robocrane.apps.identification as ident

    def boom(*_a: Any, **_k: Any) -> Any:
        raise AssertionError("the experiment ran before the target was checked")

    monkeypatch.setattr(ident, "run_friction_experiment", boom)
    for argv, needle in ((["friction", "--write"], "--write needs --out FILE"),
                         (["friction", "--write", "--out", str(SIM)], "shipped profile"),
                         (["friction", "--write", "--out", str(tmp_path / "no" / "x.toml")],
                          "does not exist"),
                         (["friction", "--write", "--out", str(tmp_path / "x.toml"), "--note",
                           "two\nlines"], "one line"),
                         (["friction", "--out", str(tmp_path / "x.toml")], "--write")):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], (argv, err)
    assert SIM.read_bytes() == (ROOT / "hw" / "sim.toml").read_bytes()
