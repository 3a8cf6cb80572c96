"""A newcomer's off-by-one in the QP layout must fail loudly, not silently drop a limit.

The mutation: one constraint block's fill kernel writes one row past its block (the
kind of edit that, with hand-kept offsets, overwrote the neighbouring fields and made
the new limit vanish while every test passed). The source tree is copied, the kernel
edited, and the controller run on the simulated crane with ``NUMBA_BOUNDSCHECK=1`` in
a fresh cache directory (as the test command's bounds-checked step runs the control
and sim tests): the first QP must latch a fault naming the ``IndexError``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"

RUN = """
from robocrane.apps.simulate import simulate
tr = simulate("nist-large", [(0.0, "button", "servo"), (0.0, "input", [0.3, 0, 0, 0, 0, 0])],
              duration_s=0.05, payload_mass=100.0)
print("FAULTS:", sorted(set(tr.status.fault)))
"""

ORIGINAL = '''def fill_cable_speed(c, lower, upper, q, cmd, p):  # pragma: no cover - compiled
    """Cable speeds ``L̇ = −Wᵀξ`` within ``±v_max`` (braking-bounded: :func:`speed_lower`)."""
    for i in range(c.shape[0]):'''
MUTATED = '''def fill_cable_speed(c, lower, upper, q, cmd, p):  # pragma: no cover - compiled
    """Cable speeds ``L̇ = −Wᵀξ`` within ``±v_max`` (braking-bounded: :func:`speed_lower`)."""
    for i in range(c.shape[0] + 1):'''


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("NUMBA_BOUNDSCHECK") == "1",
                    reason="runs its own bounds-checked process (once is enough)")
def test_a_block_overrun_is_a_latched_fault_under_boundscheck(tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    tree = tmp_path / "src"
    shutil.copytree(SRC, tree, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    for data in ("models", "hw", "solvers"):  # (the shipped data, beside src/ as in the repo)
        shutil.copytree(SRC.parent / data, tmp_path / data)
    shutil.copy(SRC.parent / "pyproject.toml", tmp_path)  # (what marks a source checkout)
    qp_file = tree / "robocrane" / "control" / "core" / "qp.py"
    text = qp_file.read_text()
    assert ORIGINAL in text  # the mutation still applies to the current source
    qp_file.write_text(text.replace(ORIGINAL, MUTATED))
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_BOUNDSCHECK="1",
               NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    done = subprocess.run([sys.executable, "-c", RUN], env=env, capture_output=True,
                          text=True, timeout=900, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    faults = done.stdout.split("FAULTS:", 1)[1]
    assert "IndexError" in faults, done.stdout[-2000:]
