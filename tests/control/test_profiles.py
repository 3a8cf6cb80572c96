"""The winch profile generator (ruckig): limits, phase synchronisation, errors, and its
two backends — ruckig's Python binding and the native shim — bit for bit the same."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from robocrane.control import ruckig_native
from robocrane.control.profiles import (
    PROFILE_ERROR,
    PROFILE_FINISHED,
    PROFILE_OK,
    STATE_SIZE,
    WinchProfiles,
)
from robocrane.errors import RobocraneError
from robocrane.model import load_crane

DT = 0.001


@pytest.fixture(scope="module")
def crane():  # type: ignore[no-untyped-def]
    return load_crane("nist-large")


@pytest.fixture(scope="module")
def native_lib() -> Path:
    """The shim, built for this environment (the README's set-up builds it; a machine
    that cannot build it fails here rather than skipping)."""
    return ruckig_native.build()


def _targets(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A wandering target: smooth motion, steps, holds at rest and tiny speeds."""
    rng = np.random.default_rng(seed)
    base = np.linspace(10.0, 11.0, 6)
    t = np.arange(n) * DT
    pos = base + 0.05 * np.sin(2.0 * np.pi * 0.4 * t[:, None] + np.arange(6))
    vel = 0.05 * 2.0 * np.pi * 0.4 * np.cos(2.0 * np.pi * 0.4 * t[:, None] + np.arange(6))
    pos[n // 3: n // 3 + 200] = pos[n // 3]  # a hold at rest
    vel[n // 3: n // 3 + 200] = 0.0
    pos[n // 2:] += 0.02 * rng.standard_normal(6)  # a step
    vel[2 * n // 3: 2 * n // 3 + 50] = 1e-12 * rng.standard_normal((50, 6))  # ~zero speeds
    return pos, vel


def _run(gen: WinchProfiles, pos: np.ndarray, vel: np.ndarray) -> tuple[np.ndarray, ...]:
    gen.reset(pos[0] - 0.01)
    n = len(pos)
    out_p, out_v, out_a = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    codes = np.empty(n, dtype=np.int64)
    for k in range(n):
        codes[k] = gen.update(pos[k], vel[k])
        out_p[k], out_v[k], out_a[k] = gen.position, gen.velocity, gen.acceleration
    return out_p, out_v, out_a, codes


@pytest.mark.parametrize("backend", ["python", "native"])
def test_profiles_keep_the_model_limits_and_reach_the_target(crane, native_lib, backend) -> None:
    lim = crane.limits
    gen = WinchProfiles(crane, DT, backend=backend)
    assert gen.backend == backend
    pos, vel = _targets(3000, seed=1)
    p, v, a, codes = _run(gen, pos, vel)
    assert np.all(np.isin(codes, (PROFILE_OK, PROFILE_FINISHED)))
    eps = 1e-9
    assert np.abs(v).max() <= lim.cable_speed_m_s + eps
    assert np.abs(a).max() <= lim.cable_accel_m_s2 + eps
    jerk = np.abs(np.diff(a, axis=0)) / DT
    assert jerk.max() <= lim.cable_jerk_m_s3 * (1 + 1e-6)
    # the positions are the integral of the speeds (a trajectory, not jumps)
    assert np.abs(np.diff(p, axis=0)).max() <= lim.cable_speed_m_s * DT + eps
    # a fixed target is reached and held (finished)
    gen.reset(np.full(6, 10.0))
    goal = 10.0 + np.array([0.01, -0.02, 0.005, 0.0, 0.015, -0.01])
    code = PROFILE_OK
    for _ in range(5000):
        code = gen.update(goal, np.zeros(6))
        if code == PROFILE_FINISHED:
            break
    assert code == PROFILE_FINISHED
    np.testing.assert_allclose(gen.position, goal, atol=1e-12)
    assert gen.calculation_us >= 0.0


@pytest.mark.parametrize("backend", ["python", "native"])
def test_phase_synchronisation_keeps_the_winches_in_ratio(crane, native_lib, backend) -> None:
    """From rest to rest, the six cables move in proportion: the platform keeps its path."""
    gen = WinchProfiles(crane, DT, backend=backend)
    start = np.full(6, 10.0)
    delta = np.array([0.04, -0.02, 0.01, 0.03, -0.035, 0.005])
    gen.reset(start)
    for _ in range(3000):
        code = gen.update(start + delta, np.zeros(6))
        moved = gen.position - start
        s = moved[0] / delta[0]
        np.testing.assert_allclose(moved, s * delta, atol=1e-12)
        if code == PROFILE_FINISHED:
            break
    assert code == PROFILE_FINISHED


def test_native_shim_is_the_python_binding_bit_for_bit(crane, native_lib) -> None:
    py = WinchProfiles(crane, DT, backend="python")
    nat = WinchProfiles(crane, DT, backend="native")
    for seed in (2, 3):
        pos, vel = _targets(2500, seed)
        a, b = _run(py, pos, vel), _run(nat, pos, vel)
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y)


@pytest.mark.parametrize("backend", ["python", "native"])
def test_a_rejected_input_holds_the_set_points(crane, native_lib, backend) -> None:
    gen = WinchProfiles(crane, DT, backend=backend)
    gen.reset(np.full(6, 10.0))
    for _ in range(20):
        assert gen.update(np.full(6, 10.1), np.zeros(6)) == PROFILE_OK
    held = (gen.position.copy(), gen.velocity.copy(), gen.acceleration.copy())
    bad = np.full(6, 10.1)
    bad[3] = math.nan
    assert gen.update(bad, np.zeros(6)) == PROFILE_ERROR
    assert gen.update(np.full(6, 10.1), np.array([0, 0, math.inf, 0, 0, 0])) == PROFILE_ERROR
    for x, y in zip(held, (gen.position, gen.velocity, gen.acceleration), strict=True):
        assert np.array_equal(x, y)
    # and it goes on from where it held
    assert gen.update(np.full(6, 10.1), np.zeros(6)) == PROFILE_OK
    assert np.all(gen.position > held[0])


def test_reset_starts_at_rest(crane, native_lib) -> None:
    for backend in ("python", "native"):
        gen = WinchProfiles(crane, DT, backend=backend)
        gen.reset(np.full(6, 10.0))
        for _ in range(50):
            gen.update(np.full(6, 10.2), np.full(6, 0.1))
        assert np.abs(gen.velocity).max() > 0
        gen.reset(np.full(6, 9.0))
        assert np.array_equal(gen.position, np.full(6, 9.0))
        assert not gen.velocity.any() and not gen.acceleration.any()
        gen.update(np.full(6, 9.0), np.zeros(6))
        assert np.array_equal(gen.position, np.full(6, 9.0))


def test_bound_storage_and_targets(crane, native_lib) -> None:
    """The controller's way: state and targets are its arrays; advance() reads them."""
    state = np.zeros(STATE_SIZE + 4)[2:2 + STATE_SIZE]
    tp, tv = np.full(6, 10.05), np.zeros(6)
    gen = WinchProfiles(crane, DT, state=state, targets=(tp, tv), backend="native")
    gen.reset(np.full(6, 10.0))
    assert gen.advance() == PROFILE_OK
    assert np.shares_memory(gen.position, state) and state[0] > 10.0
    assert np.array_equal(state[6:12], gen.velocity)
    tp[:] = 10.0  # the next cycle sees the new contents
    ref = WinchProfiles(crane, DT, backend="python")
    ref.reset(np.full(6, 10.0))
    ref.update(np.full(6, 10.05), tv)
    ref.update(np.full(6, 10.0), tv)
    gen.advance()
    assert np.array_equal(gen.position, ref.position)
    with pytest.raises(RobocraneError, match="C-contiguous float64"):
        WinchProfiles(crane, DT, state=np.zeros(STATE_SIZE, dtype=np.float32))
    with pytest.raises(RobocraneError, match="C-contiguous float64"):
        WinchProfiles(crane, DT, targets=(np.zeros(12)[::2], np.zeros(6)))
    with pytest.raises(RobocraneError, match="backend"):
        WinchProfiles(crane, DT, backend="fast")


def test_native_backend_needs_the_built_shim(crane, native_lib, tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("ROBOCRANE_NATIVE_DIR", str(tmp_path / "empty"))
    assert not ruckig_native.library_path().exists()
    with pytest.raises(RobocraneError, match="robocrane native build"):
        WinchProfiles(crane, DT, backend="native")
    assert WinchProfiles(crane, DT).backend == "python"  # auto
    monkeypatch.delenv("ROBOCRANE_NATIVE_DIR")
    assert WinchProfiles(crane, DT).backend == "native"


def test_build_reports_what_failed(native_lib, tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("ROBOCRANE_NATIVE_DIR", str(tmp_path / "lib"))
    with pytest.raises(RobocraneError, match="sources incomplete"):
        ruckig_native.build(sources=tmp_path)
    tree = tmp_path / "src-tree"
    (tree / "src" / "ruckig").mkdir(parents=True)
    (tree / "include" / "ruckig").mkdir(parents=True)
    for name in ruckig_native.RUCKIG_SOURCES:
        (tree / "src" / "ruckig" / f"{name}.cpp").write_text("this is not C++\n")
    with pytest.raises(RobocraneError, match="compiling the native ruckig shim failed"):
        ruckig_native.build(sources=tree)
    monkeypatch.setenv("CXX", str(tmp_path / "no-such-compiler"))
    with pytest.raises(RobocraneError, match=r"could not run the C\+\+ compiler"):
        ruckig_native.build(sources=tree)
    assert not ruckig_native.library_path().exists()  # nothing half-built is left to load


def test_cli_native_path(native_lib, capsys) -> None:
    from robocrane.apps.cli import main

    assert main(["native", "path", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == {"path": str(native_lib), "built": True}
    assert main(["native", "build", "--json"]) == 0  # already built: nothing to do
    assert json.loads(capsys.readouterr().out)["path"] == str(native_lib)


@pytest.mark.slow
def test_controller_runs_the_same_with_either_backend(native_lib) -> None:
    """The closed loop on the simulated crane: the same trace to the bit."""
    pytest.importorskip("mujoco")
    from robocrane.apps.bench.control import SCRIPT
    from robocrane.apps.simulate import settings_from_profile, simulate
    from robocrane.hwprofile import load_hw_profile

    crane = load_crane("nist-large")
    base = settings_from_profile(load_hw_profile(), crane)
    traces = {}
    for run in ("python", "native", "native-split"):
        backend = run.split("-")[0]
        split = run.endswith("split")
        used: list[tuple[str, bool]] = []

        def hook(c, u=used, split=split):  # type: ignore[no-untyped-def]
            u.append((c.profiles.backend, c._finish_stage is not None))
            if split:  # the separate calls (as where the C clock is not perf_counter's)
                c._finish_stage = None

        traces[run] = simulate(
            crane, SCRIPT, duration_s=1.5, payload_mass=200.0,
            settings=dataclasses.replace(base, profile_backend=backend), on_controller=hook)
        # with the shim, check, shape and output run as one compiled call
        assert used == [(backend, backend == "native")]
    a = traces["python"]
    assert np.abs(a.pose[-1, :3, 3] - a.pose[0, :3, 3]).max() > 0.01  # it did move
    for run in ("native", "native-split"):
        b = traces[run]
        for name in ("pose", "pose_estimate", "lengths_cmd", "lengths_meas", "tensions"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), (run, name)
        # the fused call's own clock marks keep the stage timings consistent
        tm = b.status.timings_s[b.t > 0.1]
        assert np.all(tm >= 0.0)
        assert np.all(tm[:, :7].sum(axis=1) <= tm[:, 7] * (1 + 1e-9))
        assert np.median(tm[:, 5]) > 0.0  # shape: ruckig did run inside the marks
