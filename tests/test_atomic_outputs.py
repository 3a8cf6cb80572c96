"""Results are never lost or silently replaced: writes are atomic, reruns refuse to
overwrite without --force, and SIGKILL at any moment leaves the previous result whole."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from robocrane import _io

ROOT = Path(__file__).resolve().parents[1]
TRIES = 10


def test_an_interrupted_write_leaves_the_old_file(tmp_path: Path) -> None:
    p = tmp_path / "r.npz"
    _io.save_npz(p, a=np.arange(3))
    with pytest.raises(KeyboardInterrupt), _io.atomic_path(p) as tmp:
        tmp.write_bytes(b"half a file")
        raise KeyboardInterrupt
    with np.load(p) as z:
        assert z["a"].tolist() == [0, 1, 2]
    assert [q.name for q in tmp_path.iterdir()] == ["r.npz"]  # no temporary left


def test_stale_temporaries_of_dead_writers_are_removed(tmp_path: Path) -> None:
    target = tmp_path / "s.json"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    stale = tmp_path / f".s.part-{dead}-abcdef.json"
    stale.write_text("{")
    mine = tmp_path / f".s.part-{os.getpid()}-abcdef.json"
    mine.write_text("{")
    _io.write_text(target, "{}")
    assert not stale.exists() and mine.exists() and target.read_text() == "{}"


def test_claim_refuses_or_dates(tmp_path: Path) -> None:
    p = tmp_path / "teleop.png"
    assert _io.claim(p) == p
    p.write_bytes(b"x")
    with pytest.raises(_io.OutputExistsError, match="pass --force"):
        _io.claim(p)
    assert _io.claim(p, "overwrite") == p
    dated = _io.claim(p, "dated")
    assert dated.parent == tmp_path and dated.name.startswith("teleop-") and not dated.exists()


STUDY_WRITER = """
import sys, numpy as np
from robocrane.studies.runner import StudyResult
from robocrane.studies.output import write_outputs
out, n = sys.argv[1], 0
rng = np.random.default_rng(0)
while True:
    n += 1
    shape = (1, 60, 60, 40)
    res = StudyResult(name="w", kind="workspace", axis_names=("x", "y", "z"),
                      axes=(np.linspace(0, 1, 60), np.linspace(0, 1, 60), np.linspace(0, 1, 40)),
                      labels=["case"], params=[{}], min_margin=rng.random(shape) + n,
                      max_tension=rng.random(shape), limiting=np.zeros(shape, np.int64),
                      status=np.zeros(shape, np.int64), summary={"cases": [], "write": n})
    write_outputs(res, out, plots=False)
    print(n, flush=True)
"""

TRACE_WRITER = """
import sys, types, numpy as np
from robocrane.apps.scenario import save_trace
out, n = sys.argv[1], 0
while True:
    n += 1
    big = np.full((20000, 4, 4), float(n))
    st = types.SimpleNamespace(step_fraction=np.zeros(20000), min_margin_n=np.zeros(20000),
                               timings_s=np.random.default_rng(n).random((20000, 8)))
    tr = types.SimpleNamespace(t=np.arange(20000.0), pose=big, pose_estimate=big, pose_cmd=big,
                               lengths_cmd=np.zeros((20000, 6)), lengths_meas=np.zeros((20000, 6)),
                               tensions=np.zeros((20000, 6)), force_z=np.zeros(20000),
                               mode=np.array(["rate"] * 20000), status=st)
    save_trace(tr, out)
    print(n, flush=True)
"""


def _kill_at_random(script: str, target: str, check: object, tmp_path: Path) -> int:
    """Start writers that rewrite ``target`` for ever; SIGKILL each at a random moment after
    its first complete write; ``check()`` the files after every kill. Returns the writes
    the killed processes had completed."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    rng = np.random.default_rng(15)
    done = 0
    for _ in range(TRIES):
        proc = subprocess.Popen([sys.executable, "-c", script, target], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert proc.stdout is not None
        first = proc.stdout.readline()  # one result is complete: now interrupt the next ones
        assert first.strip(), proc.stderr.read() if proc.stderr else ""
        time.sleep(float(rng.uniform(0.0, 0.6)))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        done += 1 + len(proc.stdout.read().split())
        check()  # type: ignore[operator]
    return done


@pytest.mark.slow
def test_sigkill_during_study_writes_never_truncates_the_result(tmp_path: Path) -> None:
    from robocrane.studies.output import StaleSummaryError, load_result

    out = tmp_path / "study"
    seen: set[int] = set()

    def check() -> None:
        res = None
        try:
            res = load_result(out / "w.npz", summary=out / "w.json")
        except StaleSummaryError:
            # killed between the two renames: the pair is told apart, never silently mixed
            res = load_result(out / "w.npz")
        assert res.min_margin.shape == (1, 60, 60, 40)
        n = int(res.summary["write"])
        assert np.all(np.floor(res.min_margin) == n)  # the whole array of one write
        json.loads((out / "w.json").read_text())
        seen.add(n)
        leftovers = [p.name for p in out.iterdir() if p.name not in ("w.npz", "w.json")]
        assert all(p.startswith(".w.part-") for p in leftovers)

    _kill_at_random(STUDY_WRITER, str(out), check, tmp_path)
    assert len(seen) >= 1


@pytest.mark.slow
def test_sigkill_during_trace_writes_never_truncates_the_trace(tmp_path: Path) -> None:
    out = tmp_path / "trace.npz"

    def check() -> None:
        with np.load(out) as z:
            pose = z["pose"]
            assert pose.shape == (20000, 4, 4) and np.all(pose == pose.flat[0])

    _kill_at_random(TRACE_WRITER, str(out), check, tmp_path)


def test_study_run_refuses_to_replace_a_result_without_force(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from robocrane.apps.cli import main

    study = ROOT / "examples" / "studies" / "workspace_nist_large.toml"
    out = tmp_path / "o"
    out.mkdir()
    (out / "workspace-nist-large.npz").write_bytes(b"previous")
    assert main(["study", "run", str(study), "--out", str(out), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "workspace-nist-large.npz: exists; pass --force" in err
    assert (out / "workspace-nist-large.npz").read_bytes() == b"previous"
