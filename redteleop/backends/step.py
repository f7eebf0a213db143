"""The control step of a controller model, as numpy code or compiled by numba.

``redteleop.law.kernel`` is one function over arrays. A model needs it with its own
sub-task and field kernel functions bound in (and, compiled, its sizes (n1, n2, m) fixed so
that every loop has literal bounds): :func:`specialise` makes that copy of the kernel,
:func:`numpy_step` and :func:`compiled_step` turn it into the callable a data steps with,
``law(t, q, v, flags, out, args)``.

Users' kernel functions: a class gives ``jit_terms`` (returning arrays) and optionally
``jit_into`` (writing in place); :func:`kernel_function` picks the in-place form, wrapping
``jit_terms`` in a copy of its results when that is all there is.
"""

from __future__ import annotations

import hashlib
import inspect
import marshal
import types
from typing import Any, Callable, NamedTuple

import numpy as np

from ..errors import RedteleopError
from ..law import kernel as _kernel
from ..law.jit import HAVE_NUMBA, jitable
from .compile import LAW_SOURCES, compile_law

#: A step: (t, q, v, flags, out, args) -> status; ``args`` the data's inputs (addresses for
#: the compiled step, the arrays themselves for the numpy one).
Law = Callable[[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, Any], int]


class Hooks(NamedTuple):
    """The kernel functions a step calls in place: master's and slave's sub-task
    (q, v, params, grad, hess_v) -> rho, and the field (xi_1, params, phi, dphi, work);
    ``None`` where the kernel does not evaluate one (the placeholder stays)."""

    subtask1: Callable[..., Any] | None
    subtask2: Callable[..., Any] | None
    field: Callable[..., Any] | None


def function_digest(fn: Callable[..., Any]) -> str:
    """A name for ``fn`` that is the same in every process: its module, qualified name and
    bytecode."""
    fn = getattr(fn, "py_func", fn)
    digest = hashlib.sha256(f"{fn.__module__}.{fn.__qualname__}".encode())
    code = getattr(fn, "__code__", None)
    if code is not None:
        digest.update(marshal.dumps(code))
    return digest.hexdigest()[:12]


def _named(fn: Any, name: str) -> Any:
    """``fn`` under the qualified name ``name``. Every specialised copy of a kernel function
    needs a name of its own: numba's symbol for compiled code is its qualified name plus a
    per-process counter, so two copies with one name, compiled and cached by two processes,
    can load into a third under one symbol, and a call of one then runs the other's code
    (other sizes: wrong memory)."""
    fn.__name__ = fn.__qualname__ = name
    return fn


_ADAPTED: dict[tuple[Any, str], Callable[..., Any]] = {}

_SUBTASK_ADAPTER = """def adapted(q, v, params, grad, hess_v):
    rho, g, h = fn(q, v, params)
    for j in range(grad.shape[0]):
        grad[j] = g[j]
        hess_v[j] = h[j]
    return rho
"""
_FIELD_ADAPTER = """def adapted(xi_1, params, phi, dphi, work):
    p, d = fn(xi_1, params)
    for i in range(phi.shape[0]):
        phi[i] = p[i]
        for j in range(phi.shape[0]):
            dphi[i, j] = d[i, j]
"""


def _adapted(fn: Callable[..., Any], source: str) -> Callable[..., Any]:
    """The jitable ``adapted`` defined by ``source`` around ``fn``, made once per pair. A
    plain function ``fn`` is called through a copy under a name of its own (:func:`_named`,
    from its bytecode): two versions of a user's function with one name, e.g. redefined in
    a notebook, compiled into kernels by two processes, must not load into a third under
    one symbol. (The one ``exec`` here: the adapter around a user's function.)"""
    if (fn, source) not in _ADAPTED:
        callee: Any = fn
        if isinstance(fn, types.FunctionType):
            callee = jitable(_named(types.FunctionType(fn.__code__, fn.__globals__, fn.__name__, fn.__defaults__,
                                                       fn.__closure__), f"{fn.__name__}_{function_digest(fn)}"))
        namespace: dict[str, Any] = {"fn": callee}
        exec(compile(source, "<kernel function adapter>", "exec"), namespace)  # noqa: S102 - fixed source
        name = f"adapted_{function_digest(fn)}_{hashlib.sha256(source.encode()).hexdigest()[:8]}"
        _ADAPTED[fn, source] = jitable(_named(namespace["adapted"], name))
    return _ADAPTED[fn, source]


def adapt_subtask(fn: Callable[..., Any]) -> Callable[..., Any]:
    """The kernel's in-place form of a sub-task's kernel function ``(q, v, params) -> (rho,
    grad, hess_v)``: ``(q, v, params, grad, hess_v) -> rho``, copying the results."""
    return _adapted(fn, _SUBTASK_ADAPTER)


def adapt_field(fn: Callable[..., Any]) -> Callable[..., Any]:
    """The kernel's in-place form of a field's kernel function ``(xi_1, params) -> (phi,
    dphi)``: ``(xi_1, params, phi, dphi, work) -> None``, copying the results."""
    return _adapted(fn, _FIELD_ADAPTER)


def kernel_function(obj: Any, evaluation: str, kind: str) -> tuple[Callable[..., Any] | None, Any]:
    """(in-place kernel function, params) when ``obj`` runs inside the compiled kernel, else
    (None, why). ``kind``: "subtask" or "field".

    A class supplies ``jit_terms`` (a jitable function: sub-task ``(q, v, params) -> (rho,
    grad, hess_v)``, field ``(xi_1, params) -> (phi, dphi)``), optionally ``jit_into`` (the
    same writing in place), and ``jit_params()`` (a 1-D float vector). A subclass keeps the
    fast path unless it overrides ``evaluation`` (``evaluate`` / ``__call__``) below the
    class that defines ``jit_terms``: then the kernel function no longer says what the
    class computes, and the step falls back to Python."""
    cls = type(obj)
    if getattr(cls, "jit_terms", None) is None:
        return None, f"{cls.__name__} has no jit_terms"
    jit_owner = next(k for k in cls.__mro__ if "jit_terms" in vars(k))
    eval_owner = next((k for k in cls.__mro__ if evaluation in vars(k)), None)
    if eval_owner is not None and not issubclass(jit_owner, eval_owner):
        return None, (f"{cls.__name__} overrides {evaluation} (in {eval_owner.__name__}) but not jit_terms "
                      f"(defined in {jit_owner.__name__})")
    params = np.ascontiguousarray(obj.jit_params(), dtype=np.float64)
    if params.ndim != 1 or not np.all(np.isfinite(params)):
        raise RedteleopError(f"{cls.__name__}.jit_params() must give a finite 1-D vector, got shape {params.shape}")
    into = vars(jit_owner).get("jit_into")  # the in-place form, if the same class gives it
    if into is not None:
        return cls.jit_into, params
    return (adapt_subtask if kind == "subtask" else adapt_field)(cls.jit_terms), params


def specialise(hooks: Hooks, sizes: tuple[int, int, int] | None = None,
               observer: int = _kernel.PAPER) -> tuple[Any, Any]:
    """(step_kernel, step_kernel_at) calling these kernel functions for the sub-tasks and
    the field, with the observers' discretisation ``observer`` (``redteleop.law.observers``
    PAPER or IMPLICIT) and, given ``sizes`` = (n1, n2, m), with those sizes fixed: the law's
    code with other functions and constants bound to ``subtask_terms_1``,
    ``subtask_terms_2``, ``field_terms`` and ``FIXED_*``, under a name of its own
    (:func:`_named`)."""
    if observer not in (_kernel.PAPER, _kernel.IMPLICIT):
        raise ValueError(f"specialise: observer must be PAPER ({_kernel.PAPER}) or IMPLICIT ({_kernel.IMPLICIT}), "
                         f"got {observer!r}")
    bound: dict[str, Any] = {
        "subtask_terms_1": hooks.subtask1 or _kernel.no_subtask_into,
        "subtask_terms_2": hooks.subtask2 or _kernel.no_subtask_into,
        "field_terms": hooks.field or _kernel.no_field_into,
        "FIXED_OBSERVER": int(observer)}
    if sizes is not None:
        n1, n2, m = (int(s) for s in sizes)
        if n1 < 1 or n2 < 1 or m not in (3, 6):
            raise ValueError(f"specialise: sizes must be (n1 >= 1, n2 >= 1, m = 3 or 6), got {sizes!r}")
        bound.update(FIXED_N1=n1, FIXED_N2=n2, FIXED_M=m)
    namespace = dict(vars(_kernel))
    namespace.update(bound)
    tag = "_".join([*(function_digest(bound[k]) for k in ("subtask_terms_1", "subtask_terms_2", "field_terms")),
                    *(str(bound.get(k, 0)) for k in ("FIXED_N1", "FIXED_N2", "FIXED_M")),
                    f"obs{int(observer)}"])
    kernel = jitable(_named(types.FunctionType(_kernel.step_kernel.__code__, namespace), f"step_kernel_{tag}"))
    namespace["step_kernel"] = kernel
    at = _named(types.FunctionType(_kernel.step_kernel_at.__code__, namespace), f"step_kernel_at_{tag}") \
        if HAVE_NUMBA else None
    return kernel, at


def numpy_step(hooks: Hooks, observer: int = _kernel.PAPER) -> Law:
    """The numpy step: ``args`` = (consts, commands, state, work, per-arm inputs..., phi, dphi)."""
    kernel, _ = specialise(hooks, observer=observer)

    def law(t: float, q: np.ndarray, v: np.ndarray, flags: np.ndarray, out: np.ndarray, args: Any) -> int:
        return int(kernel(t, q, v, args[0], args[1], flags, args[2], out, *args[3:]))
    return law


_COMPILED: dict[tuple[Any, ...], Law] = {}


def _source_digest(fn: Callable[..., Any]) -> bytes:
    """What identifies a user's kernel function in the cache key: its name and the whole
    source file it is defined in (so helpers it calls from the same file are covered), or
    its bytecode when there is no file."""
    fn = getattr(fn, "py_func", fn)
    digest = hashlib.sha256(f"{fn.__module__}.{fn.__qualname__}".encode())
    try:
        with open(inspect.getsourcefile(fn) or "", "rb") as fh:
            digest.update(fh.read())
    except (OSError, TypeError):
        digest.update(marshal.dumps(fn.__code__))
    return digest.digest()


def _signature() -> tuple[Any, ...]:
    """step_kernel_at's argument types as a data calls it: t, then q, v, flags, out,
    addresses as writable contiguous vectors."""
    from numba import types as nt

    f64, i64 = nt.float64[::1], nt.int64[::1]
    return (nt.float64, f64, f64, i64, f64, i64)


def compiled_step(hooks: Hooks, sizes: tuple[int, int, int], what: str, observer: int = _kernel.PAPER) -> Law:
    """The step for these kernel functions, sizes (n1, n2, m) and observer discretisation,
    compiled by numba with the law inlined, once per process and cached on disk in a folder
    keyed by the law's sources, the kernel functions' sources, the sizes and the observer;
    compiled now, for the one signature a data calls it with. ``what`` names it in the line
    a compile prints."""
    key = (hooks, tuple(sizes), int(observer))
    if key not in _COMPILED:
        _, at = specialise(hooks, sizes, observer)
        extra = (b"".join(_source_digest(f) for f in hooks if f is not None) + repr(tuple(sizes)).encode()
                 + f"observer {int(observer)}".encode())
        _COMPILED[key] = compile_law(at, LAW_SOURCES, extra=extra, signature=_signature(), inline=True, what=what)
    return _COMPILED[key]
