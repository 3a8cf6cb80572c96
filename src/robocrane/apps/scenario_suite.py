"""``robocrane scenario test DIR``: every scenario of a directory, in parallel, as a table.

Scenario files are ``*.scenario.toml`` under the directory (recursively). Each runs
in a worker process (``jobs`` at once, default the machine's cores) and ends as
``PASS``, ``FAIL`` (an unmet expectation), ``XFAIL`` (failed, as its ``xfail``
field expects), ``XPASS`` (passed despite its ``xfail``: turn it on), or ``ERROR``
(a malformed file: the one-line error). The exit status is 0 when nothing failed,
1 on any FAIL, 2 on any ERROR.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from robocrane.errors import RobocraneError

SUFFIX = ".scenario.toml"


@dataclass
class ScenarioResult:
    file: str
    status: str
    seconds: float
    failures: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    xfail: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def find_scenarios(directory: str | Path) -> list[Path]:
    """The scenario files under ``directory`` (or the file itself), sorted."""
    d = Path(directory)
    if d.is_file():
        return [d]
    if not d.is_dir():
        raise RobocraneError(f"{d}: no such directory")
    return sorted(d.rglob(f"*{SUFFIX}"))


def run_one(path: str, update_golden: bool = False) -> ScenarioResult:
    """Run one scenario file (in a worker)."""
    from robocrane.apps.scenario import ScenarioError, load_scenario, run_scenario

    t0 = time.perf_counter()
    try:
        sc = load_scenario(path)
        _tr, summary, failed = run_scenario(sc, update_golden=update_golden)
    except ScenarioError as exc:
        return ScenarioResult(path, "ERROR", time.perf_counter() - t0, [str(exc)])
    except RobocraneError as exc:
        return ScenarioResult(path, "ERROR", time.perf_counter() - t0, [f"{path}: {exc}"])
    dt = time.perf_counter() - t0
    if sc.xfail:
        status = "XFAIL" if failed else "XPASS"
    else:
        status = "FAIL" if failed else "PASS"
    return ScenarioResult(path, status, dt, failed, list(summary.get("notes", [])), sc.xfail)


def run_suite(paths: list[Path], jobs: int | None = None,
              update_golden: bool = False) -> list[ScenarioResult]:
    """Run ``paths`` with ``jobs`` worker processes (1: in this process)."""
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(paths) or 1))
    if jobs == 1:
        return [run_one(str(p), update_golden) for p in paths]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futs = [pool.submit(run_one, str(p), update_golden) for p in paths]
        return [f.result() for f in futs]


def table(results: list[ScenarioResult], root: Path | None = None) -> str:
    """The pass/fail table (one row per scenario, its first failure beside it)."""
    def name(r: ScenarioResult) -> str:
        p = Path(r.file)
        with_root = root is not None and root.is_dir()
        rel = p.relative_to(root) if with_root and p.is_relative_to(root) else p  # type: ignore[arg-type]
        return str(rel)

    w = max([len(name(r)) for r in results] + [8])
    lines = [f"{'scenario':<{w}}  {'result':<6}  {'time':>6}  detail", "-" * (w + 40)]
    for r in results:
        detail = r.failures[0].split(": ", 1)[-1] if r.failures else (
            f"xfail: {r.xfail}" if r.xfail else "")
        if len(r.failures) > 1:
            detail += f" (+{len(r.failures) - 1} more)"
        lines.append(f"{name(r):<{w}}  {r.status:<6}  {r.seconds:5.1f}s  {detail}")
    counts = {s: sum(r.status == s for r in results)
              for s in ("PASS", "FAIL", "XFAIL", "XPASS", "ERROR")}
    lines.append(", ".join(f"{v} {k.lower()}" for k, v in counts.items() if v) or "no scenarios")
    return "\n".join(lines)


def exit_status(results: list[ScenarioResult]) -> int:
    if any(r.status == "ERROR" for r in results):
        return 2
    return 1 if any(r.status == "FAIL" for r in results) else 0


__all__ = ["ScenarioResult", "exit_status", "find_scenarios", "run_one", "run_suite", "table"]
