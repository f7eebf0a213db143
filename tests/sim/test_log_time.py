"""A log's time axis: the time vector ``Log.load`` accepts (finite, strictly increasing;
every other one refused with a LogError naming the file)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from redteleop import Log, LogError

ROWS = 12
NV = 4


def saved(tmp_path: Path, t) -> Path:
    """A log of len(t) rows with every required array, saved by the library's own writer
    (which checks nothing about t: the check is the reader's)."""
    t = np.asarray(t, dtype=float)
    rng = np.random.default_rng(0)
    arrays = {"t": t, **{k: rng.standard_normal((len(t), NV)) for k in ("q", "v", "tau", "F")}}
    return Log(arrays, {"dt": 1e-3}).save(tmp_path / "log.npz")


def steady(rows: int = ROWS) -> np.ndarray:
    return np.arange(rows) * 1e-3


def with_(t: np.ndarray, **rows) -> np.ndarray:
    t = t.copy()
    for k, v in rows.items():
        t[int(k[1:])] = v
    return t


T = steady()
MALFORMED = {
    "repeated first": with_(T, r1=T[0]),
    "repeated middle": with_(T, r6=T[5]),
    "repeated last": with_(T, r11=T[10]),
    "reversed": T[::-1].copy(),
    "one step back": with_(T, r6=T[5] - 1e-4),
    "constant": np.full(ROWS, 0.25),
    "two rows, repeated": np.array([0.5, 0.5]),
    "nan first": with_(T, r0=np.nan),
    "nan middle": with_(T, r6=np.nan),
    "nan last": with_(T, r11=np.nan),
    "inf last": with_(T, r11=np.inf),
    "-inf first": with_(T, r0=-np.inf),
    "inf first": with_(T, r0=np.inf),
}


@pytest.mark.parametrize("name", list(MALFORMED))
def test_a_malformed_time_vector_is_refused(tmp_path, name):
    """Row k is the state at t_k: two rows at one time, time running back, or a time that
    is not a number make every rate of the log (diff(x) / diff(t)) infinite or meaningless."""
    path = saved(tmp_path, MALFORMED[name])
    with pytest.raises(LogError) as err:
        Log.load(path)
    assert str(path) in str(err.value) and "'t' is not finite and strictly increasing" in str(err.value)


@pytest.mark.parametrize("t", [
    np.cumsum(np.random.default_rng(3).uniform(1e-4, 1e-2, ROWS)),   # uneven steps
    np.array([0.0, 1e-9, 1.0, 1.0 + 1e-9, 2e3]),                     # steps nine decades apart
    np.array([-5.0, -1.0, 0.0, 3.0]),                                # a run that starts before 0
    np.nextafter(0.0, 1.0) * np.arange(6),                           # the smallest steps there are
    np.array([7.0]),                                                 # one row: nothing to compare
], ids=["uneven", "decades", "negative start", "denormal steps", "one row"])
def test_an_increasing_time_vector_is_accepted_as_it_is(tmp_path, t):
    """Strictly increasing is all the reader asks: uneven steps (a run logged with a
    changing dt, or cut and merged) load, bit for bit."""
    assert np.array_equal(Log.load(saved(tmp_path, t))["t"], t)
