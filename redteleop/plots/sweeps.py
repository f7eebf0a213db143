"""The figure of a sweep's table (:func:`redteleop.sweep`): a metric against a parameter
(lines with the Monte-Carlo spread), a gain map (heatmap), or a histogram."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.labels import axis_label, describe
from ..errors import RedteleopError
from .layout import legend, saved

SWEEP_KINDS = ("auto", "line", "heatmap", "hist")
#: A heatmap whose cells differ by less than this fraction is drawn in one colour.
FLAT_SPREAD = 1e-3


#: A line panel whose values vary by less than this fraction of their size starts its
#: axis at zero: run-to-run noise of a flat metric is not drawn as a zig-zag.
FLAT_LINE = 0.2


def _sweep_limits(ax, values: np.ndarray, logy: bool) -> None:
    """Limits of a line panel: a non-negative metric whose spread is small against its
    size from 0 (linear) or over at least a decade around it (log), so the axis shows how
    much the metric changes, not its noise magnified."""
    v = values[np.isfinite(values)]
    if not v.size:
        return
    lo, hi = float(v.min()), float(v.max())
    if logy:
        if lo > 0 and hi / lo < 10.0:
            mid = np.sqrt(lo * hi)
            ax.set_ylim(mid / np.sqrt(10.0), mid * np.sqrt(10.0))
        return
    if lo >= 0 and hi > 0 and (hi - lo) < FLAT_LINE * hi:
        ax.set_ylim(0.0, 1.15 * hi)


def plot_sweep(df, x: str, y: str | list[str] | None = None, hue: str | None = None, *, kind: str = "auto",
               path: str | Path | None = None, logy: bool = False, bins: int = 20, title: str | None = None):
    """A figure of a sweep's table (``redteleop.sweep``), one panel per metric in ``y``.

    ``kind``: "line": y against x, one line per value of ``hue``; where several runs share
    a point (Monte-Carlo samples) the line is their median and the band their min..max.
    "heatmap": x across, ``hue`` up, the colour the median y of the cell (a gain map).
    "hist": the histogram of ``x``, one per value of ``hue``. "auto": hist without ``y``,
    line with it. Only rows with status ``ok`` are drawn; the title says how many others
    there were. Returns the Figure; with ``path`` it is also written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if kind not in SWEEP_KINDS:
        raise RedteleopError(f"plot_sweep: kind must be one of {list(SWEEP_KINDS)}, got {kind!r}")
    if kind == "auto":
        kind = "hist" if y is None else "line"
    ys = [None] if kind == "hist" else ([y] if isinstance(y, str) else list(y or []))
    if kind != "hist" and not ys:
        raise RedteleopError(f"plot_sweep: kind {kind!r} needs y (a metric column)")
    if kind == "heatmap" and hue is None:
        raise RedteleopError("plot_sweep: a heatmap needs hue (the second parameter, drawn up)")
    for col in [x, hue, *ys]:
        if col is not None and col not in df.columns:
            raise RedteleopError(f"plot_sweep: no column {col!r}; columns: {list(df.columns)}")
    ok = df[df["status"] == "ok"] if "status" in df.columns else df
    left_out = len(df) - len(ok)
    fig = Figure(figsize=(5.5 * len(ys), 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(1, len(ys)))
    groups = [(None, ok)] if hue is None else list(ok.groupby(hue, sort=True))
    for ax, metric in zip(axes, ys):
        flat = False
        if kind == "hist":
            values = ok[x].to_numpy(float)
            edges = np.histogram_bin_edges(values[np.isfinite(values)], bins=bins)
            for value, g in groups:
                ax.hist(g[x].to_numpy(float), bins=edges, alpha=0.6 if hue else 0.9, edgecolor="white",
                        label=None if hue is None else f"{describe(hue)[0]} = {value:g}")
            ax.set_xlabel(axis_label(x))
            ax.set_ylabel("runs")
        elif kind == "line":
            for value, g in groups:
                stats = g.groupby(x, sort=True)[metric].agg(["median", "min", "max"])
                xs = stats.index.to_numpy(float)
                line, = ax.plot(xs, stats["median"], "o-",
                                label=None if hue is None else f"{describe(hue)[0]} = {value:g}")
                if (stats["max"] > stats["min"]).any():
                    ax.fill_between(xs, stats["min"], stats["max"], color=line.get_color(), alpha=0.2)
            ax.set_xlabel(axis_label(x))
            ax.set_ylabel(axis_label(str(metric)))
            _sweep_limits(ax, ok[metric].to_numpy(float), logy)
        else:
            cells = ok.pivot_table(index=hue, columns=x, values=metric, aggfunc="median")
            data = cells.to_numpy(float)
            shown = np.log10(data) if logy else data
            lo, hi = np.nanmin(shown), np.nanmax(shown)
            flat = np.nanmax(data) - np.nanmin(data) <= FLAT_SPREAD * np.nanmax(np.abs(data))
            if flat:  # colours would only show rounding: one colour, said in the title
                lo, hi = lo - 1.0, hi + 1.0
                metric_title = f"{describe(str(metric))[0]} (the same in every cell to {100 * FLAT_SPREAD:g} %)"
            im = ax.imshow(shown, origin="lower", aspect="auto", cmap="viridis", vmin=lo, vmax=hi)
            ax.set_xticks(range(cells.shape[1]), [f"{v:g}" for v in cells.columns])
            ax.set_yticks(range(cells.shape[0]), [f"{v:g}" for v in cells.index])
            for (i, j), v in np.ndenumerate(data):
                dark = np.isfinite(shown[i, j]) and (shown[i, j] - lo) < 0.5 * (hi - lo)
                ax.text(j, i, "-" if not np.isfinite(v) else f"{v:.3g}", ha="center", va="center", fontsize=8,
                        color="w" if dark else "k")
            if not flat:
                unit = describe(str(metric))[1]
                # the title says what the colour is; the bar its scale
                bar = fig.colorbar(im, ax=ax, label=("log10 of the value" + (f" in {unit}" if unit else "")) if logy
                                   else (unit or "value"))
                bar.formatter.set_useOffset(False)  # type: ignore[attr-defined]
            ax.grid(False)
            ax.set_xlabel(axis_label(x))
            ax.set_ylabel(axis_label(str(hue)))
        if logy and kind == "line":
            ax.set_yscale("log")
        if hue is not None and kind != "heatmap":
            legend(ax)
        if kind != "heatmap":
            ax.grid(True, alpha=0.3)
        ax.set_title(metric_title if kind == "heatmap" and flat else describe(metric or x)[0], fontsize=10, loc="left")
    if title is None:
        title = f"{len(ok)} runs" + (f" ({left_out} diverged or failed, not drawn)" if left_out else "")
    fig.suptitle(title, fontsize=11)
    return saved(fig, path)
