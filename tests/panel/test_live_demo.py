"""The live demo's pieces: the script split into joystick and commands, the operator's
takeover (the script's commands stop, its joystick is put down)."""

from __future__ import annotations

from typing import Any

import numpy as np

from robocrane.apps.demo import TELEOP_SCRIPT
from robocrane.apps.panel.live import ScriptPlayer, TakeoverOperator, split_script
from robocrane.devices.clock import SimulatedClock
from robocrane.devices.interfaces import OperatorInput


def test_split_script() -> None:
    steps, commands = split_script(TELEOP_SCRIPT, 0.05)
    assert commands[0] == (0.0, "servo")
    assert (3.0, "frame:platform") in commands and commands[-1] == (22.2, "stop")
    assert [t for t, _a, _b in steps] == sorted(t for t, _a, _b in steps)
    pressed = {t: b for t, _a, b in steps}
    assert pressed[0.0] == [3] and pressed[0.05] == [] and pressed[13.5] == [6]
    held = {t: a for t, a, _b in steps}
    assert np.allclose(held[0.5], [-0.8, 0, 0, 0, 0, 0])


class _Ctl:
    def __init__(self) -> None:
        self.applied: list[str] = []

    def command(self, name: str) -> bool:
        self.applied.append(name)
        return True


class _Scripted:
    def read(self) -> OperatorInput:
        return OperatorInput(0.0, np.full(6, 0.5), frozenset({3}), False)


def test_the_first_command_from_the_panel_takes_over() -> None:
    clock: Any = SimulatedClock()
    clock.origin_s = 0.0
    op = TakeoverOperator(_Scripted(), clock)
    player = ScriptPlayer([(0.0, "servo"), (1.0, "frame:platform"), (2.0, "stop")], clock,
                          op, 3.0)
    ctl = _Ctl()
    clock.advance(1.5)
    player(ctl, None)
    assert ctl.applied == ["servo", "frame:platform"] and "playing" in player.state()
    assert op.read().axes[0] == 0.5
    player.take_over("home", "panel:browser-1", True)
    clock.advance(1.0)
    player(ctl, None)
    assert ctl.applied == ["servo", "frame:platform"]  # the script's stop is dropped
    r = op.read()
    assert r.stale and not r.buttons and not np.any(r.axes)
    assert player.state() == "taken over by panel:browser-1"
