"""Every figure the commands write.

One builder per figure returns the matplotlib Figure (so tests can inspect its Axes); the
writers the commands call (`simulate_figures`, `sweep_figure`, `sweep_figures_extra`,
`tune_history`, `baselines_figure`, `pareto_figure`, `montecarlo_boxplots`) build, save
the PNG under the same file name as before and close. Conventions: every axes carries one
physical unit, written in brackets in its label ("[m]", "[deg]", "[N]", "[N·m]", "[m s]",
...); at most one legend per axes, placed outside the data (or a figure legend); single
samples are drawn with markers so a one-step history shows; log axes get few, plainly
formatted ticks (no overlapping minor labels). matplotlib is imported on first use with the
non-interactive Agg backend, so importing this module stays cheap.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

BEST_K = 10          # sets in best_sets.png
HIGHLIGHT_K = 3      # best sets drawn bold in parallel_coordinates.png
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


# --- uvms simulate ------------------------------------------------------------------------

def tracking_fig(t, p, euler, ref_p, ref_euler, title):
    """Pose tracking, 3 x 2 axes: x, y, z [m] (left) and φ, θ, ψ [deg] (right) of the vehicle
    against the reference; t (T,), p, euler, ref_p, ref_euler (T, 3) [m, rad]."""
    plt = _plt()
    fig, ax = plt.subplots(3, 2, figsize=(11, 8), sharex=True, layout="constrained")
    labels = ["x [m]", "y [m]", "z [m]", "φ [deg]", "θ [deg]", "ψ [deg]"]
    for i in range(6):
        a = ax[i % 3, i // 3]
        act = p[:, i] if i < 3 else euler[:, i - 3] * DEG
        ref = ref_p[:, i] if i < 3 else ref_euler[:, i - 3] * DEG
        a.plot(t, ref, "k--", lw=1, label="reference")
        a.plot(t, act, lw=1.2, label="vehicle")
        a.set_ylabel(labels[i])
        a.grid(alpha=0.3)
    for a in ax[-1]:
        a.set_xlabel("t [s]")
    fig.suptitle(f"pose tracking: {title}")
    fig.legend(*ax[0, 0].get_legend_handles_labels(), loc="outside lower center", ncol=2, fontsize=8)
    return fig


def errors_forces_fig(t, e_pose, tau, title, tip=False):
    """Errors and vehicle forces on four axes, one unit each: position error [m] (of the tip
    in S3, tip=True), attitude error [deg], force X, Y, Z [N], torque K, M, N [N·m];
    t (T,), e_pose (T, 6) [m, rad], tau (T, >= 6) applied vehicle wrench [N, N·m]."""
    plt = _plt()
    fig, ax = plt.subplots(4, 1, figsize=(10, 9), sharex=True, layout="constrained")
    rows = [("tip position error [m]" if tip else "position error [m]", e_pose[:, :3], 1.0, ["e_x", "e_y", "e_z"]),
            ("attitude error [deg]", e_pose[:, 3:6], DEG, ["e_φ", "e_θ", "e_ψ"]),
            ("force τ_v [N]", tau[:, :3], 1.0, ["X", "Y", "Z"]),
            ("torque τ_v [N·m]", tau[:, 3:6], 1.0, ["K", "M", "N"])]
    for a, (ylabel, y, scale, names) in zip(ax, rows):
        for i, lab in enumerate(names):
            a.plot(t, y[:, i] * scale, lw=1, label=lab)
        a.set_ylabel(ylabel)
        a.grid(alpha=0.3)
        _legend_right(a)
    ax[-1].set_xlabel("t [s]")
    fig.suptitle(f"errors and applied vehicle forces: {title}")
    return fig


def adaptive_fig(t, theta_hat, theta_true, title):
    """The adaptive restoring parameters Θ̂_g against the whole system's true Θ_g, one axes
    per component (B − W [N], then three moments [N·m]); t (T,), theta_hat, theta_true (T, 4)."""
    plt = _plt()
    fig, ax = plt.subplots(4, 1, figsize=(9, 8), sharex=True, layout="constrained")
    names = ["B − W [N]", "W x_g − B x_b [N·m]", "W y_g − B y_b [N·m]", "W z_g − B z_b [N·m]"]
    for i in range(4):
        ax[i].plot(t, theta_hat[:, i], label="Θ̂_g (adaptive)")
        ax[i].plot(t, theta_true[:, i], "k--", lw=1, label="Θ_g true (whole system)")
        ax[i].set_ylabel(names[i], fontsize=9)
        ax[i].grid(alpha=0.3)
    ax[-1].set_xlabel("t [s]")
    fig.suptitle(f"adaptive parameters: {title}")
    fig.legend(*ax[0].get_legend_handles_labels(), loc="outside lower center", ncol=2, fontsize=8)
    return fig


def tip_path_fig(tip_p, ref, title):
    """End-effector path: a 3-D view (z down) and beside it the top view (x north up, y east
    right, equal scales), tip against its reference, start marked; tip_p, ref (T, 3) [m]."""
    plt = _plt()
    fig = plt.figure(figsize=(12, 5.5), layout="constrained")
    a3 = fig.add_subplot(1, 2, 1, projection="3d")
    a3.plot(tip_p[:, 0], tip_p[:, 1], tip_p[:, 2], lw=1.4, color="C0", label="tip")
    a3.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1, label="tip reference")      # dashed, on top
    a3.scatter(*tip_p[0], color="k", s=15, label="start")
    a3.set_xlabel("x [m]"); a3.set_ylabel("y [m]"); a3.set_zlabel("z [m] (down)")
    a3.invert_zaxis()
    a3.set_title("3-D view")
    a2 = fig.add_subplot(1, 2, 2)
    a2.plot(tip_p[:, 1], tip_p[:, 0], lw=1.4, color="C0")
    a2.plot(ref[:, 1], ref[:, 0], "k--", lw=1)
    a2.plot(tip_p[0, 1], tip_p[0, 0], "ko", ms=4)
    a2.set_xlabel("y [m] (east)"); a2.set_ylabel("x [m] (north)")
    a2.set_aspect("equal", adjustable="datalim")
    a2.grid(alpha=0.3)
    a2.set_title("top view (north up)")
    fig.suptitle(f"tip path: {title}")
    fig.legend(*a3.get_legend_handles_labels(), loc="outside lower center", ncol=3, fontsize=8)
    return fig


def _tip_reference(mission, tr):
    """The S3 tip reference at the recorded times (T, 3) [m]."""
    import jax
    import jax.numpy as jnp
    from uvms_jax import scenarios
    p0 = jnp.asarray(tr.tip_p[0])
    f = jax.vmap(lambda s: scenarios.tip_reference(mission.scenario, s, p0).p)
    return np.asarray(f(jnp.asarray(tr.t)))


def simulate_figures(out, tr, mission, theta_true, args):
    """uvms simulate: tracking.png, errors_forces.png, adaptive_parameters.png (proposed
    controller) and tip_path.png (S3) of the recorded trajectory tr (numpy leaves, time-major);
    theta_true (T, 4) the whole system's Θ_g. Returns the file names written."""
    out = Path(out)
    title = f"{mission.model.name}, {args.scenario}, {args.controller}"
    tip = mission.scenario.kind == "tip"
    _save(tracking_fig(tr.t, tr.p, tr.euler, tr.ref_p, tr.ref_euler, title), out / "tracking.png", 110)
    _save(errors_forces_fig(tr.t, tr.e_pose, tr.tau_applied, title, tip=tip), out / "errors_forces.png", 110)
    names = ["tracking.png", "errors_forces.png"]
    if args.controller == "proposed":
        _save(adaptive_fig(tr.t, tr.ctrl.vehicle.theta_hat, theta_true, title), out / "adaptive_parameters.png", 110)
        names.append("adaptive_parameters.png")
    if tip:
        _save(tip_path_fig(tr.tip_p, _tip_reference(mission, tr), title), out / "tip_path.png", 110)
        names.append("tip_path.png")
    return names


# --- uvms sweep ---------------------------------------------------------------------------

def _edges(v, log):
    """Cell edges (n + 1,) around sorted centres v (n,), midpoints in log space if log."""
    v = np.asarray(v, float)
    if v.size == 1:
        return (np.array([v[0] / 1.5, v[0] * 1.5]) if log else np.array([v[0] - 0.5, v[0] + 0.5]))
    w = np.log(v) if log else v
    mid = (w[1:] + w[:-1]) / 2
    e = np.concatenate([[w[0] - (mid[0] - w[0])], mid, [w[-1] + (w[-1] - mid[-1])]])
    return np.exp(e) if log else e


def sweep_fig(res, design):
    """Heat map of loss_mean over the first two parameters (grid, >= 2 parameters; min over
    the others) or scatter of loss_mean against the first parameter; res maps column name ->
    (N,) values of results.csv. Returns (Figure, file name)."""
    plt = _plt()
    p = design.params
    loss = res["loss_mean"]
    fig, ax = plt.subplots(figsize=(6, 4.5), layout="constrained")
    if design.method == "grid" and len(p) >= 2:
        xs, ys = np.unique(res[p[0].column]), np.unique(res[p[1].column])
        Z = np.full((ys.size, xs.size), np.nan)
        for x, y, l in zip(res[p[0].column], res[p[1].column], loss):
            i, j = np.searchsorted(ys, y), np.searchsorted(xs, x)
            if np.isfinite(l):
                Z[i, j] = l if np.isnan(Z[i, j]) else min(Z[i, j], l)
        mesh = ax.pcolormesh(_edges(xs, p[0].scale == "log"), _edges(ys, p[1].scale == "log"),
                             np.ma.masked_invalid(Z), shading="flat")
        fig.colorbar(mesh, ax=ax, label="loss_mean (J1+...+J6)" + (" (min over others)" if len(p) > 2 else ""))
        ax.set_ylabel(p[1].column)
        if p[1].scale == "log":
            ax.set_yscale("log")
            _log_ticks(ax, "y")
        name = "heatmap_loss.png"
    else:
        ax.scatter(res[p[0].column], loss, s=12)
        ax.set_ylabel("loss_mean (J1+...+J6)")
        ax.grid(alpha=0.3)
        name = "scatter_loss.png"
    ax.set_xlabel(p[0].column)
    if p[0].scale == "log":
        ax.set_xscale("log")
        _log_ticks(ax, "x")
    ax.set_title(f"sweep {design.scenario} / {design.controller}")
    return fig, name


def sweep_figure(out, design) -> str:
    """uvms sweep: heatmap_loss.png or scatter_loss.png from out/results.csv; returns the name."""
    from .sweep import read_results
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


def best_sets_fig(res, design, best):
    """The J1..J6 means of the best sets (indices best (k,), best first) as grouped bars on
    two axes, one unit each: J1..J3 = ∫|e_x,y,z| dt [m s], J4..J6 = ∫|e_φ,θ,ψ| dt [rad s];
    one figure legend (the sets' values) outside on the right."""
    plt = _plt()
    p = design.params
    fig, axs = plt.subplots(1, 2, figsize=(12, 4), layout="constrained")
    width = 0.8 / len(best)
    for ax, js, unit in zip(axs, [(1, 2, 3), (4, 5, 6)], ["m s", "rad s"]):
        for k, i in enumerate(best):
            label = f"#{k + 1}: " + ", ".join(f"{q.column}={res[q.column][i]:.4g}" for q in p)
            ax.bar(np.arange(3) + k * width, [res[f"J{j}_mean"][i] for j in js], width, label=label, color=f"C{k % 10}")
        ax.set_xticks(np.arange(3) + 0.4 - width / 2)
        ax.set_xticklabels([f"J{j}" for j in js])
        ax.set_yscale("log")
        _log_ticks(ax, "y")
        ax.set_xlabel("performance index (mean over seeds)")
        ax.set_ylabel(f"J{js[0]}..J{js[-1]} [{unit}]")
        ax.grid(alpha=0.3, axis="y")
    fig.legend(*axs[0].get_legend_handles_labels(), loc="outside right center", fontsize=7)
    fig.suptitle(f"best {len(best)} sets by loss_mean: sweep {design.scenario} / {design.controller}")
    return fig


def sweep_figures_extra(out, design) -> list:
    """uvms sweep: parallel_coordinates.png and best_sets.png (the BEST_K best sets) from
    out/results.csv; returns the file names written (none when no loss is finite)."""
    from .sweep import read_results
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


# --- uvms tune ----------------------------------------------------------------------------

MARGIN_LABELS = [("margin_1", "m_1 = λ_min(K_s)"), ("margin_2", "m_2 = λ_min(sym(K_d K_w M̂⁻¹))"),
                 ("margin_3", "m_3 = 2 β λ_min(K_Θ)"), ("r_star", "r* (ultimate bound)")]


def _step_axis(ax, k):
    """Integer step ticks; a single step gets the range step ± 1."""
    from matplotlib import ticker
    ax.xaxis.set_major_locator(ticker.MaxNLocator(integer=True, nbins=6, min_n_ticks=1))
    if len(k) and max(k) - min(k) < 2:
        ax.set_xlim(min(k) - 1, max(k) + 1)
    ax.set_xlabel("step")
    ax.grid(alpha=0.3)


def loss_fig(history):
    """Tuning loss, its J terms and stability penalty against the step, lines with markers
    (one step shows as points); history: list of dicts with step, loss, tracking, penalty."""
    plt = _plt()
    k = [h["step"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 3.5), layout="constrained")
    ms = 4 if len(k) < 50 else 0
    ax.plot(k, [h["loss"] for h in history], "-o", ms=ms, label="loss")
    ax.plot(k, [h["tracking"] for h in history], "--s", ms=ms, label="J terms")
    ax.plot(k, [h["penalty"] for h in history], ":^", ms=ms, label="stability penalty")
    ax.set_yscale("symlog", linthresh=1e-3)
    _log_ticks(ax, "y")
    _step_axis(ax, k)
    ax.set_ylabel("tuning loss (smooth J)")
    _legend_right(ax)
    return fig


def margins_fig(history):
    """The stability margins m_1, m_2, m_3 and r* against the step, one axes each, markers
    (one step shows); log scale where all positive, else a zero line; history as loss_fig."""
    plt = _plt()
    k = [h["step"] for h in history]
    fig, axs = plt.subplots(1, 4, figsize=(12, 3), layout="constrained")
    for ax, (key, lab) in zip(axs, MARGIN_LABELS):
        v = np.asarray([h[key] for h in history], float)
        ax.plot(k, v, "-o", ms=4 if len(k) < 50 else 0)
        if np.any(np.isfinite(v)) and np.all(v[np.isfinite(v)] > 0):
            ax.set_yscale("log")
        else:                                                          # zero or violated margins
            ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_title(lab.split(" = ")[0].split(" (")[0])
        ax.set_ylabel(lab, fontsize=8)
        _step_axis(ax, k)
    fig.suptitle("stability margins of the tuned gains (eqs. 15-17)")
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
    """Best tuning loss against rollouts (log axis) of each method, step curves with markers
    (a method without a generation in the budget says so in the legend); curves maps
    method -> (rollouts (n,), best loss (n,))."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 3.5), layout="constrained")
    for name, (x, y) in curves.items():
        ax.plot(x, y, "-o", ms=3, label=name if len(x) else f"{name} (none within the budget)",
                drawstyle="steps-post")
    ax.set_xlabel("rollouts")
    ax.set_ylabel("best tuning loss")
    ax.set_xscale("log")
    _log_ticks(ax, "x", integer=True)
    ax.grid(alpha=0.3)
    _legend_right(ax)
    return fig


def baselines_figure(out, curves):
    """uvms tune --baselines: baselines.png (see baselines_fig)."""
    _save(baselines_fig(curves), Path(out) / "baselines.png", 120)


def pareto_fig(rows, K, with_start):
    """Held-out tracking loss against J8 [N s] of the K tuned points rows[1:K+1] (dicts with
    lambda, tracking, J8), their non-dominated front, the paper's gains rows[-1] and, if
    with_start, the starting gains rows[0]; legend outside below."""
    from matplotlib import ticker
    from .tune_report import _non_dominated
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5), layout="constrained")
    tuned = rows[1:K + 1]
    front = sorted(_non_dominated(tuned), key=lambda r: r["J8"])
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


# --- uvms montecarlo ----------------------------------------------------------------------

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
