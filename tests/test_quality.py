"""Static checks as tests: ruff over src/, examples/ and tests/; mypy over src/ and examples/."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str) -> list[str]:
    exe = Path(sys.executable).parent / name
    if exe.exists():
        return [str(exe)]
    found = shutil.which(name)
    if found is None:
        pytest.fail(f"{name} is not installed; run 'make test' (it installs the dev extras)")
    return [found]


def test_ruff() -> None:
    r = subprocess.run([*_tool("ruff"), "check", "src", "examples", "tests"], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow
def test_mypy() -> None:
    r = subprocess.run([sys.executable, "-m", "mypy", "src", "examples"], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
