"""What crosses between the two sites, declared once per payload: :class:`PacketLayout`.

A payload is a flat float64 vector whose fields lie end to end in the order declared, as
the kernel's vectors do (``redteleop.law.layout``): each field a scalar (``()``) or a
vector whose size is an expression of the sending arm's joints ``n`` and the task's
dimension ``m`` (the kernel's shape expressions, :func:`redteleop.law.layout.evaluate`).
From that one declaration, at one sender's dimensions (:meth:`PacketLayout.at`, a
:class:`PacketFormat`):

- the offsets: :attr:`PacketFormat.slices`, :meth:`PacketFormat.slice`, the size in values
  and in bytes;
- the accessors, a named tuple ``<Name>Fields`` made from the field names:
  :meth:`PacketFormat.unpack` (views of a payload, scalars as values, as the kernel's
  ``unpack_<name>``), :meth:`PacketFormat.refs` (scalars as 1-value views, to write them
  in place, as ``refs_<name>``) and :meth:`PacketFormat.pack`;
- what the handshake's fingerprint covers (:func:`describe`): the field names, their sizes
  and the layout's version, so two sites that would read each other's bytes differently
  refuse each other (``redteleop.network.handshake``).

A payload's bytes are its values as the machine's float64, in field order; a payload of
another length is refused (:class:`~redteleop.errors.PacketError` here; a site counts the
datagram under "size", ``redteleop.network.link``).

The declarations: what :class:`~redteleop.network.sites.TwoSites` sends through its
emulated channel (:data:`MASTER_STATE`, :data:`SLAVE_STATE`), and what a site on a real
network sends (``redteleop.network.link``): the same fields and the sender's step time
(:data:`MASTER_PACKET`, :data:`SLAVE_PACKET`).
"""

from __future__ import annotations

from collections import namedtuple
from typing import Any, Iterable, NamedTuple, Sequence

import numpy as np

from ..errors import PacketError
from ..law.layout import evaluate

#: The dimensions a payload's sizes may use: the sending arm's joints, the task's dimension.
DIMS = ("n", "m")


class PacketField(NamedTuple):
    """One field of a payload: its name and its size expression ("" for a scalar)."""

    name: str
    size: str


def _field(entry: Any, layout: str) -> PacketField:
    if not (isinstance(entry, (tuple, list)) and len(entry) == 2):
        raise PacketError(f"packet layout {layout}: a field is (name, size), got {entry!r}")
    name, size = entry
    if not (isinstance(name, str) and name.isidentifier() and not name.startswith("_")):
        raise PacketError(f"packet layout {layout}: a field's name must be an identifier not starting with '_', "
                          f"got {name!r}")
    if isinstance(size, tuple) and size == ():
        return PacketField(name, "")
    if isinstance(size, bool) or not isinstance(size, (int, str)) or (isinstance(size, int) and size < 1):
        raise PacketError(f"packet layout {layout}: field {name}'s size must be () (a scalar), an integer >= 1 or "
                          f"an expression of {' and '.join(DIMS)}, got {size!r}")
    try:   # an expression that names anything but n and m fails here, not at its first packet
        evaluate(str(size), dict.fromkeys(DIMS, 1))
    except (ValueError, SyntaxError, TypeError) as e:
        raise PacketError(f"packet layout {layout}: field {name}: {e}") from None
    return PacketField(name, str(size))


def _dimension(value: Any, name: str, layout: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise PacketError(f"packet layout {layout}: {name} must be an integer >= 1, got {value!r}")
    return int(value)


class PacketLayout:
    """The declaration of one payload (module docstring).

    ``name``: an identifier (the accessors' tuple is ``<Name>Fields``); ``fields``:
    (name, size) in wire order, size ``()`` for a scalar, else an integer >= 1 or an
    expression of ``n`` and ``m``; ``version``: raised when a field's meaning changes and
    its size does not (the handshake compares it with the names and sizes).
    """

    def __init__(self, name: str, fields: Iterable[Sequence[Any]], version: int = 1) -> None:
        if not (isinstance(name, str) and name.isidentifier() and not name.startswith("_")):
            raise PacketError(f"packet layout: the name must be an identifier not starting with '_', got {name!r}")
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise PacketError(f"packet layout {name}: version must be an integer >= 1, got {version!r}")
        self.name, self.version = name, version
        self.fields = tuple(_field(entry, name) for entry in fields)
        if not self.fields:
            raise PacketError(f"packet layout {name}: no fields")
        self.names = tuple(f.name for f in self.fields)
        twice = sorted({n for n in self.names if self.names.count(n) > 1})
        if twice:
            raise PacketError(f"packet layout {name}: fields declared twice: {', '.join(twice)}")
        self.Fields = namedtuple(f"{name.title().replace('_', '')}Fields", self.names)  # type: ignore[misc]
        self._formats: dict[tuple[int, int], PacketFormat] = {}

    def extended(self, name: str, fields: Iterable[Sequence[Any]], version: int | None = None) -> "PacketLayout":
        """A payload that carries this one's fields and then ``fields`` (version: this
        one's unless given)."""
        mine = [(f.name, f.size if f.size else ()) for f in self.fields]
        return PacketLayout(name, [*mine, *fields], self.version if version is None else version)

    def at(self, n: int, m: int) -> "PacketFormat":
        """The payload of a sender whose arm has ``n`` joints, for a task of dimension ``m``."""
        key = (_dimension(n, "n", self.name), _dimension(m, "m", self.name))
        fmt = self._formats.get(key)
        if fmt is None:
            fmt = self._formats[key] = PacketFormat(self, *key)
        return fmt

    def __repr__(self) -> str:
        return f"PacketLayout({self.name!r}, {[(f.name, f.size or ()) for f in self.fields]}, version={self.version})"


class PacketFormat:
    """A :class:`PacketLayout` at one sender's dimensions: the offsets and the accessors
    (module docstring). Made by :meth:`PacketLayout.at`."""

    def __init__(self, layout: PacketLayout, n: int, m: int) -> None:
        self.layout, self.n, self.m = layout, n, m
        self.what = f"packet {layout.name} (n = {n}, m = {m})"
        env = {"n": n, "m": m}
        self.slices: dict[str, slice | int] = {}
        self.sizes: dict[str, int] = {}
        o = 0
        for f in layout.fields:
            size = evaluate(f.size, env) if f.size else 1
            if size < 1:
                raise PacketError(f"{self.what}: field {f.name} has size {f.size} = {size}")
            self.slices[f.name] = slice(o, o + size) if f.size else o
            self.sizes[f.name] = size
            o += size
        self.size = o
        self.nbytes = 8 * o
        self._where = tuple(self.slices.values())
        self._refs = tuple(slice(s, s + 1) if isinstance(s, int) else s for s in self._where)
        self._names = frozenset(layout.names)
        # (name, where, its shape): what pack checks, once per field
        self._plan = tuple((name, where, () if isinstance(where, int) else (self.sizes[name],))
                           for name, where in self.slices.items())
        self.text = ", ".join(f"{name} {size}" for name, size in self.sizes.items())

    def slice(self, name: str) -> slice:
        """Where field ``name`` lies in the payload (a scalar: a slice of one value)."""
        where = self.slices.get(name)
        if where is None:
            raise PacketError(f"{self.what}: no field {name!r}; its fields are {', '.join(self.layout.names)}")
        return slice(where, where + 1) if isinstance(where, int) else where

    def array(self, data: Any) -> np.ndarray:
        """The payload ``data`` (a float64 vector, or its bytes) as a float64 vector of
        this layout's size, without a copy; any other length is a
        :class:`~redteleop.errors.PacketError`."""
        if isinstance(data, np.ndarray):
            if data.dtype != np.float64 or data.shape != (self.size,):
                raise PacketError(f"{self.what}: expected {self.size} float64 values ({self.text}), "
                                  f"got {data.dtype} of shape {data.shape}")
            return data
        try:
            view = memoryview(data)
        except TypeError:
            raise PacketError(f"{self.what}: a payload is a float64 vector or bytes, got {type(data).__name__}") \
                from None
        if view.nbytes != self.nbytes:
            raise PacketError(f"{self.what}: payload of {view.nbytes} bytes, expected {self.nbytes} "
                              f"({self.size} float64: {self.text})")
        return np.frombuffer(view, dtype=np.float64)

    def unpack(self, data: Any) -> Any:
        """The fields of payload ``data`` by name (views; scalars as values)."""
        vec = self.array(data)
        return self.layout.Fields(*[vec[where] for where in self._where])

    def refs(self, vec: np.ndarray) -> Any:
        """The fields of vector ``vec`` by name, each a view to write in place (a scalar:
        a view of its one value)."""
        vec = self.array(vec)
        return self.layout.Fields(*[vec[where] for where in self._refs])

    def zeros(self) -> np.ndarray:
        return np.zeros(self.size)

    def pack(self, **values: Any) -> np.ndarray:
        """A new payload with every field given by name, each checked against its size (a
        scalar: one number)."""
        if values.keys() != self._names:
            missing = [name for name in self.layout.names if name not in values]
            unknown = sorted(set(values) - self._names)
            raise PacketError(f"{self.what}: missing fields {missing}, unknown fields {unknown}")
        vec = np.empty(self.size)
        for name, where, want in self._plan:
            value = values[name]
            # numbers and float64 arrays of the right shape go straight in (TwoSites packs
            # two payloads a step); anything else is converted, then checked
            if not (isinstance(value, float) if not want else
                    isinstance(value, np.ndarray) and value.dtype == np.float64 and value.shape == want):
                try:
                    value = np.asarray(value, dtype=np.float64)
                except (TypeError, ValueError):
                    raise PacketError(f"{self.what}: field {name} must be numbers, got {value!r}") from None
                if value.shape != want:
                    raise PacketError(f"{self.what}: field {name} takes "
                                      f"{'one number' if not want else f'{want[0]} values'}, got shape {value.shape}")
            vec[where] = value
        return vec

    def describe(self) -> dict[str, Any]:
        """The layout at these dimensions, JSON-safe: its name, version, and each field's
        name and size in order (what the handshake compares)."""
        return {"name": self.layout.name, "version": self.layout.version,
                "fields": [[name, size] for name, size in self.sizes.items()]}

    def __repr__(self) -> str:
        return f"PacketFormat({self.layout.name!r}, n={self.n}, m={self.m}: {self.text})"


#: What the master site sends (``TwoSites``' channel, ``redteleop.network.sites``): its
#: arm's joint state (q_m, v_m), E_in,m, the energy its arm has put into the network so far
#: (the passivity controller's budget at the slave), and the operator's clutch (1 engaged).
MASTER_STATE = PacketLayout("master_state", [("q", "n"), ("v", "n"), ("E_in", ()), ("clutch", ())])
#: What the slave site sends: its arm's joint state (q_s, v_s), E_in,s, f_hat_e, its own
#: estimate of the environment force at its tool point (what a reflecting master reflects),
#: and the stamp of the master data it held when it computed f_hat_e (that force's round
#: trip, ``redteleop.network.compensation``).
SLAVE_STATE = PacketLayout("slave_state", [("q", "n"), ("v", "n"), ("E_in", ()), ("f_e", "m"), ("stamp", ())])
#: On a real network (``redteleop.network.link``) each payload also carries the sender's
#: step time ``t``: the slave's reference stamp is the master's, and a reflecting master
#: reads the round trip from it.
MASTER_PACKET = MASTER_STATE.extended("master_packet", [("t", ())])
SLAVE_PACKET = SLAVE_STATE.extended("slave_packet", [("t", ())])


def describe(n1: int, n2: int, m: int) -> dict[str, Any]:
    """The payloads of the two sites of a teleoperator (arms of n1 and n2 joints, task of
    dimension m) on a real network, as the handshake's fingerprint covers them."""
    return {"master": MASTER_PACKET.at(n1, m).describe(), "slave": SLAVE_PACKET.at(n2, m).describe()}


def summary(description: Any) -> str:
    """One line of a :meth:`PacketFormat.describe` (a peer's, hence checked: a
    description that is not one reads "none" or "unreadable")."""
    if description is None:
        return "none"
    try:
        fields = ", ".join(f"{name} {size}" for name, size in description["fields"])
        return f"{description['name']} v{description['version']} ({fields})"
    except (TypeError, KeyError, ValueError):
        return "unreadable"


def differences(mine: Any, theirs: Any, me: str, them: str) -> list[str]:
    """What differs between two sites' :func:`describe`, one phrase per payload."""
    out = []
    for role in ("master", "slave"):
        a = mine.get(role) if isinstance(mine, dict) else None
        b = theirs.get(role) if isinstance(theirs, dict) else None
        if a != b:
            out.append(f"{role} packet: {me} {summary(a)}, {them} {summary(b)}")
    return out
