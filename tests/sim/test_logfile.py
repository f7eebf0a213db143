"""Log files: saved atomically (an interrupted or concurrent save never leaves a corrupt
file) and loaded with every damage refused by one LogError naming the file and the fault,
in bounded memory (headers checked before anything is inflated)."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from redteleop import Log, LogError
from redteleop.sim import logfile
from tests.paths import ROOT

NV, M = 14, 3
BASES = [np.eye(4).tolist(), np.eye(4).tolist()]
TELE = {"master": "panda.toml", "slave": "panda.toml", "task": "position", "bases": BASES}


def synthetic(rows: int, seed: int = 0) -> Log:
    """A log with every required array and the derived ones (so save derives nothing)."""
    rng = np.random.default_rng(seed)
    arrays = {"t": np.arange(rows) * 1e-3, **{k: rng.standard_normal((rows, NV)) for k in ("q", "v", "tau", "F")},
              **{k: rng.standard_normal((rows, 2 * M)) for k in ("x", "F_T", "F_T_bar", "xdot")}}
    return Log(arrays, {"dt": 1e-3, "teleoperator": TELE, "seed": seed})


def write_npz(path: Path, meta, **arrays) -> Path:
    """An npz written by hand (numpy's own writer), to forge damaged logs."""
    with open(path, "wb") as fh:
        np.savez(fh, __meta__=np.array(meta if isinstance(meta, str) else json.dumps(meta)), **arrays)
    return path


def assert_log_error(path: Path, *parts: str, load=Log.load) -> str:
    with pytest.raises(LogError) as err:
        load(path)
    msg = str(err.value)
    for part in (str(path), *parts):
        assert part in msg, f"{part!r} not in {msg!r}"
    return msg


@pytest.fixture
def good(tmp_path) -> Path:
    return synthetic(50).save(tmp_path / "good.npz")


def test_round_trip_records_the_layout(good):
    """save writes each array's shape and dtype into the metadata; load checks against
    it and gives the arrays back bit for bit."""
    back = Log.load(good)
    ref = synthetic(50)
    for key in ref:
        assert np.array_equal(back[key], ref[key]), key
    assert back.meta["arrays"]["q"] == [[50, NV], "<f8"]
    assert Log.load_meta(good)["seed"] == 0


def test_compressed_save_is_smaller_and_equal(tmp_path):
    log = synthetic(200)
    log._arrays["F"][:] = 0.0  # a free-motion run: F is all zeros, deflate shrinks it
    plain = log.save(tmp_path / "plain.npz")
    small = log.save(tmp_path / "small.npz", compress=True)
    assert small.stat().st_size < plain.stat().st_size - 200 * NV * 8 // 2
    assert np.array_equal(Log.load(small)["F"], log["F"])


def test_interrupted_save_keeps_the_old_file(good, monkeypatch):
    """A KeyboardInterrupt in the middle of writing: the previous file is intact and no
    temporary file is left behind."""
    before = good.read_bytes()

    def interrupted(fh, **arrays):
        fh.write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez", interrupted)
    with pytest.raises(KeyboardInterrupt):
        synthetic(80, seed=1).save(good)
    assert good.read_bytes() == before
    assert [p.name for p in good.parent.iterdir()] == [good.name]


WRITER = """
import sys
sys.path.insert(0, {root!r})
from tests.sim.test_logfile import synthetic
log = synthetic(int(sys.argv[1]), seed=int(sys.argv[1]))
for _ in range(15):
    log.save(sys.argv[2])
"""


def test_concurrent_writers_leave_one_complete_file(tmp_path):
    """Two processes saving different logs to the same path at the same time: the file is
    always one of the two logs, complete, and no temporary file remains."""
    out = tmp_path / "shared.npz"
    code = WRITER.format(root=str(ROOT))
    procs = [subprocess.Popen([sys.executable, "-c", code, str(rows), str(out)]) for rows in (3000, 5000)]
    assert [p.wait(timeout=300) for p in procs] == [0, 0]
    back = Log.load(out)
    ref = synthetic(back.steps, seed=back.steps)
    assert back.steps in (3000, 5000)
    assert all(np.array_equal(back[k], ref[k]) for k in ref)
    assert [p.name for p in tmp_path.iterdir()] == [out.name]


# -- damaged files -----------------------------------------------------------------

def test_truncated(good, tmp_path):
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    assert_log_error(cut, "not a zip archive, or truncated")


def _data_offset(path: Path, member: str) -> int:
    """Where the bytes of ``member`` start in the file (after its local zip header)."""
    info = zipfile.ZipFile(path).getinfo(member)
    with open(path, "rb") as fh:
        fh.seek(info.header_offset + 26)
        name_len, extra_len = struct.unpack("<HH", fh.read(4))
    return info.header_offset + 30 + name_len + extra_len


def test_flipped_byte_is_a_bad_crc(good):
    data = bytearray(good.read_bytes())
    data[_data_offset(good, "q.npy") + 500] ^= 0xFF
    good.write_bytes(bytes(data))
    assert_log_error(good, "'q'", "damaged", "CRC")


def test_npy_renamed_npz(tmp_path):
    path = tmp_path / "array.npz"
    with open(path, "wb") as fh:
        np.save(fh, np.zeros(10))
    assert_log_error(path, "a single .npy array")


@pytest.mark.parametrize("meta, fault", [("5", "a JSON int, not an object"), ('"text"', "a JSON str, not an object"),
                                         ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
                                         ("{not json", "not valid JSON")])
def test_meta_not_an_object(tmp_path, meta, fault):
    arrays = {k: synthetic(5)[k] for k in logfile.REQUIRED}
    assert_log_error(write_npz(tmp_path / "m.npz", meta, **arrays), fault)
    assert_log_error(tmp_path / "m.npz", fault, load=Log.load_meta)


def test_incomplete_teleoperator_metadata(tmp_path):
    arrays = {k: synthetic(5)[k] for k in logfile.REQUIRED}
    meta = {"teleoperator": {"master": "panda.toml", "task": "position", "bases": BASES}}
    assert_log_error(write_npz(tmp_path / "m.npz", meta, **arrays), "'teleoperator' has no 'slave'")


@pytest.mark.parametrize("drop", ["t", "q"])
def test_missing_required_array(tmp_path, drop):
    arrays = {k: synthetic(5)[k] for k in logfile.REQUIRED if k != drop}
    assert_log_error(write_npz(tmp_path / "m.npz", {}, **arrays), f"no {drop} array")


def test_wrong_shapes_and_times(tmp_path):
    arrays = {k: synthetic(5)[k] for k in logfile.REQUIRED}
    assert_log_error(write_npz(tmp_path / "a.npz", {}, **{**arrays, "v": arrays["v"][:4]}), "'v' has shape (4, 14)")
    assert_log_error(write_npz(tmp_path / "b.npz", {}, **{**arrays, "tau": arrays["tau"][:, :3]}), "'tau'")
    assert_log_error(write_npz(tmp_path / "c.npz", {}, **{**arrays, "t": arrays["t"][::-1].copy()}),
                     "strictly increasing")
    assert_log_error(write_npz(tmp_path / "d.npz", {}, **arrays, extra=np.zeros(3)), "'extra'", "not 5 rows")


def test_member_disagreeing_with_the_recorded_layout(good, tmp_path):
    meta = Log.load_meta(good)
    meta["arrays"]["q"] = [[50, 7], "<f8"]
    arrays = dict(Log.load(good)._arrays)
    assert_log_error(write_npz(tmp_path / "m.npz", meta, **arrays), "'q'", "(50, 14)", "the metadata records (50, 7)")


def test_forged_huge_shape_is_refused_without_allocating(good, tmp_path):
    """A member whose npy header declares shape (1e12,) (7.3 TiB) over a few bytes of
    data: refused from the header and the zip directory, allocating nothing big."""
    import io

    fake = io.BytesIO()
    np.lib.format.write_array_header_1_0(fake, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
    fake.write(np.zeros(50).tobytes())
    forged = tmp_path / "forged.npz"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(forged, "w") as dst:
        for info in src.infolist():
            dst.writestr(info.filename, fake.getvalue() if info.filename == "t.npy" else src.read(info))
    tracemalloc.start()
    msg = assert_log_error(forged, "'t'", "declares shape (1000000000000,)")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert "damaged or forged" in msg and peak < 10 << 20


def test_zip_bomb_is_refused_and_meta_read_alone(tmp_path):
    """A 60 MB array of zeros deflates to ~60 kB: load with a 10 MB bound refuses it from
    the declared sizes, and load_meta (``--from``) reads only the metadata; neither
    inflates the array (peak traced memory far below its size)."""
    rows = 60_000_000 // (8 * NV)
    bomb = tmp_path / "bomb.npz"
    arrays = {"t": np.arange(rows) * 1e-3, **{k: np.zeros((rows, NV)) for k in ("q", "v", "tau", "F")}}
    with open(bomb, "wb") as fh:
        np.savez_compressed(fh, __meta__=np.array(json.dumps({"dt": 1e-3})), **arrays)
    del arrays
    assert bomb.stat().st_size < 2_000_000
    tracemalloc.start()
    assert_log_error(bomb, "GB bound", load=lambda p: Log.load(p, max_bytes=10_000_000))
    assert Log.load_meta(bomb) == {"dt": 1e-3}
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 5 << 20
