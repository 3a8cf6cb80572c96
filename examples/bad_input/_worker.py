"""Runs mutants against whichever robocrane is importable (the audit's worker process).

Started by ``audit.py`` with ``PYTHONPATH`` pointing at the tree under test, it reads one
JSON request per line on stdin — ``{"id", "kind", "source", "text"}`` — writes the
mutant to ``ROOT/<source>`` in its scratch tree, runs the loader and a short ``check``,
``sim``, ``simulate`` or ``study run`` in-process through the public entry points (the
same in every version of robocrane), and answers one JSON line per request: each
step's exit status, its stdout and stderr, any exception that escaped (a traceback),
whether MuJoCo left ``MUJOCO_LOG.TXT`` in the working directory.

Only public entry points that every version has are used, so the same worker measures
the tree before a change and after it. Its own stdout and stderr (file descriptors 1 and
2, where MuJoCo's C code prints) go to a file; answers go to a duplicate of stdout.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import time
import traceback
import warnings
from pathlib import Path
from typing import Any

SIM_S = "0.05"


def _step(name: str, fn: Any) -> dict[str, Any]:
    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    code: Any = 0
    exc = None
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            warnings.catch_warnings():
        warnings.simplefilter("always")  # as a fresh process would print them
        try:
            code = fn()
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
        except Exception as e:  # (what the audit looks for)
            from robocrane.errors import RobocraneError

            if isinstance(e, RobocraneError):
                err.write(f"{e}\n")
                code = 2
            else:
                exc = "".join(traceback.format_exception(e))[-3000:]
                code = None
    return {"step": name, "code": code, "stdout": out.getvalue()[-4000:],
            "stderr": err.getvalue()[-4000:], "exception": exc,
            "seconds": round(time.perf_counter() - t0, 3)}


def _cli(argv: list[str]) -> Any:
    from robocrane.apps.cli import main

    return lambda: main(argv)


def _steps(kind: str, path: Path, scratch: Path) -> list[dict[str, Any]]:
    f = str(path)
    if kind == "model":
        first = _step("check", _cli(["check", f, "--json"]))
        steps = [first]
        if first["code"] == 0 and '"kind": "crane"' in first["stdout"]:
            steps.append(_step("sim", _cli(["sim", "--model", f, "--duration", SIM_S,
                                            "--json"])))
        return steps
    if kind == "hw":
        from robocrane.hwprofile import load_hw_profile

        holder: dict[str, Any] = {}

        def load() -> int:
            holder["p"] = load_hw_profile(f)
            return 0

        first = _step("load", load)
        steps = [first]
        if first["code"] == 0 and holder["p"].drives.backend == "sim":
            steps.append(_step("sim", _cli(["sim", "--profile", f, "--duration", SIM_S,
                                            "--json"])))
        return steps
    if kind == "solver":
        from robocrane.control.solvers import load_solver_profile

        first = _step("load", lambda: (load_solver_profile(f), 0)[1])
        steps = [first]
        if first["code"] == 0:
            import robocrane

            def run() -> int:
                robocrane.simulate("nist-large", [(0.0, "button", "servo"),
                                                  (0.005, "input", [0.3, 0, 0, 0, 0, 0])],
                                   duration_s=0.03, solver=f)
                return 0

            steps.append(_step("simulate", run))
        return steps
    if kind == "scenario":
        return [_step("simulate", _cli(["simulate", f, "--json"]))]
    out = scratch / "study-out"
    return [_step("study run", _cli(["study", "run", f, "--out", str(out), "--no-plots",
                                     "--force", "--json"]))]


def main() -> int:
    if len(sys.argv) < 2:
        print(__doc__.split("\n\n")[0])
        return 0
    scratch = Path(sys.argv[1]).resolve()
    root = scratch / "tree"
    cwd = scratch / "cwd"
    cwd.mkdir(parents=True, exist_ok=True)
    os.chdir(cwd)
    answers = os.fdopen(os.dup(1), "w", buffering=1)
    noise = os.open(scratch / "worker-output.txt", os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    os.dup2(noise, 1)
    os.dup2(noise, 2)
    try:
        from robocrane.paths import allow  # (a tree that confines paths: allow the scratch)

        allow([scratch])
    except ImportError:
        pass
    for line in sys.stdin:
        req = json.loads(line)
        path = root / req["source"]
        original = path.read_bytes()
        path.write_text(req["text"], encoding="utf-8")
        try:
            steps = _steps(req["kind"], path, scratch)
        finally:  # (a study names the model a model mutant replaced)
            path.write_bytes(original)
        log = cwd / "MUJOCO_LOG.TXT"
        littered = log.exists()
        if littered:
            log.unlink()
        answers.write(json.dumps({"id": req["id"], "steps": steps,
                                  "mujoco_log_in_cwd": littered}) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
