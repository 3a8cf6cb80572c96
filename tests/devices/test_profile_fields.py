"""The hardware-profile fields of commissioning and the operator devices: each value
out of range is one error naming the file and the field (never a traceback), and the
Stewart joystick's axis map and calibration from the profile reach the device."""

from __future__ import annotations

import copy
import io
import json
import subprocess
import sys
import tomllib
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robocrane.hwprofile import HW_DIR, HardwareProfileError, load_hw_profile_data

CANOPEN = tomllib.loads((HW_DIR / "nist-large-canopen.toml").read_text())
SIM = tomllib.loads((HW_DIR / "sim.toml").read_text())


def load(base: dict[str, Any], **tables: dict[str, Any]) -> Any:
    data = copy.deepcopy(base)
    for name, fields in tables.items():
        data.setdefault(name, {}).update(fields)
    return load_hw_profile_data(data, "hw/lab.toml")


@pytest.mark.parametrize(("tables", "field", "words"), [
    ({"drives": {"master_node_id": 3}}, "drives.master_node_id", "already a drive's"),
    ({"drives": {"master_node_id": 200}}, "drives.master_node_id", "at most 127"),
    ({"drives": {"master_heartbeat_s": 0.2, "master_timeout_s": 0.3}},
     "drives.master_timeout_s", "twice"),
    ({"drives": {"abort_connection": "explode"}}, "drives.abort_connection", "one of"),
    ({"drives": {"eds": 5}}, "drives.eds", "file name"),
    ({"drives": {"eds": ["a.eds", "b.eds"]}}, "drives.eds", "6 file names"),
    ({"drives": {"software_limits_m": [5.0, 1.0]}}, "drives.software_limits_m", "min < max"),
    ({"drives": {"sync_watchdog": "yes"}}, "drives.sync_watchdog", "true or false"),
    ({"reference": {"method": "guess"}}, "reference.method", "one of"),
    ({"reference": {"method": "homing", "homing_method": 36,
                    "homing_lengths_m": [4.0] * 6}}, "reference.homing_method", "1..35 and 37"),
    ({"reference": {"method": "homing"}}, "reference.homing_lengths_m", "missing"),
    ({"reference": {"tolerance_m": 0}}, "reference.tolerance_m", "positive"),
    ({"reference": {"colour": "red"}}, "reference.colour", "unknown field"),
    ({"estop": {"input_bit": 40}}, "estop.input_bit", "at most 31"),
    ({"estop": {"drives": [1, 1]}}, "estop.drives", "distinct"),
    ({"estop": {"source": "pushbutton"}}, "estop.source", "one of"),
    ({"operator": {"permutation": [1, 2, 3, 4, 5, 5]}}, "operator.permutation", "1..6"),
    ({"operator": {"signs": [1, 1, 2, 1, 1, 1]}}, "operator.signs", "plausible range [-1, 1]"),
    ({"operator": {"dead_zone": 1.5}}, "operator.dead_zone", "plausible range [0, 1]"),
    ({"operator": {"dead_zone": 1.0}}, "operator.dead_zone", "[0, 1)"),
    ({"operator": {"signs": [1, 1, 0.5, 1, 1, 1]}}, "operator.signs", "1 or -1"),
    ({"operator": {"full_scale": [0, 1, 1, 1, 1, 1]}}, "operator.full_scale", "positive"),
    ({"operator": {"backend": "spacenavd", "socket": ""}}, "operator.socket", "spacenavd"),
])
def test_bad_fields_name_file_and_field(tables: dict[str, Any], field: str, words: str) -> None:
    with pytest.raises(HardwareProfileError) as info:
        load(CANOPEN, **tables)
    msg = str(info.value)
    assert msg.startswith(f"hw/lab.toml: {field}: ") and words in msg, msg
    assert "\n" not in msg


def test_sim_profiles_take_no_reference_or_drive_estop() -> None:
    with pytest.raises(HardwareProfileError, match=r"reference: .*canopen drives only"):
        load(SIM, reference={"file": "x.json"})
    with pytest.raises(HardwareProfileError, match=r"estop.source: .*canopen"):
        load(SIM, estop={"source": "drive-input"})


def test_defaults_of_the_canopen_profile() -> None:
    data = copy.deepcopy(CANOPEN)
    del data["timeouts"]["heartbeat_s"]
    p = load_hw_profile_data(data, str(HW_DIR / "nist-large-canopen.toml"))
    assert p.timeouts.heartbeat_s == 0.5  # a realistic CANopen heartbeat timeout
    co = p.drives.canopen
    assert co is not None
    assert (co.master_node_id, co.master_timeout_s, co.abort_connection) == (127, 0.5,
                                                                            "quick-stop")
    assert p.reference is not None and p.reference.file.endswith(
        "hw/nist-large-canopen.reference.json")
    p = load(CANOPEN, drives={"eds": "eds/x.eds"})
    assert p.drives.canopen.eds == (str(Path("hw/eds/x.eds").resolve()),) * 6


def test_a_bad_profile_on_the_command_line_is_one_line(tmp_path: Path) -> None:
    hw = tmp_path / "lab.toml"
    hw.write_text((HW_DIR / "nist-large-canopen.toml").read_text().replace(
        "input_bit = 3", "input_bit = 99"))
    r = subprocess.run([sys.executable, "-m", "robocrane.apps.cli", "home", "--hw", str(hw),
                        "--at-home"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "estop.input_bit" in r.stderr and str(hw) in r.stderr


def test_stewart_axis_map_and_calibration_from_the_profile(tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    from robocrane.apps.cli import main
    from robocrane.devices.open import open_devices
    from robocrane.devices.stewart import StewartJoystickInput, load_leg_calibration
    from robocrane.hwprofile import load_hw_profile
    from robocrane.model import load_crane, load_joystick
    from robocrane.poses import pose_from_xyzrpy, xyzrpy_from_pose

    joy = load_joystick("stewart-joystick")
    # the handle held at three known poses (neutral, pushed down 4 mm, shifted and
    # twisted), read by legs that sit 0.05 V high with 3 % more gain than nominal
    moves = [(0, 0, 0, 0, 0, 0), (0.0, 0.0, 0.004, 0, 0, 0), (0.003, 0, 0, 0, 0, 0.05)]
    poses = [joy.home @ pose_from_xyzrpy(*m) for m in moves]
    readings = [list(joy.offset_v + 0.05 + 1.03 * joy.volts_per_m
                     * (joy.cable_lengths(T) - joy.leg_min_m)) for T in poses]
    (tmp_path / "readings.json").write_text(json.dumps(readings))
    head, tail = (HW_DIR / "sim.toml").read_text().split("[operator]")
    rest = tail.split("\n[", 1)[1]
    hw = tmp_path / "joy.toml"
    hw.write_text(head + '[operator]\nbackend = "stewart-joystick"\n'
                  "permutation = [2, 1, 3, 4, 5, 6]\nsigns = [-1, 1, 1, 1, 1, 1]\n"
                  'calibration = "stewart.cal.json"\n\n[' + rest)
    args = ["devices", "calibrate-stewart", "--hw", str(hw), "--readings",
            str(tmp_path / "readings.json"), "--json"]
    for T in poses:
        args += ["--pose", *map(str, xyzrpy_from_pose(T))]
    out = io.StringIO()
    with redirect_stdout(out):
        assert main(args) == 0
    res = json.loads(out.getvalue())
    assert res["max_residual_v"] < 1e-6  # three poses, two unknowns per leg: exact data fits
    cal = load_leg_calibration(str(tmp_path / "stewart.cal.json"))
    np.testing.assert_allclose(cal.volts_per_m, 1.03 * joy.volts_per_m, rtol=1e-6)
    profile = load_hw_profile(hw)
    with open_devices(profile, load_crane("nist-large")) as devices:
        op = devices.operator
        assert isinstance(op, StewartJoystickInput)
        np.testing.assert_allclose(op.calibration.volts_per_m, cal.volts_per_m)
        assert op.config.permutation == (1, 0, 2, 3, 4, 5)
        assert op.config.signs == (-1.0, 1.0, 1.0, 1.0, 1.0, 1.0)


def test_calibrate_stewart_bad_readings_file(tmp_path: Path) -> None:
    bad = tmp_path / "r.json"
    bad.write_text("{not json")
    head, tail = (HW_DIR / "sim.toml").read_text().split("[operator]")
    hw = tmp_path / "joy.toml"
    hw.write_text(head + '[operator]\nbackend = "stewart-joystick"\ncalibration = "c.json"\n\n['
                  + tail.split("\n[", 1)[1])
    r = subprocess.run([sys.executable, "-m", "robocrane.apps.cli", "devices",
                        "calibrate-stewart", "--hw", str(hw), "--readings", str(bad),
                        "--pose", "0", "0", "0", "0", "0", "0", "--pose", "0", "0", "0.1", "0",
                        "0", "0"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "r.json" in r.stderr, r.stderr
