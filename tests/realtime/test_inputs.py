"""The person's inputs (redteleop.realtime.inputs) and the hand target they move
(redteleop.realtime.hand), binding by binding with the direction checked against the
documentation: every keyboard key of the README's table, every SpaceMouse axis from its HID
report bytes, every gamepad axis and button from its js_event bytes (and pygame's hat), the
widgets' sliders and buttons, the recorded input's playback on a fake clock (row k at k dt),
the device thread's error report, and the hand filter (integration, SO(3) composition, the
critically damped response). No device and no display: the decoders get bytes, the
keyboard a pipe, the gamepad a FIFO."""

from __future__ import annotations

import math
import os
import struct

import numpy as np
import pinocchio as pin
import pytest

from redteleop.errors import RedteleopError
from redteleop.realtime.hand import HandTarget
from redteleop.realtime.inputs import GamepadInput, InputBase, KeyboardInput, RecordedInput, SpaceMouseInput
from redteleop.realtime.inputs import gamepad, keyboard, spacemouse
from redteleop.realtime.inputs.base import K_P_STEP, TARGET, VELOCITY

SPEED, ANGULAR = 0.05, 0.5
DT = 1e-3


def _unit(i: int, sign: float) -> np.ndarray:
    e = np.zeros(6)
    e[i] = sign
    return e


def _moves_the_hand(motion, index: int, sign: float) -> None:
    """Integrated for 0.2 s by the hand target (pose task), ``motion`` moves the raw and the
    smoothed target along component ``index`` with ``sign`` and nowhere else."""
    hand = HandTarget(pose=True)
    hand.motion[:] = motion
    for _ in range(200):
        value = hand.step(True, DT)
    for target in (hand.raw, value):
        assert np.sign(target[index]) == sign, target
        assert np.abs(np.delete(target, index)).max() < 1e-12, target


# -- the keyboard ------------------------------------------------------------------------
#: The README's table: key -> (component of the 6-vector: x, y, z, rx, ry, rz; direction).
KEYS = {"w": (0, +1), "s": (0, -1), "a": (1, +1), "d": (1, -1), "q": (2, +1), "e": (2, -1),
        "z": (3, +1), "x": (3, -1), "t": (4, +1), "g": (4, -1), "c": (5, +1), "v": (5, -1)}
#: The README's table: key -> the command counter it presses.
BUTTONS = {" ": "clutch", "f": "reflection", "+": "faster", "=": "faster", "-": "slower", "_": "slower", "h": "home"}


@pytest.fixture
def keys():
    """A keyboard on the read end of a pipe (no terminal: its thread is not started, the
    test polls it), and a function that types bytes and polls once."""
    r, w = os.pipe()
    inp = KeyboardInput(speed=SPEED, angular_speed=ANGULAR, fd=r)

    def type_(data: bytes):
        os.write(w, data)
        inp._poll_once()
        return inp.read()
    yield inp, type_
    os.close(r)
    os.close(w)


@pytest.mark.parametrize("key", sorted(KEYS) + ["W", "C"])
def test_each_motion_key_moves_the_hand_target_the_way_the_readme_says(keys, key):
    """A press of each key gives the hand target the velocity of its row of the table, at
    the keyboard's speed (m/s) or angular speed (rad/s), and the hand target moves that
    way; upper case is the same key."""
    _, type_ = keys
    index, sign = KEYS[key.lower()]
    cmd = type_(key.encode())
    assert cmd.mode == VELOCITY and not cmd.quit and cmd.pressed > 0
    assert np.array_equal(cmd.motion, _unit(index, sign) * (SPEED if index < 3 else ANGULAR))
    _moves_the_hand(cmd.motion, index, sign)


@pytest.mark.parametrize("key", sorted(BUTTONS))
def test_each_button_key_presses_its_command_once(keys, key):
    """Each button key adds one press to its counter and to no other; the motion stays
    zero."""
    inp, type_ = keys
    before = inp.read()
    cmd = type_(key.encode())
    name = BUTTONS[key]
    for counter in ("clutch", "reflection", "faster", "slower", "home"):
        assert getattr(cmd, counter) == getattr(before, counter) + (counter == name), counter
    assert cmd.motion == (0.0,) * 6 and not cmd.quit
    assert type_(key.encode())._asdict()[name] == getattr(before, name) + 2


def test_escape_quits_and_an_arrow_key_does_nothing(keys):
    """A lone Escape quits; an arrow key (ESC [ A) is neither Escape nor a motion key."""
    _, type_ = keys
    cmd = type_(b"\x1b[A\x1bOP")
    assert not cmd.quit and cmd.motion == (0.0,) * 6
    assert type_(b"\x1b").quit


def test_opposite_keys_cancel_and_two_axes_add(keys):
    """W and S held together give no x velocity; W and A give +x and +y at full speed each."""
    inp, type_ = keys
    assert type_(b"ws").motion[0] == 0.0
    inp.keys = keyboard.HeldKeys()
    assert type_(b"wa").motion[:3] == (SPEED, SPEED, 0.0)


def test_keyboard_held_window():
    """Escape sequences (arrows) are not Escape; a key counts as held for FIRST_HOLD after
    an isolated press and REPEAT_HOLD after a repeated one."""
    assert keyboard.parse_keys(b"Wq\x1b[A \x1bOP+\x1b") == ["w", "q", " ", "+", keyboard.ESC]
    held = keyboard.HeldKeys()
    held.press("w", 10.0)
    assert held.held(10.0 + keyboard.FIRST_HOLD - 0.01) == ["w"] and held.held(10.0 + keyboard.FIRST_HOLD + 1e-6) == []
    for t in (20.0, 20.4, 20.43):   # the first auto-repeat after 0.4 s, then 30 ms apart
        held.press("w", t)
    assert held.held(20.43 + keyboard.REPEAT_HOLD - 0.01) == ["w"] and held.held(20.43 + keyboard.REPEAT_HOLD + 1e-6) == []


def test_keyboard_refuses_a_non_positive_speed():
    with pytest.raises(RedteleopError, match="speed"):
        KeyboardInput(speed=0.0, fd=0)


# -- the SpaceMouse ----------------------------------------------------------------------
#: The module's documentation: HID frame x right, y toward the user, z down; the hand
#: target's: push the cap away = +x, left = +y, lift = +z, rotations about the same axes.
#: (HID component: 0-2 translation, 3-5 rotation; counts) -> the world velocity per unit.
SPACEMOUSE = [("right", 0, 175, (1, -1)), ("left", 0, -175, (1, +1)),
              ("toward the user", 1, 175, (0, -1)), ("away", 1, -175, (0, +1)),
              ("down", 2, 175, (2, -1)), ("lifted", 2, -175, (2, +1)),
              ("about the HID x (right)", 3, 175, (4, -1)), ("about the HID y", 4, 175, (3, -1)),
              ("about the HID z (down)", 5, 175, (5, -1)), ("about the HID z, the other way", 5, -175, (5, +1))]


def _reports(component: int, counts: int, wireless: bool) -> list[bytes]:
    """The report(s) of a cap moved along one HID component: report 1 (translation; on
    newer devices also the rotation, bytes 7-12) and report 2 (rotation, older devices)."""
    values = [0] * 6
    values[component] = counts
    if wireless:
        return [bytes([1]) + struct.pack("<6h", *values)]
    return [bytes([1]) + struct.pack("<3h", *values[:3]), bytes([2]) + struct.pack("<3h", *values[3:])]


@pytest.mark.parametrize("wireless", [False, True], ids=["reports-1-2", "report-1-wireless"])
@pytest.mark.parametrize("what,component,counts,world", SPACEMOUSE, ids=[row[0] for row in SPACEMOUSE])
def test_each_spacemouse_axis_moves_the_hand_target_the_documented_way(what, component, counts, world, wireless):
    """Half a deflection (175 of 350 counts) along one HID axis, through the report bytes:
    half the speed along one world axis, with the documented sign, nothing elsewhere."""
    state = None
    for report in _reports(component, counts, wireless):
        state = spacemouse.decode_report(report, state)
    v = spacemouse.to_world(state[0], state[1], speed=SPEED, angular_speed=ANGULAR)
    index, sign = world
    assert np.array_equal(v, _unit(index, sign) * 0.5 * (SPEED if index < 3 else ANGULAR))
    _moves_the_hand(v, index, sign)


def test_spacemouse_scale_dead_zone_and_clip():
    """Full deflection is 350 counts (clipped beyond), below 5 % of it nothing moves."""
    assert spacemouse.to_world((0, -350, 0), (0, 0, 0), SPEED, ANGULAR)[0] == SPEED
    assert spacemouse.to_world((0, -1000, 0), (0, 0, 0), SPEED, ANGULAR)[0] == SPEED
    assert spacemouse.to_world((0, 0, -17), (0, 0, 0), SPEED, ANGULAR)[2] == 0.0        # 4.9 %
    assert spacemouse.to_world((0, 0, -18), (0, 0, 0), SPEED, ANGULAR)[2] == pytest.approx(SPEED * 18 / 350)


def test_spacemouse_reports_keep_the_other_half_of_the_state():
    """Report 1 of an older device carries no rotation and report 2 no translation: each
    leaves the other as it was; report 3 is the buttons; an unknown report changes nothing."""
    state = spacemouse.decode_report(bytes([2]) + struct.pack("<3h", 10, 20, 30))
    state = spacemouse.decode_report(bytes([1]) + struct.pack("<3h", -1, -2, -3), state)
    assert state == ((-1, -2, -3), (10, 20, 30), 0)
    state = spacemouse.decode_report(bytes([3, 0b0110, 0]), state)
    assert state == ((-1, -2, -3), (10, 20, 30), 0b0110)
    assert spacemouse.decode_report(bytes([0x17, 100]), state) == state


class _Hid:
    """A hidapi device that returns the given reports, then nothing."""

    def __init__(self, reports):
        self.reports = [list(r) for r in reports]

    def read(self, size, timeout_ms):
        return self.reports.pop(0) if self.reports else []


def test_spacemouse_buttons_press_on_the_press_not_the_release():
    """Button 1 (bit 0) toggles the clutch, 2 the reflection, 3 and 4 the motion scale up and
    down: each press counts once, a release or a held button not at all; the device's
    motion follows the cap."""
    inp = SpaceMouseInput(speed=SPEED, angular_speed=ANGULAR)
    inp._dev = _Hid([bytes([3, 0b0001, 0]), bytes([3, 0b0011, 0]), bytes([3, 0b0010, 0]), bytes([3, 0b1100, 0]),
                     bytes([3, 0, 0]), bytes([3, 0b0001, 0]), bytes([1]) + struct.pack("<3h", 0, -350, 0)])
    counts = []
    for _ in range(7):
        inp._poll_once()
        cmd = inp.read()
        counts.append((cmd.clutch, cmd.reflection, cmd.faster, cmd.slower))
    assert counts == [(1, 0, 0, 0), (1, 1, 0, 0), (1, 1, 0, 0), (1, 1, 1, 1), (1, 1, 1, 1), (2, 1, 1, 1),
                      (2, 1, 1, 1)]
    assert cmd.motion == (SPEED, 0.0, 0.0, 0.0, 0.0, 0.0)


# -- the gamepad -------------------------------------------------------------------------
#: The module's table, axes numbered as xpad and SDL number them (left stick 0, 1; right
#: stick 3, 4; D-pad 6, 7), positive right and down: (axis, value) -> world (component, sign).
GAMEPAD = [("left stick forward", 1, -32767, (0, +1)), ("left stick back", 1, 32767, (0, -1)),
           ("left stick left", 0, -32767, (1, +1)), ("left stick right", 0, 32767, (1, -1)),
           ("right stick up", 4, -32767, (2, +1)), ("right stick down", 4, 32767, (2, -1)),
           ("right stick left", 3, -32767, (5, +1)), ("right stick right", 3, 32767, (5, -1)),
           ("D-pad up", 7, -32767, (4, +1)), ("D-pad down", 7, 32767, (4, -1)),
           ("D-pad left", 6, -32767, (3, +1)), ("D-pad right", 6, 32767, (3, -1))]
#: xpad's buttons: A 0, B 1, X 2, LB 4, RB 5, Start 7.
PAD_BUTTONS = {0: "clutch", 1: "reflection", 2: "home", 4: "slower", 5: "faster", 7: "quit"}


def _js(value: int, kind: int, number: int, ms: int = 1000) -> bytes:
    """One Linux js_event: u32 time (ms), s16 value, u8 type (1 button, 2 axis), u8 number."""
    return struct.pack("<IhBB", ms, value, kind, number)


@pytest.fixture
def pad(tmp_path):
    """A GamepadInput on a FIFO standing in for /dev/input/js0 (its thread not started: the
    test polls it), and a function that writes events and polls once."""
    path = tmp_path / "js0"
    os.mkfifo(path)
    inp = GamepadInput(speed=SPEED, angular_speed=ANGULAR, device=str(path), backend="js")
    inp._open()
    w = os.open(path, os.O_WRONLY)

    def send(*events: bytes):
        os.write(w, b"".join(events))
        inp._poll_once()
        return inp.read()
    yield inp, send
    os.close(w)
    inp._release()


@pytest.mark.parametrize("what,axis,value,world", GAMEPAD, ids=[row[0] for row in GAMEPAD])
def test_each_gamepad_axis_moves_the_hand_target_the_documented_way(pad, what, axis, value, world):
    """A full stick or D-pad press along one axis, as js_event bytes from the device: the
    full speed along one world axis with the documented sign, nothing elsewhere; half the
    travel, half of it."""
    _, send = pad
    index, sign = world
    full = SPEED if index < 3 else ANGULAR
    cmd = send(_js(value, 0x02, axis))
    assert cmd.mode == VELOCITY and np.array_equal(cmd.motion, _unit(index, sign) * full)
    _moves_the_hand(cmd.motion, index, sign)
    half = send(_js(value // 2, 0x02, axis)).motion
    assert np.array_equal(half, _unit(index, sign) * full * (abs(value // 2) / 32767))


def test_gamepad_axes_combine_and_the_dead_zone_absorbs_the_rest_offset(pad):
    """Two axes at once each give their own component; an axis within 10 % of the travel
    (a stick's rest offset) gives nothing, just beyond it its value."""
    _, send = pad
    cmd = send(_js(-32767, 0x02, 1), _js(16000, 0x02, 3))
    assert cmd.motion == pytest.approx((SPEED, 0.0, 0.0, 0.0, 0.0, -ANGULAR * 16000 / 32767), rel=1e-15, abs=0)
    cmd = send(_js(3276, 0x02, 1), _js(0, 0x02, 3))
    assert cmd.motion == (0.0,) * 6
    assert send(_js(-3277, 0x02, 1)).motion[0] == pytest.approx(SPEED * 3277 / 32767, rel=1e-15)


@pytest.mark.parametrize("number,name", sorted(PAD_BUTTONS.items()))
def test_each_gamepad_button_presses_its_command_once(pad, number, name):
    """A press (value 1) presses the button's command once; held (a repeated 1) or
    released (0) it presses nothing more; the driver's initial state (type | 0x80) is no
    press."""
    _, send = pad
    before = send(_js(1, 0x01 | 0x80, number))._asdict()   # the state on open: held already
    assert before["quit"] is False and all(before[c] == 0 for c in ("clutch", "reflection", "home", "faster", "slower"))
    send(_js(0, 0x01, number))
    cmd = send(_js(1, 0x01, number))._asdict()
    if name == "quit":
        assert cmd["quit"] is True
    else:
        assert cmd[name] == 1 and all(cmd[c] == 0 for c in ("clutch", "reflection", "home", "faster", "slower")
                                      if c != name) and not cmd["quit"]
        assert send(_js(1, 0x01, number))._asdict()[name] == 1
        send(_js(0, 0x01, number))
        assert send(_js(1, 0x01, number))._asdict()[name] == 2


def test_js_events_decode_from_their_bytes():
    """struct js_event is little-endian u32, s16, u8, u8; any other length is refused."""
    assert gamepad.decode_js_event(_js(-32767, 0x02, 4, ms=1234)) == (1234, -32767, 0x02, 4)
    with pytest.raises(ValueError):
        gamepad.decode_js_event(b"\x00" * 7)


class _Joystick:
    def __init__(self, axes, hat):
        self.axes, self.hat = axes, hat

    def get_numaxes(self):
        return len(self.axes)

    def get_axis(self, n):
        return self.axes[n]

    def get_numhats(self):
        return 1

    def get_hat(self, n):
        return self.hat


class _Pygame:
    JOYBUTTONDOWN = 1539

    def __init__(self, buttons=()):
        from types import SimpleNamespace

        events = [SimpleNamespace(type=self.JOYBUTTONDOWN, button=b) for b in buttons]
        self.event = SimpleNamespace(get=lambda: [events.pop(0) for _ in range(len(events))])


@pytest.mark.parametrize("hat,world", [((0, 1), (4, +1)), ((0, -1), (4, -1)), ((-1, 0), (3, +1)), ((1, 0), (3, -1))],
                         ids=["up", "down", "left", "right"])
def test_pygames_hat_is_the_d_pad(hat, world):
    """pygame reports the D-pad as a hat, y positive up (the joystick device: positive
    down): up is still rotation about +y, left about +x."""
    inp = GamepadInput(speed=SPEED, angular_speed=ANGULAR, backend="pygame")
    inp.period = 0.0
    inp._pg = (_Pygame(buttons=[0]), _Joystick([0.0] * 6, hat))
    inp._poll_once()
    cmd = inp.read()
    index, sign = world
    assert np.array_equal(cmd.motion, _unit(index, sign) * ANGULAR) and cmd.clutch == 1
    inp._pg = None


# -- the widgets -------------------------------------------------------------------------
@pytest.mark.parametrize("name,index", [("x", 0), ("y", 1), ("z", 2), ("rx", 3), ("ry", 4), ("rz", 5)])
def test_each_slider_sets_its_component_of_the_hand_target(name, index):
    """A slider moved from Python publishes the target itself (TARGET mode) with its value
    in its own component; the others stay zero."""
    pytest.importorskip("ipywidgets")
    from redteleop.realtime.inputs.widgets import WidgetsInput

    inp = WidgetsInput(task="pose")
    inp.sliders[name].value = -0.05 if index < 3 else 0.4
    cmd = inp.read()
    assert cmd.mode == TARGET and np.array_equal(cmd.motion, _unit(index, 1.0) * (-0.05 if index < 3 else 0.4))


def test_widget_buttons_press_their_commands_and_home_zeroes_the_sliders():
    """The clutch and reflection toggles count a press per change, the k_p buttons per
    click, home sets every slider back to zero, stop quits; the position task has three
    sliders."""
    pytest.importorskip("ipywidgets")
    from redteleop.realtime.inputs.widgets import WidgetsInput

    inp = WidgetsInput(task="position")
    assert list(inp.sliders) == ["x", "y", "z"]
    inp.sliders["x"].value, inp.sliders["z"].value = 0.1, -0.03
    assert inp.read().motion == (0.1, 0.0, -0.03, 0.0, 0.0, 0.0)
    inp.clutch.value = False
    inp.clutch.value = True
    inp.reflection.value = False
    inp.faster.click()
    inp.faster.click()
    inp.slower.click()
    cmd = inp.read()
    assert (cmd.clutch, cmd.reflection, cmd.faster, cmd.slower) == (2, 1, 2, 1) and not cmd.quit
    inp.home_button.click()
    assert inp.read().motion == (0.0,) * 6 and all(s.value == 0.0 for s in inp.sliders.values())
    inp.quit_button.click()
    assert inp.read().quit


# -- the recorded hand, on a fake clock ------------------------------------------------------
class _Clock:
    """The recorded input's wall clock (s), moved by the test; its thread's sleep is nothing."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def sleep(self, s):
        pass


def _recorded(K=50, commands=None, **kw):
    targets = np.zeros((K, 3))
    targets[:, 0] = np.arange(K) * 1e-3     # row k holds k mm: the row is readable off the target
    targets[:, 2] = -np.arange(K) * 1e-4
    clock = _Clock()
    inp = RecordedInput(targets, commands, dt=DT, clock=clock, sleep=clock.sleep, **kw)
    inp._open()
    t0 = clock.t
    return inp, clock, t0, targets


@pytest.mark.parametrize("frac", [0.0, 0.25, 0.5, 0.75, 0.999])
def test_recorded_input_plays_row_k_during_step_k(frac):
    """At any instant of [t_0 + k dt, t_0 + (k + 1) dt) the published target is row k of
    the recording, from the first poll on; past the end, the last row."""
    inp, clock, t0, targets = _recorded()
    assert inp.read().mode == TARGET and inp.read().motion[:3] == tuple(targets[0])
    for k in range(0, 50):
        # (an instant strictly inside the row: k dt itself is not exact in binary)
        clock.t = t0 + (k + max(frac, 1e-6)) * DT
        inp._poll_once()
        assert inp.read().motion[:3] == tuple(targets[k]), k
    clock.t = t0 + 80.5 * DT
    inp._poll_once()
    assert inp.read().motion[:3] == tuple(targets[-1])


def test_recorded_input_loops_when_asked():
    """``loop=True``: past the end the playback starts over at row 0."""
    inp, clock, t0, targets = _recorded(loop=True)
    for k in (49, 50, 51, 123):
        clock.t = t0 + (k + 0.5) * DT
        inp._poll_once()
        assert inp.read().motion[:3] == tuple(targets[k % 50]), k


def test_recorded_commands_press_where_they_change():
    """A change of the recorded clutch column is one clutch press, the reflection turning
    off or on one reflection press, a k_p step by K_P_STEP^n n presses of faster or slower,
    all at the row where the recording changes (and not before)."""
    K = 60
    cmd = np.ones((K, 3))
    cmd[:, 1] = 0.7
    cmd[10:20, 0] = 0.0             # released at 10, engaged at 20
    cmd[30:, 1] = 0.0               # reflection off at 30
    cmd[40:, 2] = K_P_STEP ** 2     # two steps up at 40
    cmd[50:, 2] = K_P_STEP          # one down at 50
    inp, clock, t0, _ = _recorded(K, cmd)
    seen = {}
    for k in range(K):
        clock.t = t0 + (k + 0.5) * DT
        inp._poll_once()
        c = inp.read()
        seen[k] = (c.clutch, c.reflection, c.faster, c.slower)
    assert seen[9] == (0, 0, 0, 0) and seen[10] == (1, 0, 0, 0) and seen[19] == (1, 0, 0, 0) and seen[20] == (2, 0, 0, 0)
    assert seen[29] == (2, 0, 0, 0) and seen[30] == (2, 1, 0, 0)
    assert seen[39] == (2, 1, 0, 0) and seen[40] == (2, 1, 2, 0) and seen[50] == (2, 1, 2, 1) and seen[59] == seen[50]


def test_recorded_input_checks_its_shapes():
    with pytest.raises(RedteleopError, match="K x 3 or K x 6"):
        RecordedInput(np.zeros((5, 4)))
    with pytest.raises(RedteleopError, match="commands must be 5 x 3"):
        RecordedInput(np.zeros((5, 3)), np.zeros((4, 3)))


# -- the device thread ---------------------------------------------------------------------
def test_a_device_that_raises_reports_one_line_and_stops():
    """The polling thread turns an exception into the command's ``error`` (its first line,
    with the exception's type), which the loop reads and stops on; a heartbeat per poll
    before."""
    class Flaky(InputBase):
        name = "flaky"
        polls = 0

        def _poll_once(self):
            self.polls += 1
            if self.polls == 3:
                raise OSError("device unplugged\nsecond line")

    dev = Flaky()
    stamps = []
    original = dev._publish

    def publish(**fields):
        original(**fields)
        stamps.append(dev.read().stamp)
    dev._publish = publish
    dev._run()
    assert dev.read().error == "OSError: device unplugged" and dev.polls == 3
    assert len(stamps) == 3 and stamps == sorted(stamps)   # two heartbeats, then the error


# -- the hand target -----------------------------------------------------------------------
def test_the_hand_target_integrates_a_velocity():
    """Velocity mode: the raw target advances by dt * motion per step (position task: the
    first three components only)."""
    hand = HandTarget(pose=False)
    hand.motion[:] = (0.05, -0.02, 0.01, 1.0, 1.0, 1.0)
    for _ in range(1000):
        hand.step(True, DT)
    assert hand.raw[:3] == pytest.approx([0.05, -0.02, 0.01], rel=1e-12)
    assert np.all(hand.raw[3:] == 0.0) and np.all(hand.value[3:] == 0.0)


def test_rotations_compose_on_so3_in_the_world_frame():
    """Pose task: an angular velocity w (world frame) for n steps turns the raw target's
    rotation R into exp(n dt w) R (left multiplication: the world frame), not R exp(...)."""
    hand = HandTarget(pose=True)
    hand.raw[3:6] = (math.pi / 2, 0.0, 0.0)
    w = np.array([0.0, 0.0, 0.8])
    hand.motion[3:6] = w
    for _ in range(500):
        hand.step(True, DT)
    want = pin.log3(pin.exp3(0.5 * w) @ pin.exp3(np.array([math.pi / 2, 0.0, 0.0])))
    assert hand.raw[3:6] == pytest.approx(want, abs=1e-12)
    assert not np.allclose(want, pin.log3(pin.exp3(np.array([math.pi / 2, 0.0, 0.0])) @ pin.exp3(0.5 * w)))


def test_the_hand_filter_is_critically_damped_at_its_frequency():
    """A step of the raw target (target mode): the smoothed target follows the critically
    damped response 1 - (1 + w t) e^(-w t), w = 2 pi filter_hz, within w dt (semi-implicit
    Euler is first order: its error on a response of time scale 1/w is of order w dt), never
    overshoots; a ramp comes out no faster than it goes in."""
    for hz in (3.0, 1.0):
        hand = HandTarget(pose=False, filter_hz=hz)
        w = 2 * math.pi * hz
        hand.motion[:3] = (1.0, 0.0, 0.0)
        y = np.array([hand.step(False, DT)[0] for _ in range(4000)])
        t = np.arange(1, 4001) * DT
        assert np.abs(y - (1 - (1 + w * t) * np.exp(-w * t))).max() < w * DT
        assert y.max() <= 1.0 and np.all(np.diff(y) >= 0.0)
    hand = HandTarget(pose=False)
    hand.motion[:3] = (SPEED, 0.0, 0.0)
    y = np.array([hand.step(True, DT)[0] for _ in range(2000)])
    assert np.all(np.diff(y) >= 0.0) and np.all(np.diff(y) <= SPEED * DT * (1 + 1e-9))


def test_home_sends_the_raw_target_home_and_the_filter_follows():
    hand = HandTarget(pose=True)
    hand.motion[:] = (0.05, 0.0, 0.0, 0.0, 0.0, 0.3)
    for _ in range(500):
        hand.step(True, DT)
    hand.home()
    hand.motion[:] = 0.0
    assert np.all(hand.raw == 0.0) and hand.value[0] > 0.01
    for _ in range(3000):
        hand.step(True, DT)
    assert np.abs(hand.value).max() < 1e-6


@pytest.mark.parametrize("bad", [0.0, -3.0, float("nan"), "3"])
def test_the_hand_filter_frequency_must_be_positive(bad):
    with pytest.raises(RedteleopError, match="filter_hz"):
        HandTarget(pose=False, filter_hz=bad)
