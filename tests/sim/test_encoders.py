"""Encoders on the cable rollers: scaling, quantisation, counter wrap, noise."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import robocrane
from robocrane.crane import Crane, EncoderSpec
from robocrane.devices.interfaces import CounterUnwrapper, wrap_counts, wrapped_difference

from .helpers import command_lengths, counts_per_m, read

pytest.importorskip("mujoco")
from robocrane.sim import SensorNoise, SimOptions, SimulatedCrane


def test_counts_start_as_length_since_home(large: Crane) -> None:
    """At a pose away from home the counters read ``round(cpm·(L − L_home))``."""
    pose = robocrane.pose_from_xyzrpy(0.3, -0.2, 3.4, 0.05, -0.1, 0.2)
    sim = SimulatedCrane(large, pose=pose)
    cpm = counts_per_m(sim)
    expected = np.floor(cpm * (large.cable_lengths(pose) - large.cable_lengths(large.home)) + 0.5)
    np.testing.assert_array_equal(read(sim), expected)


def test_counts_follow_cable_length_at_the_model_scaling(crane: Crane) -> None:
    """Each cable paid out or hauled in by up to 10 cm (one move of all six):

    * the count change equals ``counts_per_m`` times the geometric length
      change ``ΔL`` to within the change of the cable's stretch ``Δ(L − λ)``
      (the roller counts cable passing it, not the distance to the platform)
      plus 2 counts (quantisation, servo hold);
    * it equals ``counts_per_m·Δλ`` (cable paid off the drum) to within the
      strain ``t/EA`` of that cable plus 2 counts.
    """
    sim = SimulatedCrane(crane)
    cpm = counts_per_m(sim)
    c0, l0, lam0 = read(sim), sim.cable_lengths(), sim.unstretched_lengths()
    delta = np.array([0.1, -0.05, 0.02, 0.08, -0.03, 0.0])
    command_lengths(sim, delta, v_m_s=0.1, a_m_s2=0.3)
    sim.advance_to(3.0)
    dc = (read(sim) - c0).astype(float)
    dl, dlam = sim.cable_lengths() - l0, sim.unstretched_lengths() - lam0
    dstretch = np.abs(dl - dlam)
    assert np.all(np.abs(dc - cpm * dl) <= np.abs(cpm) * dstretch + 2)
    strain = np.maximum(sim.tensions(), sim.statics_tensions(crane.home)) / crane.cables.ea_n
    assert np.all(np.abs(dc - cpm * dlam) <= np.abs(cpm * dlam) * strain + 2)
    np.testing.assert_allclose(dc, np.rint(delta * cpm), atol=2)  # the servo got there


def test_counter_wrap_is_handled(large: Crane) -> None:
    """A 16-bit counter starting 500 counts below the wrap: a +2000-count move
    crosses it (the raw reading goes 65036 → 1500) and a −2000-count move on
    another drive crosses zero the other way; targets are raw counter values,
    and the unwrapper's continuous counts match the length change (2 counts)."""
    assert large.encoders is not None
    crane = dataclasses.replace(large, encoders=EncoderSpec(large.encoders.counts_per_m, 16))
    start = np.array([65036, 65036, 1000, 1000, 30000, 30000], dtype=np.int64)
    sim = SimulatedCrane(crane, options=SimOptions(initial_counts=tuple(start.tolist())))
    raw = np.zeros(6, dtype=np.int64)
    np.testing.assert_array_equal(sim.drives.read_counts(raw), start)
    unwrap = CounterUnwrapper(16, initial=start)
    move = np.array([2000, 0, -2000, 0, 0, 0])
    target = wrap_counts(start + move, 16)
    assert target[0] == 1500 and target[2] == 64536
    cpm = counts_per_m(sim)
    sim.drives.command_position(target, np.full(6, 0.05) * cpm, np.full(6, 0.2) * cpm)
    cont = np.zeros(6, dtype=np.int64)
    lam0 = sim.unstretched_lengths()
    for _ in range(300):  # 3 s in 10 ms reads: far less than half a range between reads
        sim.advance_to(sim.time_s + 0.01)
        unwrap.update(sim.drives.read_counts(raw), cont)
    assert np.all((raw >= 0) & (raw < 1 << 16))
    assert abs(int(raw[0]) - 1500) <= 2 and abs(int(raw[2]) - 64536) <= 2
    np.testing.assert_allclose(cont - start, move, atol=2)
    np.testing.assert_allclose((sim.unstretched_lengths() - lam0) * cpm, move, atol=3)


def test_wrap_helpers() -> None:
    assert wrap_counts([-1, 256, 257], 8).tolist() == [255, 0, 1]
    assert wrapped_difference([1, 255], [255, 1], 8).tolist() == [2, -2]
    big = np.array([np.iinfo(np.int64).min], dtype=np.int64)
    assert wrapped_difference(big, np.array([np.iinfo(np.int64).max]), 64).tolist() == [1]
    u = CounterUnwrapper(4, initial=np.zeros(6, dtype=np.int64))
    out = np.zeros(6, dtype=np.int64)
    for raw in (5, 10, 15, 4, 9):  # +5 each time through two wraps of 16
        u.update(np.full(6, raw), out)
    assert out[0] == 25


def test_noise_is_seeded_and_off_by_default(large: Crane) -> None:
    """Off: reads are exact. On: two plants with one seed read the same noisy
    values; another seed differs; the boards' own loop sees no noise (the
    platform does not move differently)."""
    quiet = SimulatedCrane(large)
    assert np.all(read(quiet) == 0)
    noise = SensorNoise(encoder_counts=2.0, analog_v=0.01)
    a, b, c = (SimulatedCrane(large, seed=s, noise=noise) for s in (5, 5, 6))
    ra = np.array([read(a) for _ in range(200)])
    rb = np.array([read(b) for _ in range(200)])
    rc = np.array([read(c) for _ in range(200)])
    np.testing.assert_array_equal(ra, rb)
    assert not np.array_equal(ra, rc)
    assert 1.5 < ra.std() < 2.5
    va, vb = a.analog.read(np.zeros(16)), b.analog.read(np.zeros(16))
    np.testing.assert_array_equal(va, vb)
    a.advance_to(1.0)
    quiet.advance_to(1.0)
    np.testing.assert_array_equal(a.pose(), quiet.pose())
