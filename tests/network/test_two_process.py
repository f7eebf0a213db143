"""Two sites as two real OS processes on localhost (``redteleop site slave|master``), no
mock of the socket: a short run saves both logs and merges them; a handshake that differs
(dt, robots) is refused on both sides with the message; wrong key, replay, truncation,
garbage and a stranger's packets are counted and move nothing; a killed master leaves
the slave holding (log saved), and a restarted master re-engages without a torque step;
a key file readable by others is refused. Runs are short (2-6 s at 1 kHz): what is checked
is what the sites did, not how fast (benchmarks/two_process.py measures that)."""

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
#: ms, which neither stops a site (overruns) nor, outside the watchdog's test, holds it.
RELAXED = ("--max-overruns", "1000000", "--timeout", "1.0")
#: Both arms start at home.
HOME = {"initial.master_offset": 0.0, "initial.slave_offset": 0.0}
AT_HOME = tuple(a for key, value in HOME.items() for a in ("--set", f"{key}={value}"))


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "redteleop.cli", *args]


@pytest.fixture(scope="module")
def key(tmp_path_factory) -> Path:
    return keygen(tmp_path_factory.mktemp("key") / "site.key")


def _slave(key: Path, out: Path, duration: float, *extra: str) -> tuple[subprocess.Popen, int]:
    """A slave listening on a free port of 127.0.0.1: (its process, the port)."""
    p = subprocess.Popen(_cli("site", "slave", SCENARIO, "--listen", "127.0.0.1:0", "--key", str(key),
                              "--duration", str(duration), "--out", str(out), "--wait", "120", *RELAXED, *extra),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=ROOT)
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
    # the slave's received stream through an emulated 20 ms channel, the master's as it is
    slave, port = _slave(key, tmp_path / "slave.npz", 3.0, "--delay", "0.02")
    master = _master(key, port, tmp_path / "master.npz", 3.0)
    (rm, _out_m, err_m), (rs, _out_s, err_s) = _wait(master), _wait(slave)
    assert rm == 0 and rs == 0, (err_m, err_s)
    logs = [Log.load(tmp_path / f"{role}.npz") for role in ("master", "slave")]
    for log, role in zip(logs, ("master", "slave")):
        site = log.meta["site"]
        assert site["role"] == role and log.steps == 3000
        assert site["rejected_total"] == 0 and site["lost"] == 0       # localhost: nothing refused, nothing lost
        # the loops start together (the handshake's instant); a loop that fell behind on a
        # loaded machine sends its last packets after the other has stopped
        assert site["received"] >= 2700 and not [e for e in site["events"] if e["kind"] == "hold"]
        assert np.all(np.asarray(log["link_hold"]) == 0.0)
    master_log, slave_log = logs
    # the emulated delay: the master data the slave used is 20 ms old and more (the wire on
    # top; the channel runs in step time, so a loop catching up after a stall sees less)
    age_s, age_m = np.asarray(slave_log["link_age"])[500:], np.asarray(master_log["link_age"])[500:]
    assert np.median(age_s) >= 0.02 and np.median(age_m) < 0.02
    assert slave_log.meta["site"]["channel"]["delay"] == [0.02, 0.02] and master_log.meta["site"]["channel"] is None
    # same machine, same clock: the measured offset is the error of NTP's estimate only
    assert abs(master_log.meta["site"]["clock"]["offset_s"]) < 1e-3
    assert abs(master_log.meta["timing"]["start_ns"] - slave_log.meta["timing"]["start_ns"]) < 1e6
    # what crossed is what the other site had, bit for bit: the master's copy of the slave's
    # state is the slave's own state of a step near (a step of the same instant less the delay
    # on the wire; a loop that fell behind and catches up sees the other's later steps)
    n1 = master_log.teleoperator().n[0]
    held = np.asarray(master_log["q"])[:, n1:]
    own = np.asarray(slave_log["q"])[:, n1:]
    for k in range(1000, 2900, 50):
        assert any(np.array_equal(own[j], held[k]) for j in range(k - 300, min(k + 300, len(own)))), k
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
    # the watchdog at 0.2 s rather than 0.05: a loaded machine's stalls must not hold it
    # before the kill (benchmarks/two_process.py measures the default)
    # the slave runs until told to stop (SIGTERM: its partial log saved, exit 143), however
    # long a loaded machine takes to start the second master
    # Both arms start at home and the operator moves the master slowly (a 2 cm circle at
    # 0.1 Hz, 1.3 cm/s): the clutch's release holds the slave at its reference, which it
    # still travels to, so what the slave moves after the kill is its coordination error
    # ||e2|| then (measured: 7.0 mm at the scenario's 7.9 cm/s), plus its braking
    slow = (*AT_HOME, "--set", "operator.amplitude=[0.0, 0.02, 0.02]", "--set", "operator.frequency=[0.0, 0.1, 0.1]")
    slave, port = _slave(key, tmp_path / "slave.npz", 120.0, "--timeout", "0.2", *slow)
    first = _master(key, port, tmp_path / "m1.npz", 120.0, *slow)
    _running(first)
    time.sleep(3.0)      # the loop starts a second after this line (the handshake's lead)
    first.send_signal(signal.SIGKILL)
    first.wait()
    second = _master(key, port, tmp_path / "m2.npz", 2.0, *slow)
    r2, _, err2 = _wait(second)
    time.sleep(0.5)
    slave.send_signal(signal.SIGTERM)
    rs, _, err_s = _wait(slave)
    assert r2 == 0 and rs == 143, (err2, err_s)
    assert "interrupted" in err_s and "partial log saved" in err_s
    assert not (tmp_path / "m1.npz").exists()   # killed: nothing saved, nothing half-written
    log = Log.load(tmp_path / "slave.npz")
    events = log.meta["site"]["events"]
    kinds = [e["kind"] for e in events]
    assert kinds[:3] == ["hold", "session", "resume"], kinds
    dt = log.meta["dt"]
    hold = next(e for e in events if e["kind"] == "hold")
    resume = next(e for e in events if e["kind"] == "resume")
    k_hold, k_resume = hold["step"], resume["step"]
    assert hold["silent_s"] >= 0.2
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
    # re-engaged without a torque step: the slave's largest step-to-step torque change after
    # the resume is within the largest of the steady run before the kill
    s2 = log.teleoperator().slices[1]
    dtau = np.abs(np.diff(np.asarray(log["tau"])[:, s2], axis=0)).max(axis=1)
    steady = dtau[500:k_hold - 100].max()
    assert dtau[k_resume:k_resume + int(1.0 / dt)].max() <= steady
    assert np.asarray(log["link_hold"])[k_hold + 1:k_resume].min() == 1.0


def test_key_readable_by_others_is_refused(tmp_path):
    path = keygen(tmp_path / "open.key")
    os.chmod(path, 0o644)
    rc = subprocess.run(_cli("site", "slave", SCENARIO, "--key", str(path)), capture_output=True, text=True,
                        env=ENV, cwd=ROOT, timeout=120)
    assert rc.returncode == 2
    lines = rc.stderr.strip().splitlines()
    assert len(lines) == 1 and "permissions 0644" in lines[0] and "chmod 600" in lines[0]
