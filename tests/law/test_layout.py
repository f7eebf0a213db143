"""Named layouts (``redteleop.law.layout``): offsets, views, slices and packing derived from
one list of fields, and a wrong or missing field an error naming it."""

from __future__ import annotations

import numpy as np
import pytest

from redteleop.law.layout import Layout


def test_layout_derives_offsets_views_and_packing():
    """Fields end to end in spec order; views, slices and pack agree; adding a field is
    one entry; a wrong shape or a missing field is an error naming it."""
    lay = Layout("demo", ("n1", "n2", "m"), [("a", "N"), ("s", ()), ("b", ("m", "K")), ("c", "2 * n1 + 1")])
    assert lay.size(2, 3, 3) == 5 + 1 + 18 + 5
    assert lay.slices(2, 3, 3) == {"a": slice(0, 5), "s": 5, "b": slice(6, 24), "c": slice(24, 29)}
    b = np.arange(18.0).reshape(3, 6)
    vec = lay.pack(2, 3, 3, a=np.ones(5), s=2.5, b=b, c=np.full(5, 7.0))
    views = lay.views(vec, 2, 3, 3)
    np.testing.assert_array_equal(views.b, b)
    assert views.s == 2.5 and np.shares_memory(views.a, vec)
    with pytest.raises(ValueError, match="field b has shape"):
        lay.pack(2, 3, 3, a=np.ones(5), s=1.0, b=np.ones(3), c=np.ones(5))
    with pytest.raises(TypeError, match="missing \\['c'\\]"):
        lay.pack(2, 3, 3, a=np.ones(5), s=1.0, b=b)
    more = Layout("demo2", ("n1", "n2", "m"), [*((f.name, f.shape) for f in lay.fields), ("extra", "m")])
    assert more.size(2, 3, 3) == lay.size(2, 3, 3) + 3 and more.slices(2, 3, 3)["extra"] == slice(29, 32)
