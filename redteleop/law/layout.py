"""Named layouts of the kernel's flat vectors, each defined once.

The compiled kernel takes a handful of flat float64 (or int64) vectors: the controller's
state, the step's outputs, the gains, the per-arm constants, the flags. A :class:`Layout`
names the fields of one vector and gives each a shape written in terms of the layout's
dimensions (e.g. ``"N"`` = n1 + n2, ``"K"`` = 2 m, ``("3", "3")``, ``()`` a scalar).
Everything else is derived from that one list:

- in Python: :meth:`Layout.size`, :meth:`Layout.slices` (name -> slice, or int index for a
  scalar), :meth:`Layout.views` (a named tuple of views into a vector), :meth:`Layout.pack`;
- for the kernel, generated jitable functions: ``layout.unpack(vec, *dims)`` returns a
  named tuple of views (scalars as values), ``layout.refs`` the same with scalars as
  1-value views, and ``layout.write(vec, *dims, name=value, ...)``
  writes every field, so adding a field is one line in the spec (plus its value where it
  is computed), and a missing or misspelt field is an error at compile time, not a wrong
  index at run time.

The generated code is plain slicing, the same the hand-written offset chains did, so the
kernel computes bit for bit what it computed before.
"""

from __future__ import annotations

from collections import namedtuple
from typing import NamedTuple

import numpy as np

from .._jit import HAVE_NUMBA, address_as_voidptr, jitable, numba

#: Dimensions derived from the basic ones when those are present.
_DERIVED = (("N", "n1 + n2", ("n1", "n2")), ("K", "2 * m", ("m",)))


class Field(NamedTuple):
    """One named entry of a layout: ``shape`` is a tuple of size expressions (``()`` a
    scalar, read as a value by ``unpack`` and addressed by an int index in Python)."""

    name: str
    shape: tuple[str, ...]
    fortran: bool = False


class Layout:
    """The fields of one flat vector, laid end to end in the order given.

    ``dims``: the names of the dimensions the shapes use (arguments of the generated
    functions, in this order); ``fields``: (name, shape) pairs, shape an expression
    string, a tuple of them, or ``()``; expressions may call ``<layout>_size(...)`` of
    layouts in ``parts`` (for a vector that embeds others).
    """

    def __init__(self, name: str, dims: tuple[str, ...], fields, dtype=np.float64, parts=()):
        self.name = name
        self.dims = tuple(dims)
        self.dtype = np.dtype(dtype)
        parsed = []
        for fname, shape, *order in fields:
            shape = (shape,) if isinstance(shape, (str, int)) else tuple(shape)
            parsed.append(Field(fname, tuple(str(s) for s in shape), order == ["F"]))
        names = [f.name for f in parsed]
        if len(set(names)) != len(names):
            raise ValueError(f"layout {name}: duplicate field names in {names}")
        self.fields = tuple(parsed)
        self.names = tuple(names)
        self._parts = {f"{p.name}_size": p.size_jit for p in parts}
        self.Views = namedtuple(f"{name.title().replace('_', '')}Views", self.names)
        self._generate()

    # -- code generation (one source for Python and numba) --------------------------
    def _prelude(self) -> list[str]:
        lines = []
        for dname, expr, needs in _DERIVED:
            if all(d in self.dims for d in needs):
                lines.append(f"    {dname} = {expr}")
        return lines

    def _generate(self) -> None:
        args = ", ".join(self.dims)
        sig = f"vec, {args}" if args else "vec"
        unpack = [f"def unpack({sig}):", *self._prelude(), "    o = 0"]
        refs = [f"def refs({sig}):", *self._prelude(), "    o = 0"]
        write = [f"def write({sig}, {', '.join(self.names)}):", *self._prelude(), "    o = 0"]
        size_terms = []
        for f in self.fields:
            if not f.shape:
                refs.append(f"    {f.name} = vec[o:o + 1]")
                refs.append("    o += 1")
                unpack.append(f"    {f.name} = vec[o]")
                write.append(f"    vec[o] = {f.name}")
                unpack.append("    o += 1")
                write.append("    o += 1")
                size_terms.append("1")
                continue
            n = " * ".join(f"({s})" for s in f.shape)
            view = f"vec[o:o + {n}]"
            if len(f.shape) > 1 and f.fortran:  # column-major: the transpose of the reversed shape
                view += f".reshape(({', '.join(reversed(f.shape))})).T"
            elif len(f.shape) > 1:
                view += f".reshape(({', '.join(f.shape)}))"
            unpack.append(f"    {f.name} = {view}")
            refs.append(f"    {f.name} = {view}")
            refs.append(f"    o += {n}")
            write.append(f"    vec[o:o + {n}] = {f.name}" if len(f.shape) == 1 else f"    {view}[:] = {f.name}")
            unpack.append(f"    o += {n}")
            write.append(f"    o += {n}")
            size_terms.append(n)
        unpack.append(f"    return _Views({', '.join(self.names)})")
        refs.append(f"    return _Views({', '.join(self.names)})")
        write.append("    return o")
        size = [f"def size({args}):", *self._prelude(), f"    return {' + '.join(size_terms) or '0'}"]
        # The compiled twins of unpack and refs: each array field a numba.carray/farray at
        # its address, so a view costs neither a reshape call (numba's reshape goes through
        # a C helper at every call) nor a reference count; the caller keeps ``vec`` alive.
        compiled = []
        for kind in ("unpack", "refs"):
            lines = [f"def {kind}_nb({sig}):", *self._prelude(), "    o = 0", "    base = vec.ctypes.data"]
            for f in self.fields:
                if not f.shape:
                    lines.append(f"    {f.name} = vec[o]" if kind == "unpack" else f"    {f.name} = vec[o:o + 1]")
                    lines.append("    o += 1")
                    continue
                make = "farray" if f.fortran and len(f.shape) > 1 else "carray"
                lines.append(f"    {f.name} = numba.{make}(address_as_voidptr(base + {self.dtype.itemsize} * o), "
                             f"({', '.join(f.shape)},), _dtype)")
                lines.append(f"    o += {' * '.join(f'({s})' for s in f.shape)}")
            lines.append(f"    return _Views({', '.join(self.names)})")
            lines += ["", f"def {kind}_typer({sig}):", f"    return {kind}_impl"]
            compiled += lines + [""]
        self.compiled_source = "\n".join(compiled) + "\n"
        self.source = "\n".join(unpack + [""] + refs + [""] + write + [""] + size) + "\n"
        namespace = {"_Views": self.Views, **self._parts}
        exec(compile(self.source, f"<layout {self.name}>", "exec"), namespace)  # noqa: S102 - generated from the spec above
        self.unpack_py, self.write_py, self.size_py = namespace["unpack"], namespace["write"], namespace["size"]
        #: the generated functions, callable from Python and from compiled code
        self.unpack = self.unpack_py
        #: as ``unpack``, with scalar fields as 1-value views (to write them in place)
        self.refs = namespace["refs"]
        self.write = jitable(self.write_py)
        self.size_jit = jitable(self.size_py)
        if HAVE_NUMBA:
            nb = {**namespace, "numba": numba, "address_as_voidptr": address_as_voidptr, "_dtype": self.dtype.type}
            exec(compile(self.compiled_source, f"<layout {self.name}, compiled>", "exec"), nb)  # noqa: S102
            for kind, func in (("unpack", self.unpack), ("refs", self.refs)):
                nb[f"{kind}_impl"] = numba.extending.register_jitable(nb[f"{kind}_nb"])
                numba.extending.overload(func, jit_options={"fastmath": False})(nb[f"{kind}_typer"])

    # -- Python side ---------------------------------------------------------------
    def _dims(self, dims) -> tuple[int, ...]:
        if len(dims) != len(self.dims):
            raise TypeError(f"layout {self.name}: expected dimensions {self.dims}, got {dims}")
        return tuple(int(d) for d in dims)

    def size(self, *dims) -> int:
        return int(self.size_py(*self._dims(dims)))

    def slices(self, *dims) -> dict:
        """name -> slice of the flat vector (int index for a scalar field)."""
        views = self.unpack_py(np.arange(self.size(*dims), dtype=np.float64), *self._dims(dims))
        out = {}
        for f, view in zip(self.fields, views):
            if not f.shape:
                out[f.name] = int(view)
            else:
                flat = np.asarray(view).ravel()
                out[f.name] = slice(int(flat[0]), int(flat[-1]) + 1) if flat.size else slice(0, 0)
        return out

    def shapes(self, *dims) -> dict:
        """name -> shape tuple of each field at these dimensions."""
        views = self.unpack_py(np.zeros(self.size(*dims)), *self._dims(dims))
        return {f.name: np.shape(v) for f, v in zip(self.fields, views)}

    def views(self, vec: np.ndarray, *dims):
        """Named views into ``vec`` (scalars read as values: use :meth:`slices` to write them)."""
        dims = self._dims(dims)
        if vec.shape != (self.size(*dims),):
            raise ValueError(f"layout {self.name}: vector of {self.size(*dims)} values expected, got {vec.shape}")
        return self.unpack_py(vec, *dims)

    def zeros(self, *dims) -> np.ndarray:
        return np.zeros(self.size(*dims), dtype=self.dtype)

    def pack(self, *dims, **values) -> np.ndarray:
        """A new vector with every field given by name (each checked against its shape)."""
        missing = [n for n in self.names if n not in values]
        unknown = sorted(set(values) - set(self.names))
        if missing or unknown:
            raise TypeError(f"layout {self.name}: missing {missing}, unknown {unknown}")
        shapes = self.shapes(*dims)
        vec = self.zeros(*dims)
        cast = {}
        for name in self.names:
            value = np.asarray(values[name], dtype=self.dtype)
            if value.shape != shapes[name]:
                raise ValueError(f"layout {self.name}: field {name} has shape {value.shape}, expected {shapes[name]}")
            cast[name] = value if shapes[name] else value.item()
        self.write_py(vec, *self._dims(dims), **cast)
        return vec

    def __repr__(self) -> str:
        return f"Layout({self.name!r}, {self.dims}, {[(f.name, f.shape) for f in self.fields]})"


class Input(NamedTuple):
    """One array the compiled kernel reads in place: shape expressions and memory order."""

    name: str
    shape: tuple[str, ...]
    fortran: bool


class InputSpec:
    """The arrays the compiled kernel reads in place, by name (one list: the order of the
    address vector, the shapes and the memory order are all derived from it), checked at
    construction with :meth:`check`."""

    def __init__(self, dims: tuple[str, ...], inputs, parts=()):
        self.dims = tuple(dims)
        self._parts = tuple(parts)
        self.inputs = tuple(Input(n, tuple(s) if not isinstance(s, str) else (s,), f) for n, s, f in inputs)
        self.names = tuple(i.name for i in self.inputs)
        self.Views = namedtuple("KernelInputs", self.names)
        self.at = self._generate() if HAVE_NUMBA else None

    def _generate(self):
        """``at(addresses, *dims)``: the named tuple of numba views of the inputs at those
        addresses (compiled code only)."""
        lines = [f"def at(a, {', '.join(self.dims)}):"]
        lines += [f"    {dname} = {expr}" for dname, expr, needs in _DERIVED if all(d in self.dims for d in needs)]
        for k, i in enumerate(self.inputs):
            make = "farray" if i.fortran else "carray"
            lines.append(f"    {i.name} = numba.{make}(address_as_voidptr(a[{k}]), ({', '.join(i.shape)},), np.float64)")
        lines.append(f"    return _Views({', '.join(self.names)})")
        self.source = "\n".join(lines) + "\n"
        namespace = {"_Views": self.Views, "numba": numba, "np": np, "address_as_voidptr": address_as_voidptr,
                     **{f"{p.name}_size": p.size_jit for p in self._parts}}
        exec(compile(self.source, "<kernel inputs>", "exec"), namespace)  # noqa: S102 - generated from the spec
        return jitable(namespace["at"])

    def shapes(self, *dims) -> dict:
        env = {f"{p.name}_size": p.size for p in self._parts}
        env.update(zip(self.dims, dims))
        for dname, expr, needs in _DERIVED:
            if all(d in env for d in needs):
                env[dname] = eval(expr, {}, dict(env))  # noqa: S307 - the spec's own expressions
        return {i.name: tuple(int(eval(s, {}, dict(env))) for s in i.shape) for i in self.inputs}  # noqa: S307

    def check(self, arrays: dict, *dims) -> tuple[np.ndarray, ...]:
        """The arrays in address order, each checked (float64, shape, memory order)."""
        from ..errors import ShapeError

        shapes = self.shapes(*dims)
        out = []
        for spec in self.inputs:
            arr = arrays[spec.name]
            if not (isinstance(arr, np.ndarray) and arr.dtype == np.float64 and arr.shape == shapes[spec.name]
                    and (arr.flags.f_contiguous if spec.fortran else arr.flags.c_contiguous)):
                raise ShapeError(f"kernel input {spec.name}: expected a {'column' if spec.fortran else 'row'}-major "
                                 f"float64 array of shape {shapes[spec.name]}, got {np.asarray(arr).dtype} "
                                 f"{np.shape(arr)}")
            out.append(arr)
        return tuple(out)

    def addresses(self, arrays: tuple[np.ndarray, ...]) -> np.ndarray:
        return np.array([a.ctypes.data for a in arrays], dtype=np.int64)
