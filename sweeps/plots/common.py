"""The helpers every figure shares: the Agg pyplot, saving, readable log ticks, a legend
outside on the right, integer step axes and cell edges for heat maps."""

from __future__ import annotations

import numpy as np

DEG = 180.0 / np.pi


def _plt():
    """matplotlib.pyplot on the non-interactive Agg backend."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path, dpi):
    """Write fig as a PNG at dpi and close it."""
    fig.savefig(path, dpi=dpi)
    _plt().close(fig)


def _log_ticks(ax, axis="x", integer=False):
    """Readable ticks on a log or symlog axis (call after plotting): under one decade a few
    evenly spaced values (integers if integer), under 3 decades 1, 2, 5 x 10^k, else the
    decades; labelled plainly ('%g'), minor ticks unlabelled (no crowded '2x10^3 3x10^3')."""
    from matplotlib import ticker
    a = ax.xaxis if axis == "x" else ax.yaxis
    lo, hi = sorted(ax.get_xlim() if axis == "x" else ax.get_ylim())
    lt = a.get_transform().linthresh if a.get_scale() == "symlog" else None
    if lo > 0 and hi > lo:
        span = np.log10(hi / lo)
    else:                                                   # symlog through 0: the linear part counts one
        span = 1.0 + np.log10(max(abs(lo), abs(hi), lt or 1.0) / (lt or 1.0))
    if span < 1:
        major = ticker.MaxNLocator(nbins=4, integer=integer, min_n_ticks=2)
    else:
        subs = (1.0, 2.0, 5.0) if span < 3 else (1.0,)
        major = (ticker.LogLocator(base=10, subs=subs, numticks=12) if lt is None else
                 ticker.SymmetricalLogLocator(linthresh=lt, base=10, subs=subs))
    a.set_major_locator(major)
    a.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    if lt is None:
        a.set_minor_locator(ticker.LogLocator(base=10, subs=np.arange(2, 10), numticks=12))
    a.set_minor_formatter(ticker.NullFormatter())


def _legend_right(ax, **kw):
    """One legend, outside the axes on the right, vertically centred."""
    return ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, **kw)


def _step_axis(ax, k):
    """Integer step ticks; a single step gets the range step ± 1."""
    from matplotlib import ticker
    ax.xaxis.set_major_locator(ticker.MaxNLocator(integer=True, nbins=6, min_n_ticks=1))
    if len(k) and max(k) - min(k) < 2:
        ax.set_xlim(min(k) - 1, max(k) + 1)
    ax.set_xlabel("step")
    ax.grid(alpha=0.3)


def _edges(v, log):
    """Cell edges (n + 1,) around sorted centres v (n,), midpoints in log space if log."""
    v = np.asarray(v, float)
    if v.size == 1:
        return (np.array([v[0] / 1.5, v[0] * 1.5]) if log else np.array([v[0] - 0.5, v[0] + 0.5]))
    w = np.log(v) if log else v
    mid = (w[1:] + w[:-1]) / 2
    e = np.concatenate([[w[0] - (mid[0] - w[0])], mid, [w[-1] + (w[-1] - mid[-1])]])
    return np.exp(e) if log else e
