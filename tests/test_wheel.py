"""A built wheel works: installed (not editable) into a fresh environment, used from
another directory, it finds its shipped models, hardware and solver profiles.

The wheel is built from a copy of the checkout (so the build leaves nothing behind),
installed with its dependencies from the package index (through pip's cache), and run
with a fresh numba cache directory (it compiles its kernels cold: about half a minute).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
IGNORE = shutil.ignore_patterns(".venv", ".git", "out", "build", "dist", "__pycache__",
                                "*.egg-info", ".pytest_cache", ".mypy_cache", ".ruff_cache")
SCENARIO = """\
model = "nist-large"        # a shipped model, by name
duration_s = 0.05
hw = "sim"                  # a shipped hardware profile; the default solver profile (gi)

[[events]]
t_s = 0.0
button = "servo"

[[events]]
t_s = 0.0
input = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]
"""
WHERE = ("import json, robocrane, robocrane.resources as r; print(json.dumps("
         "{'package': robocrane.__file__, 'solvers': str(r.shipped_dir('solvers'))}))")


def _run(argv: list[str], env: dict[str, str], cwd: Path, timeout_s: float = 600) -> str:
    done = subprocess.run(argv, env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=timeout_s)
    assert done.returncode == 0, f"{argv}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


@pytest.mark.slow
def test_the_wheel_installs_and_runs_from_elsewhere(tmp_path: Path) -> None:
    source = tmp_path / "checkout"
    shutil.copytree(ROOT, source, ignore=IGNORE)
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("NUMBA_", "PYTHON", "VIRTUAL_ENV"))}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")  # cold, and nothing shared
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w",
          str(tmp_path / "dist"), str(source)], env, tmp_path)
    (wheel,) = (tmp_path / "dist").glob("robocrane-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for kind in ("models", "hw", "solvers"):
        shipped = {p.name for p in (ROOT / kind).iterdir() if p.suffix in (".toml", ".md")}
        assert {n.rsplit("/", 1)[1] for n in names
                if n.startswith(f"robocrane/_data/{kind}/")} == shipped
    code = {p.relative_to(ROOT / "src").as_posix() for p in (ROOT / "src").rglob("*.py")}
    assert code <= names, f"modules missing from the wheel: {sorted(code - names)}"

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], env, tmp_path)
    py, exe = venv / "bin" / "python", venv / "bin" / "robocrane"
    _run([str(py), "-m", "pip", "install", "--quiet", str(wheel)], env, tmp_path, 1200)

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = json.loads(_run([str(py), "-c", WHERE], env, elsewhere))
    assert Path(where["package"]).is_relative_to(venv)  # the installed copy, not the checkout
    assert Path(where["solvers"]).is_relative_to(venv) and Path(where["solvers"]).is_dir()
    check = json.loads(_run([str(exe), "check", "nist-large", "--json"], env, elsewhere))
    assert check["name"] == "nist-large" and check["home_feasible"] is True
    (elsewhere / "short.toml").write_text(SCENARIO)
    summary = json.loads(_run([str(exe), "simulate", "short.toml", "--json"], env, elsewhere))
    assert summary["cycles"] == 50, summary


def test_a_checkout_reads_its_own_directories() -> None:
    """From the source tree (an editable install, as here) the shipped data is the
    repository's top-level directories, found by name from the loaders."""
    from robocrane.control.solvers import SOLVERS_DIR, load_solver_profile
    from robocrane.hwprofile import HW_DIR, resolve_hw_profile_path
    from robocrane.model import resolve_model_path
    from robocrane.resources import KINDS, shipped_dir, shipped_file

    for kind in KINDS:
        assert shipped_dir(kind).resolve() == ROOT / kind
    assert (HW_DIR.resolve(), SOLVERS_DIR.resolve()) == (ROOT / "hw", ROOT / "solvers")
    assert resolve_model_path("nist-mobile").resolve() == ROOT / "models" / "nist-mobile.toml"
    assert resolve_hw_profile_path("sim-spaceball").resolve() == ROOT / "hw" / "sim-spaceball.toml"
    assert Path(load_solver_profile("gi").source).resolve() == ROOT / "solvers" / "gi.toml"
    assert shipped_file("models", "no-such-crane") is None


def test_the_package_list_holds_every_package() -> None:
    """pyproject's fixed package list (code and shipped data) names every package under
    src/: a new package that is not added would be missing from the wheel."""
    import tomllib

    from setuptools import find_packages

    listed = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    code = {p for p in listed["packages"] if not p.startswith("robocrane._data")}
    assert code == set(find_packages(str(ROOT / "src")))
    data = set(listed["packages"]) - code
    assert data == {f"robocrane._data.{d}" for d in ("models", "hw", "solvers")}
    assert set(listed["package-dir"]) == {"", *data}
