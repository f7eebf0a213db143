"""One source of truth for the law, two ways to run it.

Every part of the control law is a plain function over numpy arrays decorated with
:func:`jitable`. Called from Python it runs as ordinary numpy code. When numba is
installed, ``numba.extending.register_jitable`` also lets compiled code call it, so the
composed step (``redteleop.law.control_step``) can be compiled once (:func:`compile_law`)
into the fast path without a second copy of the law.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Callable

try:  # numba is optional (extra "fast")
    import numba
    from numba.extending import register_jitable as _register_jitable

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised on installs without numba
    numba = None
    HAVE_NUMBA = False

_LAW_MODULES = ("_jit.py", "coordinates.py", "projector.py", "observers.py", "target.py",
                "task.py", "nullspace.py", "subtask_law.py", "law.py")


def jitable(func: Callable) -> Callable:
    """Mark a law function: plain Python when called from Python, inlinable by numba."""
    if HAVE_NUMBA:
        return _register_jitable(func)
    return func


def numba_disabled() -> bool:
    """``REDTELEOP_NUMBA=0`` forces the pure-numpy path everywhere."""
    return os.environ.get("REDTELEOP_NUMBA", "1").strip().lower() in {"0", "false", "no", "off"}


def _cache_dir() -> str:
    """A cache folder keyed by the law's sources, so an edit never runs stale code.

    numba's own cache only watches the file of the compiled function, not the files of the
    functions it inlines; keying the folder by all of them closes that gap.
    """
    here = Path(__file__).parent
    digest = hashlib.sha256()
    for name in _LAW_MODULES:
        digest.update((here / name).read_bytes())
    digest.update(numba.__version__.encode())
    base = os.environ.get("XDG_CACHE_HOME", str(Path.home() / ".cache"))
    return str(Path(base) / "redteleop" / f"numba-{digest.hexdigest()[:16]}")


def compile_law(func: Callable) -> Callable:
    """Compile ``func`` with numba (cached on disk); return it unchanged without numba."""
    if not HAVE_NUMBA or numba_disabled():
        return func
    old = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = _cache_dir()
    try:
        return numba.njit(cache=True, fastmath=False, nogil=True)(func)
    finally:
        numba.config.CACHE_DIR = old
