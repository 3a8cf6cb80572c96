"""Plausible ranges: the shared Table helper applies them, the loaders refuse what no crane
has (each case the bad-input audit found), and the READMEs state the same ranges."""

from __future__ import annotations

import copy
import math
import re
from pathlib import Path
from typing import Any

import pytest

from robocrane import plausible
from robocrane.config import Table, read_toml
from robocrane.errors import ConfigError, ModelError
from robocrane.hwprofile import HardwareProfileError, load_hw_profile_data
from robocrane.model import load_model_data
from robocrane.studies.spec import StudyError, load_study_data

from .conftest import MODELS, ROOT

HW = ROOT / "hw"


# -- the helper ----------------------------------------------------------------------------
def test_table_checks_numbers_integers_and_arrays_against_the_ranges() -> None:
    ranges = {"a.mass_kg": plausible.Range(0.0, 10.0, "kg"),
              "a.pose": plausible.POSE,
              "a.count": plausible.Range(1, 5),
              "rows.x_m": plausible.Range(-1.0, 1.0, "m")}
    data = {"a": {"mass_kg": 11.0, "pose": [0, 0, 0, 0, 0, 7.0], "count": 6},
            "rows": [{"x_m": 0.5}, {"x_m": 2.0}]}
    a = Table(data, "f.toml", ranges=ranges).table("a")
    with pytest.raises(ConfigError) as e:
        a.number("mass_kg")
    assert str(e.value) == ("f.toml: a.mass_kg: 11 kg is outside the plausible range "
                            "[0, 10] kg")
    with pytest.raises(ConfigError, match=r"a\.pose: entry \[5\]: 7 rad .*\[-2π, 2π\] rad"):
        a.array("pose", (6,))
    with pytest.raises(ConfigError, match=r"a\.count: 6 is outside .*\[1, 5\]"):
        a.integer("count")
    rows = Table(data, "f.toml", ranges=ranges).tables("rows")
    assert rows[0].number("x_m") == 0.5
    with pytest.raises(ConfigError, match=r"rows\[1\]\.x_m: 2 m"):
        rows[1].number("x_m")  # nested tables inherit the ranges, indices left out
    # without ranges nothing changes
    assert Table({"mass_kg": 1e300}, "f.toml").number("mass_kg") == 1e300


def test_range_text_and_lookup() -> None:
    assert plausible.Range(0.0, 1e5, "kg", lo_open=True).text() == "(0, 100000] kg"
    assert plausible.lookup(plausible.MODEL, "obstacles[3].center_m") is not None
    assert plausible.lookup(plausible.SCENARIO, "expect.golden.tolerance.pose") is not None
    assert plausible.lookup(plausible.MODEL, "nosuch.field") is None


# -- what the audit found accepted -----------------------------------------------------------
def _model() -> dict[str, Any]:
    return copy.deepcopy(read_toml(MODELS / "nist-large.toml"))


def _set(data: dict[str, Any], dotted: str, value: Any) -> None:
    *parents, key = dotted.split(".")
    for p in parents:
        data = data[p]
    data[key] = value


@pytest.mark.parametrize("field, value", [
    ("platform.mass_kg", 1e300), ("payload.max_mass_kg", 1e300), ("cables.t_max_n", 1e300),
    ("limits.cable_speed_m_s", 1e300), ("winches.torque_limit_nm", 1e300),
    ("cables.damping_ratio", 1e300), ("platform.com_m", [0.0, 0.0, 1e300]),
    ("payload.com_m", [1e300, 0.0, 0.0]), ("force_sensor.position_m", [0.0, 0.0, 1e300]),
    ("force_sensor.plate_half_size_m", 1e300), ("platform.inertia_kg_m2", [60.0, 60.0, 0.0]),
    ("cables.ea_n", 1e300), ("encoders.counts_per_m", 1e300),
])
def test_implausible_model_values_are_refused_naming_the_field(field: str, value: Any) -> None:
    data = _model()
    _set(data, field, value)
    with pytest.raises(ModelError) as e:
        load_model_data(data, "m.toml")
    assert e.value.field == field
    assert "plausible range" in e.value.problem or "positive definite" in e.value.problem
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("gravity, needle", [
    ([0.0, 0.0, -9.81], "leans 180°"), ([0.0, 0.0, 0.0], "|g| = 0"),
    ([9.81, 0.0, 1.0], "leans"), ([0.0, 0.0, 1e-3], "|g|"),
    ([0.0, 0.0, 100.0], "plausible range [-30, 30]"),
])
def test_gravity_must_point_into_the_workspace(gravity: list[float], needle: str) -> None:
    data = _model()
    data["gravity_m_s2"] = gravity
    with pytest.raises(ModelError) as e:
        load_model_data(data, "m.toml")
    assert e.value.field == "gravity_m_s2" and needle in e.value.problem


def test_a_model_may_say_gravity_points_elsewhere_but_never_up() -> None:
    data = _model()
    data["gravity_m_s2"] = [3.0, 0.0, 9.3]  # a crane on a slope: 18° from +Z
    with pytest.raises(ModelError, match="gravity_any_direction"):
        load_model_data(copy.deepcopy(data), "m.toml")
    data["gravity_any_direction"] = True
    crane = load_model_data(copy.deepcopy(data), "m.toml")
    assert crane.gravity[0] == 3.0
    data["gravity_m_s2"] = [0.0, 0.0, -9.81]  # away from the platform: the cables cannot hold
    with pytest.raises(ModelError, match="pull the platform away"):
        load_model_data(data, "m.toml")


def test_home_pose_must_hang_below_the_exit_points() -> None:
    data = _model()
    g = data["geometry"]
    del g["home_drop_m"]
    g["home_pose_xyzrpy"] = [0.0, 0.0, -3.0, 0.0, 0.0, 0.0]
    with pytest.raises(ModelError) as e:
        load_model_data(data, "m.toml")
    assert e.value.field == "geometry.home_pose_xyzrpy" and "+Z" in e.value.problem


def test_a_platform_the_cables_cannot_hold_at_home_is_refused() -> None:
    data = _model()
    data["platform"]["com_m"] = [-1.0, 0.0, 0.05]  # 1 m off-centre on a 1.5 m platform
    with pytest.raises(ModelError) as e:
        load_model_data(data, "m.toml")
    assert e.value.field == "platform" and "push" in e.value.problem


def test_the_platform_inertia_is_required() -> None:
    data = _model()
    del data["platform"]["inertia_kg_m2"]
    with pytest.raises(ModelError) as e:
        load_model_data(data, "m.toml")
    assert e.value.field == "platform.inertia_kg_m2" and "missing" in e.value.problem


def _profile(name: str = "sim") -> dict[str, Any]:
    return copy.deepcopy(read_toml(HW / f"{name}.toml"))


@pytest.mark.parametrize("field, value", [
    ("timeouts.operator_timeout_s", 1e300), ("timeouts.heartbeat_s", 1e300),
    ("timeouts.operator_timeout_s", 3.0), ("analog.load_cell_offset_v", 1e300),
    ("analog.range_v", 1e300), ("sim.analog_noise_v", 1e300), ("sim.encoder_noise_counts", 1e300),
    ("analog.load_cell_scale_v_per_n", 1e300), ("sim.platform_damping", [1e300, 0.0]),
    ("drives.following_error_limit_m", 1e300),
])
def test_implausible_profile_values_are_refused(field: str, value: Any) -> None:
    data = _profile()
    _set(data, field, value)
    with pytest.raises(HardwareProfileError) as e:
        load_hw_profile_data(data, "p.toml")
    assert e.value.field == field and "plausible range" in e.value.problem


def test_no_number_switches_the_stale_input_watchdog_off() -> None:
    data = _profile()
    data["timeouts"]["operator_timeout_s"] = plausible.MAX_TIMEOUT_S
    assert load_hw_profile_data(copy.deepcopy(data), "p.toml").timeouts.operator_timeout_s == 2.0
    data["timeouts"]["operator_timeout_s"] = math.nextafter(plausible.MAX_TIMEOUT_S, 3.0)
    with pytest.raises(HardwareProfileError, match="operator_timeout_s"):
        load_hw_profile_data(data, "p.toml")


def test_a_load_cell_offset_outside_the_input_range_is_refused() -> None:
    data = _profile()
    data["analog"]["load_cell_offset_v"] = 12.0  # range_v = 10
    with pytest.raises(HardwareProfileError, match="load_cell_offset_v: 12 V lies outside"):
        load_hw_profile_data(data, "p.toml")


def test_a_study_payload_com_at_1e300_is_refused() -> None:
    data = copy.deepcopy(read_toml(ROOT / "examples" / "studies" / "orientation_nist_large.toml"))
    data["payload"]["com_m"] = [0.0, 0.0, 1e300]
    with pytest.raises(StudyError) as e:
        load_study_data(data, str(ROOT / "examples" / "studies" / "x.toml"))
    assert e.value.field == "payload.com_m" and "plausible range" in e.value.problem


# -- every number read has a range, and the READMEs state them -------------------------------
def test_every_number_the_loaders_read_from_the_shipped_files_has_a_range(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import robocrane.config as config

    original = config.Table.range_of
    seen: list[tuple[str, Any]] = []

    def spy(self: Table, key: str) -> Any:
        seen.append((self.field(key), self.ranges))
        return original(self, key)

    monkeypatch.setattr(config.Table, "range_of", spy)
    for m in MODELS.glob("*.toml"):
        load_model_data(read_toml(m), str(m))
    for h in HW.glob("*.toml"):
        load_hw_profile_data(read_toml(h), str(h))
    from robocrane.apps.scenario import load_scenario
    from robocrane.control.solvers import load_solver_profile
    from robocrane.studies.spec import load_study

    for s in (ROOT / "solvers").glob("*.toml"):
        load_solver_profile(s)
    for sc in (ROOT / "examples" / "scenarios").glob("*.scenario.toml"):
        load_scenario(sc)
    for st in (ROOT / "examples" / "studies").glob("*.toml"):
        load_study(st)
    missing = sorted({f for f, ranges in seen if plausible.lookup(ranges, f) is None})
    assert not missing, f"numbers read without a plausible range: {missing}"


def _readme_rows(path: Path) -> dict[str, str]:
    """``section.field`` → the row's text, from a README's tables under ``[section]``
    headings (``Top level`` for the root)."""
    rows: dict[str, str] = {}
    section = ""
    for line in path.read_text(encoding="utf-8").splitlines():
        m = re.match(r"^#+ `?\[\[?(\w+)\]?\]`?", line)
        if m:
            section = m.group(1)
        elif line.startswith("## Top level"):
            section = ""
        elif line.startswith("#"):
            section = "?"
        m = re.match(r"^\| `(\w+)`", line)
        if m and section != "?":
            rows[f"{section}.{m.group(1)}" if section else m.group(1)] = line
    return rows


def _range_text(spec: plausible.Spec) -> str:
    if isinstance(spec, plausible.Range):
        return spec.text()
    return ", ".join(dict.fromkeys(r.text() for r in spec))


@pytest.mark.parametrize("readme, table", [("models/README.md", plausible.MODEL),
                                           ("hw/README.md", plausible.HW)])
def test_the_readmes_state_each_range_beside_its_field(readme: str, table: plausible.Ranges
                                                        ) -> None:
    rows = _readme_rows(ROOT / readme)
    for field, spec in table.items():
        assert field in rows, f"{readme}: no row for {field}"
        assert _range_text(spec) in rows[field], (
            f"{readme}: {field}'s row does not state {_range_text(spec)}: {rows[field]}")
