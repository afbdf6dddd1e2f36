"""The figure of uvms montecarlo: box plots of the metrics per controller (and gain set)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import _plt, _save

BOX_METRICS = [("loss", "loss = J1+...+J6 (m s and rad s summed)"), ("J3", "J3 = ∫|e_z| dt [m s]"),
               ("J7", "J7 = max ‖e_pos‖ [m]"), ("J8", "J8 = ∫‖τ_v‖ dt [N s]")]


def boxplots_fig(rows, ctrls, failure=None, sets=None):
    """Box plots of loss, J3, J7, J8 per controller over the samples that did not diverge,
    one axes per metric labelled with its unit; with sets (gain set names) the sets' boxes
    side by side per controller, one colour each; a dashed line at each failure threshold
    (failure {J name: threshold}, e.g. J7 > 2 m); one figure legend below. rows: dicts of
    strings (samples.csv rows with controller, gains (sets), diverged, loss, J3, J7, J8)."""
    from ..columns import unit
    plt = _plt()
    from matplotlib.patches import Patch
    fig, axes = plt.subplots(1, 4, figsize=(13, 4.2), layout="constrained")
    groups = sets or [None]
    width = 0.8 / len(groups)
    handles = [Patch(facecolor=f"C{k}", alpha=0.5, edgecolor="k", label=f"gains {g}") for k, g in enumerate(sets or [])]
    for ax, (name, lab) in zip(axes, BOX_METRICS):
        for k, g in enumerate(groups):
            data = [[float(r[name]) for r in rows if r["controller"] == c and r["diverged"] != "true"
                     and (g is None or r["gains"] == g)] for c in ctrls]
            pos = np.arange(1, len(ctrls) + 1) + (k - (len(groups) - 1) / 2) * width
            style = {} if g is None else dict(patch_artist=True, boxprops=dict(facecolor=f"C{k}", alpha=0.5),
                                              medianprops=dict(color="k"))
            ax.boxplot(data, positions=pos, widths=0.6 * width if g is not None else None, manage_ticks=False,
                       **style)
        ax.set_xticks(np.arange(1, len(ctrls) + 1), ctrls)
        ax.set_xlim(0.5, len(ctrls) + 0.5)
        if name in (failure or {}):
            line = ax.axhline(failure[name], color="C3", ls="--", lw=1.2,
                              label=f"failure threshold: {name} > {failure[name]:g} {unit(name)}")
            handles.append(line)
        ax.set_title(name)
        ax.set_ylabel(lab, fontsize=8)
        ax.set_xlabel("controller")
        ax.grid(alpha=0.3)
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 4), fontsize=8)
    fig.suptitle("Monte Carlo: distributions over samples (diverged samples left out)")
    return fig


def montecarlo_boxplots(out, rows, ctrls, failure=None, sets=None):
    """uvms montecarlo: boxplots.png (see boxplots_fig)."""
    _save(boxplots_fig(rows, ctrls, failure, sets), Path(out) / "boxplots.png", 110)
