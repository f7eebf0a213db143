"""Legends that never cover the data they describe (matplotlib).

A panel asks for its legend with :func:`legend`: ``where="best"`` lets matplotlib place it
inside the axes where it covers least, ``"below"`` / ``"right"`` puts it outside. Before a
figure is saved, :func:`settle` draws it, measures each inside legend's box against every
curve, marker and filled region of its axes (and of their twins) in display coordinates,
and moves a legend that still covers something below its axes; the constrained layout then
makes room for it. Artists whose gid is :data:`BACKGROUND` (shaded time spans, the inside
of a wall or an object's footprint under the paths) may be covered: they are context, not
data, and usually span the whole panel. :func:`saved` settles a figure and writes it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

#: gid of an artist a legend may cover (a shaded span or region behind the data).
BACKGROUND = "background"
#: Legend font size (points): the axis labels' size less one.
LEGEND_SIZE = 9.0
#: Space between an axes' x-axis labels and a legend placed below it (points).
_PAD = 4.0

WHERE = ("best", "below", "right")


def legend(ax, handles: Sequence | None = None, labels: Sequence[str] | None = None, *, where: str = "best",
           ncol: int = 1, **kwargs: Any):
    """The legend of ``ax`` (its labelled artists unless ``handles``/``labels`` are given),
    at ``where`` (:data:`WHERE`); returns it. ``"best"`` legends are checked by
    :func:`settle` and moved below their axes if they cover data."""
    if where not in WHERE:
        raise ValueError(f"legend: where must be one of {WHERE}, got {where!r}")
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    kw = {"fontsize": LEGEND_SIZE, "ncol": ncol, "framealpha": 0.9, **kwargs}
    if where == "best":
        leg = ax.legend(handles, labels, loc="best", **kw)
    elif where == "right":
        leg = ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, **kw)
    else:
        # as wide as the axes (never wider: the layout would shrink the axes to fit it)
        leg = ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(0.0, 0.0, 1.0, 0.0), mode="expand",
                        borderaxespad=0.0, **kw)
    leg._redteleop_where = where  # type: ignore[attr-defined]
    leg._redteleop_args = (list(handles), list(labels or []), kw)  # type: ignore[attr-defined]
    return leg


def _segments_hit(xy: np.ndarray, box) -> bool:
    """Whether the polyline ``xy`` (display coordinates, NaN rows break it) has a vertex in
    ``box`` or a segment crossing it (Liang-Barsky clipping of every segment at once)."""
    if len(xy) == 0:
        return False
    finite = np.isfinite(xy).all(axis=1)
    x0, x1, y0, y1 = box.x0, box.x1, box.y0, box.y1
    inside = finite & (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
    if inside.any():
        return True
    if len(xy) < 2:
        return False
    ok = finite[:-1] & finite[1:]
    p, d = xy[:-1][ok], np.diff(xy, axis=0)[ok]
    if not len(p):
        return False
    lo, hi = np.zeros(len(p)), np.ones(len(p))
    for k, (a, b) in enumerate(((x0, x1), (y0, y1))):
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (a - p[:, k]) / d[:, k], (b - p[:, k]) / d[:, k]
        still = d[:, k] == 0
        # a segment parallel to this axis: inside the slab for all t, or never
        out_slab = still & ((p[:, k] < a) | (p[:, k] > b))
        t_in, t_out = np.where(still, -np.inf, np.minimum(ta, tb)), np.where(still, np.inf, np.maximum(ta, tb))
        lo, hi = np.maximum(lo, t_in), np.minimum(hi, t_out)
        hi = np.where(out_slab, -1.0, hi)
    return bool((lo <= hi).any())


def _artist_paths(artist) -> list[tuple[Any, bool]]:
    """(display vertices, filled) of what ``artist`` draws."""
    from matplotlib.collections import Collection, PathCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    if isinstance(artist, Line2D):
        path = artist.get_transform().transform_path(artist.get_path())
        return [(path.vertices, False)]
    if isinstance(artist, Patch):
        path = artist.get_transform().transform_path(artist.get_path())
        return [(path.vertices, artist.get_fill())]
    if isinstance(artist, Collection):
        if isinstance(artist, PathCollection):   # markers (scatter): the points themselves
            return [(artist.get_offset_transform().transform(artist.get_offsets()), False)]
        tr = artist.get_transform()
        return [(tr.transform_path(p).vertices, True) for p in artist.get_paths()]
    return []


def covered(leg, axes: Sequence | None = None) -> list:
    """The visible, non-background artists of ``axes`` (default: the legend's axes and its
    twins) that the drawn legend ``leg`` covers: a vertex or segment inside its box, or a
    filled region containing a corner of it. Call after the figure is drawn."""
    from matplotlib.path import Path

    box = leg.get_window_extent()
    if axes is None:
        axes = twins(leg.axes)
    corners = np.array([[box.x0, box.y0], [box.x1, box.y0], [box.x1, box.y1], [box.x0, box.y1]])
    hits = []
    for ax in axes:
        for artist in list(ax.lines) + list(ax.collections) + list(ax.patches):
            if not artist.get_visible() or artist.get_gid() == BACKGROUND or artist is ax.patch:
                continue
            for xy, filled in _artist_paths(artist):
                if _segments_hit(np.asarray(xy, dtype=float), box) or (
                        filled and len(xy) > 2 and Path(xy).contains_points(corners).any()):
                    hits.append(artist)
                    break
    return hits


def twins(ax) -> list:
    """``ax`` and the axes drawn on the same place (``twinx``)."""
    return [a for a in ax.figure.axes if a is ax or a.get_position().bounds == ax.get_position().bounds]


def _below(leg) -> None:
    """Replace an axes' legend by the same one below the axes."""
    ax = leg.axes
    handles, labels, kw = leg._redteleop_args
    leg.remove()
    legend(ax, handles, labels, where="below", **{k: v for k, v in kw.items() if k not in ("fontsize", "framealpha")})


def legends(fig) -> list:
    """Every axes legend of ``fig``."""
    return [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]


def settle(fig, passes: int = 2) -> list:
    """Draw ``fig`` and move each inside legend that covers data below its axes; a legend
    below its axes is also offset under the x-axis labels. Returns the legends moved."""
    moved = []
    for _ in range(passes):
        fig.canvas.draw()
        bad = [leg for leg in legends(fig) if getattr(leg, "_redteleop_where", "best") == "best" and covered(leg)]
        if not bad:
            break
        for leg in bad:
            moved.append(leg.axes)
            _below(leg)
    _under_labels(fig)
    return moved


def _under_labels(fig) -> None:
    """Offset every below-the-axes legend by the height of its axes' x-axis labels."""
    from matplotlib.transforms import offset_copy

    below = [leg for leg in legends(fig) if getattr(leg, "_redteleop_where", "") == "below"]
    if not below:
        return
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for leg in below:
        ax = leg.axes
        # the lowest x-axis decoration of the axes and its twins (a twin's own x axis is hidden)
        boxes = [a.xaxis.get_tightbbox(renderer) for a in twins(ax)]
        low = min((bb.y0 for bb in boxes if bb is not None), default=ax.bbox.y0)
        drop = max(ax.bbox.y0 - low, 0.0) * 72.0 / fig.dpi + _PAD
        leg.set_bbox_to_anchor((0.0, 0.0, 1.0, 0.0), transform=offset_copy(ax.transAxes, fig=fig, x=0.0, y=-drop,
                                                                            units="points"))
    fig.canvas.draw()


def saved(fig, path: str | Path | None):
    """``fig`` with its legends settled (moved off the data they would cover), also written
    to ``path`` (PNG, PDF, SVG: by the suffix) when one is given."""
    settle(fig)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=100)
    return fig
