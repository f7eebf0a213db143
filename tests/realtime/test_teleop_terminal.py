"""``redteleop teleop --input keyboard`` driven through a pseudo-terminal, as a person at a
terminal would: keys move the hand target, space releases the clutch, Esc quits and saves
the session, and the terminal's settings are what they were before, after Esc, after
Ctrl-C (SIGINT) and after SIGTERM. A terminal that goes away stops the session safely
with one line.

The loop may run slower than real time (a loaded machine, or the numpy law:
REDTELEOP_NUMBA=0): the overrun stop is off, and what the keys did is read off the session
by step, not by the wall clock: the raw hand target's velocity at each step (recovered from
the smoothed target the session records) is the keyboard's speed or zero, and the steps at
which it moved are placed against the instants the test typed the keys by each step's own
start time (its deadline plus its lateness, on this machine's one monotonic clock)."""

from __future__ import annotations

import os
import pty
import signal
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import redteleop as rt
from redteleop.realtime.inputs.keyboard import FIRST_HOLD, REPEAT_HOLD

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="pseudo-terminals of Linux")

#: The scenario: the built-in plant (no MuJoCo start-up), a floor under the slave.
SCENARIO = "stiff-contact-feedback"
#: The keyboard's hand speed, m/s (the default).
SPEED = 0.05


class Terminal:
    """A child process on the slave side of a pty (its stdin, and stdout/stderr unless
    piped), the master side drained by a thread into ``self.text``."""

    def __init__(self, args, tmp_path: Path, pipe_output: bool = False):
        self.master, self.slave = pty.openpty()
        self.before = termios.tcgetattr(self.slave)
        out = subprocess.PIPE if pipe_output else self.slave
        env = {**os.environ, "COLUMNS": "200"}
        self.proc = subprocess.Popen([sys.executable, "-m", "redteleop.cli", *args], stdin=self.slave, stdout=out,
                                     stderr=out, cwd=tmp_path, env=env)
        self.chunks: list[bytes] = []
        if not pipe_output:   # (a thread blocked reading the master would keep it open past a close)
            threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self) -> None:
        while True:
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            if not data:
                return
            self.chunks.append(data)

    @property
    def text(self) -> str:
        return b"".join(self.chunks).decode("utf-8", "replace")

    def wait_for(self, marker: str, timeout: float = 240.0) -> None:
        deadline = time.time() + timeout
        while marker not in self.text:
            if self.proc.poll() is not None or time.time() > deadline:
                raise AssertionError(f"no {marker!r} on the terminal; it shows:\n{self.text[-2000:]}")
            time.sleep(0.05)

    def keys(self, data: bytes) -> int:
        """Type ``data``; returns the perf_counter_ns just before."""
        now = time.perf_counter_ns()
        os.write(self.master, data)
        return now

    def hold(self, key: bytes, seconds: float, every: float = 0.03) -> tuple[int, int]:
        """A held key as a terminal sends it: one press, then auto-repeat every ``every`` s;
        returns the perf_counter_ns of the first and of the last press."""
        end = time.perf_counter() + seconds
        first = last = self.keys(key)
        while time.perf_counter() < end:
            time.sleep(every)
            last = self.keys(key)
        return first, last

    def finish(self, timeout: float = 60.0) -> int:
        return self.proc.wait(timeout)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


@pytest.fixture
def terminal(tmp_path):
    made = []

    def start(*extra, pipe_output=False):
        # (no overrun stop: a loop slower than real time is not what these tests are about)
        t = Terminal(["teleop", SCENARIO, "--input", "keyboard", "--no-view", "--record", "session.npz",
                      "--duration", "120", "--max-overruns", "1000000000", *extra], tmp_path, pipe_output)
        made.append(t)
        return t
    yield start
    for t in made:
        t.close()


def _raw_velocity(log: rt.Log) -> np.ndarray:
    """The raw hand target's velocity at each step (m/s), from the smoothed target the
    session records: the hand filter's step (redteleop.realtime.hand.hand_step: y' += dt
    (w^2 (raw - y) - 2 w y'), y += dt y', from rest at home) solved for raw."""
    dt = log.meta["dt"]
    w = 2 * np.pi * log.meta["session"]["coupling"]["filter_hz"]
    y = np.vstack([np.zeros((1, 3)), np.asarray(log["hand"])[:, :3]])
    rate = np.vstack([np.zeros((1, 3)), np.diff(y, axis=0) / dt])
    raw = y[:-1] + ((rate[1:] - rate[:-1]) / dt + 2 * w * rate[:-1]) / w ** 2
    return np.diff(np.vstack([np.zeros((1, 3)), raw]), axis=0) / dt


def _moving_steps(log: rt.Log, axis: int) -> np.ndarray:
    """The steps at which the raw target moved; at each, its velocity is the keyboard's speed
    along +``axis``, at every other step zero: the direction of the key and its speed,
    nothing else moved. (The recovered velocity is exact to the rounding of the recorded
    target, 1e-17 m, amplified by 1 / (w^2 dt^3): about 1e-10 m/s.)"""
    v = _raw_velocity(log)
    tol = 1e-6 * SPEED
    moving = np.abs(v[:, axis] - SPEED) < tol
    assert np.all(moving | (np.abs(v[:, axis]) < tol)), v[~moving][:5]
    assert np.abs(np.delete(v, axis, axis=1)).max() < tol
    return np.flatnonzero(moving)


def _step_begins(log: rt.Log) -> np.ndarray:
    """perf_counter_ns at which each step started: its deadline plus its lateness."""
    dt_ns = int(round(log.meta["dt"] * 1e9))
    return log.meta["timing"]["start_ns"] + np.arange(log.steps) * dt_ns + np.round(np.asarray(log["late"]) * 1e9)


def test_keys_move_the_hand_clutch_releases_esc_quits(terminal, tmp_path):
    """W held for 1 s (auto-repeat every 30 ms) moves the hand target +x at the keyboard's
    speed, from no earlier than the first press until REPEAT_HOLD after the last (less the
    loop's longest gap between two steps, which it cannot see within); space releases the
    clutch after that; Esc quits with exit 0 and the session saved; during the run the
    terminal is in cbreak mode (no canonical input, no echo), after it exactly as before."""
    term = terminal()
    term.wait_for("keys:")
    term.wait_for(" | ")   # the status line: the loop runs
    running = termios.tcgetattr(term.slave)
    assert not running[3] & termios.ICANON and not running[3] & termios.ECHO
    first, last = term.hold(b"w", 1.0)
    time.sleep(REPEAT_HOLD + 0.5)
    space = term.keys(b" ")
    time.sleep(0.5)
    term.keys(b"\x1b")
    assert term.finish() == 0, term.text
    assert termios.tcgetattr(term.slave) == term.before
    assert "session saved to session.npz" in term.text
    log = rt.Log.load(tmp_path / "session.npz")
    assert log.meta["stop"]["kind"] == "quit"
    cmd, begin = log["command"], _step_begins(log)
    moving = _moving_steps(log, 0)
    assert len(moving) > 0 and np.abs(log["hand"][-1, 1:]).max() < 1e-9    # only W was pressed
    assert begin[moving[0]] >= first
    assert begin[moving[-1]] >= last + REPEAT_HOLD * 1e9 - np.diff(begin).max()
    assert cmd[0, 0] == 1.0 and cmd[-1, 0] == 0.0
    released = int(np.flatnonzero(cmd[:, 0] == 0.0)[0])
    assert begin[released] >= space and released > moving[-1]   # after the hold, as typed
    assert np.all(cmd[released:, 0] == 0.0)
    assert log.meta["scenario"]["operator"]["type"] == "recorded"


def test_an_isolated_press_moves_for_the_first_hold(terminal, tmp_path):
    """One press of Q (no auto-repeat) moves the target +z at the keyboard's speed for
    FIRST_HOLD: the window that bridges a terminal's auto-repeat delay (the last step that
    moved is no earlier than FIRST_HOLD after the press, less the loop's longest gap between
    two steps)."""
    term = terminal()
    term.wait_for(" | ")
    pressed = term.keys(b"q")
    time.sleep(FIRST_HOLD + 0.5)
    esc = term.keys(b"\x1b")
    assert term.finish() == 0, term.text
    log = rt.Log.load(tmp_path / "session.npz")
    begin = _step_begins(log)
    moving = _moving_steps(log, 2)
    assert len(moving) > 0 and begin[moving[0]] >= pressed and begin[moving[-1]] < esc
    assert begin[moving[-1]] >= pressed + FIRST_HOLD * 1e9 - np.diff(begin).max()


@pytest.mark.parametrize("sig,status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_saves_the_session_and_restores_the_terminal(terminal, tmp_path, sig, status):
    """Ctrl-C (SIGINT: in cbreak mode the terminal still sends it) and SIGTERM stop the
    session: exit 130 / 143, one line saying where, the session saved, the terminal's
    settings restored."""
    term = terminal()
    term.wait_for(" | ")
    term.hold(b"a", 0.3)
    time.sleep(0.2)
    term.proc.send_signal(sig)
    assert term.finish() == status, term.text
    assert termios.tcgetattr(term.slave) == term.before
    lines = [line for line in term.text.splitlines() if line.startswith("redteleop: interrupted")]
    assert len(lines) == 1 and "session saved to session.npz" in lines[0]
    log = rt.Log.load(tmp_path / "session.npz")
    assert log.steps > 0 and log.meta["stop"]["kind"] == "interrupt"
    assert log["hand"][-1, 1] > 0.0 and len(_moving_steps(log, 1)) > 0   # A moved it +y


def test_a_closed_terminal_stops_the_session_safely(terminal, tmp_path):
    """The terminal goes away (its master side closed: reads fail): the keyboard's thread
    reports the error, the loop releases the clutch and holds, the session is saved, and
    one line on stderr says so (exit 1)."""
    term = terminal(pipe_output=True)
    deadline = time.time() + 240
    while termios.tcgetattr(term.slave)[3] & termios.ICANON:   # until cbreak: the keyboard is open
        assert time.time() < deadline and term.proc.poll() is None
        time.sleep(0.05)
    time.sleep(1.0)
    os.close(term.master)
    out, err = term.proc.communicate(timeout=120)
    assert term.proc.returncode == 1, (out, err)
    lines = [line for line in err.decode().splitlines() if line.startswith("redteleop:")]
    assert len(lines) == 1 and "stopped safely" in lines[0] and "session saved to session.npz" in lines[0]
    log = rt.Log.load(tmp_path / "session.npz")
    assert log.meta["stop"]["kind"] == "input" and log["command"][-1, 0] == 0.0
