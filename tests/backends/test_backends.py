"""Compilation (``redteleop.backends``): the compiled-code cache repairs itself (an entry
damaged on disk, truncated or empty ``.nbi``/``.nbc``, is discarded with one warning line
and recompiled, and the next process loads the repaired entry; real processes on a private
XDG_CACHE_HOME, on the plant's small compiled update); specialised kernels have names of
their own; compiling leaves numba's configuration and LLVM's inlining threshold as they
were; the generated sources are what the generator writes."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from tests.paths import ROOT

pytest.importorskip("numba")

# compile (or load) the plant's update, call it, report where it came from
CALL = """
import warnings
import numpy as np
from redteleop.plants.euler import _euler_update as f
warnings.simplefilter("always")
n = 3
out = np.zeros(n), np.zeros(n)
status = f(np.ones(n), np.ones(n), np.ones(n), np.zeros(n), np.full(n, 9.0), 0.5, np.full(n, 9.0), *out)
assert status == 0 and np.allclose(out[1], 1.5) and np.allclose(out[0], 1.75), (status, out)
print("hits", sum(f.stats.cache_hits.values()), "misses", sum(f.stats.cache_misses.values()))
"""


def _call(cache_home) -> subprocess.CompletedProcess:
    env = {**os.environ, "XDG_CACHE_HOME": str(cache_home), "REDTELEOP_NUMBA": "1"}
    proc = subprocess.run([sys.executable, "-c", CALL], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return proc


def _entries(cache_home, suffix):
    return sorted(p for p in cache_home.rglob(f"*euler_update-*{suffix}"))


@pytest.mark.parametrize("damage", ["truncate index", "empty data"])
def test_damaged_cache_entry_is_discarded_and_recompiled(tmp_path, damage):
    first = _call(tmp_path)
    assert first.stdout.split() == ["hits", "0", "misses", "1"] and "damaged" not in first.stderr
    which = _entries(tmp_path, ".nbi" if "index" in damage else ".nbc")
    assert which, "the first process must have written the cache entry"
    for path in which:
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 3] if damage.startswith("truncate") else b"")
    healed = _call(tmp_path)  # would raise UnpicklingError / EOFError without the repair
    warnings = [line for line in healed.stderr.splitlines() if "CacheWarning" in line]
    assert len(warnings) == 1 and "euler_update" in warnings[0] and "recompiling" in warnings[0], healed.stderr
    assert healed.stdout.split() == ["hits", "0", "misses", "1"]
    again = _call(tmp_path)  # the repaired entry loads
    assert again.stdout.split() == ["hits", "1", "misses", "0"] and "CacheWarning" not in again.stderr


_KERNEL_NAMES = """
from redteleop.backends.step import Hooks, adapt_subtask, specialise
from redteleop.subtasks.joint_limits import joint_limit_into
from tests.user_classes import posture_terms
limits = Hooks(joint_limit_into, joint_limit_into, None)
for hooks, sizes in ((limits, (7, 7, 3)), (limits, (7, 6, 3)), (limits, (7, 7, 6)),
                     (Hooks(adapt_subtask(posture_terms), joint_limit_into, None), (7, 7, 3))):
    kernel, kernel_at = specialise(hooks, sizes)
    print(kernel.__qualname__, kernel_at.__qualname__)
"""


def test_specialised_kernels_have_names_of_their_own_in_every_process():
    """numba names compiled code by its qualified name and a per-process counter; two
    specialised kernels with one name, compiled and cached by two processes and loaded
    into a third, can resolve to one symbol, and the step then runs the other kernel's code
    (other sizes: wrong memory; the suite saw a ZeroDivisionError and a crash). So every
    specialisation (sizes, kernel functions) has a name of its own, the same in every
    process (the cache finds it again)."""
    runs = [subprocess.run([sys.executable, "-c", _KERNEL_NAMES], capture_output=True, text=True, check=True,
                           cwd=ROOT).stdout.split() for _ in range(2)]
    assert runs[0] == runs[1]
    assert len(set(runs[0])) == len(runs[0]) == 8


def test_two_versions_of_a_users_kernel_function_compile_under_names_of_their_own():
    """A user's kernel function redefined with other code under the same name (a
    notebook's cell run again) is compiled through a copy named from its bytecode: the two
    versions never share a symbol, and the copy computes what the user's function does."""
    import numpy as np

    from redteleop.backends.step import adapt_subtask

    versions = []
    for body in ("return 0.5, -q, -v", "return 1.5, q, v"):
        namespace = {}
        exec(f"def my_terms(q, v, params):\n    {body}\n", namespace)  # noqa: S102 - a test's own source
        versions.append(namespace["my_terms"])
    callees = [adapt_subtask(f).__globals__["fn"] for f in versions]
    assert callees[0].__qualname__ != callees[1].__qualname__
    assert all(c.__qualname__.startswith("my_terms_") for c in callees)
    q, v = np.arange(3.0), np.ones(3)
    for f, c in zip(versions, callees):
        assert [np.asarray(x).tolist() for x in c(q, v, None)] == [np.asarray(x).tolist() for x in f(q, v, None)]


def test_compiling_leaves_numbas_cache_folder_and_llvms_inlining_as_they_were(monkeypatch):
    """compile_law points numba's cache at its own folder only while the dispatcher's cache
    is made; the inlining threshold raised for the kernel goes back to the value it had:
    LLVM's own default for numba's level when nothing set it, else the value set before."""
    import numba
    import numpy as np

    from redteleop.backends import compile as bc

    before = numba.config.CACHE_DIR
    f = bc.compile_law(lambda x: x + 1.0, extra=b"test-cache-folder")
    assert f(np.float64(1.0)) == 2.0 and numba.config.CACHE_DIR == before
    seen = []
    monkeypatch.setattr(bc, "set_inline_threshold", lambda value: seen.append(value) or
                        setattr(bc, "_threshold_set", int(value)))
    monkeypatch.setattr(bc, "_threshold_set", None)
    with bc.inlining(5000):
        assert seen == [5000]
    assert seen == [5000, bc._llvm_default_threshold()] and bc._threshold_set is None
    monkeypatch.setattr(bc, "_threshold_set", 400)
    with bc.inlining(5000):
        pass
    assert seen[-1] == 400 and bc._threshold_set == 400


def test_generated_sources_are_what_the_generator_writes():
    """The layouts' accessors and the sized loops are checked-in source: regenerating them
    from the declarations gives the files as they are (a declaration changed without
    ``python -m redteleop.backends.codegen`` fails here, naming the file)."""
    from redteleop.backends import codegen

    assert codegen.stale() == []
