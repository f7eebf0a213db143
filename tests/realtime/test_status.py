"""The status line of a real-time session (redteleop.realtime.status): it fits the
terminal it is printed in, one column to spare (a carriage return cannot redraw a wrapped
line), and what it gives up first is what a person steers by least."""

from __future__ import annotations

import io
from types import SimpleNamespace

import numpy as np
import pytest

from redteleop.realtime import status as st

M = 3   # the fake's task dimension


class Input:
    """An input device with a long status of its own (the keyboard's, keys held)."""

    def status(self) -> str:
        return "speed 100 cm/s 1.00 rad/s [WASDQE]"


def _runner(engaged: bool, steps: int = 50) -> SimpleNamespace:
    """What status_text reads of a runner, with values as wide as a bad session gives:
    hours in, milliseconds late, hundreds of newtons."""
    dt = 1e-3
    out = {"f_hat": slice(0, 2 * M), "k_f": 2 * M, "kappa": 2 * M + 1}
    row = np.zeros(2 * M + 2)
    row[M:2 * M], row[2 * M], row[2 * M + 1] = 333.3, 0.8, 1.0
    return SimpleNamespace(
        latest=steps - 1, dt=dt, T=np.arange(steps) * dt + 9876.5,
        LATE=np.full(steps, 98_765_000), COMPUTE=np.full(steps, 2_000_000),
        COMMAND=np.tile([1.0 if engaged else 0.0, 0.8, 1.0], (steps, 1)),
        OUT=np.tile(row, (steps, 1)), outputs=out, tele=SimpleNamespace(m=M),
        PLANT={"contact_force": np.full((steps, 3), 577.4)},
        coupling=SimpleNamespace(wrench=np.full(6, 577.4)), input=Input())


@pytest.mark.parametrize("engaged", [True, False])
@pytest.mark.parametrize("columns", [40, 80, 120, 200])
def test_the_line_fits_the_terminal_and_keeps_the_time_and_the_clutch(columns, engaged):
    runner = _runner(engaged)
    full = st.status_text(runner)
    line = st.status_text(runner, columns)
    assert len(line) <= columns - 1, (len(line), line)
    assert "9876.5" in line and ("clutch on" if engaged else "clutch OFF") in line, line
    assert (line == full) == (len(full) <= columns - 1)   # cut only when it has to be


def test_the_least_important_fields_go_first():
    """Narrower terminals lose the input's words, then the loop's lateness, then the
    forces, in that order; a field is never dropped while a less important one is shown."""
    runner = _runner(True)
    order = ["[WASDQE]", "overruns/s", "refl", "k_f"]   # least important first
    widths = range(200, 20, -1)
    gone = {word: next((w for w in widths if word not in st.status_text(runner, w)), 0) for word in order}
    assert list(gone.values()) == sorted(gone.values(), reverse=True), gone
    assert gone["[WASDQE]"] > gone["overruns/s"] > gone["refl"] > gone["k_f"] > 0, gone


def test_a_terminal_line_is_as_wide_as_the_terminal_at_that_moment(monkeypatch):
    """StatusLine reads the terminal's width at each line: the same runner printed in a
    wider window gets a longer line; a sink (no terminal) gets the whole line."""
    runner = _runner(False)
    stream = io.StringIO()
    line = st.StatusLine(stream)
    line._runner = runner
    for columns in (60, 150):
        monkeypatch.setattr(st.shutil, "get_terminal_size", lambda fallback=(80, 24), c=columns: SimpleNamespace(columns=c))
        line._emit(line._text(), end="\n")
    printed = [t.removeprefix("\r").removesuffix("\x1b[K") for t in stream.getvalue().splitlines()]
    assert [len(t) <= c - 1 for t, c in zip(printed, (60, 150))] == [True, True]
    assert len(printed[1]) > len(printed[0])
    seen: list[str] = []
    sink = st.StatusLine(sink=seen.append)
    sink._runner = runner
    sink._emit(sink._text())
    assert seen == [st.status_text(runner)]


def test_a_field_refuses_forms_that_grow():
    with pytest.raises(ValueError, match="longest to the shortest"):
        st.Field(0, "short", "much longer")
