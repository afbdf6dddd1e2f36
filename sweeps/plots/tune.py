"""The figures of uvms tune: the loss and stability-margin histories, the baselines'
best-loss curves and the tracking / J8 Pareto front."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import _legend_right, _log_ticks, _plt, _save, _step_axis

MARGIN_LABELS = [("margin_1", "m_1 = λ_min(K_s)"), ("margin_2", "m_2 = λ_min(sym(K_d K_w M̂⁻¹))"),
                 ("margin_3", "m_3 = 2 β λ_min(K_Θ)"), ("r_star", "r* (ultimate bound)")]


def non_dominated(rows):
    """The rows no other row beats in both tracking and J8 (lower is better)."""
    return [r for r in rows if not any(o["tracking"] <= r["tracking"] and o["J8"] <= r["J8"]
                                       and (o["tracking"] < r["tracking"] or o["J8"] < r["J8"]) for o in rows)]


def _scale_to_data(ax, v):
    """A log y axis where the finite values are positive and span more than a decade, else
    linear; either way limited to the data (matplotlib's 5 % margins), never to 0 or a floor."""
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if v.size and v.min() > 0 and v.max() > 10 * v.min():
        ax.set_yscale("log")
        _log_ticks(ax, "y")


LOSS_PANELS = [("loss", "loss"), ("tracking", "J terms"), ("penalty", "stability penalty")]


def loss_fig(history):
    """The tuning loss, its J terms and its stability penalty against the step, one axes each
    with its own limits (a fall from 17 to 12 fills its axes; the loss line never hides the
    J terms'), lines with markers (one step shows as points); history: list of dicts with
    step, loss, tracking, penalty."""
    plt = _plt()
    k = [h["step"] for h in history]
    fig, axs = plt.subplots(3, 1, figsize=(6, 5.5), sharex=True, layout="constrained")
    ms = 4 if len(k) < 50 else 0
    for n, (ax, (key, name), style) in enumerate(zip(axs, LOSS_PANELS, ("-o", "--s", ":^"))):
        v = [h[key] for h in history]
        ax.plot(k, v, style, ms=ms, color=f"C{n}")
        ax.set_ylabel(name)
        _scale_to_data(ax, v)
        _step_axis(ax, k)
    for ax in axs[:-1]:
        ax.set_xlabel("")
    fig.suptitle("tuning loss = J terms + stability penalty (smooth J, normalised)", fontsize=10)
    return fig


def margins_fig(history):
    """The stability margins m_1, m_2, m_3 and r* of each step's gains against the step, one
    axes each, markers (one step shows); log scale where all positive, else a zero line;
    history as loss_fig."""
    plt = _plt()
    k = [h["step"] for h in history]
    fig, axs = plt.subplots(1, 4, figsize=(12, 3), layout="constrained")
    for ax, (key, lab) in zip(axs, MARGIN_LABELS):
        v = np.asarray([h[key] for h in history], float)
        ax.plot(k, v, "-o", ms=4 if len(k) < 50 else 0)
        if np.any(np.isfinite(v)) and np.all(v[np.isfinite(v)] > 0):
            ax.set_yscale("log")
            _log_ticks(ax, "y")
        else:                                                          # zero or violated margins
            ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_title(lab.split(" = ")[0].split(" (")[0])
        ax.set_ylabel(lab, fontsize=8)
        _step_axis(ax, k)
    fig.suptitle("stability margins of the gains at each step (eqs. 15-17; the condition holds while "
                 "m_1, m_2, m_3 > 0)")
    return fig


def tune_history(out, history, certified):
    """uvms tune: loss.png and, for certified (proposed-controller) runs, margins.png of the
    history rows (list of dicts, one per step). Nothing for an empty history."""
    if not history:
        return
    _save(loss_fig(history), Path(out) / "loss.png", 120)
    if certified:
        _save(margins_fig(history), Path(out) / "margins.png", 120)


def baselines_fig(curves):
    """Best tuning loss of each method against rollouts (log axis) and, when the curves carry
    times, against wall time from the method's start, its compilation included (second
    panel): step curves with markers (a method without a generation in the budget says so
    in the legend); curves maps method -> (rollouts (n,), best loss (n,)[, time_s (n,)])."""
    plt = _plt()
    timed = all(len(c) == 3 for c in curves.values())
    fig, axs = plt.subplots(1, 2 if timed else 1, figsize=(11 if timed else 6.5, 3.5), layout="constrained",
                            squeeze=False)
    panels = [(axs[0, 0], 0, "rollouts")] + ([(axs[0, 1], 2, "wall time from the method's start [s]")] if timed else [])
    for ax, col, xlabel in panels:
        for name, c in curves.items():
            ax.plot(c[col], c[1], "-o", ms=3, label=name if len(c[0]) else f"{name} (none within the budget)",
                    drawstyle="steps-post")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("best tuning loss")
        ax.set_xscale("log")
        _log_ticks(ax, "x", integer=col == 0)
        ax.grid(alpha=0.3)
    _legend_right(axs[0, -1])
    return fig


def baselines_figure(out, curves):
    """uvms tune --baselines: baselines.png (see baselines_fig)."""
    _save(baselines_fig(curves), Path(out) / "baselines.png", 120)


def pareto_fig(rows, K, with_start):
    """Held-out tracking loss against J8 [N s] of the K tuned points rows[1:K+1] (dicts with
    lambda, tracking, J8), their non-dominated front, the paper's gains rows[-1] and, if
    with_start, the starting gains rows[0]; legend outside below."""
    from matplotlib import ticker
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5), layout="constrained")
    tuned = rows[1:K + 1]
    front = sorted(non_dominated(tuned), key=lambda r: r["J8"])
    ax.plot([r["J8"] for r in tuned], [r["tracking"] for r in tuned], "o", color="C0", label="tuned, weight λ of J8")
    ax.plot([r["J8"] for r in front], [r["tracking"] for r in front], "-", color="C0", label="non-dominated")
    for r in tuned:
        ax.annotate(f"λ={r['lambda']:.2f}", (r["J8"], r["tracking"]), textcoords="offset points", xytext=(4, 4),
                    fontsize=8)
    ax.plot(rows[-1]["J8"], rows[-1]["tracking"], "r*", ms=12, label="paper's gains")
    if with_start:
        ax.plot(rows[0]["J8"], rows[0]["tracking"], "ks", label="starting gains")
    ax.xaxis.set_major_locator(ticker.MaxNLocator(nbins=5))
    ax.yaxis.set_major_locator(ticker.MaxNLocator(nbins=6))
    ax.set_xlabel("J8 = ∫‖τ_v‖ dt [N s] (held-out mean)")
    ax.set_ylabel("tracking loss (held-out mean)")
    ax.grid(alpha=0.3)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=2, fontsize=8)
    return fig


def pareto_figure(out, rows, K, with_start):
    """uvms tune --pareto: pareto.png (see pareto_fig)."""
    _save(pareto_fig(rows, K, with_start), Path(out) / "pareto.png", 120)
