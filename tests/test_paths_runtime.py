"""Paths named by files stay where they may lead; the runtime directory is private."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest

from robocrane import paths, runtime
from robocrane.apps.scenario import ScenarioError, load_scenario
from robocrane.hwprofile import HardwareProfileError, load_hw_profile, load_hw_profile_data
from robocrane.studies.spec import StudyError, load_study

from .conftest import MODELS, ROOT

SCENARIO = """model = "{model}"
duration_s = 0.1
{extra}
[[events]]
t_s = 0.0
button = "servo"
"""


@pytest.fixture(autouse=True)
def _no_allowed_roots(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    monkeypatch.delenv(paths.ENV, raising=False)
    paths.reset_allowed()
    yield
    paths.reset_allowed()


def _scenario(tmp_path: Path, model: str = "nist-large", extra: str = "") -> Path:
    sc = tmp_path / "s.scenario.toml"
    sc.write_text(SCENARIO.format(model=model, extra=extra))
    return sc


@pytest.mark.parametrize("value", ["../../../../../../../../etc/passwd", "/etc/passwd"])
@pytest.mark.parametrize("key", ["model", "hw", "solver"])
def test_a_scenario_cannot_name_files_elsewhere(tmp_path: Path, key: str, value: str) -> None:
    extra = f'{key} = "{value}"' if key != "model" else ""
    sc = _scenario(tmp_path, value if key == "model" else "nist-large", extra)
    with pytest.raises(ScenarioError) as e:
        load_scenario(sc)
    assert e.value.field == key and "outside" in e.value.problem
    assert "--allow-path" in e.value.problem  # says how to allow it


def test_shipped_names_files_beside_and_allowed_roots_still_work(tmp_path: Path) -> None:
    assert load_scenario(_scenario(tmp_path)).model == "nist-large"
    (tmp_path / "mine.toml").write_bytes((MODELS / "nist-large.toml").read_bytes())
    assert Path(load_scenario(_scenario(tmp_path, "mine.toml")).model) == tmp_path / "mine.toml"
    sub = tmp_path / "scenarios"
    sub.mkdir()
    outside = _scenario(sub, "../mine.toml")  # the scenario's own directory is sub/
    with pytest.raises(ScenarioError, match="outside"):
        load_scenario(outside)
    paths.allow([tmp_path])
    assert Path(load_scenario(outside).model) == tmp_path / "mine.toml"


def test_a_symbolic_link_out_of_the_directory_is_followed_and_refused(tmp_path: Path) -> None:
    (tmp_path / "link.toml").symlink_to("/etc/hostname")
    with pytest.raises(ScenarioError, match="outside"):
        load_scenario(_scenario(tmp_path, "link.toml"))


def test_the_golden_trace_stays_beside_the_scenario(tmp_path: Path) -> None:
    sc = _scenario(tmp_path, extra="")
    sc.write_text(sc.read_text() + '\n[expect.golden]\nfile = "/tmp/elsewhere.npz"\n')
    with pytest.raises(ScenarioError) as e:
        load_scenario(sc)
    assert e.value.field == "expect.golden.file"


def test_a_study_cannot_name_a_model_elsewhere(tmp_path: Path) -> None:
    st = tmp_path / "s.toml"
    st.write_text('[study]\nname = "x"\nmodel = "/etc/passwd"\n[grid]\nx_m = [0, 1]\n'
                  'y_m = [0, 1]\nz_m = [2, 3]\ncells = 2\n')
    with pytest.raises(StudyError) as e:
        load_study(st)
    assert e.value.field == "study.model" and "outside" in e.value.problem
    shipped = ROOT / "examples" / "studies" / "workspace_nist_large.toml"
    assert load_study(shipped).cases  # "../../models/nist-large.toml": the shipped data


def test_a_profile_cannot_name_a_joystick_model_elsewhere() -> None:
    import tomllib

    data = tomllib.loads((ROOT / "hw" / "sim.toml").read_text())
    data["operator"] = {"backend": "stewart-joystick", "model": "../../../../etc/passwd"}
    with pytest.raises(HardwareProfileError) as e:
        load_hw_profile_data(data, str(ROOT / "hw" / "lab.toml"))
    assert e.value.field == "operator.model"
    data["operator"] = {"backend": "stewart-joystick"}
    prof = load_hw_profile_data(data, str(ROOT / "hw" / "lab.toml"))
    assert Path(prof.operator.joystick_model).name == "stewart-joystick.toml"


def test_the_solver_option_is_confined_too(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    from robocrane.apps.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["servo", "--solver", "/etc/passwd", "--duration", "0.01", "--no-record"]) == 2
    assert "--solver" in capsys.readouterr().err


# -- the runtime directory ---------------------------------------------------------------------
@pytest.fixture
def rdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "rt"
    monkeypatch.setenv(runtime.ENV, str(d))
    return d


def test_the_runtime_directory_is_created_private(rdir: Path) -> None:
    assert runtime.runtime_dir() == rdir
    assert stat.S_IMODE(os.stat(rdir).st_mode) == 0o700
    assert runtime.expand("@runtime/spaceball") == str(rdir / "spaceball")
    assert runtime.expand("/dev/ttyS0") == "/dev/ttyS0"
    with pytest.raises(runtime.RuntimeDirError):
        runtime.expand("@runtime/../x")


def test_a_runtime_directory_others_can_enter_is_refused(rdir: Path) -> None:
    rdir.mkdir(mode=0o755)
    os.chmod(rdir, 0o755)
    with pytest.raises(runtime.RuntimeDirError, match="755"):
        runtime.runtime_dir()


def test_a_runtime_directory_that_is_a_link_is_refused(rdir: Path, tmp_path: Path) -> None:
    target = tmp_path / "theirs"
    target.mkdir(mode=0o700)
    rdir.symlink_to(target)
    with pytest.raises(runtime.RuntimeDirError, match="symbolic link"):
        runtime.runtime_dir()


@pytest.mark.skipif(os.getuid() != 0, reason="making a directory someone else's needs root")
def test_a_runtime_directory_of_someone_else_is_refused(rdir: Path) -> None:
    rdir.mkdir(mode=0o700)
    os.chown(rdir, 12345, 12345)
    with pytest.raises(runtime.RuntimeDirError, match="belongs to user id 12345"):
        runtime.runtime_dir()


def test_the_default_runtime_directory_is_per_user(monkeypatch: pytest.MonkeyPatch,
                                                   tmp_path: Path) -> None:
    monkeypatch.delenv(runtime.ENV, raising=False)
    monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    assert runtime.candidate().name == f"robocrane-{os.getuid()}"
    xdg = tmp_path / "xdg"
    xdg.mkdir(mode=0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(xdg))
    assert runtime.candidate() == xdg / "robocrane"
    assert runtime.candidate() != Path("/tmp/robocrane-spaceball")


def test_the_spaceball_profile_and_emulator_use_the_runtime_directory(rdir: Path) -> None:
    from robocrane.devices import spaceball_emulator

    prof = load_hw_profile("sim-spaceball")
    assert prof.operator.port == str(rdir / "spaceball")
    assert "/tmp/robocrane-spaceball" not in (ROOT / "hw" / "sim-spaceball.toml").read_text()
    assert spaceball_emulator.link_dir_path(spaceball_emulator.DEFAULT_LINK_DIR) == rdir


def test_a_profile_whose_runtime_directory_is_unsafe_names_the_port(rdir: Path) -> None:
    rdir.mkdir(mode=0o777)
    os.chmod(rdir, 0o777)
    with pytest.raises(HardwareProfileError) as e:
        load_hw_profile("sim-spaceball")
    assert e.value.field == "operator.port"
