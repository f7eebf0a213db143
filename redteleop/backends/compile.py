"""Compiling a law function with numba: the on-disk cache, its self-repair, the inlining
threshold, and the line a user sees while it happens.

Everything here that touches process-wide state does so under numba's compiler lock (no
other thread compiles meanwhile) and puts it back before the lock is released:

- the cache folder: ``numba.config.CACHE_DIR`` is read when a dispatcher's cache is made,
  so it is set for that moment only and restored to the value it had;
- LLVM's inlining threshold: raised while the kernel compiles, then set back to the value
  it had. llvmlite cannot read an LLVM option back, so the value it had is the last one set
  here (:data:`_threshold_set`) or, if none was, the value LLVM uses when the option is
  unset: its rule for numba's optimisation level (``llvm::getInlineParams``: 250 at -O3,
  225 below). A program that sets ``-inline-threshold`` itself through llvmlite should
  do so through :func:`set_inline_threshold`.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import threading
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from ..errors import CacheWarning
from ..law.jit import HAVE_NUMBA, numba, numba_disabled

PACKAGE = Path(__file__).resolve().parent.parent

#: The package folders whose sources the law's compiled code comes from: the cache folder
#: is keyed by every ``.py`` below them, so an edit never runs stale code (numba's own cache
#: only watches the compiled function's file, not the files of the functions it inlines).
LAW_SOURCES = ("law",)

#: LLVM's inlining threshold while the kernel compiles (``compile_law(..., inline=True)``):
#: high enough that the whole law is inlined into the one compiled step, so the sizes fixed
#: at its top reach every loop as constants and no view crosses a call. Measured (position
#: task, kernel alone): 7.97 us at numba's default, 5.28 us at 3,000, 2.99 us here.
INLINE_THRESHOLD = 100_000

#: The last value of ``-inline-threshold`` set through this module (None: never set, LLVM's
#: per-level default applies).
_threshold_set: int | None = None


def source_files(sources: Sequence[str]) -> list[Path]:
    """Every ``.py`` file of the package folders or files ``sources``."""
    files: list[Path] = []
    for name in sources:
        path = PACKAGE / name
        files.extend(sorted(path.rglob("*.py")) if path.is_dir() else [path])
    return files


def cache_root() -> Path:
    """The folder of the compiled-code caches: ``$XDG_CACHE_HOME/redteleop``."""
    return Path(os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")) / "redteleop"


def cache_dir(sources: Sequence[str] = LAW_SOURCES, extra: bytes = b"") -> str:
    """A cache folder keyed by the sources of the compiled code (and ``extra``, e.g. the
    sources of user functions it calls): ``$XDG_CACHE_HOME/redteleop/numba-<digest>``."""
    digest = hashlib.sha256()
    for path in source_files(sources):
        digest.update(str(path.relative_to(PACKAGE)).encode())
        digest.update(path.read_bytes())
    digest.update(numba.__version__.encode())
    digest.update(extra)
    return str(cache_root() / f"numba-{digest.hexdigest()[:16]}")


def _llvm_default_threshold() -> int:
    """The inlining threshold LLVM applies when ``-inline-threshold`` is unset, at numba's
    optimisation level (``llvm::getInlineParams``)."""
    return 250 if int(getattr(numba.config, "OPT", 3)) >= 3 else 225


def set_inline_threshold(value: int) -> None:
    """Set LLVM's ``-inline-threshold`` (process-wide) and remember it (:data:`_threshold_set`)."""
    import llvmlite.binding as llvm

    global _threshold_set
    llvm.set_option("redteleop", f"-inline-threshold={int(value)}")
    _threshold_set = int(value)


@contextlib.contextmanager
def _compiler_lock() -> Iterator[None]:
    from numba.core.compiler_lock import global_compiler_lock

    with global_compiler_lock:
        yield


@contextlib.contextmanager
def inlining(threshold: int) -> Iterator[None]:
    """LLVM's inlining threshold at ``threshold`` for what compiles inside, then back to the
    value it had (module docstring), all under numba's compiler lock."""
    with _compiler_lock():
        before = _threshold_set
        set_inline_threshold(threshold)
        try:
            yield
        finally:
            set_inline_threshold(_llvm_default_threshold() if before is None else before)
            if before is None:
                globals()["_threshold_set"] = None  # the default again, not a value someone chose


@contextlib.contextmanager
def _cache_folder(folder: str) -> Iterator[None]:
    """``numba.config.CACHE_DIR`` at ``folder`` while a dispatcher's cache is made."""
    with _compiler_lock():
        config: Any = numba.config
        old = config.CACHE_DIR
        config.CACHE_DIR = folder
        try:
            yield
        finally:
            config.CACHE_DIR = old


#: Announces a compile (a cache miss): ``announce(what)`` before, the returned callable
#: after (with the seconds it took). The default prints one line each on stderr.
Announcer = Callable[[str], Callable[[float], None]]


#: What a first compile of the whole law takes (the position-task step of two Pandas, cold
#: cache, on two cores free or shared: ``benchmarks/results/measurements.md``); a first run
#: says so.
EXPECTED = "about 1.5 min on 2 free cores, up to 9 min on busy ones"
#: Seconds between the "still compiling" lines (on a terminal the line updates in place).
HEARTBEAT = 10.0


def _print_announcer(what: str) -> Callable[[float], None]:
    if sys.stderr is None:
        return lambda seconds: None
    print(f"redteleop: compiling {what} with numba, once: later runs load it from the cache in "
          f"{cache_root()}...", file=sys.stderr, flush=True)
    stop = threading.Event()
    tty = sys.stderr.isatty()

    def beat() -> None:  # progress: never silent for more than HEARTBEAT s
        t0 = time.perf_counter()
        while not stop.wait(HEARTBEAT):
            line = f"redteleop: still compiling, {time.perf_counter() - t0:.0f} s so far"
            print(f"\r{line}" if tty else line, end="" if tty else "\n", file=sys.stderr, flush=True)

    thread = threading.Thread(target=beat, name="redteleop-compile-progress", daemon=True)
    thread.start()

    def done(seconds: float) -> None:
        stop.set()
        thread.join()
        print(("\r" if tty else "") + f"redteleop: compiled {what} in {seconds:.0f} s", file=sys.stderr, flush=True)
    return done


announce: Announcer = _print_announcer


def compile_law(func: Callable[..., Any], sources: Sequence[str] = LAW_SOURCES, extra: bytes = b"",
                signature: Any = None, inline: bool = False, what: str | None = None,
                expected: str | None = None) -> Callable[..., Any]:
    """``func`` compiled with numba, cached on disk in a folder keyed by ``sources`` (the
    package folders its code comes from) and ``extra``; ``func`` itself without numba or
    with ``REDTELEOP_NUMBA=0``. Given a ``signature`` (numba argument types) it is compiled
    now, else at its first call; ``inline``: with every function it calls inlined
    (:data:`INLINE_THRESHOLD`). ``what`` names it in the line a cache miss prints (None:
    a small function, compiled in seconds, without a line); ``expected``, the time it takes,
    is said with it (default :data:`EXPECTED`, the whole law's)."""
    if not HAVE_NUMBA or numba_disabled():
        return func
    folder = cache_dir(sources, extra + (b"inline" if inline else b""))
    with _cache_folder(folder):
        dispatcher = numba.njit(cache=True, fastmath=False, nogil=True)(func)
    _self_healing(dispatcher, None if what is None else f"{what} ({expected or EXPECTED})")
    if signature is not None:
        with inlining(INLINE_THRESHOLD) if inline else contextlib.nullcontext():
            dispatcher.compile(signature)
    return dispatcher


def _cache_entries(cache_file: Any) -> list[Path]:
    """The files of one function's entry in numba's cache: its index
    (``name-line.pyXY.nbi``) and its data files (``name-line.pyXY.N.nbc``)."""
    index = Path(cache_file._index_path)
    stem = index.name[: -len(".nbi")]
    return [index, *Path(cache_file._cache_path).glob(f"{stem}.*.nbc")]


def _self_healing(dispatcher: Any, what: str | None) -> None:
    """Make ``dispatcher``'s on-disk cache repair itself: an entry that fails to load (a
    truncated or empty ``.nbi``/``.nbc``: UnpicklingError, EOFError, ...) is deleted, with
    one warning line, and the function is compiled and cached afresh. numba writes each file
    to a temporary name and renames it, so concurrent writers leave complete files; what it
    cannot survive is a file damaged afterwards (a full disk, a killed copy), which it would
    otherwise fail on in every later process. A cache miss also announces the compile
    (:data:`announce`) and its duration.

    Hooks the dispatcher's ``Cache.load_overload`` (numba 0.5x/0.6x); with another layout
    the dispatcher is left as numba made it."""
    cache: Any = getattr(dispatcher, "_cache", None)
    cache_file = getattr(cache, "_cache_file", None)
    if cache_file is None or not hasattr(cache_file, "_index_path"):  # pragma: no cover - another numba
        return
    load = cache.load_overload
    save = cache.save_overload
    started: list[Any] = []

    def load_overload(sig: Any, target_context: Any) -> Any:
        try:
            data = load(sig, target_context)
        except Exception as err:  # any failure to read back our own cache: discard it
            for path in _cache_entries(cache_file):
                path.unlink(missing_ok=True)
            warnings.warn(f"the compiled-code cache of {what or dispatcher.py_func.__name__} in "
                          f"{cache_file._cache_path} was damaged "
                          f"({type(err).__name__}: {str(err)[:80]}); discarded, recompiling", CacheWarning,
                          stacklevel=2)
            data = None
        if data is None and what is not None:
            started.append((time.perf_counter(), announce(what)))
        return data

    def save_overload(sig: Any, data: Any) -> Any:
        out = save(sig, data)
        while started:
            t0, done = started.pop()
            done(time.perf_counter() - t0)
        return out

    cache.load_overload = load_overload
    cache.save_overload = save_overload
