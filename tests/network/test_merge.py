"""Merging a master site's and a slave site's logs (redteleop.realtime.merge) on the
measured clock offset, with declared site logs: the slave's clock 37.5 ms ahead of the
master's (each site's estimate off by 0.1 ms, with its own sign), the slave's loop started
a chosen number of steps after (or before) the master's. Every value of every row
names its site and its row, so where each merged row comes from is checked exactly."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop as rt
from redteleop.errors import LogError
from redteleop.realtime.merge import merge, offset_ns
from redteleop.sim.simulation import Log
from tests.network.fakes import OFFSET_NS

DT = 1e-3
DT_NS = 1_000_000
START_M = 5_000_000_000          # the master's step 0 on its own clock (ns)
#: Each site's estimate of the other's clock (s): the master's is the slave's minus its own,
#: the slave's the master's minus its own; both 0.1 ms off, in opposite directions.
EST_M, EST_S = (OFFSET_NS - 100_000) * 1e-9, -(OFFSET_NS + 100_000) * 1e-9
PER_SITE = ("late", "compute", "control", "link_delay", "link_age", "link_rtt", "link_offset", "link_hold", "link_rx",
            "link_lost", "link_rejected")


@pytest.fixture(scope="module")
def tele():
    return rt.Teleoperator("panda", "panda")


#: The logged keys and their columns: joint space (N), task space (K, m per arm), the
#: master's reflected force (m), a scalar (""), or a number of columns.
KEYS = {"q": "N", "v": "N", "F": "N", "tau": "N", "F_hat": "N", "e_T": "K", "x": "K", "kappa": "",
        "E_site": 2, "f_reflected": "m", "contact_force": 3, **dict.fromkeys(PER_SITE, "")}


def _value(site, key, row):
    """The value every column of ``key`` holds in ``row`` of ``site``'s log (0: master, 1: slave)."""
    return 10_000.0 * (site + 1) + 100.0 * (sorted(KEYS).index(key) + 1) + 0.001 * row


def _log(tele, site, steps, start_ns, estimate, samples=16, dt=DT, session="00000000000000aa"):
    role = ("master", "slave")[site]
    width = {"N": tele.nv, "K": 2 * tele.m, "m": tele.m, "": None}
    rows = {"t": np.arange(steps) * dt}
    for key, kind in KEYS.items():
        if (key == "f_reflected" and site == 1) or (key == "contact_force" and site == 0):
            continue   # what only one site logs
        cols = width.get(kind, kind) if isinstance(kind, str) else kind
        column = np.array([_value(site, key, r) for r in range(steps)])
        rows[key] = column if cols is None else np.repeat(column[:, None], cols, axis=1)
    meta = {"dt": dt, "teleoperator": {"task": tele.task}, "robot_files": {"master": "m", "slave": "s"},
            "controller": "RedundantTeleopController", "timing": {"start_ns": int(start_ns)},
            "site": {"role": role, "session": session,
                     "clock": {"offset_s": estimate, "rtt_s": 2e-4, "samples": samples}}}
    return Log(rows, meta, tele)


def _pair(tele, late_steps, steps_m=60, steps_s=70, samples=(16, 16)):
    """Logs of a slave whose step 0 came ``late_steps`` steps after the master's in true
    time (its clock reading OFFSET_NS ahead)."""
    start_s = START_M + int(round(late_steps * DT_NS)) + OFFSET_NS
    return (_log(tele, 0, steps_m, START_M, EST_M, samples[0]),
            _log(tele, 1, steps_s, start_s, EST_S, samples[1]))


@pytest.mark.parametrize("samples, want", [((16, 16), OFFSET_NS), ((16, 0), OFFSET_NS - 100_000),
                                           ((0, 16), OFFSET_NS + 100_000), ((0, 0), 0)])
def test_offset_is_the_slaves_clock_minus_the_masters(tele, samples, want):
    """The master's estimate is the slave's clock minus its own, the slave's the reverse:
    the offset is their mean with the slave's negated, one alone when the other site
    measured nothing, 0 when neither did."""
    master, slave = _pair(tele, 0, samples=samples)
    assert abs(offset_ns(master, slave) - want) < 1e-6


@pytest.mark.parametrize("late, steps_s", [(3, 70), (-4, 70), (-4, 50), (2.4, 70), (2.6, 70), (0, 60)])
def test_rows_land_where_the_offset_puts_them(tele, late, steps_s):
    """Master row i started at START_M + i dt (its clock), slave row j at its start + j dt
    (its clock, 37.5 ms ahead): on one clock the slave's row nearest master row i is
    j = i - round(late). The merged rows are the overlap, each arm's from its own site at
    that pairing; the per-site columns are (master, slave); age and lost follow TwoSites
    (master -> slave at the slave, slave -> master at the master); q_recv / v_recv each arm as
    the other site held it."""
    steps_m = 60
    master, slave = _pair(tele, late, steps_m, steps_s)
    shift = -int(round(late))                 # the slave's row of master row 0
    i0, i1 = max(0, -shift), min(steps_m, steps_s - shift)
    run = merge(master, slave)
    rm, rs = np.arange(i0, i1), np.arange(i0, i1) + shift
    assert run.steps == i1 - i0
    assert run.meta["merge"]["shift_steps"] == shift
    assert run.meta["merge"]["master_rows"] == [i0, i1] and run.meta["merge"]["slave_rows"] == [i0 + shift, i1 + shift]
    assert abs(run.meta["merge"]["offset_s"] - OFFSET_NS * 1e-9) < 1e-12
    assert np.array_equal(run["t"], np.asarray(master["t"])[rm])

    def col(site, key, rows):
        return np.array([_value(site, key, r) for r in rows])

    s1, s2, m = *tele.slices, tele.m
    for key in ("q", "v", "F", "tau", "F_hat"):
        assert np.array_equal(run[key][:, s1], np.repeat(col(0, key, rm)[:, None], 7, axis=1)), key
        assert np.array_equal(run[key][:, s2], np.repeat(col(1, key, rs)[:, None], 7, axis=1)), key
    for key in ("e_T", "x"):
        assert np.array_equal(run[key][:, :m], np.repeat(col(0, key, rm)[:, None], m, axis=1)), key
        assert np.array_equal(run[key][:, m:], np.repeat(col(1, key, rs)[:, None], m, axis=1)), key
    assert np.array_equal(run["kappa"], col(1, "kappa", rs))            # the rest: the slave's, where the task is
    assert np.array_equal(run["contact_force"][:, 0], col(1, "contact_force", rs))
    assert np.array_equal(run["f_reflected"][:, 0], col(0, "f_reflected", rm))
    for key in PER_SITE:
        assert np.array_equal(run[key], np.stack([col(0, key, rm), col(1, key, rs)], axis=1)), key
    assert np.array_equal(run["E_in"], np.stack([col(0, "E_site", rm), col(1, "E_site", rs)], axis=1))
    assert np.array_equal(run["E_out"], run["E_in"])                   # both columns of E_site hold one value
    assert np.array_equal(run["age"], np.stack([col(1, "link_age", rs), col(0, "link_age", rm)], axis=1))
    assert np.array_equal(run["lost"], np.stack([col(1, "link_lost", rs), col(0, "link_lost", rm)], axis=1))
    assert np.array_equal(run["q_recv"][:, s1], np.repeat(col(1, "q", rs)[:, None], 7, axis=1))
    assert np.array_equal(run["q_recv"][:, s2], np.repeat(col(0, "q", rm)[:, None], 7, axis=1))
    assert np.array_equal(run["v_recv"][:, s1], np.repeat(col(1, "v", rs)[:, None], 7, axis=1))
    assert run.meta["steps"] == run.steps and run.meta["t0"] == run["t"][0] and run.meta["controller"] == "TwoProcesses"


def test_energies_split_into_in_and_out(tele):
    """E_site is (E_in, E_out) of each site's port: E_in's columns are the two sites' first
    column, E_out's their second."""
    master, slave = _pair(tele, 0)
    for log, (e_in, e_out) in ((master, (1.0, 2.0)), (slave, (3.0, 4.0))):
        log._arrays["E_site"] = np.tile([e_in, e_out], (log.steps, 1)) * np.arange(1, log.steps + 1)[:, None]
    run = merge(master, slave)
    k = np.arange(1, run.steps + 1)
    assert np.array_equal(run["E_in"], np.stack([1.0 * k, 3.0 * k], axis=1))
    assert np.array_equal(run["E_out"], np.stack([2.0 * k, 4.0 * k], axis=1))


def test_merge_refuses_logs_of_another_run(tele):
    master, slave = _pair(tele, 0)
    with pytest.raises(LogError, match="not the log of a master site.*it is the slave's"):
        merge(slave, slave)
    with pytest.raises(LogError, match="dt = 0.002 s, the master's is 0.001 s"):
        merge(master, _log(tele, 1, 70, START_M + OFFSET_NS, EST_S, dt=0.002))
    far = _pair(tele, 60)      # the slave started as the master's 60 steps ended
    with pytest.raises(LogError, match=r"do not overlap in time \(the slave's steps are -60 steps"):
        merge(*far)
    edge = merge(*_pair(tele, 59))            # one row in common: merged
    assert edge.steps == 1 and edge.meta["merge"]["master_rows"] == [59, 60]
    assert merge(master, _log(tele, 1, 70, START_M + OFFSET_NS, EST_S, session="bb")).meta["merge"][
        "sessions_agree"] is False
