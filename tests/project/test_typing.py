"""The public API is annotated: every parameter and the return of every public function,
class constructor and public method reachable from ``redteleop.__all__`` (mypy checks the
package itself in ``make test``)."""

from __future__ import annotations

import inspect

import pytest

import redteleop as rt


def _public_callables():
    for name in rt.__all__:
        obj = getattr(rt, name)
        if inspect.isclass(obj) and obj.__module__.startswith("redteleop") and not issubclass(obj, BaseException) \
                and not getattr(obj, "_is_protocol", False):
            for attr, member in vars(obj).items():
                if (attr == "__init__" or not attr.startswith("_")) and inspect.isfunction(member):
                    yield f"{name}.{attr}", member
        elif inspect.isfunction(obj) and obj.__module__.startswith("redteleop"):
            yield name, obj


@pytest.mark.parametrize("name,func", list(_public_callables()), ids=lambda x: x if isinstance(x, str) else "")
def test_public_callable_is_fully_annotated(name, func):
    sig = inspect.signature(func)
    missing = [p.name for p in sig.parameters.values()
               if p.name not in ("self", "cls") and p.annotation is inspect.Parameter.empty]
    assert not missing, f"{name}: parameters without annotation {missing}"
    assert sig.return_annotation is not inspect.Signature.empty, f"{name}: no return annotation"
