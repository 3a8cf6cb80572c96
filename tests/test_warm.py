"""``robocrane cache warm`` and the first-compile notice of the ``robocrane`` command."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

from robocrane.apps import compile_notice
from robocrane.apps.cli import main
from robocrane.apps.warm import CRANE_MODELS, warm

IK = ["-m", "robocrane.apps.cli", "ik", "nist-large", "--pose", "0.3", "-0.2", "3.1", "0", "0",
      "0.087", "--json"]


def _run(env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    done = subprocess.run([sys.executable, *IK], env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert len(json.loads(done.stdout)["lengths_m"]) == 6  # stdout stays one JSON object
    return done


def test_the_command_says_once_when_it_compiles(tmp_path: Path) -> None:
    """In a fresh cache the command compiles and says so on one stderr line, naming the
    function; with the cache filled it compiles nothing and says nothing."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["NUMBA_CACHE_DIR"] = str(tmp_path)
    first = _run(env).stderr.splitlines()
    assert len(first) == 1 and first[0].startswith("robocrane: compiling numba kernels"), first
    assert "starting with robocrane." in first[0]
    assert "about a minute" in first[0] and "cache warm" in first[0]
    assert _run(env).stderr == ""


def test_main_called_from_python_installs_no_notice(capsys) -> None:
    before = compile_notice._LISTENER
    assert main(["check", "nist-large", "--json"]) == 0
    capsys.readouterr()
    assert compile_notice._LISTENER is before


def test_warm_runs_the_jobs_and_says_what_it_did() -> None:
    out = io.StringIO()
    res = warm(out)
    lines = out.getvalue().splitlines()
    assert lines[0] == "compiling robocrane's kernels for this environment, about a minute…"
    assert len(lines) == 2 and res["directory"] in lines[1] and " s (cache: " in lines[1]
    assert set(res["jobs_s"]) == {f"{j} {m}" for m in CRANE_MODELS for j in ("simulate",
                                                                              "studies")}
