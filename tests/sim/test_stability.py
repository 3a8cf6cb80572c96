"""The plant refuses parameters its explicit physics step cannot integrate: the check is
the linearised step's spectral radius, and it matches what the plant does."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import robocrane
from robocrane.crane import Crane

pytest.importorskip("mujoco")
import robocrane.sim.plant as plant
from robocrane.sim import SimulatedCrane
from robocrane.sim.options import SimOptions

from ..conftest import MODELS


@pytest.mark.parametrize("omega_dt", [0.05, 0.3, 1.0, 1.9])
def test_the_step_radius_is_the_one_mode_stability_condition(omega_dt: float) -> None:
    """For one mode (ω, ζ) semi-implicit Euler with explicit damping is stable exactly
    when (ωΔt)² + 4ζωΔt < 4."""
    dt, omega = 1e-3, omega_dt / 1e-3
    for zeta in np.linspace(0.0, 20.0, 81):
        r = plant.step_radius(np.eye(1), np.array([[omega**2]]),
                              np.array([[2.0 * zeta * omega]]), dt)
        closed = omega_dt**2 + 4.0 * zeta * omega_dt < 4.0
        if abs(omega_dt**2 + 4.0 * zeta * omega_dt - 4.0) > 1e-6:
            assert (r <= plant.STABLE_RADIUS) == closed, (zeta, r)


def _with_damping(crane: Crane, zeta: float) -> Crane:
    return dataclasses.replace(crane, cables=dataclasses.replace(crane.cables,
                                                                 damping_ratio=zeta))


def _largest_stable(crane: Crane) -> float:
    with pytest.raises(plant.SimParameterError) as e:
        SimulatedCrane(_with_damping(crane, 10.0))
    assert e.value.field == "cables.damping_ratio"
    return float(e.value.problem.rsplit(" ", 1)[1])


def _motion_after(crane: Crane, zeta: float) -> float:
    pose = robocrane.pose_from_xyzrpy(0.01, 0.0, 3.0, 0.0, 0.0, 0.01)
    sim = SimulatedCrane(_with_damping(crane, zeta), pose=pose)
    sim.step(3000)
    return float(np.abs(sim.twist()).max())


def test_the_refused_damping_is_where_the_plant_goes_unstable(
        large: Crane, monkeypatch: pytest.MonkeyPatch) -> None:
    zeta = _largest_stable(large)
    assert 5.0 < zeta < 10.0  # nist-large at 1 ms: about 8
    SimulatedCrane(_with_damping(large, 0.98 * zeta))  # accepted just below
    assert _motion_after(large, 0.98 * zeta) < 1e-6  # and it settles
    monkeypatch.setattr(plant, "STABLE_RADIUS", math.inf)  # the check off: just above it
    assert _motion_after(large, 1.05 * zeta) > 1e-4  # chatters on its cables


def test_absurd_damping_is_refused_naming_the_field(large: Crane) -> None:
    with pytest.raises(plant.SimParameterError) as e:
        SimulatedCrane(_with_damping(large, 1e300))
    assert str(e.value).startswith(f"{large.source}: cables.damping_ratio: 1e+300 makes")


def test_platform_drag_beyond_the_explicit_step_is_refused(large: Crane) -> None:
    SimulatedCrane(large, options=SimOptions(platform_damping=(1e4, 1e3)))
    with pytest.raises(plant.SimParameterError) as e:
        SimulatedCrane(large, options=SimOptions(platform_damping=(1e6, 1e6)))
    assert e.value.field == "sim.platform_damping" and e.value.file == plant.PROFILE


def test_the_sim_verb_names_the_profile_for_its_own_fields(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from robocrane.apps.cli import main

    prof = tmp_path / "draggy.toml"
    prof.write_text((MODELS.parent / "hw" / "sim.toml").read_text().replace(
        "platform_damping = [0.0, 0.0]", "platform_damping = [1e6, 1e6]"))
    assert main(["sim", "--profile", str(prof), "--duration", "0.01"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"robocrane sim: {prof}: sim.platform_damping:")
