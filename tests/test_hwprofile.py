"""Hardware profiles: the shipped default, the documented example, and malformed
files rejected with errors that name the file and the field."""

from __future__ import annotations

import copy
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robocrane.errors import ConfigError
from robocrane.hwprofile import (
    DEFAULT_BUTTONS,
    HardwareProfileError,
    friction_or_model,
    load_hw_profile,
    load_hw_profile_data,
)

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "hw" / "sim.toml"


def _sim_data() -> dict[str, Any]:
    return tomllib.loads(SIM.read_text())


def test_default_profile_is_all_simulated() -> None:
    p = load_hw_profile()
    assert p.source == str(SIM) and p.name == "sim"
    assert (p.drives.backend, p.torque.backend, p.analog.backend, p.clock) == ("sim",) * 4
    assert p.operator.backend == "scripted" and p.uses_sim
    assert p.period_s == 0.001 and p.physics_steps_per_period() == 1
    assert p.sim.physics_dt_s == pytest.approx(0.001, rel=1e-12)
    assert p.sim.board_dt_s == pytest.approx(1 / 3000, rel=1e-12)
    assert not p.sim.noise and p.sim.seed == 0
    assert p.analog.force_sensor_channel == 0
    assert p.analog.load_cell_channels == (1, 2, 3, 4, 5, 6)
    assert dict(p.buttons) == dict(DEFAULT_BUTTONS)
    assert p.button_action(6) == "force" and p.button_action(4) is None
    assert p.timeouts.operator_timeout_s == 0.25 and p.calibration is None
    assert load_hw_profile("sim").drives == p.drives  # by shipped name


def test_readme_examples_load() -> None:
    """Every complete TOML profile in hw/README.md is valid (docs cannot drift)."""
    text = (ROOT / "hw" / "README.md").read_text()
    blocks = [b for b in re.findall(r"```toml\n(.*?)```", text, re.S) if "[clock]" in b]
    assert blocks
    for b in blocks:
        p = load_hw_profile_data(tomllib.loads(b), "hw/README.md")
        assert p.drives.backend == "canopen" and p.calibration is not None
        assert p.drives.canopen is not None and p.drives.canopen.node_ids[0] == 11
        np.testing.assert_allclose(p.calibration.viscous_nm_s, 0.004)
        c, _ = friction_or_model(p, np.zeros(6), np.zeros(6))
        assert c[0] == 0.31


def _with(change: dict[str, Any], remove: tuple[str, ...] = ()) -> dict[str, Any]:
    data = copy.deepcopy(_sim_data())
    for key in remove:
        section, _, field = key.partition(".")
        if field:
            del data[section][field]
        else:
            del data[section]
    for key, value in change.items():
        section, _, field = key.partition(".")
        if field:
            data.setdefault(section, {})[field] = value
        else:
            data[section] = value
    return data


BAD: list[tuple[dict[str, Any], tuple[str, ...], str, str]] = [
    ({"drives.backend": "ethercat"}, (), "drives.backend", "must be one of"),
    ({"drives.speed": 3}, (), "drives.speed", "unknown field"),
    ({"extra": {"a": 1}}, (), "extra", "unknown field"),
    ({}, ("clock",), "clock", "missing"),
    ({}, ("drives.backend",), "drives.backend", "missing"),
    ({"analog.force_sensor_channel": 16}, (), "analog.force_sensor_channel", "at most 15"),
    ({"analog.force_sensor_channel": 3}, (), "analog.load_cell_channels", "already used"),
    ({"analog.load_cell_channels": [1, 2, 3]}, (), "analog.load_cell_channels", "6 channel"),
    ({"analog.joystick_channels": [8, 9, 10, 11, 12, 1.5]}, (), "analog.joystick_channels",
     "integers"),
    ({"analog.range_v": -1.0}, (), "analog.range_v", "positive"),
    # clock "sim" needs simulated drives
    ({"drives.backend": "canopen", "drives.node_ids": [1, 2, 3, 4, 5, 6],
      "torque.backend": "canopen", "torque.rated_torque_nm": 5.0,
      "analog": {"backend": "none"}}, (), "clock.backend", "simulated clock"),
    ({"drives.backend": "canopen"}, (), "drives.node_ids", "missing"),
    ({"drives.backend": "canopen", "drives.node_ids": [1, 1, 2, 3, 4, 5]}, (),
     "drives.node_ids", "distinct"),
    ({"drives.backend": "canopen", "drives.node_ids": [1, 2, 3, 4, 5, 200]}, (),
     "drives.node_ids", "1..127"),
    ({"torque.backend": "canopen"}, (), "torque.rated_torque_nm", "missing"),
    ({"operator.backend": "spaceball"}, (), "operator.port", "missing"),
    ({"operator.backend": "spaceball", "operator.port": ""}, (), "operator.port", "serial"),
    ({"operator.backend": "stewart-joystick", "analog.joystick_channels": []}, (),
     "analog.joystick_channels", "six A/D channels"),
    ({"operator.timeout_s": 0.2}, (), "operator.timeout_s", "unknown field"),
    ({"timeouts.operator_timeout_s": 0.0}, (), "timeouts.operator_timeout_s", "positive"),
    ({"timeouts.heartbeat_s": 0.0005}, (), "timeouts.heartbeat_s", "control period"),
    ({"control.period_s": "1ms"}, (), "control.period_s", "must be a number"),
    ({"sim.physics_dt_s": 0.0004}, (), "sim.physics_dt_s", "whole number"),
    ({"sim.physics_dt_s": 0.01}, (), "sim.physics_dt_s", "at most"),
    ({"sim.board_dt_s": 0.0004}, (), "sim.board_dt_s", "whole number"),
    ({"sim.board_dt_s": 0.002}, (), "sim.board_dt_s", "physics step"),
    ({"sim.board_dt_s": 0.0}, (), "sim.board_dt_s", "at least"),
    ({"sim.noise": "yes"}, (), "sim.noise", "true or false"),
    ({"sim.seed": -3}, (), "sim.seed", "at least 0"),
    ({"sim.platform_damping": [1.0]}, (), "sim.platform_damping", "two numbers"),
    ({"buttons": {"one": "force"}}, (), "buttons.one", "button numbers"),
    ({"buttons": {"40": "force"}}, (), "buttons.40", "1..32"),
    ({"buttons": {"1": "fly"}}, (), "buttons.1", "unknown command 'fly'"),
    ({"buttons": {"1": "frame:sideways"}}, (), "buttons.1", "unknown command"),
    ({"buttons": {"1": "force", "2": "force"}}, (), "buttons.2", "already on button 1"),
    ({"calibration": {"coulomb_nm": [0.1, 0.2], "viscous_nm_s": 0.0}}, (),
     "calibration.coulomb_nm", "shape 6"),
    ({"calibration": {"coulomb_nm": -0.1, "viscous_nm_s": 0.0}}, (),
     "calibration.coulomb_nm", "negative"),
    ({"calibration": {"coulomb_nm": 0.1}}, (), "calibration.viscous_nm_s", "missing"),
]
BAD += [
    ({"torque.backend": "canopen", "torque.rated_torque_nm": 5.0}, (), "torque.backend",
     "canopen drives"),
    ({"clock.backend": "monotonic", "drives.backend": "canopen",
      "drives.node_ids": [1, 2, 3, 4, 5, 6], "analog": {"backend": "none"}}, (),
     "torque.backend", "simulated torque"),
    ({"analog.backend": "none"}, (), "analog.backend", "no channels"),
]


@pytest.mark.parametrize(("change", "remove", "field", "problem"), BAD,
                         ids=[f"{b[2]}-{j}" for j, b in enumerate(BAD)])
def test_malformed_profiles_name_the_field(change: dict[str, Any], remove: tuple[str, ...],
                                           field: str, problem: str) -> None:
    with pytest.raises(HardwareProfileError) as exc:
        load_hw_profile_data(_with(change, remove), "hw/bad.toml")
    err = exc.value
    assert isinstance(err, ConfigError)
    assert err.file == "hw/bad.toml" and err.field == field, str(err)
    assert problem in err.problem, str(err)
    assert str(err).startswith(f"hw/bad.toml: {field}: ")


def test_file_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(HardwareProfileError, match="file not found"):
        load_hw_profile(tmp_path / "missing.toml")
    bad = tmp_path / "broken.toml"
    bad.write_text("[drives\nbackend = 'sim'\n")
    with pytest.raises(HardwareProfileError, match=r"broken\.toml: invalid TOML"):
        load_hw_profile(bad)


def test_minimal_profile_and_button_remap() -> None:
    data = {
        "clock": {"backend": "sim"},
        "drives": {"backend": "sim"},
        "torque": {"backend": "sim"},
        "analog": {"backend": "sim"},
        "operator": {"backend": "scripted"},
        "buttons": {"1": "force", "12": "rate-zero", "9": "stop", "8": "frame:platform"},
        "control": {"period_s": 0.002},
    }
    p = load_hw_profile_data(data, "min.toml")
    assert p.name == "min" and dict(p.buttons) == {1: "force", 8: "frame:platform", 9: "stop",
                                                   12: "rate-zero"}
    assert p.physics_steps_per_period() == 2 and p.analog.force_sensor_channel is None
    assert p.sim.board_dt_s == pytest.approx(1 / 3000)
    assert p.timeouts.heartbeat_s == 0.1 and p.drives.following_error_limit_m == 0.02


def test_sim_steps_default_to_the_nearest_whole_fractions() -> None:
    """Without ``[sim]`` steps: the physics step is 1 ms or the control period if
    shorter, the board step the whole fraction of it nearest 1/3 ms; given steps
    are snapped to whole fractions."""
    def sim_of(period: float, **sim: float) -> tuple[float, float]:
        data = {"clock": {"backend": "sim"}, "drives": {"backend": "sim"},
                "torque": {"backend": "sim"}, "analog": {"backend": "sim"},
                "operator": {"backend": "scripted"}, "control": {"period_s": period},
                "sim": sim}
        p = load_hw_profile_data(data, "steps.toml")
        return p.sim.physics_dt_s, p.sim.board_dt_s

    assert sim_of(0.0005) == pytest.approx((0.0005, 0.00025))
    assert sim_of(0.045) == pytest.approx((0.001, 1 / 3000))
    assert sim_of(0.001, physics_dt_s=0.0005) == pytest.approx((0.0005, 0.00025))
    assert sim_of(0.001, board_dt_s=0.000333) == pytest.approx((0.001, 1 / 3000))
    assert sim_of(0.001, physics_dt_s=1 / 3000) == pytest.approx((1 / 3000, 1 / 3000))
