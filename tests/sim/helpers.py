"""Shared helpers of the simulated-crane tests (independent references)."""

from __future__ import annotations

import numpy as np

from robocrane.crane import Crane
from robocrane.devices.interfaces import wrapped_difference
from robocrane.poses import integrate_twist
from robocrane.sim import SimOptions, SimulatedCrane
from robocrane.statics import Load, gravity_wrench


def damped_options(crane: Crane, rate_per_s: float = 2.0, **kwargs: object) -> SimOptions:
    """Options with air drag ``rate·M`` and ``rate·I`` so swinging settles in seconds."""
    m = crane.platform.mass_kg
    i = float(np.mean(np.diag(crane.platform.inertia_kg_m2)))
    return SimOptions(platform_damping=(rate_per_s * m, rate_per_s * i), **kwargs)


def counts_per_m(sim: SimulatedCrane) -> np.ndarray:
    enc = sim.crane.encoders
    assert enc is not None
    return np.asarray(enc.counts_per_m)


def read(sim: SimulatedCrane) -> np.ndarray:
    """The counters as signed counts (raw readings are modulo 2**bits: a count
    just below zero reads 2**bits − 1)."""
    out = np.zeros(6, dtype=np.int64)
    raw = sim.drives.read_counts(out)
    return wrapped_difference(raw, np.zeros(6, dtype=np.int64), sim.drives.counter_bits)


def command_lengths(sim: SimulatedCrane, delta_m: np.ndarray, v_m_s: float, a_m_s2: float) -> None:
    """Trapezoidal moves changing each cable by ``delta_m`` (counts from the model scaling)."""
    cpm = counts_per_m(sim)
    target = read(sim) + np.rint(np.asarray(delta_m) * cpm).astype(np.int64)
    sim.drives.command_position(target, np.full(6, v_m_s) * np.abs(cpm),
                                np.full(6, a_m_s2) * np.abs(cpm))


def elastic_equilibrium(crane: Crane, lam: np.ndarray, guess: np.ndarray,
                        slack: tuple[int, ...] = (), payload_mass: float = 0.0,
                        payload_com: np.ndarray | None = None,
                        wrench: np.ndarray | None = None) -> np.ndarray:
    """Pose where elastic cables of unstretched lengths ``lam`` hold the platform.

    Solves ``Σ t_i(T)·W_i(T) + w_ext(T) = 0`` with ``t_i = EA·max(0, L_i − λ_i)/λ_i``
    (cables in ``slack`` carry nothing) by Newton's method on SE3 with a
    finite-difference Jacobian — an independent reference built on the
    kinematics and statics modules only.
    """
    ea = crane.cables.ea_n
    mask = np.ones(6)
    mask[list(slack)] = 0.0
    com = np.zeros(3) if payload_com is None else payload_com

    def residual(pose: np.ndarray) -> np.ndarray:
        lengths = crane.cable_lengths(pose)
        t = mask * np.maximum(0.0, ea * (lengths - lam) / lam)
        w = gravity_wrench(crane, pose, Load.of(crane, payload_mass, com))
        if wrench is not None:
            w = w + wrench
        return crane.structure_matrix(pose) @ t + w

    pose = np.array(guess, dtype=np.float64)
    for _ in range(50):
        r = residual(pose)
        if np.abs(r).max() < 1e-8:
            return pose
        jac = np.empty((6, 6))
        for j in range(6):
            d = np.zeros(6)
            d[j] = 1e-7
            jac[:, j] = (residual(integrate_twist(pose, d)) - r) / 1e-7
        pose = integrate_twist(pose, -np.linalg.solve(jac, r))
    raise AssertionError(f"elastic equilibrium did not converge (residual {np.abs(r).max()})")
