"""Model files: the shipped models load; malformed ones give errors naming the field."""

from __future__ import annotations

import copy
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import robocrane
from robocrane.config import read_toml
from robocrane.crane import Crane, StewartJoystick
from robocrane.errors import ModelError
from robocrane.model import load_model, load_model_data, seed_geometry

from .conftest import MODELS


@pytest.mark.parametrize("name", ["nist-large", "nist-mobile", "stewart-joystick"])
def test_shipped_models_load_read_only(name: str) -> None:
    m = load_model(MODELS / f"{name}.toml")
    assert m.name == name
    for arr in (m.base_points, m.platform_points, m.home):
        assert not arr.flags.writeable
        with pytest.raises(ValueError):
            arr[0, 0] = 1.0
    if isinstance(m, Crane):
        assert not m.gravity.flags.writeable
        assert not m.winches.drum_radius_m.flags.writeable  # type: ignore[union-attr]
        assert m.feasibility(m.home).feasible


def test_nist_large_numbers_from_the_sources(large: Crane) -> None:
    # upper triangle side 6 m, platform side 1.5 m (seed geometry, eq. 1-2)
    a = large.base_points
    assert np.linalg.norm(a[0] - a[1]) < 6.0  # distinct exit points near the vertices
    upper, _ = seed_geometry(3.0, 0.75)
    assert np.linalg.norm(upper[0] - upper[2]) == pytest.approx(6.0)
    assert len({tuple(np.round(p, 9)) for p in a}) == 6
    p = large.platform_points
    assert np.linalg.norm(p[0] - p[2]) == pytest.approx(1.5)
    assert large.payload.max_mass_kg == 855.0
    np.testing.assert_allclose(large.encoders.counts_per_m, 1100 / 0.0254)  # type: ignore[union-attr]
    assert set(large.tools) >= {"pipe-flange"}
    assert {o.shape for o in large.obstacles} == {"box", "cylinder"}


def test_every_number_is_sourced_or_marked_estimate() -> None:
    """Each numeric assignment in a shipped model carries a comment: a source tag or ESTIMATE."""
    for path in MODELS.glob("*.toml"):
        for lineno, line in enumerate(path.read_text().splitlines(), 1):
            s = line.strip()
            if s.startswith("#") or "=" not in s or not re.search(r"=\s*[-\[\d]", s):
                continue
            if re.search(r"=\s*\[?\s*0(\.0)?\s*[,\]]?\s*(#|$)", s) and "offset" in s:
                continue  # a zero offset is a definition, not a measurement
            assert "#" in s, f"{path.name}:{lineno}: number without a source or ESTIMATE: {s}"
            comment = s.split("#", 1)[1]
            assert "ESTIMATE" in comment or re.search(r"\[[A-Za-z]+\]", comment), (
                f"{path.name}:{lineno}: comment names neither a source nor ESTIMATE: {s}"
            )


@pytest.fixture
def good() -> dict[str, Any]:
    return copy.deepcopy(read_toml(MODELS / "nist-large.toml"))


def _err(data: dict[str, Any]) -> ModelError:
    with pytest.raises(ModelError) as info:
        load_model_data(data, "bad.toml")
    return info.value


def test_missing_field(good: dict[str, Any]) -> None:
    del good["cables"]["t_max_n"]
    e = _err(good)
    assert e.field == "cables.t_max_n" and "missing" in e.problem
    assert str(e).startswith("bad.toml: cables.t_max_n:")


def test_wrong_type(good: dict[str, Any]) -> None:
    good["platform"]["mass_kg"] = "heavy"
    e = _err(good)
    assert e.field == "platform.mass_kg" and "number" in e.problem
    good["platform"]["mass_kg"] = True
    assert _err(good).field == "platform.mass_kg"


def test_negative_mass(good: dict[str, Any]) -> None:
    good["platform"]["mass_kg"] = -5.0
    e = _err(good)
    assert e.field == "platform.mass_kg" and "positive" in e.problem


def test_t_min_above_t_max(good: dict[str, Any]) -> None:
    good["cables"]["t_min_n"] = 9000.0
    e = _err(good)
    assert e.field == "cables.t_min_n" and "below t_max_n" in e.problem


@pytest.mark.parametrize(
    "edit",
    [
        lambda g: g["geometry"].update(platform_half_side_m=0.0),
        lambda g: g["geometry"].update(exit_offset_m=[0.25, 0.25, 9.0]),
    ],
    ids=["zero-platform", "offset-too-long"],
)
def test_degenerate_geometry_values(good: dict[str, Any], edit: Any) -> None:
    edit(good)
    assert _err(good).field.startswith("geometry")


def test_degenerate_explicit_geometry(good: dict[str, Any]) -> None:
    base, plat = seed_geometry(3.0, 0.75, (0.25, 0.25, 0.25))
    g = {"base_points_m": base.tolist(), "platform_points_m": plat.tolist(), "home_drop_m": 3.0}
    good["geometry"] = dict(g)
    assert isinstance(load_model_data(copy.deepcopy(good), "ok.toml"), Crane)
    # all platform points at one spot: W is singular
    good["geometry"] = dict(g, platform_points_m=[[0.0, 0.0, 0.0]] * 6)
    e = _err(good)
    assert e.field.startswith("geometry") and ("degenerate" in e.problem)
    # a home pose in the exit plane: every cable horizontal
    in_plane = {k: v for k, v in g.items() if k != "home_drop_m"}
    good["geometry"] = dict(in_plane, home_pose_xyzrpy=[0.0] * 6)
    assert "singular" in _err(good).problem
    # a home drop no crane has (1 nm) is refused as implausible before that
    good["geometry"] = dict(g, home_drop_m=1e-9)
    assert "plausible range" in _err(good).problem
    # both kinds of geometry at once
    good["geometry"] = dict(g, upper_half_side_m=3.0)
    assert "not both" in _err(good).problem
    good["geometry"] = dict(g, base_points_m=base.tolist()[:5])
    assert _err(good).field == "geometry.base_points_m"


def test_unknown_key(good: dict[str, Any]) -> None:
    good["cables"]["t_maxx_n"] = 1.0
    e = _err(good)
    assert e.field == "cables.t_maxx_n" and "unknown" in e.problem
    good2 = copy.deepcopy(good)
    del good2["cables"]["t_maxx_n"]
    good2["colour"] = "red"
    assert _err(good2).field == "colour"


def test_other_errors(good: dict[str, Any], tmp_path: Path) -> None:
    good["obstacles"][0]["shape"] = "sphere"
    assert _err(good).field == "obstacles[0].shape"
    bad = tmp_path / "broken.toml"
    bad.write_text("name = 'x'\n[geometry\n")
    with pytest.raises(ModelError, match="invalid TOML"):
        load_model(bad)
    with pytest.raises(ModelError, match="file not found"):
        load_model(tmp_path / "missing.toml")
    bad.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ModelError, match="cannot read"):
        load_model(bad)
    with pytest.raises(ModelError, match="joystick"):
        robocrane.load_crane(MODELS / "stewart-joystick.toml")
    with pytest.raises(ModelError, match="crane model"):
        robocrane.load_joystick(MODELS / "nist-large.toml")


def test_inertia_validation(good: dict[str, Any]) -> None:
    good["platform"]["inertia_kg_m2"] = [1.0, 1.0, 5.0]  # violates the triangle inequality
    assert _err(good).field == "platform.inertia_kg_m2"
    good["platform"]["inertia_kg_m2"] = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    assert "symmetric" in _err(good).problem


def test_joystick_stroke_check() -> None:
    data = copy.deepcopy(read_toml(MODELS / "stewart-joystick.toml"))
    data["legs"]["max_length_m"] = 0.1
    e = _err(data)
    assert e.field == "legs"
    j = load_model_data(copy.deepcopy(read_toml(MODELS / "stewart-joystick.toml")))
    assert isinstance(j, StewartJoystick)
