"""Two sites as two real OS processes on localhost (``redteleop site slave|master``), no
mock of the socket: a short run saves both logs and merges them; a handshake that differs
(dt, robots) is refused on both sides with the message; wrong key, replay, truncation,
garbage and a stranger's packets are counted and move nothing; a killed master leaves
the slave holding (log saved), and a restarted master re-engages without a torque step;
a key file readable by others is refused. Runs are short (2-6 s at 1 kHz): what is checked
is what the sites did, not how fast (benchmarks/two_process.py measures that). A site may
run slower than real time (a loaded machine, or the numpy law: REDTELEOP_NUMBA=0): the
checks bound what crossed by the steps' own times (both sites' step times are logged on the
one monotonic clock of this machine), and the kill test waits for the slave's steps, which
it reads from the slave process, not for the wall clock."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from redteleop.network import handshake as hs
from redteleop.network import packets as pk
from redteleop.network.keys import keygen, load_key
from redteleop.network.transport import UdpTransport
from redteleop.realtime.site import build_site, site_extra
from redteleop.sim import scenario as scn
from redteleop.sim.simulation import Log
from tests.paths import ROOT

SCENARIO = "free-motion"
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}
#: The logic is checked here, not the timing: a loaded machine may stall a loop for tens of
#: ms, which neither stops a site (overruns) nor, outside the watchdog's test, holds it; a
#: site that lags the other by seconds is not stopped as if its peer were gone (the tests
#: where it is gone give --peer-timeout after these); and the loops keep the normal
#: scheduler (a loop behind its period at SCHED_FIFO never sleeps: it would take a core).
RELAXED = ("--max-overruns", "1000000", "--timeout", "1.0", "--peer-timeout", "600", "--priority", "0")
#: Both arms start at home.
HOME = {"initial.master_offset": 0.0, "initial.slave_offset": 0.0}
AT_HOME = tuple(a for key, value in HOME.items() for a in ("--set", f"{key}={value}"))


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "redteleop.cli", *args]


#: ``python -c OBSERVED STEPFILE site ...``: the command line as it is, whose real-time loop
#: also writes its number of completed steps into STEPFILE (one int64): what a test waits on
#: when it needs the site to have run some steps, whatever its pace.
OBSERVED = """
import sys
import numpy as np
from redteleop.cli import main
from redteleop.realtime import site
steps = np.memmap(sys.argv[1], dtype=np.int64, mode="r+", shape=(1,))
class Observed(site.RealtimeRunner):
    def __init__(self, *args, after_step=None, **kw):
        def counted(k, t, q, v, tau):
            after_step(k, t, q, v, tau)
            steps[0] = k + 1
        super().__init__(*args, after_step=counted, **kw)
site.RealtimeRunner = Observed
sys.exit(main(sys.argv[2:]))
"""


class StepCounter:
    """The completed steps of an observed site (:data:`OBSERVED`)."""

    def __init__(self, path: Path):
        self.path = path
        np.zeros(1, dtype=np.int64).tofile(path)
        self._steps = np.memmap(path, dtype=np.int64, mode="r", shape=(1,))

    def __int__(self) -> int:
        return int(self._steps[0])

    def wait_for(self, steps: int, proc: subprocess.Popen, timeout: float = 600.0) -> None:
        deadline = time.monotonic() + timeout
        while int(self) < steps:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"the site stopped or stalled at step {int(self)} (waited for {steps})")
            time.sleep(0.05)


def _step_times(log: Log) -> tuple[np.ndarray, np.ndarray]:
    """When each step began and ended (ns of perf_counter_ns, the same clock for both
    processes on one machine): its deadline start_ns + k dt plus its lateness, plus its
    compute time."""
    dt_ns = int(round(log.meta["dt"] * 1e9))
    begin = log.meta["timing"]["start_ns"] + np.arange(log.steps) * dt_ns + np.round(np.asarray(log["late"]) * 1e9)
    return begin, begin + np.round(np.asarray(log["compute"]) * 1e9)


@pytest.fixture(scope="module")
def key(tmp_path_factory) -> Path:
    return keygen(tmp_path_factory.mktemp("key") / "site.key")


def _slave(key: Path, out: Path, duration: float, *extra: str,
           observed: StepCounter | None = None) -> tuple[subprocess.Popen, int]:
    """A slave listening on a free port of 127.0.0.1: (its process, the port); ``observed``:
    it counts its steps there."""
    args = ("site", "slave", SCENARIO, "--listen", "127.0.0.1:0", "--key", str(key), "--duration", str(duration),
            "--out", str(out), "--wait", "120", *RELAXED, *extra)
    cmd = _cli(*args) if observed is None else [sys.executable, "-c", OBSERVED, str(observed.path), *args]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=ROOT)
    assert p.stdout is not None
    deadline = time.monotonic() + 300   # a cold numba cache compiles first
    while time.monotonic() < deadline:
        line = p.stdout.readline()
        if not line:
            raise AssertionError(f"the slave stopped before listening: {p.stderr.read() if p.stderr else ''}")
        found = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
        if found:
            return p, int(found.group(1))
    raise AssertionError("the slave did not listen")


def _master(key: Path, port: int, out: Path, duration: float, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(_cli("site", "master", SCENARIO, "--connect", f"127.0.0.1:{port}", "--key", str(key),
                                 "--duration", str(duration), "--out", str(out), "--wait", "120", *RELAXED,
                                 *extra),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=ROOT)


def _running(p: subprocess.Popen) -> None:
    """Wait until a master has connected and runs (its line on stdout)."""
    assert p.stdout is not None
    while True:
        line = p.stdout.readline()
        if not line:
            raise AssertionError(f"the master stopped: {p.stderr.read() if p.stderr else ''}")
        if "running" in line:
            return


def _wait(p: subprocess.Popen, timeout: float = 300) -> tuple[int, str, str]:
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def _tool(log: Log, arm: int) -> np.ndarray:
    """The arm's tool point (m) per row: the log's derived task coordinates."""
    m = log.teleoperator().m
    x = np.asarray(log["x"])
    return x[:, :3] if arm == 0 else x[:, m:m + 3]


def test_run_saves_both_logs_and_merges(key, tmp_path):
    """Both sites run 3000 steps and save; every packet the other site sent while this one
    still ran arrived (localhost: nothing refused, nothing lost) and no watchdog held before
    the other had stopped; the slave's stream through an emulated 20 ms channel is that
    much older, the master's as old as the wire and the slave's last step; what crossed is
    the other site's state bit for bit; the clock offset is within NTP's bound; the merged
    log is the two sites' rows."""
    # the slave's received stream through an emulated 20 ms channel, the master's as it is
    slave, port = _slave(key, tmp_path / "slave.npz", 3.0, "--delay", "0.02")
    master = _master(key, port, tmp_path / "master.npz", 3.0)
    (rm, _out_m, err_m), (rs, _out_s, err_s) = _wait(master), _wait(slave)
    assert rm == 0 and rs == 0, (err_m, err_s)
    logs = [Log.load(tmp_path / f"{role}.npz") for role in ("master", "slave")]
    times = [_step_times(log) for log in logs]
    # same machine, same clock: each site's offset estimate is off by at most half its round
    # trip (NTP); the bound enters the ages below, which each site reads on its estimate
    rtt_ns = []
    for log in logs:
        clock = log.meta["site"]["clock"]
        assert clock["samples"] > 0 and abs(clock["offset_s"]) <= clock["rtt_s"] / 2 + 1e-9, clock
        rtt_ns.append(clock["rtt_s"] * 1e9)
    for i, (log, role) in enumerate(zip(logs, ("master", "slave"))):
        site = log.meta["site"]
        assert site["role"] == role and log.steps == 3000 and site["sent"] == 3000
        assert site["rejected_total"] == 0 and site["lost"] == 0       # localhost: nothing refused, nothing lost
        # a packet is sent within its step: the other's packets of the steps that ended before
        # this site's last step began (less 0.1 s for the kernel to deliver) were received; a
        # loop that fell behind sends its last packets after the other has stopped
        (begin, _), (_, peer_end) = times[i], times[1 - i]
        assert np.count_nonzero(peer_end < begin[-1] - 1e8) <= site["received"] <= 3000
        # the watchdog held only once the other site's loop had ended
        holds = [e for e in site["events"] if e["kind"] == "hold"]
        assert all(e["time_ns"] > peer_end[-1] for e in holds), (holds, peer_end[-1])
        first_hold = holds[0]["step"] if holds else log.steps
        assert np.all(np.asarray(log["link_hold"])[:first_hold] == 0.0)
    master_log, slave_log = logs
    (begin_m, end_m), (begin_s, end_s) = times
    age_s, age_m = np.asarray(slave_log["link_age"]), np.asarray(master_log["link_age"])
    assert slave_log.meta["site"]["channel"]["delay"] == [0.02, 0.02] and master_log.meta["site"]["channel"] is None
    # the emulated delay (20 steps, in step time): the master data the slave used at step k
    # was read from the socket at step k - 20 or before, so it is at least that old
    k = np.arange(500, 3000)
    assert np.all(age_s[k] >= (begin_s[k] - end_s[k - 20] - rtt_ns[1] / 2) * 1e-9)
    assert np.median(age_s[k]) >= 0.02
    # the loops start together (the handshake's instant)
    assert abs(master_log.meta["timing"]["start_ns"] - slave_log.meta["timing"]["start_ns"]) < 1e6
    # what crossed is what the other site had, bit for bit, and the newest it had: the
    # master's copy of the slave's state at step k is the slave's own state of a step that
    # began before the master's step k ended and no older than the last slave step that
    # ended 0.1 s before the master's began (the master's data: as old as that, no more)
    n1 = master_log.teleoperator().n[0]
    held = np.asarray(master_log["q"])[:, n1:]
    own = np.asarray(slave_log["q"])[:, n1:]
    for k in range(1000, 3000, 50):
        lo = max(int(np.count_nonzero(end_s < begin_m[k] - 1e8)) - 1, 0)
        hi = int(np.count_nonzero(begin_s < end_m[k]))
        assert any(np.array_equal(own[j], held[k]) for j in range(lo, hi)), (k, lo, hi)
        assert age_m[k] <= (end_m[k] - begin_s[lo] + rtt_ns[0] / 2) * 1e-9, (k, age_m[k])
    rc = subprocess.run(_cli("merge", str(tmp_path / "master.npz"), str(tmp_path / "slave.npz"), "--out",
                             str(tmp_path / "run.npz")), capture_output=True, text=True, env=ENV, cwd=ROOT)
    assert rc.returncode == 0, rc.stderr
    run = Log.load(tmp_path / "run.npz")
    shift = run.meta["merge"]["shift_steps"]
    assert abs(shift) <= 2 and run.steps == 3000 - abs(shift)
    s1, s2 = run.teleoperator().slices
    i0 = run.meta["merge"]["master_rows"][0]
    assert np.array_equal(run["q"][:, s1], np.asarray(master_log["q"])[i0:i0 + run.steps, s1])
    assert np.array_equal(run["q"][:, s2], np.asarray(slave_log["q"])[i0 + shift:i0 + shift + run.steps, s2])
    assert run["late"].shape == (run.steps, 2) and run["age"].shape == (run.steps, 2)
    for verb in (("summary", str(tmp_path / "run.npz")),
                 ("plot", str(tmp_path / "run.npz"), "--out", str(tmp_path / "run.png"))):
        rc = subprocess.run(_cli(*verb), capture_output=True, text=True, env=ENV, cwd=ROOT)
        assert rc.returncode == 0, rc.stderr
    assert (tmp_path / "run.png").stat().st_size > 0


def test_handshake_mismatch_refused_on_both_sides(key, tmp_path):
    slave, port = _slave(key, tmp_path / "slave.npz", 2.0)
    master = _master(key, port, tmp_path / "master.npz", 2.0, "--dt", "0.002")
    (rm, _, err_m), (rs, _, err_s) = _wait(master), _wait(slave)
    assert rm == 2 and rs == 2
    for err in (err_m, err_s):
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "dt: slave 0.001 s, master 0.002 s" in lines[0], err
    assert not (tmp_path / "master.npz").exists() and not (tmp_path / "slave.npz").exists()
    # another robot (a copy of the Panda under another name: the same kernel sizes)
    other = tmp_path / "panda2.toml"
    text = (ROOT / "robots" / "panda.toml").read_text()
    other.write_text(re.sub(r'(?m)^name\s*=\s*"panda"', 'name = "panda2"', text))
    slave, port = _slave(key, tmp_path / "slave.npz", 2.0)
    master = _master(key, port, tmp_path / "master.npz", 2.0, "--slave", str(other))
    (rm, _, err_m), (rs, _, err_s) = _wait(master), _wait(slave)
    assert rm == 2 and rs == 2
    for err in (err_m, err_s):
        assert "slave robot: slave panda, master panda2" in err, err


def test_bad_packets_counted_and_harmless(key, tmp_path):
    """The test is the master (the library's handshake, a real socket): it sends the
    slave valid packets of a master at rest, and among them packets of another key,
    replays, truncations, garbage, a wrong payload size and a stranger's packets. Each is
    counted under its cause; the slave stays where it is."""
    # both arms start at home (no offset for the slave to close): a slave that moves was moved
    # by a packet
    slave, port = _slave(key, tmp_path / "slave.npz", 3.5, *AT_HOME)
    setup = build_site("master", scn.apply_settings(scn.load_scenario(SCENARIO), HOME))["setup"]
    k = load_key(key)
    me, stranger = UdpTransport(("127.0.0.1", 0)), UdpTransport(("127.0.0.1", 0))
    peer = me.resolve("127.0.0.1", port)
    shake = hs.connect(me, k, hs.site_info(setup.controller, setup.q0, site_extra(setup)), peer, 60.0)
    n1 = setup.tele.n[0]
    state = np.concatenate([setup.q0[:n1], np.zeros(n1), [0.0, 1.0, 0.0]])
    rng = np.random.default_rng(1)
    sent = {"tag": 0, "replay": 0, "length": 0, "short": 0, "magic": 0, "size": 0, "address": 0}
    while time.perf_counter_ns() < shake.start_ns:
        time.sleep(1e-3)
    seq, last = 0, b""
    # 2 s of a 1 kHz master, then silence: everything sent arrives 1.5 s before the slave stops
    for step in range(2000):
        deadline = shake.start_ns + step * 1_000_000
        while time.perf_counter_ns() < deadline:
            time.sleep(2e-4)
        state[-1] = step * 1e-3
        raw = pk.encode(k, pk.DATA, shake.session, seq, time.perf_counter_ns(), 0, 0,
                        memoryview(state).cast("B"))
        seq += 1
        me.send(raw, peer)
        bad = step % 10
        if bad == 1:
            me.send(pk.encode(bytes(32), pk.DATA, shake.session, seq + 5, 1, 0, 0, memoryview(state).cast("B")), peer)
            sent["tag"] += 1
        elif bad == 2 and last:
            me.send(last, peer)
            sent["replay"] += 1
        elif bad == 3:
            me.send(raw[:-int(rng.integers(1, 40))], peer)
            sent["length"] += 1
        elif bad == 4:
            me.send(bytes(int(rng.integers(0, 60))), peer)
            sent["short"] += 1
        elif bad == 5:
            me.send(rng.bytes(int(rng.integers(80, 400))), peer)
            sent["magic"] += 1
        elif bad == 6:
            me.send(pk.encode(k, pk.DATA, shake.session, seq, 1, 0, 0, memoryview(state[:-1]).cast("B")), peer)
            seq += 1
            sent["size"] += 1
        elif bad == 7:
            stranger.send(raw, peer)
            sent["address"] += 1
        last = raw
    rs, _, err = _wait(slave)
    me.close()
    stranger.close()
    assert rs == 0, err
    log = Log.load(tmp_path / "slave.npz")
    site = log.meta["site"]
    # random garbage may start with the magic by chance: never; a garbage of 80+ bytes is refused at its magic
    assert site["rejected"] == {cause: count for cause, count in sent.items() if count}
    tool = _tool(log, 1)
    assert np.abs(tool - tool[0]).max() < 1e-3    # a master at rest: the slave holds its start within 1 mm


def test_killed_master_slave_holds_then_restart_reengages(key, tmp_path):
    # the watchdog at 0.2 s rather than 0.05 (benchmarks/two_process.py measures the default):
    # a loaded machine's stalls should not hold it before the kill; one that does (a master
    # silent for 0.2 s) must have resumed, and the hold checked is the kill's
    # the slave runs until told to stop (SIGTERM: its partial log saved, exit 143), however
    # long a loaded machine takes to start the second master; the test waits for the
    # slave's steps (it counts them: OBSERVED), so that the log holds a steady run before
    # the kill (2 s of steps, as the master's operator has long ramped up) and a hold of 0.6 s
    # and more before the restart, at any pace
    # Both arms start at home and the operator moves the master slowly (a 2 cm circle at
    # 0.1 Hz, 1.3 cm/s): the clutch's release holds the slave at its reference, which it
    # still travels to, so what the slave moves after the kill is its coordination error
    # ||e2|| then (measured: 7.0 mm at the scenario's 7.9 cm/s), plus its braking
    timeout = 0.2
    slow = (*AT_HOME, "--set", "operator.amplitude=[0.0, 0.02, 0.02]", "--set", "operator.frequency=[0.0, 0.1, 0.1]")
    steps = StepCounter(tmp_path / "slave.steps")
    slave, port = _slave(key, tmp_path / "slave.npz", 120.0, "--timeout", str(timeout), *slow, observed=steps)
    first = _master(key, port, tmp_path / "m1.npz", 120.0, *slow)
    _running(first)
    steps.wait_for(2000, slave)
    first.send_signal(signal.SIGKILL)
    first.wait()
    # the hold comes after `timeout` s of silence (at most 200 steps at the pace of real time,
    # fewer behind it, plus what a loop catches up), then 0.6 s of it is checked
    steps.wait_for(int(steps) + 2000, slave)
    # the second master runs until the slave has stepped through its re-engagement (its
    # loop starts at most the handshake's lead, 1000 steps, after this line, then the clutch
    # ramp), then stops on SIGTERM like the slave (its partial log saved, exit 143)
    second = _master(key, port, tmp_path / "m2.npz", 120.0, *slow)
    _running(second)
    steps.wait_for(int(steps) + 2500, slave)
    second.send_signal(signal.SIGTERM)
    r2, _, err2 = _wait(second)
    time.sleep(0.5)
    slave.send_signal(signal.SIGTERM)
    rs, _, err_s = _wait(slave)
    assert r2 == 143 and rs == 143, (err2, err_s)
    assert "interrupted" in err_s and "partial log saved" in err_s and "partial log saved" in err2
    assert Log.load(tmp_path / "m2.npz").meta["stop"]["kind"] == "interrupt"
    assert not (tmp_path / "m1.npz").exists()   # killed: nothing saved, nothing half-written
    log = Log.load(tmp_path / "slave.npz")
    events = log.meta["site"]["events"]
    kinds = [e["kind"] for e in events]
    i = kinds.index("session")   # the second master's first packet
    assert kinds[i - 1:i + 2] == ["hold", "session", "resume"], kinds
    assert all(kinds[j + 1] == "resume" for j in range(i - 1) if kinds[j] == "hold"), kinds
    dt = log.meta["dt"]
    hold, resume = events[i - 1], events[i + 1]
    k_hold, k_resume = hold["step"], resume["step"]
    assert hold["silent_s"] >= timeout and 2000 <= k_hold and k_hold + 700 < k_resume
    # held: the slave's tool moves less than 5 mm from the hold on, and is at rest 0.5 s later
    tool = _tool(log, 1)
    moved = np.linalg.norm(tool[k_hold:k_resume] - tool[k_hold], axis=1)
    assert moved.max() < 5e-3, (moved.max(), np.linalg.norm(log["e_T"][k_hold, 3:6]))
    # braked 0.5 s after the hold: its speed (averaged over 0.1 s, above the sgn observers'
    # chatter) is below a fifth of the master's 1.3 cm/s (measured 1.5 mm/s); what it still
    # moves is the creep to its held reference, bounded by ||e2|| then (e2 decays over ~1 s)
    rest, window = int(round(0.5 / dt)), int(round(0.1 / dt))
    after = tool[k_hold + rest:k_resume]
    mean_speed = np.linalg.norm(after[window:] - after[:-window], axis=1).max() / (window * dt)
    assert mean_speed < 0.2 * 2 * np.pi * 0.1 * 0.02, mean_speed
    e2_then = np.linalg.norm(np.asarray(log["e_T"])[k_hold + rest, 3:6])
    drift = np.linalg.norm(after - after[0], axis=1).max()
    assert drift < e2_then + 5e-4, (drift, e2_then)
    # re-engaged without a torque step: the slave's step-to-step torque change at the switch
    # to the new master (whose first state is 2 cm and more from the old one's last) is
    # within the largest of the steady run before the kill, and the coupling kappa comes
    # back from 0 along the clutch ramp, never faster than the ramp's steepest (35/16 per
    # ramp, the septic's), to 1 after it. (Later in the ramp the torque's steps follow the
    # new master's packets, which a loop slower than the other receives in bunches: a
    # machine's pace, not the re-engagement.)
    s2 = log.teleoperator().slices[1]
    dtau = np.abs(np.diff(np.asarray(log["tau"])[:, s2], axis=0)).max(axis=1)
    steady = dtau[500:k_hold - 100].max()
    assert dtau[k_resume - 1:k_resume + 10].max() <= steady
    ramp = int(round(log.meta["clutch_ramp"] / dt))
    kappa = np.asarray(log["kappa"])
    assert kappa[k_resume - 1] == 0.0 and np.all(kappa[k_resume + ramp + 1:k_resume + ramp + 100] == 1.0)
    assert np.all(np.diff(kappa[k_resume - 1:k_resume + ramp + 1]) >= 0.0)
    assert np.diff(kappa[k_resume - 1:k_resume + ramp + 1]).max() <= 35 / 16 / ramp * (1 + 1e-9)
    assert np.asarray(log["link_hold"])[k_hold + 1:k_resume].min() == 1.0


def test_key_readable_by_others_is_refused(tmp_path):
    path = keygen(tmp_path / "open.key")
    os.chmod(path, 0o644)
    rc = subprocess.run(_cli("site", "slave", SCENARIO, "--key", str(path)), capture_output=True, text=True,
                        env=ENV, cwd=ROOT, timeout=120)
    assert rc.returncode == 2
    lines = rc.stderr.strip().splitlines()
    assert len(lines) == 1 and "permissions 0644" in lines[0] and "chmod 600" in lines[0]
