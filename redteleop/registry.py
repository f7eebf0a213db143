"""Named entries of an extension point: the delay compensations, the input devices, the
plants a scenario names. An entry is registered once, by name, as an object or as
``"module:attribute"`` (imported when first asked for: what the scenario schema checks
must not load the network's or a device's code); an unknown name is one error that lists
the known ones. A new entry touches its own module and one :meth:`Registry.register`."""

from __future__ import annotations

import importlib
from typing import Any, Callable, Generic, Iterator, TypeVar

from .errors import RedteleopError

T = TypeVar("T")


class Registry(Generic[T]):
    """The entries of one extension point, by name (``what`` names it in errors)."""

    def __init__(self, what: str, entries: dict[str, str | T] | None = None) -> None:
        if not what:
            raise ValueError("Registry: say what it holds")
        self.what = what
        self._entries: dict[str, str | T] = {}
        for name, entry in (entries or {}).items():
            self.register(name, entry)

    def register(self, name: str, entry: str | T | None = None) -> Any:
        """Add ``entry`` under ``name`` (a name already taken is refused); without an entry,
        a decorator that registers what it decorates."""
        if not isinstance(name, str) or not name or name != name.strip():
            raise RedteleopError(f"{self.what}: a name must be a non-empty string without outer spaces, got {name!r}")
        if entry is None:
            def decorate(obj: T) -> T:
                self.register(name, obj)
                return obj
            return decorate
        if name in self._entries:
            raise RedteleopError(f"{self.what} {name!r} is already registered")
        if isinstance(entry, str) and ":" not in entry:
            raise RedteleopError(f"{self.what} {name!r}: a lazy entry is 'module:attribute', got {entry!r}")
        self._entries[name] = entry
        return entry

    def names(self) -> tuple[str, ...]:
        """The registered names, in registration order."""
        return tuple(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def unknown(self, name: Any, where: str = "") -> RedteleopError:
        """The error for a name not registered: it lists the known ones."""
        return RedteleopError(f"{where}unknown {self.what} {name!r}; known: {', '.join(self._entries)}")

    def get(self, name: str, where: str = "") -> T:
        """The entry ``name`` (imported now if it was registered lazily)."""
        if name not in self._entries:
            raise self.unknown(name, where)
        entry = self._entries[name]
        if isinstance(entry, str):
            module, _, attr = entry.partition(":")
            entry = getattr(importlib.import_module(module), attr)
            self._entries[name] = entry
        return entry  # type: ignore[return-value]

    def make(self, name: str, *args: Any, where: str = "", **kwargs: Any) -> Any:
        """``get(name)(*args, **kwargs)``: the entry, when it is a factory, called."""
        factory: Callable[..., Any] = self.get(name, where)  # type: ignore[assignment]
        return factory(*args, **kwargs)

    def __repr__(self) -> str:
        return f"Registry({self.what!r}, {list(self._entries)})"
