"""The panel's logic without a browser: one browser in control, lit buttons, the scopes'
sliding window relative to its start, the preview's named violations, typed targets."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from robocrane.apps.channel.checks import (
    check_path,
    check_pose,
    extrapolate,
    goto_command,
    interpolate,
    parse_target,
)
from robocrane.apps.channel.snapshot import snapshot_layout
from robocrane.apps.panel.logic import (
    BUTTONS,
    ControlLock,
    ScopeBuffer,
    format_pose,
    lit_buttons,
    margin_colour,
    mode_line,
)
from robocrane.control.modes import COMMANDS, Mode, valid_command
from robocrane.poses import pose_from_xyzrpy


def test_one_browser_holds_control_until_released_or_gone() -> None:
    lock = ControlLock()
    lock.connect(1, "browser 1")
    lock.connect(2, "browser 2")
    assert lock.may_command(1) == (False, "take control first (nobody holds it)")
    assert lock.take(1) == (True, "")
    assert lock.may_command(1)[0]
    ok, why = lock.take(2)
    assert not ok and why == "browser 1 holds control"
    ok, why = lock.may_command(2)
    assert not ok and "read-only: browser 1 holds control" in why
    assert lock.describe(1) == "browser 1 (you)" and lock.describe(2) == "browser 1"
    assert not lock.release(2) and lock.holder == 1  # only the holder releases
    assert lock.disconnect(1) and lock.holder is None  # gone: free again
    assert lock.take(2)[0] and lock.release(2) and lock.holder is None


def _row(**kw: Any) -> dict[str, Any]:
    lay = snapshot_layout()
    row = lay.decode(np.zeros(lay.width))
    row.update(kw)
    return row


def test_buttons_lit_from_the_controllers_state() -> None:
    lit = dict(zip([b.command for b in BUTTONS],
                   lit_buttons(_row(mode=int(Mode.FORCE), frame=1, rate=0.0)), strict=True))
    assert lit["servo"] and lit["force"] and lit["frame:platform"] and lit["rate-zero"]
    assert not lit["stop"] and not lit["frame:base"] and not lit["servo-off"]
    lit = dict(zip([b.command for b in BUTTONS],
                   lit_buttons(_row(mode=int(Mode.STOPPED), rate=0.5)), strict=True))
    assert lit["stop"] and not lit["servo"] and lit["frame:base"] and not lit["rate-zero"]
    assert mode_line(_row(mode=int(Mode.RATE), frame=2, rate=0.25, translate_only=1.0),
                     "pipe-flange") == "RATE · frame tool:pipe-flange · rate 0.25 · one axis"


def test_every_argument_free_command_has_a_button() -> None:
    names = {b.command.split(":")[0] for b in BUTTONS}
    plain = {c.name for c in COMMANDS if not c.takes_argument}
    assert plain - names == {"reset"}  # (beside the status line)
    assert all(valid_command(b.command) for b in BUTTONS)


def test_scopes_are_relative_to_the_window_start() -> None:
    lay = snapshot_layout()
    buf = ScopeBuffer(lay, window_s=10.0)
    rows = np.zeros((800, lay.width))
    t = np.arange(800) * 0.02  # 16 s at 50 per second
    rows[:, lay["t_s"].offset] = t
    pose = np.array([pose_from_xyzrpy(0.6 + 0.01 * s / 16.0, -0.3, 4.7, 0.0, 0.0,
                                      math.radians(1.0) * s / 16.0) for s in t])
    rows[:, lay["pose_est"].offset:lay["pose_est"].offset + 16] = pose.reshape(-1, 16)
    lm = lay["lengths_meas"].offset
    rows[:, lm:lm + 6] = 4.0 + 0.001 * t[:, None]
    rows[:, lay["t_meas"].offset:lay["t_meas"].offset + 6] = 500.0
    for k in range(0, 800, 100):  # arrives in pieces
        buf.extend(rows[k:k + 100])
    s = buf.series(max_points=300)
    assert -10.0 - 1e-9 <= s["t"][0] and s["t"][-1] == 0.0 and len(s["t"]) <= 300
    # the 1 cm move over 16 s: 6.25 mm within the window, from zero at its start
    assert s["position_mm"][0, 0] == pytest.approx(0.0)
    assert s["position_mm"][-1, 0] == pytest.approx(10.0 * 10.0 / 16.0, abs=0.1)
    assert s["orientation_deg"][-1, 2] == pytest.approx(10.0 / 16.0, abs=0.02)
    assert s["lengths_meas_mm"][-1, 0] == pytest.approx(10.0, abs=0.05)
    assert s["tensions_measured"] and np.all(s["tensions_n"] == 500.0)
    buf.extend(rows[:5])  # the clock went back (a new run): the window starts afresh
    assert len(buf) == 5


def test_cable_colours_by_margin() -> None:
    assert margin_colour(4025.0, 50.0, 8000.0) == pytest.approx((0.0, 0.75, 0.1))
    assert margin_colour(40.0, 50.0, 8000.0) == (0.85, 0.0, 0.85)  # beyond a limit
    assert margin_colour(float("nan"), 50.0, 8000.0) == (0.85, 0.0, 0.85)
    near = margin_colour(60.0, 50.0, 8000.0)
    assert near[0] > 0.8 and near[1] < 0.1  # red at the limit


@pytest.mark.parametrize(("text", "why"), [
    ("", "type 3 or 6 numbers"),
    ("1 2", "type 3 or 6 numbers"),
    ("1, two, 3", "'two' is not a number"),
    ("0 0 4 0 0 400", "within ±180"),
    ("nan 0 4", "finite"),
])
def test_typed_targets_with_clear_errors(text: str, why: str) -> None:
    xyz, msg = parse_target(text)
    assert xyz is None and why in msg


def test_typed_target_round_trip() -> None:
    xyz, msg = parse_target("0.6, -0.3, 4.7, 0, 0, 10")
    assert msg == "" and xyz is not None
    assert xyz[5] == pytest.approx(math.radians(10))
    assert parse_target(format_pose(xyz))[0] == pytest.approx(xyz, abs=1e-3)
    assert goto_command(xyz).startswith("goto:0.600000,-0.300000,4.700000")
    assert valid_command(goto_command(xyz))


def test_preview_names_each_violation(large: Any) -> None:
    from robocrane.control.clearance import ClearanceModel

    cl = ClearanceModel(large, None, np.zeros(3), every=1)
    ok = check_pose(large, pose_from_xyzrpy(0.3, -0.2, 4.4), 150.0, (0, 0, 0), cl, 0.05)
    assert ok.ok and np.all(np.isfinite(ok.tensions))
    plane = check_pose(large, pose_from_xyzrpy(0.0, 0.0, 0.2), 150.0, (0, 0, 0), cl, 0.05)
    assert any("below the upper plane" in p for p in plane.problems)
    slack = check_pose(large, pose_from_xyzrpy(3.0, 0.0, 4.5), 150.0, (0, 0, 0), cl, 0.05)
    assert any("below t_min" in p and p.startswith("cable ") for p in slack.problems)
    table = check_pose(large, pose_from_xyzrpy(0.6, -0.3, 4.98), 150.0, (0, 0, 0), cl, 0.05)
    assert any("platform / work-table" in p for p in table.problems), table.problems
    bad = check_pose(large, np.full((4, 4), np.nan), 150.0, (0, 0, 0), cl, 0.05)
    assert bad.problems == ["the pose is not a finite 4×4 transform"]


def test_path_and_ahead(large: Any) -> None:
    from robocrane.control.clearance import ClearanceModel

    cl = ClearanceModel(large, None, np.zeros(3), every=1)
    a = pose_from_xyzrpy(-0.6, -0.3, 4.5)
    b = pose_from_xyzrpy(1.4, -0.3, 4.5)  # straight through the work table's space?
    mid = interpolate(a, b, 0.5)
    assert mid[:3, 3] == pytest.approx([0.4, -0.3, 4.5])
    assert check_path(large, a, pose_from_xyzrpy(-0.5, -0.3, 4.5), 150.0, (0, 0, 0), cl,
                      0.05) == []
    # (farther out, cable 2 leaves the band the controller keeps: named on the way)
    out = check_path(large, a, pose_from_xyzrpy(-0.9, -0.3, 4.5), 150.0, (0, 0, 0), cl, 0.05)
    assert out and "cable 2's tension" in out[0] and "the controller keeps" in out[0]
    low = pose_from_xyzrpy(0.6, -0.3, 4.75)
    under = check_path(large, pose_from_xyzrpy(-0.6, -0.3, 4.75), low, 150.0, (0, 0, 0),
                       cl, 0.05)
    assert all(p.startswith("on the way") for p in under)
    ahead = extrapolate(a, np.array([0.1, 0, 0, 0, 0, 0]), 1.0)
    assert ahead[0, 3] == pytest.approx(-0.5)
