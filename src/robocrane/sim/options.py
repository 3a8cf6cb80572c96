"""Settings of the simulated crane (the ``[sim]`` part of a hardware profile)."""

from __future__ import annotations

from dataclasses import dataclass, field

from robocrane.hwprofile import (
    DEFAULT_ANALOG,
    DEFAULT_BOARD_DT_S,
    DEFAULT_PHYSICS_DT_S,
    AnalogConfig,
    HardwareProfile,
)


@dataclass(frozen=True)
class SensorNoise:
    """Seeded sensor noise (off by default).

    Attributes:
        encoder_counts: standard deviation of the encoder *read* noise [counts]
            (rounded to whole counts; the boards' own loop sees the true counter).
        analog_v: standard deviation of the A/D noise on every channel [V].
    """

    encoder_counts: float = 0.0
    analog_v: float = 0.0

    @property
    def enabled(self) -> bool:
        """Whether any noise is on."""
        return self.encoder_counts > 0.0 or self.analog_v > 0.0


@dataclass(frozen=True)
class SimOptions:
    """How the plant is simulated.

    Attributes:
        physics_dt_s: rigid-body and contact step (MuJoCo) [s] (default 1 ms).
        board_dt_s: servo-board, winch and encoder step [s] (default 1/3000 s,
            about the seed's 340 µs board cycle); the physics step must be a
            whole number of board steps.
        seed: seed of the noise generator (``numpy.random.default_rng``).
        noise: sensor noise (off by default).
        servo_bandwidth_hz: position-loop bandwidth of the emulated boards.
        following_error_limit_m: position error that faults a drive [m].
        platform_damping: viscous drag on the platform ``(N·s/m, N·m·s/rad)``.
        plate_mass_kg: sensor-plate mass (None: ``min(1 kg, 0.5 %`` of the platform)).
        analog: the A/D channel map.
        initial_counts: counter values at the start (None: counts since home,
            ``counts_per_m·(L − L_home)``); an offset near ``2**bits`` exercises wrap.
        drives_enabled: start with the drives enabled, holding position
            (otherwise disabled with brakes applied).
        native: step in compiled code through MuJoCo's C API by address; False: the
            public-API fallback, the same trajectory (None: native where available,
            unless ``ROBOCRANE_SIM_NATIVE=0``; see :mod:`robocrane._cabi`).
        visual: add non-colliding geoms that draw the platform.
        tendons: add MuJoCo spatial tendons along the cables (for rendering and
            checks; the cable forces never use them, and they cost about a
            quarter of each physics step).
    """

    physics_dt_s: float = DEFAULT_PHYSICS_DT_S
    board_dt_s: float = DEFAULT_BOARD_DT_S
    seed: int = 0
    noise: SensorNoise = field(default_factory=SensorNoise)
    servo_bandwidth_hz: float = 8.0
    following_error_limit_m: float = 0.02
    platform_damping: tuple[float, float] = (0.0, 0.0)
    plate_mass_kg: float | None = None
    analog: AnalogConfig = DEFAULT_ANALOG
    initial_counts: tuple[int, ...] | None = None
    drives_enabled: bool = True
    native: bool | None = None
    visual: bool = False
    tendons: bool = False

    @classmethod
    def from_profile(cls, profile: HardwareProfile) -> SimOptions:
        """The options a hardware profile asks for (``[sim]``, ``[drives]``, ``[analog]``)."""
        s = profile.sim
        noise = SensorNoise(s.encoder_noise_counts, s.analog_noise_v) if s.noise else SensorNoise()
        return cls(
            physics_dt_s=s.physics_dt_s,
            board_dt_s=s.board_dt_s,
            seed=s.seed,
            noise=noise,
            servo_bandwidth_hz=s.servo_bandwidth_hz,
            following_error_limit_m=profile.drives.following_error_limit_m,
            platform_damping=s.platform_damping,
            analog=profile.analog,
        )
