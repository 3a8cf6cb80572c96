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
    Mode.HOME: ("setpoint", "home", False, False, False),
    Mode.STOPPED: ("idle", "none", True, False, True),
    Mode.FAULT: ("idle", "none", True, False, False),
}

OF, R, F, S, H, X, E = (Mode.OFF, Mode.RATE, Mode.FORCE, Mode.STIFFNESS, Mode.HOME,
                        Mode.STOPPED, Mode.FAULT)
# command -> the mode it leads to from (OFF, RATE, FORCE, STIFFNESS, HOME, STOPPED, FAULT);
# None: refused (the mode stays)
TRANSITIONS = {
    "servo": (R, R, F, S, R, None, None),
    "servo-off": (OF, OF, OF, OF, OF, None, None),
    "force": (None, F, R, F, F, None, None),
    "stiffness": (None, S, S, R, S, None, None),
    "home": (None, H, H, H, H, None, None),
    "stop": (X, X, X, X, X, None, None),
    "reset": (None, None, None, None, None, OF, OF),
    "rate-up": (OF, R, F, S, H, None, None),
    "frame:platform": (OF, R, F, S, H, None, None),
    "translate-one-axis": (OF, R, F, S, H, None, None),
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
        ok = ms.command(name, 1.0, ("pipe-flange",))
        assert ok == (expected is not None), (name, start)
        assert ms.mode == (start if expected is None else expected), (name, start)
        assert len(ms.events) == int(ok)


def test_the_command_list_is_complete_and_parses() -> None:
    names = {c.name for c in COMMANDS}
    mode_commands = {c.name for c in COMMANDS if c.kind == "mode"}
    assert mode_commands <= set(TRANSITIONS)
    for c in COMMANDS:
        written = f"{c.name}:platform" if c.takes_argument else c.name
        assert valid_command(written) and parse_command(written) is not None
    assert set(DEFAULT_BUTTONS.values()) <= names
    for bad in ("fly", "frame", "frame:sideways", "servo:now", "", "reset:x"):
        assert not valid_command(bad), bad
    with pytest.raises(RobocraneError, match="unknown command"):
        ModeState().command("fly")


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
    written = [f"{c.name}:platform" if c.takes_argument else c.name for c in COMMANDS]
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
