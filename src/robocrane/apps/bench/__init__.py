"""The benchmark suite (``robocrane bench``): medians, p99 and ratios to a baseline.

Benchmarks are programs, not timed tests. Each suite returns rows
``{"name", "unit", "median", "p99", "baseline", "ratio", "note"}`` where the
baseline is a straightforward implementation measured in the same run on the
same inputs (machines here are shared and noisy: compare ratios and medians).
``ratio`` is baseline / ours (> 1 means faster than the baseline).

Suites: one module each in this package, with a ``run(quick: bool) -> list[dict]``
function (:data:`SUITES`). A bar over the suites shows on stderr while they run (only
on a terminal, never with ``--json``).
"""

from __future__ import annotations

import importlib
import json
import math
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

import numpy as np

Row = dict[str, Any]

#: suite name -> module with ``run(quick) -> list[Row]``
SUITES: dict[str, str] = {
    "kinematics": "robocrane.apps.bench.kinematics",
    "studies": "robocrane.apps.bench.studies",
    "sim": "robocrane.apps.bench.sim",
    "control": "robocrane.apps.bench.control",
}


def percentile_row(name: str, samples_s: np.ndarray, unit: str = "us",
                   baseline_s: np.ndarray | None = None, note: str = "") -> Row:
    """Summarise per-call times [s] as median/p99 in ``unit`` (``us`` or ``ms``)."""
    scale = {"us": 1e6, "ms": 1e3, "s": 1.0, "ns": 1e9}[unit]
    row: Row = {
        "name": name,
        "unit": unit,
        "median": float(np.median(samples_s) * scale),
        "p99": float(np.percentile(samples_s, 99) * scale),
        "baseline": None,
        "ratio": None,
        "note": note,
    }
    if baseline_s is not None:
        row["baseline"] = float(np.median(baseline_s) * scale)
        row["ratio"] = row["baseline"] / row["median"] if row["median"] > 0 else math.inf
    return row


def time_calls(fn: Callable[[], object], repeat: int) -> np.ndarray:
    """Per-call wall times [s] of ``repeat`` calls (after two warm-up calls)."""
    fn()
    fn()
    out = np.empty(repeat)
    clock = time.perf_counter
    for i in range(repeat):
        t0 = clock()
        fn()
        out[i] = clock() - t0
    return out


def format_rows(rows: list[Row]) -> str:
    head = f"{'benchmark':<52} {'median':>10} {'p99':>10} {'baseline':>10} {'ratio':>7}  note"
    lines = [head, "-" * len(head)]
    for r in rows:
        def f(v: Any) -> str:
            return "-" if v is None else f"{v:10.3f}"
        unit = r.get("unit", "")
        if r.get("median") is None and r.get("value") is not None:  # a single figure
            r = dict(r, median=r["value"])
            extra = {k: v for k, v in r.items() if k.endswith(("_us_per_period", "model"))}
            if extra and not r.get("note"):
                r["note"] = ", ".join(f"{k} {v:.1f}" if isinstance(v, float) else f"{k} {v}"
                                      for k, v in extra.items())
        ratio = r.get("ratio")
        rtext = "      -" if ratio is None else f"{ratio:6.1f}x"
        lines.append(f"{r['name'][:52]:<52} {f(r.get('median'))} {f(r.get('p99'))} "
                     f"{f(r.get('baseline'))} {rtext}  [{unit}] {r.get('note', '')}")
    return "\n".join(lines)


def run_benchmarks(suites: list[str], *, quick: bool = False, json_output: bool = False,
                   model: str = "nist-large", progress_stream: TextIO | None = None) -> int:
    """Run the named suites (all when empty) and print their rows; a progress bar over
    the suites goes to ``progress_stream`` (stderr) when it is a terminal and the
    output is not JSON."""
    from tqdm import tqdm

    from robocrane.apps.cli import UsageError
    from robocrane.progress import progress_bar

    names = suites or list(SUITES)
    unknown = [s for s in names if s not in SUITES]
    if unknown:
        raise UsageError(f"unknown benchmark suite {unknown[0]!r}; suites: {', '.join(SUITES)}")
    results: dict[str, list[Row]] = {}
    bar = progress_bar(len(names), unit="suite", desc="bench", stream=progress_stream,
                       enabled=False if json_output else None, leave=False)
    try:
        for name in names:
            bar.set_postfix_str(name)
            try:
                mod = importlib.import_module(SUITES[name])
            except ModuleNotFoundError:
                if suites:
                    raise UsageError(f"benchmark suite {name!r} is not available") from None
                bar.update(1)
                continue
            rows = (mod.run(quick=quick, model=model) if name == "kinematics"
                    else mod.run(quick=quick))
            results[name] = rows
            if not json_output:  # around the bar, which stays below the tables
                tqdm.write(f"\n== {name} ==\n{format_rows(rows)}", file=sys.stdout)
                sys.stdout.flush()
            bar.update(1)
    finally:
        bar.close()
    if json_output:
        print(json.dumps(results))
    return 0


if __name__ == "__main__":  # pragma: no cover
    run_benchmarks([], quick=False)
