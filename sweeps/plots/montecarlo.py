"""The figure of uvms montecarlo: box plots of the metrics per controller."""

from __future__ import annotations

from pathlib import Path

from .common import _plt, _save

BOX_METRICS = [("loss", "loss = J1+...+J6 (m s and rad s summed)"), ("J3", "J3 = ∫|e_z| dt [m s]"),
               ("J7", "J7 = max ‖e_pos‖ [m]"), ("J8", "J8 = ∫‖τ_v‖ dt [N s]")]


def boxplots_fig(rows, ctrls):
    """Box plots of loss, J3, J7, J8 per controller over the samples that did not diverge,
    one axes per metric labelled with its unit; rows: dicts of strings (samples.csv rows with
    controller, diverged, loss, J3, J7, J8), ctrls: controller names."""
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(13, 3.8), layout="constrained")
    for ax, (name, lab) in zip(axes, BOX_METRICS):
        data = [[float(r[name]) for r in rows if r["controller"] == c and r["diverged"] != "true"] for c in ctrls]
        ax.boxplot(data, tick_labels=ctrls)
        ax.set_title(name)
        ax.set_ylabel(lab, fontsize=8)
        ax.set_xlabel("controller")
        ax.grid(alpha=0.3)
    fig.suptitle("Monte Carlo: distributions over samples (diverged samples left out)")
    return fig


def montecarlo_boxplots(out, rows, ctrls):
    """uvms montecarlo: boxplots.png (see boxplots_fig)."""
    _save(boxplots_fig(rows, ctrls), Path(out) / "boxplots.png", 110)
