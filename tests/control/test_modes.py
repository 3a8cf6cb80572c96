"""The mode table and the one command list: every mode's properties, every command's
transition from every mode, and that buttons, hardware profiles, settings and scripts
all accept exactly the same commands."""

from __future__ import annotations

import pytest

from robocrane.control.modes import (
    COMMANDS,
    DEFAULT_BUTTONS,
    FRAME_PLATFORM,
    FRAME_TOOL,
    Mode,
    ModeState,
    parse_command,
    valid_command,
)
from robocrane.errors import RobocraneError

# mode -> (path, twist, latched, force control, disables drives)
PROPERTIES = {
    Mode.OFF: ("idle", "none", False, False, True),
    Mode.RATE: ("setpoint", "operator", False, False, False),
    Mode.FORCE: ("setpoint", "operator", False, True, False),
    Mode.STIFFNESS: ("torque", "operator", False, False, False),
    Mode.HOME: ("setpoint", "target", False, False, False),
    Mode.STOPPED: ("idle", "none", True, False, True),
    Mode.FAULT: ("idle", "none", True, False, False),
    Mode.GOTO: ("setpoint", "target", False, False, False),
    Mode.STOPPING: ("setpoint", "none", True, False, False),
}

OF, R, F, S, H, X, E, G, P = (Mode.OFF, Mode.RATE, Mode.FORCE, Mode.STIFFNESS, Mode.HOME,
                              Mode.STOPPED, Mode.FAULT, Mode.GOTO, Mode.STOPPING)
# command -> the mode it leads to from (OFF, RATE, FORCE, STIFFNESS, HOME, STOPPED, FAULT,
# GOTO, STOPPING); None: refused (the mode stays)
TRANSITIONS = {
    "servo": (R, R, F, S, R, None, None, R, None),
    "servo-off": (OF, P, P, P, P, None, None, P, None),
    "force": (None, F, R, F, F, None, None, F, None),
    "stiffness": (None, S, S, R, S, None, None, S, None),
    "home": (None, H, H, H, H, None, None, H, None),
    "goto:0.1,0,3,0,0,0": (None, G, G, G, G, None, None, G, None),
    "stop": (X, P, P, P, P, None, None, P, None),
    "reset": (None, None, None, None, None, OF, OF, None, None),
    "rate-up": (OF, R, F, S, H, None, None, G, None),
    "rate:0.3": (OF, R, F, S, H, None, None, G, None),
    "force-setpoint:150": (OF, R, F, S, H, None, None, G, None),
    "stiffness-gains:1e4,5e3": (OF, R, F, S, H, None, None, G, None),
    "frame:platform": (OF, R, F, S, H, None, None, G, None),
    "translate-one-axis": (OF, R, F, S, H, None, None, G, None),
}


def test_every_mode_states_what_it_does() -> None:
    assert set(PROPERTIES) == set(Mode)
    for m, (path, twist, latched, force, disables) in PROPERTIES.items():
        assert (m.path, m.twist, m.latched, m.force_control, m.disables_drives) == (
            path, twist, latched, force, disables), m
        assert m.moves == (path != "idle") and m.accepts_input == (twist == "operator")
        assert m.label == m.name.lower()


@pytest.mark.parametrize("name", sorted(TRANSITIONS))
def test_every_command_from_every_mode(name: str) -> None:
    for start, expected in zip(list(Mode), TRANSITIONS[name], strict=True):
        ms = ModeState(mode=start)
        # (what the command would do, asked before: nothing changes)
        assert ms.next_mode(name) == (expected if cmd_kind(name) == "mode" else None), (
            name, start)
        assert ms.mode == start
        ok = ms.command(name, 1.0, ("pipe-flange",))
        assert ok == (expected is not None), (name, start)
        assert ms.mode == (start if expected is None else expected), (name, start)
        assert len(ms.events) == int(ok)
        if expected == Mode.STOPPING:  # where the controlled stop ends
            assert ms.stop_to == (Mode.OFF if name == "servo-off" else Mode.STOPPED)
        if start == Mode.STOPPING:
            assert "stopping" in ms.refusal


def cmd_kind(name: str) -> str:
    parsed = parse_command(name)
    assert parsed is not None
    return parsed[0].kind


def test_the_command_list_is_complete_and_parses() -> None:
    names = {c.name for c in COMMANDS}
    mode_commands = {c.name for c in COMMANDS if c.kind == "mode"}
    assert mode_commands <= {name.split(":")[0] for name in TRANSITIONS}
    for c in COMMANDS:
        written = _written(c)
        assert valid_command(written) and parse_command(written) is not None
    assert set(DEFAULT_BUTTONS.values()) <= names
    for bad in ("fly", "frame", "frame:sideways", "servo:now", "", "reset:x", "goto",
                "goto:1,2,3", "goto:1,2,3,4,5,nan", "rate:fast", "rate:", "force-setpoint:1,2",
                "stiffness-gains:1e4"):
        assert not valid_command(bad), bad
    with pytest.raises(RobocraneError, match="unknown command"):
        ModeState().command("fly")


def _written(c):  # type: ignore[no-untyped-def]
    """A valid way to write command ``c``."""
    return {"frame": "frame:platform", "goto": "goto:0,0,3,0,0,0", "rate": "rate:0.5",
            "force-setpoint": "force-setpoint:150",
            "stiffness-gains": "stiffness-gains:1e4,1e4"}.get(c.name, c.name)


def test_parameters_within_their_limits() -> None:
    ms = ModeState(mode=Mode.RATE)
    assert ms.command("rate:0.25") and ms.rate == 0.25
    assert not ms.command("rate:1.5") and "not within [0, 1]" in ms.refusal and ms.rate == 0.25
    assert ms.command("force-setpoint:350") and ms.force_setpoint_n == 350.0
    assert not ms.command("force-setpoint:-1") and ms.force_setpoint_n == 350.0
    assert ms.command("stiffness-gains:5e4,3e4")
    assert (ms.stiffness_n_m, ms.stiffness_nm_rad) == (5e4, 3e4)
    assert not ms.command("stiffness-gains:0,3e4") and ms.refusal
    assert ms.command("goto:0.1,0.2,3,0,0,0.1") and ms.mode == Mode.GOTO
    assert ms.goal_xyzrpy == (0.1, 0.2, 3.0, 0.0, 0.0, 0.1)
    assert not ModeState().command("goto:0,0,3,0,0,0")  # not from off: servo first


def test_rate_and_frames() -> None:
    ms = ModeState(mode=Mode.RATE, rate=0.95, rate_step=0.1)
    ms.command("rate-up")
    assert ms.rate == 1.0
    for _ in range(12):
        ms.command("rate-down")
    assert ms.rate == 0.0
    ms.command("frame:platform")
    assert ms.frame == FRAME_PLATFORM
    assert ms.command("tool-frame", tools=("pipe-flange",))
    assert ms.frame == FRAME_TOOL and ms.tool == "pipe-flange"
    assert ms.command("tool-frame")
    assert ms.frame == FRAME_PLATFORM  # back to the frame before
    assert not ms.command("frame:tool:no-such-tool", tools=("pipe-flange",))


def test_one_command_list_serves_buttons_profiles_settings_and_scripts() -> None:
    """Every command is accepted on a button by the hardware profile, by the settings
    and by a scripted timeline; an unknown one is refused by all three."""
    from robocrane.apps.simulate import _parse_timeline
    from robocrane.control.settings import ControllerSettings
    from robocrane.hwprofile import HardwareProfileError, load_hw_profile_data
    from robocrane.hwprofile import load_hw_profile as load

    base = load()
    with open(base.source, "rb") as f:
        import tomllib

        data = tomllib.load(f)
    written = [_written(c) for c in COMMANDS]
    data["buttons"] = {str(i + 1): name for i, name in enumerate(written)}
    profile = load_hw_profile_data(data, "hw/all-buttons.toml")
    assert list(profile.buttons.values()) == written
    ControllerSettings(buttons=dict(profile.buttons)).validate()
    _parse_timeline([(0.0, "button", name) for name in written], ("pipe-flange",), 1.0)
    data["buttons"] = {"1": "fly"}
    with pytest.raises(HardwareProfileError, match="unknown command"):
        load_hw_profile_data(data, "hw/bad.toml")
    with pytest.raises(RobocraneError, match="not a valid mapping"):
        ControllerSettings(buttons={1: "fly"}).validate()
    with pytest.raises(RobocraneError, match="unknown command"):
        _parse_timeline([(0.0, "button", "fly")], (), 1.0)
