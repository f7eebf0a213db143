"""Parameters declared once: frozen dataclasses whose fields carry their metadata.

A parameter is a field made by :func:`param`: its default, its kind (what values it takes,
:data:`KINDS`), its unit and doc, its key in a scenario file (``toml``, "table.key") and the
place the kernel reads it (``slot``, "vector.field"). Everything else is derived from the
declaration by :class:`Declared`:

- validation at construction (one error naming the parameter, of the class's ``error``
  type), with values normalised (numpy scalars to floats, sequences to tuples);
- ``to_dict`` / ``from_dict`` (the log's metadata, JSON-safe), pickling and copies (a
  frozen dataclass);
- the scenario schema and ``--set`` (``schema()``: TOML key -> kind, the same kinds the
  scenario validator reads), and ``from_toml`` (a scenario table -> the object);
- the kernel's packing (``slots()``: slot -> value, read by the controller's model);
  a parameter declared ``compiled=True`` has no slot: its value picks which compiled
  kernel the model runs (one kernel per value, e.g. the observers' discretisation).

So a new parameter is one field here plus its use in the law.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any, ClassVar, Mapping, NamedTuple

import numpy as np

from .errors import RedteleopError


class Spec(NamedTuple):
    """What a parameter is (the metadata of a :func:`param` field)."""

    kind: str
    doc: str
    unit: str = ""
    toml: str = ""
    slot: str = ""
    optional: bool = False
    toml_kind: Any = None
    shape: Any = None
    choices: tuple[str, ...] = ()
    compiled: bool = False


#: The kinds of parameter values, and what each accepts (Python, and TOML unless a field
#: gives its own ``toml_kind``): the scenario validator reads the same names.
KINDS: dict[str, str] = {
    "pos": "a positive number",
    "nonneg": "a number >= 0",
    "bool": "True or False",
    "pos_or_vec": "a positive number or a list of positive numbers",
    "pos_pair": "two positive numbers",
    "force_limit": "a positive number of N, 'effort' or None",
    "torque_limit": "'effort', None or positive limits per joint",
    "subtask_model": "a name",
    "choice": "one of its names",
}


def param(default: Any, *, kind: str, doc: str, unit: str = "", toml: str = "", slot: str = "",
          optional: bool = False, toml_kind: Any = None, shape: Any = None, choices: tuple[str, ...] = (),
          compiled: bool = False) -> Any:
    """A declared parameter: a dataclass field whose metadata is its :class:`Spec`. ``slot``
    names where the kernel reads it ("vector.field"), ``shape`` that field's shape in the
    layout's size expressions when the kind does not say it (e.g. "m" for one value per
    task row). Kind "choice" takes one of the names ``choices``. ``compiled``: the value is
    no number the kernel reads but picks the kernel the model compiles (so no slot)."""
    if kind not in KINDS:
        raise ValueError(f"param: unknown kind {kind!r}; known: {sorted(KINDS)}")
    if (kind == "choice") != bool(choices):
        raise ValueError("param: kind 'choice' and choices go together")
    if compiled and slot:
        raise ValueError("param: a compiled choice has no kernel slot")
    return dataclasses.field(default=default, metadata={"spec": Spec(kind, doc, unit, toml, slot, optional,
                                                                     toml_kind, shape, tuple(choices), compiled)})


def is_real(value: Any) -> bool:
    """A real number (numpy scalars included), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(value)
    except (OverflowError, TypeError):
        return False


def _normalise(kind: str, value: Any, optional: bool) -> tuple[bool, Any]:
    """(accepted, normalised value) of ``value`` for ``kind``."""
    if value is None:
        return optional, None
    if kind == "bool":
        return isinstance(value, (bool, np.bool_)), bool(value) if isinstance(value, (bool, np.bool_)) else value
    if kind in ("pos", "nonneg"):
        if not (is_real(value) and _finite(value)):
            return False, value
        v = float(value)
        return (v > 0.0 if kind == "pos" else v >= 0.0), v
    if kind == "pos_or_vec":
        if is_real(value):
            return _finite(value) and float(value) > 0.0, float(value)
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple, np.ndarray)):
            return False, value
        items = list(np.ravel(value)) if isinstance(value, np.ndarray) else list(value)
        if not items or not all(is_real(x) for x in items):
            return False, value
        rows = tuple(float(x) for x in items)
        return all(_finite(x) and x > 0.0 for x in rows), rows
    if kind == "pos_pair":
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple, np.ndarray)):
            return False, value
        items = list(value)
        if len(items) != 2 or not all(is_real(x) for x in items):
            return False, value
        pair = (float(items[0]), float(items[1]))
        return all(_finite(x) and x > 0.0 for x in pair), pair
    if kind == "force_limit":
        if value == "effort":
            return True, "effort"
        return is_real(value) and _finite(value) and float(value) > 0.0, float(value) if is_real(value) else value
    if kind == "torque_limit":
        if isinstance(value, str):
            return value == "effort", value
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            return False, value
        ok = arr.ndim == 1 and arr.size > 0 and bool(np.all(np.isfinite(arr) & (arr > 0)))
        return ok, tuple(arr.tolist()) if ok else value
    if kind == "subtask_model":
        return isinstance(value, str), value
    raise AssertionError(f"unknown kind {kind!r}")  # pragma: no cover - param() checks kinds


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class Declared:
    """Base of the frozen parameter dataclasses: validation, dicts, schema and slots, all
    from the fields' :class:`Spec`. Subclasses set ``error`` (the exception type) and
    ``label`` (how a message names a parameter: "gain {name}")."""

    error: ClassVar[type[RedteleopError]] = RedteleopError
    label: ClassVar[str] = "{name}"

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            spec: Spec = f.metadata["spec"]
            value = getattr(self, f.name)
            if spec.kind == "choice":
                if not (isinstance(value, str) and value in spec.choices):
                    raise self.error(f"{self.label.format(name=f.name)} must be one of "
                                     f"{', '.join(map(repr, spec.choices))}, got {_shown(value)}")
                continue
            ok, norm = _normalise(spec.kind, value, spec.optional)
            if not ok:
                raise self.error(f"{self.label.format(name=f.name)} must be {KINDS[spec.kind]}, "
                                 f"got {_shown(value)}")
            object.__setattr__(self, f.name, norm)

    # -- the declaration ---------------------------------------------------------------
    @classmethod
    def specs(cls) -> dict[str, Spec]:
        """name -> :class:`Spec` of every parameter, in declaration order."""
        return {f.name: f.metadata["spec"] for f in dataclasses.fields(cls)}  # type: ignore[arg-type]

    @classmethod
    def schema(cls) -> dict[str, dict[str, Any]]:
        """The scenario schema of these parameters: TOML table -> {key: kind}."""
        out: dict[str, dict[str, Any]] = {}
        for spec in cls.specs().values():
            if spec.toml:
                table, key = spec.toml.split(".")
                kind = spec.choices if spec.kind == "choice" else spec.kind
                out.setdefault(table, {})[key] = kind if spec.toml_kind is None else spec.toml_kind
        return out

    @classmethod
    def from_toml(cls, scenario: Mapping[str, Any]) -> Any:
        """The parameters a (validated) scenario sets, the others at their defaults; a TOML
        "none" is None."""
        kwargs = {}
        for name, spec in cls.specs().items():
            if not spec.toml:
                continue
            table, key = spec.toml.split(".")
            if key in scenario.get(table, {}):
                value = scenario[table][key]
                kwargs[name] = None if value == "none" and spec.optional else value
        return cls(**kwargs)

    # -- values ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Every parameter, JSON-safe (tuples as lists)."""
        return {name: list(v) if isinstance(v, tuple) else v
                for name, v in ((n, getattr(self, n)) for n in self.specs())}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Any:
        names = set(cls.specs())
        unknown = sorted(set(data) - names)
        if unknown:
            raise cls.error(f"unknown {cls.label.format(name='parameter').split()[0]}(s) {unknown}; "
                            f"known: {sorted(names)}")
        return cls(**dict(data))

    def replace(self, **changes: Any) -> Any:
        """A copy with ``changes`` (validated as at construction)."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    def kernel_values(self, m: int) -> dict[str, Any]:
        """slot ("vector.field") -> the value the kernel reads there, for a task of
        dimension m, of every parameter with a slot (:meth:`kernel_value` converts)."""
        return {spec.slot: self.kernel_value(name, m) for name, spec in self.specs().items() if spec.slot}

    def kernel_value(self, name: str, m: int) -> Any:
        """The kernel's form of parameter ``name``: a bool as 1.0 / 0.0, anything else as
        it is (subclasses expand per-row values)."""
        value = getattr(self, name)
        return (1.0 if value else 0.0) if isinstance(value, bool) else value
