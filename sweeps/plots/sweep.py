"""The figures of uvms sweep: the loss heat map or scatter, parallel coordinates and the
best sets, read from results.csv."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .common import _edges, _log_ticks, _plt, _save

BEST_K = 10          # sets in best_sets.png
HIGHLIGHT_K = 3      # best sets drawn bold in parallel_coordinates.png


def read_results(path) -> dict:
    """A CSV of numbers (header row first) as {column: (N,) float array}."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    cols = rows[0]
    data = np.array([[float(x) for x in r] for r in rows[1:]], float).reshape(-1, len(cols))
    return {c: data[:, j] for j, c in enumerate(cols)}


def sweep_fig(res, design):
    """Heat map of loss_mean over the first two parameters (grid, >= 2 parameters; min over
    the others) or scatter of loss_mean against the first parameter; res maps column name ->
    (N,) values of results.csv. Returns (Figure, file name)."""
    plt = _plt()
    p = design.params
    loss = res["loss_mean"]
    fig, ax = plt.subplots(figsize=(6, 4.5), layout="constrained")
    best = ""
    if design.method == "grid" and len(p) >= 2:
        xs, ys = np.unique(res[p[0].column]), np.unique(res[p[1].column])
        Z = np.full((ys.size, xs.size), np.nan)
        for x, y, l in zip(res[p[0].column], res[p[1].column], loss):
            i, j = np.searchsorted(ys, y), np.searchsorted(xs, x)
            if np.isfinite(l):
                Z[i, j] = l if np.isnan(Z[i, j]) else min(Z[i, j], l)
        mesh = ax.pcolormesh(_edges(xs, p[0].scale == "log"), _edges(ys, p[1].scale == "log"),
                             np.ma.masked_invalid(Z), shading="flat", edgecolors="white", linewidth=0.8)
        fig.colorbar(mesh, ax=ax, label="loss_mean (J1+...+J6)" + (" (min over others)" if len(p) > 2 else ""))
        if np.isfinite(Z).any():
            i, j = np.unravel_index(np.nanargmin(Z), Z.shape)
            ax.plot(xs[j], ys[i], "*", ms=16, color="white", mec="black", mew=1.0)
            best = _best(Z[i, j], [(p[0].column, xs[j]), (p[1].column, ys[i])])
        if np.isnan(Z).any():
            ax.set_facecolor("0.8")
            best += "; grey: every seed diverged"
        ax.set_ylabel(p[1].column)
        if p[1].scale == "log":
            ax.set_yscale("log")
            _log_ticks(ax, "y")
        name = "heatmap_loss.png"
    else:
        ax.scatter(res[p[0].column], loss, s=12)
        if np.isfinite(loss).any():
            i = np.nanargmin(loss)
            ax.plot(res[p[0].column][i], loss[i], "*", ms=14, color="C3", mec="black", mew=0.8)
            best = _best(loss[i], [(q.column, res[q.column][i]) for q in p])
        ax.set_ylabel("loss_mean (J1+...+J6)")
        ax.grid(alpha=0.3)
        name = "scatter_loss.png"
    ax.set_xlabel(p[0].column)
    if p[0].scale == "log":
        ax.set_xscale("log")
        _log_ticks(ax, "x")
    ax.set_title(f"sweep {design.scenario} / {design.controller}" + best, fontsize=10)
    return fig, name


def _best(loss, at) -> str:
    """The title line naming the best set: its loss_mean and its parameter values."""
    return f"\n★ best: loss_mean {loss:.4g} at " + ", ".join(f"{c}={v:.4g}" for c, v in at)


def sweep_figure(out, design) -> str:
    """uvms sweep: heatmap_loss.png or scatter_loss.png from out/results.csv; returns the name."""
    fig, name = sweep_fig(read_results(Path(out) / "results.csv"), design)
    _save(fig, Path(out) / name, 100)
    return name


def parallel_coordinates_fig(res, design, highlight=HIGHLIGHT_K):
    """Parallel coordinates of the swept parameters and loss_mean, each axis normalised to
    its range (log10 for log-scale parameters; its min and max written at its ends), thin
    lines coloured by loss with a colorbar, the `highlight` best sets bold on top; res maps
    column name -> (N,) values. None when no loss is finite."""
    plt = _plt()
    from matplotlib import cm, colors
    p, loss = design.params, res["loss_mean"]
    ok = np.isfinite(loss)
    if not np.any(ok):
        return None
    order = np.argsort(np.where(ok, loss, np.inf))[:int(ok.sum())]
    best = set(order[:highlight].tolist())
    cols = [q.column for q in p] + ["loss_mean"]
    logs = [q.scale == "log" for q in p] + [False]
    fig, ax = plt.subplots(figsize=(max(6, 1.8 * len(cols)), 4.2), layout="constrained")
    norm = colors.Normalize(np.min(loss[ok]), max(np.max(loss[ok]), np.min(loss[ok]) * (1 + 1e-12) + 1e-300))
    cmap = plt.get_cmap("viridis")                  # low loss dark: the bold best lines stand out
    y = np.empty((loss.size, len(cols)))
    for j, (c, lg) in enumerate(zip(cols, logs)):
        x = np.log10(np.maximum(res[c], 1e-300)) if lg else res[c]
        lo, hi = np.nanmin(x[ok]), np.nanmax(x[ok])
        y[:, j] = (x - lo) / (hi - lo) if hi > lo else 0.5
        vlo, vhi = np.nanmin(res[c][ok]), np.nanmax(res[c][ok])
        ax.axvline(j, color="0.3", lw=0.8, zorder=1)
        ax.annotate(f"{vlo:.4g}", (j, 0), xytext=(0, -3), textcoords="offset points", ha="center", va="top", fontsize=7)
        ax.annotate(f"{vhi:.4g}", (j, 1), xytext=(0, 3), textcoords="offset points", ha="center", va="bottom", fontsize=7)
    for i in order[::-1]:
        bold = i in best
        ax.plot(range(len(cols)), y[i], color=cmap(norm(loss[i])), lw=2.2 if bold else 0.6,
                alpha=1.0 if bold else 0.45, zorder=3 if bold else 2)
    ax.set_xticks(range(len(cols)))
    ax.set_xticklabels([c + ("\n(log axis)" if lg else "") for c, lg in zip(cols, logs)])
    ax.set_xlim(-0.2, len(cols) - 0.8)
    ax.set_ylim(-0.1, 1.1)
    ax.set_yticks([])
    ax.set_xlabel("swept parameter")
    ax.set_ylabel("value, min to max of each axis")
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, label="loss_mean (J1+...+J6)")
    ax.set_title(f"parallel coordinates of {order.size} sets (best {len(best)} bold)")
    return fig


J_LABELS = ["J1 = ∫|e_x| dt [m s]", "J2 = ∫|e_y| dt [m s]", "J3 = ∫|e_z| dt [m s]",
            "J4 = ∫|e_φ| dt [rad s]", "J5 = ∫|e_θ| dt [rad s]", "J6 = ∫|e_ψ| dt [rad s]"]


def best_sets_fig(res, design, best):
    """The J1..J6 means of the best sets (indices best (k,), best first): one axes per J,
    a bar per set on a linear axis from 0 (bar heights compare as ratios), sets in rank
    order and colour; one figure legend (the sets' values) outside on the right."""
    plt = _plt()
    p = design.params
    fig, axs = plt.subplots(2, 3, figsize=(13, 5.5), layout="constrained")
    ranks = np.arange(len(best))
    for j, (ax, lab) in enumerate(zip(axs.ravel(), J_LABELS)):
        for k, i in enumerate(best):
            label = f"#{k + 1}: " + ", ".join(f"{q.column}={res[q.column][i]:.4g}" for q in p)
            ax.bar(k, res[f"J{j + 1}_mean"][i], 0.8, label=label, color=f"C{k % 10}")
        ax.set_ylim(bottom=0)
        ax.set_xticks(ranks, [f"#{k + 1}" for k in ranks], fontsize=8)
        ax.set_xlabel("set, by rank", fontsize=8)
        ax.set_ylabel(lab, fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    fig.legend(*axs[0, 0].get_legend_handles_labels(), loc="outside right center", fontsize=7)
    fig.suptitle(f"J1..J6 (mean over seeds) of the best {len(best)} sets by loss_mean: "
                 f"sweep {design.scenario} / {design.controller}")
    return fig


def sweep_figures_extra(out, design) -> list:
    """uvms sweep: parallel_coordinates.png and best_sets.png (the BEST_K best sets) from
    out/results.csv; returns the file names written (none when no loss is finite)."""
    out = Path(out)
    res = read_results(out / "results.csv")
    fig = parallel_coordinates_fig(res, design)
    if fig is None:
        return []
    _save(fig, out / "parallel_coordinates.png", 100)
    loss = res["loss_mean"]
    ok = np.isfinite(loss)
    best = np.argsort(np.where(ok, loss, np.inf))[:min(BEST_K, int(ok.sum()))]
    _save(best_sets_fig(res, design, best), out / "best_sets.png", 100)
    return ["parallel_coordinates.png", "best_sets.png"]
