"""The bad-input audit: mutate every shipped file's leaves and count what gets through.

Each mutant (``_mutants.py``: a leaf deleted, NaN, ±inf, ±1e300, 0, negative, the wrong
type or shape, an unknown key, a path escape, broken TOML) is written into a scratch copy
of the tree and run through its loader and a short ``check``/``sim``/``simulate``/``study
run`` (``_worker.py``, in a separate process, so that a hang is a timeout and not the
end of the audit). Every outcome is one of

* **rejected, named**: exit status 2 with one line that names the file and the field;
* **rejected, unnamed**: refused, but with more than one line (a warning first) or
  without the file or the field;
* **traceback**: an exception escaped (or a status other than 0, 1, 2);
* **hang**: no answer within the timeout;
* **accepted**: it loaded and ran — *nonsense accepted* when the oracle says a crane
  could not have it (:func:`_mutants.expectation`).

Run it on this tree, or on another checkout with ``--tree DIR`` (the figures before a
change)::

    python examples/bad_input/audit.py                 # a seeded sample of 12 mutants
    python examples/bad_input/audit.py --sample 300 --seed 1
    python examples/bad_input/audit.py --all --json    # every mutant (about 6000)
    python examples/bad_input/audit.py --all --tree /tmp/robocrane-before
"""

from __future__ import annotations

import argparse
import json
import os
import random
import select
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _mutants import ROOT, Mutant, all_mutants

WORKER = Path(__file__).resolve().parent / "_worker.py"
COPIED = ("models", "hw", "solvers", "examples/scenarios", "examples/studies")
TIMEOUT_S = 120.0
FIRST_TIMEOUT_S = 900.0
"""The first answer may wait for numba to compile a tree's kernels."""
STATUSES = ("rejected_named", "rejected_unnamed", "traceback", "hang", "nonsense_accepted",
            "accepted")


@dataclass
class Outcome:
    """What became of one mutant (see the module docstring)."""

    id: str
    status: str
    expect: str
    why: str
    message: str = ""
    steps: list[str] = field(default_factory=list)
    warnings_printed: bool = False
    mujoco_log_in_cwd: bool = False


def _message(step: dict[str, Any]) -> tuple[str, int]:
    """The error a step reported and how many lines it took (a JSON error counts one)."""
    err = [ln for ln in step["stderr"].splitlines() if ln.strip()]
    out = [ln for ln in step["stdout"].splitlines() if ln.strip()]
    if out and out[-1].startswith("{") and '"error"' in out[-1]:
        try:
            return str(json.loads(out[-1])["error"]), len(err) + len(out)
        except (ValueError, KeyError):
            pass
    return " | ".join(err), len(err)


def _names_field(m: Mutant, message: str) -> bool:
    if Path(m.source).name not in message:
        return False
    if m.op == "invalid_toml" or not m.field:
        return True
    from _mutants import plausible

    key = m.field
    while key.endswith("]"):
        key = key[:key.rindex("[")]
    tokens = {key, plausible.generic(key), key.rpartition(".")[2]}
    parent = key.rpartition(".")[0]
    if parent:
        tokens |= {parent, plausible.generic(parent)}
    return any(t and t in message for t in tokens)


def classify(m: Mutant, answer: dict[str, Any] | None) -> Outcome:
    """The outcome of one mutant from the worker's answer (None: it timed out)."""
    if answer is None:
        return Outcome(m.id, "hang", m.expect, m.why)
    steps = answer["steps"]
    names = [s["step"] for s in steps]
    printed = any("RuntimeWarning" in s["stderr"] for s in steps)
    o = Outcome(m.id, "accepted", m.expect, m.why, steps=names, warnings_printed=printed,
                mujoco_log_in_cwd=bool(answer.get("mujoco_log_in_cwd")))
    for s in steps:
        if s["exception"] is not None or s["code"] not in (0, 1, 2):
            o.status, o.message = "traceback", (s["exception"] or f"exit {s['code']}")
            return o
    for s in steps:
        if s["code"] == 2:
            msg, lines = _message(s)
            o.message = msg
            o.status = ("rejected_named" if lines == 1 and _names_field(m, msg)
                        else "rejected_unnamed")
            return o
    if m.expect == "reject":
        o.status = "nonsense_accepted"
    return o


class Worker:
    """One worker process on a scratch copy of ``tree``."""

    def __init__(self, tree: Path) -> None:
        self.tree = tree
        self.scratch = Path(tempfile.mkdtemp(prefix="robocrane-audit-"))
        for rel in COPIED:
            shutil.copytree(tree / rel, self.scratch / "tree" / rel)
        self.first = True
        self._start()

    def _start(self) -> None:
        env = dict(os.environ, PYTHONPATH=str(self.tree / "src"))
        self.proc = subprocess.Popen([sys.executable, str(WORKER), str(self.scratch)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env,
                                     text=True, bufsize=1)

    def run(self, m: Mutant) -> dict[str, Any] | None:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        req = {"id": m.id, "kind": m.kind, "source": m.source, "text": m.text}
        try:
            self.proc.stdin.write(json.dumps(req) + "\n")
            self.proc.stdin.flush()
        except BrokenPipeError:
            self.restart()
            return None
        timeout = FIRST_TIMEOUT_S if self.first else TIMEOUT_S
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        line = self.proc.stdout.readline() if ready else ""
        if not line:  # a hang (or the worker died): start a fresh one
            self.restart()
            return None
        self.first = False
        return dict(json.loads(line))

    def restart(self) -> None:
        self.proc.kill()
        self.proc.wait()
        self.first = True
        self._start()

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        shutil.rmtree(self.scratch, ignore_errors=True)


def select_mutants(sample: int | None, seed: int, kinds: Sequence[str] = ()) -> list[Mutant]:
    """All mutants (``sample`` None) or a seeded sample of them, of ``kinds`` (all)."""
    ms = [m for m in all_mutants() if not kinds or m.kind in kinds]
    if sample is not None and sample < len(ms):
        ms = random.Random(seed).sample(ms, sample)
    return ms


def run(mutants: Sequence[Mutant], tree: Path = ROOT, progress: bool = False) -> list[Outcome]:
    """Run ``mutants`` against ``tree`` and classify each."""
    worker = Worker(tree)
    out: list[Outcome] = []
    t0 = time.monotonic()
    try:
        for i, m in enumerate(mutants):
            out.append(classify(m, worker.run(m)))
            if progress and (i + 1) % 100 == 0:
                print(f"# {i + 1}/{len(mutants)} mutants, {time.monotonic() - t0:.0f} s",
                      file=sys.stderr, flush=True)
    finally:
        worker.close()
    return out


def counts(outcomes: Sequence[Outcome]) -> dict[str, int]:
    """The audit's figures: mutants, each status, printed warnings, MuJoCo logs in cwd."""
    c = Counter(o.status for o in outcomes)
    d = {"mutants": len(outcomes), **{s: c.get(s, 0) for s in STATUSES}}
    d["rejected"] = d["rejected_named"] + d["rejected_unnamed"]
    d["warnings_printed"] = sum(o.warnings_printed for o in outcomes)
    d["mujoco_log_in_cwd"] = sum(o.mujoco_log_in_cwd for o in outcomes)
    return d


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("--all", action="store_true", help="every mutant (about 6000)")
    ap.add_argument("--sample", type=int, default=12, help="a seeded sample of this many")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kind", action="append", default=[],
                    choices=("model", "hw", "solver", "scenario", "study"))
    ap.add_argument("--tree", type=Path, default=ROOT,
                    help="the checkout under test (default: this one)")
    ap.add_argument("--json", action="store_true", help="the counts and the bad outcomes")
    ap.add_argument("--show", type=int, default=10, help="list this many bad outcomes")
    args = ap.parse_args(argv)
    ms = select_mutants(None if args.all else args.sample, args.seed, args.kind)
    outcomes = run(ms, args.tree.resolve(), progress=True)
    figures = counts(outcomes)
    bad = [o for o in outcomes if o.status not in ("rejected_named", "accepted")]
    if args.json:
        print(json.dumps({"counts": figures, "bad": [asdict(o) for o in bad]}))
    else:
        width = max(len(k) for k in figures)
        for k, v in figures.items():
            print(f"{k:<{width}}  {v}")
        for o in bad[:args.show]:
            print(f"- {o.status}: {o.id} ({o.why}): {o.message[:300]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
