"""Input devices: the authors' Xbox mapping (pygame events and a stand-in joystick), scripted input."""

from __future__ import annotations

import math
import os

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerohaptix.teleop.inputs import (
    GamepadInput,
    InputCommand,
    InputDevice,
    InputError,
    ScriptedInput,
    XboxAxes,
)


class StandInJoystick:
    def __init__(self, n_axes: int = 6, n_buttons: int = 11) -> None:
        self.axes = [0.0] * n_axes
        self.pressed = [False] * n_buttons

    def get_numaxes(self) -> int:
        return len(self.axes)

    def get_numbuttons(self) -> int:
        return len(self.pressed)

    def get_axis(self, i: int) -> float:
        return self.axes[i]

    def get_button(self, i: int) -> bool:
        return self.pressed[i]


@settings(max_examples=60, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))
def test_authors_mapping_on_a_stand_in_joystick(ry, rx, ly, lx):
    j = StandInJoystick()
    j.axes[3], j.axes[2], j.axes[1], j.axes[0] = ry, rx, ly, lx
    cmd = GamepadInput(joystick=j).read(0.5)
    # SDL: stick up is negative; right stick Y = forward, X = right, left Y = up
    assert cmd.v_cmd.tolist() == pytest.approx([-5 * ry, -5 * rx, -5 * ly], abs=1e-12)
    assert cmd.yaw_input == pytest.approx(-lx)  # stick right = turn right = negative about +z
    expected_rate = -lx * math.radians(60) if abs(lx) > 0.3 else 0.0
    assert cmd.yaw_rate == pytest.approx(expected_rate)
    assert cmd.t == 0.5
    assert cmd.idle == (np.linalg.norm(cmd.v_cmd) < 0.01 and abs(lx) <= 0.3)


def test_axis_numbers_and_signs_are_configurable():
    j = StandInJoystick()
    j.axes[4] = -1.0
    j.axes[5] = 0.5
    g = GamepadInput(joystick=j, axes=XboxAxes(forward=4, right=5, up=1, yaw=0), max_speed=2.0)
    assert g.read().v_cmd.tolist() == pytest.approx([2.0, -1.0, 0.0])
    g2 = GamepadInput(joystick=j, axes=XboxAxes(forward=4, right=5, invert_y=False))
    assert g2.read().v_cmd[0] == pytest.approx(-5.0)
    j.pressed[7] = j.pressed[0] = True
    assert g.read().buttons == {"A", "start"}
    with pytest.raises(InputError, match="axes.forward"):
        XboxAxes(forward=-1)
    with pytest.raises(InputError, match="max_speed"):
        GamepadInput(joystick=j, max_speed=0)


def test_out_of_range_and_nan_axes_are_clipped_or_centred():
    j = StandInJoystick()
    j.axes[3] = -1.5
    j.axes[2] = float("nan")
    cmd = GamepadInput(joystick=j).read()
    assert cmd.v_cmd.tolist() == [5.0, 0.0, 0.0]


@pytest.fixture
def pygame_events(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    pg = pytest.importorskip("pygame", reason="pygame (the 'teleop' extra) is not installed")
    g = GamepadInput(require=False)
    pg.event.clear()
    yield pg, g
    g.close()


def test_gamepad_reads_synthetic_pygame_joystick_events(pygame_events):
    pg, g = pygame_events
    post = pg.event.post
    post(pg.event.Event(pg.JOYAXISMOTION, joy=0, instance_id=0, axis=3, value=-1.0))  # right stick up
    post(pg.event.Event(pg.JOYAXISMOTION, joy=0, instance_id=0, axis=2, value=0.5))  # right stick right
    post(pg.event.Event(pg.JOYAXISMOTION, joy=0, instance_id=0, axis=1, value=0.2))  # left stick down a bit
    post(pg.event.Event(pg.JOYAXISMOTION, joy=0, instance_id=0, axis=0, value=-0.8))  # left stick left
    post(pg.event.Event(pg.JOYBUTTONDOWN, joy=0, instance_id=0, button=7))
    cmd = g.read(1.0)
    assert cmd.v_cmd.tolist() == pytest.approx([5.0, -2.5, -1.0])
    assert cmd.yaw_rate == pytest.approx(0.8 * math.radians(60))
    assert cmd.buttons == {"start"}
    post(pg.event.Event(pg.JOYBUTTONUP, joy=0, instance_id=0, button=7))
    post(pg.event.Event(pg.JOYAXISMOTION, joy=0, instance_id=0, axis=0, value=0.2))  # inside the dead band
    cmd = g.read(1.1)
    assert cmd.buttons == frozenset() and cmd.yaw_rate == 0.0
    assert cmd.v_cmd.tolist() == pytest.approx([5.0, -2.5, -1.0])  # axes hold their last value


def test_an_unplugged_gamepad_reads_centred(pygame_events):
    pg, g = pygame_events
    pg.event.post(pg.event.Event(pg.JOYAXISMOTION, joy=0, instance_id=0, axis=3, value=-1.0))
    assert g.read().v_cmd[0] == 5.0
    pg.event.post(pg.event.Event(pg.JOYDEVICEREMOVED, instance_id=0))
    cmd = g.read()
    assert cmd.idle and not g.connected


def test_missing_gamepad_is_a_clear_error(pygame_events):
    pg, _ = pygame_events
    n = pg.joystick.get_count()
    with pytest.raises(InputError, match=f"no gamepad number {n}"):
        GamepadInput(index=n)


def test_scripted_input_forms_and_errors():
    s = ScriptedInput(lambda t: (t, 0.0, -1.0))
    assert isinstance(s, InputDevice)
    assert s.read(2.0).v_cmd.tolist() == [2.0, 0.0, -1.0]
    s = ScriptedInput(lambda t: (0, 0, 0, 0.5))
    assert s.read(0).yaw_rate == pytest.approx(0.5 * math.radians(60))
    s = ScriptedInput(lambda t: {"v_cmd": (1, 2, 3), "buttons": ["start"]})
    cmd = s.read(0)
    assert cmd.buttons == {"start"} and cmd.v_cmd.tolist() == [1, 2, 3]
    fixed = InputCommand(np.array([1.0, 0, 0]))
    assert ScriptedInput(lambda t: fixed).read(3) is fixed
    with pytest.raises(InputError, match="expected"):
        ScriptedInput(lambda t: (1, 2)).read(0)
    with pytest.raises(InputError, match="finite"):
        ScriptedInput(lambda t: (1, float("inf"), 0)).read(0)
    with pytest.raises(InputError, match="callable"):
        ScriptedInput(42)


def test_replay_from_a_log_holds_each_frame(tmp_path):
    df = pd.DataFrame({"t": [0.0, 0.02, 0.04], "vcmd_x": [1.0, 2.0, 3.0], "vcmd_y": [0.0, 0.5, 0.0],
                       "vcmd_z": [0.0, 0.0, -1.0], "yaw_input": [0.0, 0.0, 1.0]})
    path = tmp_path / "log.parquet"
    df.to_parquet(path)
    s = ScriptedInput.from_log(path)
    assert s.read(0.0).v_cmd.tolist() == [1.0, 0.0, 0.0]
    assert s.read(0.03).v_cmd.tolist() == [2.0, 0.5, 0.0]
    late = s.read(10.0)
    assert late.v_cmd.tolist() == [3.0, 0.0, -1.0] and late.yaw_input == 1.0
    with pytest.raises(InputError, match="yaw_input"):
        ScriptedInput.from_log(df.drop(columns="yaw_input"))
