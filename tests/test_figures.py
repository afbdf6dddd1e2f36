"""Every figure of sweeps/plots.py, built from small synthetic data (no JAX, no simulation)
and checked through matplotlib's objects: axis labels with units, one unit per axes, at most
one legend per axes without repeated entries, legends clear of the data, tick labels that do
not overlap, single samples visible, a colorbar where colour carries a value."""

import re
from pathlib import Path
from types import SimpleNamespace as NS

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.legend import Legend  # noqa: E402
from mpl_toolkits.mplot3d import Axes3D  # noqa: E402

from sweeps import plots  # noqa: E402


@pytest.fixture(autouse=True)
def _close_all():
    yield
    plt.close("all")


# --- checks -------------------------------------------------------------------------------

def _is_cbar(ax):
    return ax.get_label() == "<colorbar>"


def _plain(fig):
    """The 2-D data axes (no colorbars, no 3-D axes)."""
    return [a for a in fig.axes if not _is_cbar(a) and not isinstance(a, Axes3D)]


def _units(label):
    return re.findall(r"\[([^\]]+)\]", label)


def _legends(fig):
    """Every legend of the figure: figure legends and the Legend artists of each axes."""
    return list(fig.legends) + [c for a in fig.axes for c in a.get_children() if isinstance(c, Legend)]


def check_labels(fig):
    """Every 2-D axes has a y label and an x label (its own or that of an axes sharing its x)."""
    for a in _plain(fig):
        assert a.get_ylabel(), f"axes {a.get_title()!r} has no y label"
        sib = a.get_shared_x_axes().get_siblings(a)
        assert any(s.get_xlabel() for s in sib), f"axes {a.get_ylabel()!r} has no x label"
    for a in fig.axes:
        if _is_cbar(a):
            assert a.get_ylabel() or a.get_xlabel(), "colorbar without a label"


def _renderer(fig):
    if not isinstance(fig.canvas, FigureCanvasAgg):     # a figure the writer closed
        FigureCanvasAgg(fig)
    fig.canvas.draw()                       # lays the figure out (constrained layout) once
    return fig.canvas.get_renderer()


def check_legends(fig, r):
    """At most one legend per axes, no entry twice in the whole figure, and no legend over
    data: no line vertex (inside its axes) and no bar lies under any legend's box."""
    for a in fig.axes:
        assert sum(isinstance(c, Legend) for c in a.get_children()) <= 1
    texts = [t.get_text() for leg in _legends(fig) for t in leg.get_texts()]
    assert len(texts) == len(set(texts)), f"repeated legend entries {texts}"
    for leg in _legends(fig):
        box = leg.get_window_extent(r)
        for a in _plain(fig):
            abox = a.get_window_extent(r)
            for line in a.get_lines():
                xy = line.get_transform().transform(np.asarray(line.get_xydata(), float))
                xy = xy[np.all(np.isfinite(xy), axis=1)]
                inside_ax = ((xy[:, 0] >= abox.x0) & (xy[:, 0] <= abox.x1) & (xy[:, 1] >= abox.y0)
                             & (xy[:, 1] <= abox.y1))
                under = ((xy[:, 0] > box.x0) & (xy[:, 0] < box.x1) & (xy[:, 1] > box.y0) & (xy[:, 1] < box.y1))
                assert not np.any(inside_ax & under), f"legend covers data of {a.get_ylabel()!r}"
            for patch in a.patches:
                assert not patch.get_window_extent(r).overlaps(box), f"legend covers bars of {a.get_ylabel()!r}"


def check_ticks(fig, r):
    """No two tick labels (major or minor) of one axis overlap or touch (2 px apart at least)."""
    for a in _plain(fig):
        for axis in (a.xaxis, a.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            labels = [t for minor in (False, True) for t, loc in
                      zip(axis.get_ticklabels(minor=minor), axis.get_ticklocs(minor=minor))
                      if t.get_visible() and t.get_text() and lo <= loc <= hi]
            boxes = [t.get_window_extent(r).padded(1.0) for t in labels]
            for i in range(len(boxes)):
                for j in range(i + 1, len(boxes)):
                    assert not boxes[i].overlaps(boxes[j]), \
                        f"tick labels {labels[i].get_text()!r} and {labels[j].get_text()!r} overlap"


def check_all(fig):
    check_labels(fig)
    r = _renderer(fig)
    check_legends(fig, r)
    check_ticks(fig, r)


@pytest.fixture
def saved(monkeypatch):
    """file name -> the Figure a writer saved (written at 30 dpi here: the same files, faster)."""
    figs, real = {}, Figure.savefig

    def save(self, path, *a, **k):
        figs[Path(path).name] = self
        real(self, path, *a, **{**k, "dpi": 30})
    monkeypatch.setattr(Figure, "savefig", save)
    return figs


# --- synthetic data -----------------------------------------------------------------------

T = 200
t = np.linspace(0.0, 5.0, T)
rng = np.random.default_rng(0)


def _wiggle(n, scale):
    """(T, n) signals that fill their axes (a legend inside would cover some of them)."""
    return scale * np.stack([np.sin(7 * t + k) + 0.3 * rng.standard_normal(T) for k in range(n)], 1)


def _trajectory():
    e = np.concatenate([_wiggle(3, 0.5), _wiggle(3, 0.02)], 1)
    tau = np.concatenate([_wiggle(3, 3000.0), _wiggle(3, 800.0), _wiggle(2, 5.0)], 1)
    return NS(t=t, p=_wiggle(3, 1.0), euler=_wiggle(3, 0.1), ref_p=_wiggle(3, 1.0), ref_euler=_wiggle(3, 0.1),
              e_pose=e, tau_applied=tau, tip_p=_wiggle(3, 0.5) + 2.0,
              ctrl=NS(vehicle=NS(theta_hat=_wiggle(4, 100.0))))


def _design(method, params):
    return NS(method=method, scenario="S2", controller="proposed",
              params=[NS(column=c, scale=s) for c, s in params], columns=[c for c, _ in params])


def _sweep_results(n=40):
    """Random design over K_s (log, 500..8000), beta (linear), K_d (log, 1..30) with J means."""
    rng = np.random.default_rng(1)
    res = {"K_s": rng.permutation(np.geomspace(500, 8000, n)), "beta": rng.uniform(0, 0.2, n),
           "K_d": np.exp(rng.uniform(0, np.log(30), n))}
    J = np.abs(rng.normal(1.0, 0.5, (n, 6))) * (1 + 1000 / res["K_s"])[:, None]
    res.update({f"J{j + 1}_mean": J[:, j] for j in range(6)}, loss_mean=J.sum(1))
    return res, _design("random", [("K_s", "log"), ("beta", "linear"), ("K_d", "log")])


def _write_csv(path, res):
    cols = list(res)
    rows = [",".join(repr(float(res[c][i])) for c in cols) for i in range(len(res[cols[0]]))]
    path.write_text(",".join(cols) + "\n" + "\n".join(rows) + "\n")


HISTORY_1 = [{"step": 0, "loss": 2.0, "tracking": 1.5, "penalty": 0.5, "margin_1": 3.0, "margin_2": 1.0,
              "margin_3": 0.2, "r_star": 0.1}]


# --- uvms simulate ------------------------------------------------------------------------

def test_tracking_units_and_legend_clear_of_data():
    tr = _trajectory()
    fig = plots.tracking_fig(tr.t, tr.p, tr.euler, tr.ref_p, tr.ref_euler, "m, S2, proposed")
    check_all(fig)
    units = sorted(_units(a.get_ylabel())[0] for a in _plain(fig))
    assert units == ["deg"] * 3 + ["m"] * 3
    assert all(_units(a.get_xlabel()) == ["s"] for a in _plain(fig) if a.get_xlabel())


@pytest.mark.parametrize("tip", [False, True])
def test_errors_forces_one_unit_per_axes(tip):
    tr = _trajectory()
    fig = plots.errors_forces_fig(tr.t, tr.e_pose, tr.tau_applied, "m, S3, proposed", tip=tip)
    check_all(fig)
    units = []
    for a in _plain(fig):
        u = _units(a.get_ylabel())
        assert len(u) == 1 and "," not in u[0], f"mixed units in {a.get_ylabel()!r}"
        assert len(a.get_lines()) == 3
        units.append(u[0])
    assert units[0] == "m" and units[1] in ("rad", "deg") and units[2] == "N" and units[3] in ("N·m", "N m")
    assert ("tip" in _plain(fig)[0].get_ylabel()) == tip
    # the attitude axes shows the attitude errors (deg: scaled by 180/π)
    y = _plain(fig)[1].get_lines()[0].get_ydata()
    scale = 180 / np.pi if units[1] == "deg" else 1.0
    np.testing.assert_allclose(y, tr.e_pose[:, 3] * scale)


def test_adaptive_parameters_units_and_legend():
    tr = _trajectory()
    fig = plots.adaptive_fig(tr.t, tr.ctrl.vehicle.theta_hat, _wiggle(4, 100.0), "m, S2, proposed")
    check_all(fig)
    assert [_units(a.get_ylabel()) for a in _plain(fig)] == [["N"], ["N·m"], ["N·m"], ["N·m"]]
    assert len(_legends(fig)) == 1


def test_tip_path_has_3d_and_top_view():
    tr = _trajectory()
    fig = plots.tip_path_fig(tr.tip_p, tr.tip_p + 0.1, "m, S3, proposed")
    check_all(fig)
    a3 = [a for a in fig.axes if isinstance(a, Axes3D)]
    a2 = _plain(fig)
    assert len(a3) == 1 and len(a2) == 1
    labels = {a2[0].get_xlabel().split(" (")[0], a2[0].get_ylabel().split(" (")[0]}
    assert labels == {"x [m]", "y [m]"}
    assert a2[0].get_aspect() == 1.0                                   # equal scales
    assert len(a2[0].get_lines()) >= 2                                 # tip and reference
    assert a3[0].get_xlabel() == "x [m]" and a3[0].get_ylabel() == "y [m]" and "[m]" in a3[0].get_zlabel()


def test_simulate_figures_writes_the_files(tmp_path, monkeypatch, saved):
    tr = _trajectory()
    monkeypatch.setattr(plots.mission, "_tip_reference", lambda mission, tr: tr.tip_p + 0.1)     # no JAX
    mission = NS(model=NS(name="m"), scenario=NS(kind="tip"))
    names = plots.simulate_figures(tmp_path, tr, mission, _wiggle(4, 1.0), NS(scenario="S3", controller="proposed"))
    assert names == ["tracking.png", "errors_forces.png", "adaptive_parameters.png", "tip_path.png"]
    assert sorted(saved) == sorted(names)
    for n in names:
        assert (tmp_path / n).stat().st_size > 1000
    assert [_units(a.get_ylabel()) for a in _plain(saved["errors_forces.png"])] == [["m"], ["deg"], ["N"], ["N·m"]]
    assert len(_plain(saved["tip_path.png"])) == 1                      # the top view beside the 3-D one
    mission = NS(model=NS(name="m"), scenario=NS(kind="vehicle"))
    monkeypatch.setattr(plots.mission, "_save", lambda fig, path, dpi: plt.close(fig))    # names only
    assert plots.simulate_figures(tmp_path / ".", tr, mission, None, NS(scenario="S2", controller="pid")) == \
        ["tracking.png", "errors_forces.png"]


# --- uvms sweep ---------------------------------------------------------------------------

def test_sweep_scatter_log_ticks_do_not_overlap():
    res, d = _sweep_results()
    fig, name = plots.sweep_fig(res, d)
    assert name == "scatter_loss.png"
    check_all(fig)
    assert fig.axes[0].get_xscale() == "log"
    i = np.argmin(res["loss_mean"])                                     # the best set starred
    assert [(ln.get_xdata()[0], ln.get_ydata()[0]) for ln in fig.axes[0].get_lines()] == \
        [(res["K_s"][i], res["loss_mean"][i])] and "best" in fig.axes[0].get_title()


def test_sweep_heat_map_has_colorbar():
    xs, ys = np.geomspace(500, 8000, 5), np.array([0.0, 0.1])
    X, Y = np.meshgrid(xs, ys)
    res = {"K_s": X.ravel(), "beta": Y.ravel(), "loss_mean": (X * (1 + Y)).ravel()}
    fig, name = plots.sweep_fig(res, _design("grid", [("K_s", "log"), ("beta", "linear")]))
    assert name == "heatmap_loss.png"
    check_all(fig)
    assert any(_is_cbar(a) for a in fig.axes)
    # the log axis (1.5 decades) reads: >= 3 labelled ticks in view, plain numbers
    ax = _plain(fig)[0]
    lo, hi = ax.get_xlim()
    shown = [t.get_text() for minor in (False, True)
             for t, x in zip(ax.xaxis.get_ticklabels(minor=minor), ax.xaxis.get_ticklocs(minor=minor))
             if t.get_text() and lo <= x <= hi]
    assert len(shown) >= 3 and all(float(x) > 0 for x in shown), shown


def test_sweep_heat_map_marks_the_best_cell_and_the_grid():
    """A marker on the cell of the lowest loss_mean (named in the title), cell edges drawn."""
    xs, ys = np.geomspace(500, 8000, 5), np.array([0.0, 0.1, 0.2])
    X, Y = np.meshgrid(xs, ys)
    L = (np.log(X) - np.log(2000)) ** 2 + (Y - 0.1) ** 2
    res = {"K_s": X.ravel(), "beta": Y.ravel(), "loss_mean": L.ravel()}
    fig, _ = plots.sweep_fig(res, _design("grid", [("K_s", "log"), ("beta", "linear")]))
    check_all(fig)
    ax = _plain(fig)[0]
    marks = [(ln.get_xdata()[0], ln.get_ydata()[0]) for ln in ax.get_lines() if ln.get_marker() not in ("", "None")]
    assert marks == [(xs[2], 0.1)]
    assert "best" in ax.get_title() and "K_s=2000" in ax.get_title()
    mesh = ax.collections[0]
    assert mesh.get_linewidth()[0] > 0 and mesh.get_edgecolor().shape[0] == 1


def test_parallel_coordinates_thin_lines_and_colorbar():
    res, d = _sweep_results()
    fig = plots.parallel_coordinates_fig(res, d)
    check_all(fig)
    cbar = [a for a in fig.axes if _is_cbar(a)]
    assert len(cbar) == 1 and "loss" in cbar[0].get_ylabel()
    widths = [ln.get_linewidth() for ln in _plain(fig)[0].get_lines() if len(ln.get_xdata()) > 2]
    assert len(widths) == 40
    bold = [w for w in widths if w >= 1.5]
    assert 1 <= len(bold) <= plots.HIGHLIGHT_K and max(widths) > min(widths)
    assert np.median(widths) <= 1.0
    assert plots.parallel_coordinates_fig({**res, "loss_mean": np.full(40, np.nan)}, d) is None


def test_best_sets_one_unit_per_axes_and_legend_outside():
    res, d = _sweep_results()
    best = np.argsort(res["loss_mean"])[:plots.BEST_K]
    fig = plots.best_sets_fig(res, d, best)
    check_all(fig)
    assert [_units(a.get_ylabel()) for a in _plain(fig)] == [["m s"]] * 3 + [["rad s"]] * 3
    assert len(_legends(fig)) == 1 and len(_legends(fig)[0].get_texts()) == plots.BEST_K


def test_best_sets_bars_from_zero_on_linear_axes():
    """Bar heights compare as ratios: every axes linear from 0, its bars the sets' J means."""
    res, d = _sweep_results()
    best = np.argsort(res["loss_mean"])[:plots.BEST_K]
    fig = plots.best_sets_fig(res, d, best)
    for j, a in enumerate(_plain(fig)):
        assert a.get_yscale() == "linear" and a.get_ylim()[0] == 0
        np.testing.assert_allclose([p.get_height() for p in a.patches], res[f"J{j + 1}_mean"][best])


def test_sweep_writers_read_results_csv(tmp_path, saved):
    res, d = _sweep_results(12)
    _write_csv(tmp_path / "results.csv", res)
    assert plots.sweep_figure(tmp_path, d) == "scatter_loss.png"
    assert plots.sweep_figures_extra(tmp_path, d) == ["parallel_coordinates.png", "best_sets.png"]
    for n in ("scatter_loss.png", "parallel_coordinates.png", "best_sets.png"):
        assert (tmp_path / n).stat().st_size > 1000
    assert any(_is_cbar(a) for a in saved["parallel_coordinates.png"].axes)
    _write_csv(tmp_path / "results.csv", {**res, "loss_mean": np.full(12, np.nan)})
    assert plots.sweep_figures_extra(tmp_path, d) == []                 # no finite loss: no figure


# --- uvms tune ----------------------------------------------------------------------------

def _visible_points(ax):
    """Lines that show their samples: a marker and >= 1 finite point (scatter: >= 1 offset)."""
    lines = [ln for ln in ax.get_lines() if np.isfinite(np.asarray(ln.get_ydata(), float)).any()
             and ln.get_marker() not in (None, "", "None", " ") and ln.get_markersize() > 0]
    return len(lines) + sum(len(c.get_offsets()) for c in ax.collections)


def test_one_step_tune_history_is_visible():
    fig = plots.loss_fig(HISTORY_1)
    check_all(fig)
    assert [_visible_points(a) for a in fig.axes] == [1, 1, 1]
    fig = plots.margins_fig(HISTORY_1)
    check_all(fig)
    assert len(_plain(fig)) == 4 and all(_visible_points(a) >= 1 for a in _plain(fig))


def test_tune_history_writes_the_files(tmp_path, saved):
    plots.tune_history(tmp_path / ".", [], True)
    assert not list(tmp_path.iterdir())
    plots.tune_history(tmp_path, HISTORY_1, False)
    assert [p.name for p in tmp_path.iterdir()] == ["loss.png"]
    assert sum(_visible_points(a) for a in saved["loss.png"].axes) == 3     # one step: three points
    hist = [{**HISTORY_1[0], "step": k, "loss": 2.0 / (k + 1)} for k in range(5)]
    plots.tune_history(tmp_path, hist, True)
    assert (tmp_path / "margins.png").stat().st_size > 1000


def test_loss_axes_bracket_their_data():
    """A fall from 17 to 11.8 with no penalty: the loss and the J terms each on their own
    linear axes limited to the data (not 1e-3..10 of a symlog shared with a zero penalty)."""
    hist = [{**HISTORY_1[0], "step": k, "loss": v, "tracking": v, "penalty": 0.0}
            for k, v in enumerate(np.linspace(17.0, 11.8, 8))]
    fig = plots.loss_fig(hist)
    check_all(fig)
    for a in fig.axes[:2]:
        lo, hi = a.get_ylim()
        assert a.get_yscale() == "linear" and 11.8 - 0.6 < lo < 11.8 and 17.0 < hi < 17.0 + 0.6, (lo, hi)
        assert len(a.get_lines()) == 1
    assert "penalty" in fig.axes[2].get_ylabel()


def test_margins_title_says_every_step():
    fig = plots.margins_fig([{**HISTORY_1[0], "step": k} for k in range(3)])
    title = fig._suptitle.get_text()
    assert "tuned gains" not in title and "each step" in title


def test_baselines_ticks_markers_legend(tmp_path, saved):
    curves = {"gradient": ([2, 4, 6], [3.0, 2.0, 1.5]), "random": ([4, 8, 12], [3.5, 2.5, 2.4]),
              "cmaes": ([4], [3.2])}
    plots.baselines_figure(tmp_path, curves)
    assert (tmp_path / "baselines.png").stat().st_size > 1000
    fig = saved["baselines.png"]
    check_all(fig)
    assert _visible_points(fig.axes[0]) == 3


def test_baselines_against_rollouts_and_wall_time(tmp_path, saved):
    """Curves with times (time_s from each method's start, compilation included): a second
    panel against wall time with the same points."""
    curves = {"gradient": ([8, 16, 24], [3.0, 2.0, 1.5], [70.0, 75.0, 80.0]),
              "cmaes": ([128, 256], [3.2, 2.2], [12.0, 14.0])}
    plots.baselines_figure(tmp_path, curves)
    fig = saved["baselines.png"]
    check_all(fig)
    assert len(fig.axes) == 2 and "wall time" in fig.axes[1].get_xlabel()
    assert _visible_points(fig.axes[0]) == _visible_points(fig.axes[1]) == 2          # a curve per method
    assert list(fig.axes[1].get_lines()[0].get_xdata()) == [70.0, 75.0, 80.0]


def test_pareto_ticks_units_legend(tmp_path, saved):
    """J8 of a 50 s mission (~2e5 N s): six-digit tick labels, which crowded the old axis."""
    J8 = np.linspace(236000.0, 201000.0, 4)
    rows = ([{"point": "initial", "lambda": None, "tracking": 3.0, "J8": 218000.0}]
            + [{"point": f"l{k}", "lambda": (k + .5) / 4, "tracking": 2.0 + 0.3 * k, "J8": J8[k]} for k in range(4)]
            + [{"point": "paper", "lambda": None, "tracking": 3.1, "J8": 199000.0}])
    plots.pareto_figure(tmp_path, rows, 4, True)
    assert (tmp_path / "pareto.png").stat().st_size > 1000
    fig = saved["pareto.png"]
    check_all(fig)
    assert _units(fig.axes[0].get_xlabel()) == ["N s"]
    assert len(plots.pareto_fig(rows, 4, False).axes[0].get_lines()) == 3     # no starting-gains marker


# --- uvms montecarlo ----------------------------------------------------------------------

def _mc_rows(ctrls, sets=(None,)):
    return [{"controller": c, "diverged": "true" if i == 0 else "false", "loss": str(rng.random()),
             "J3": str(rng.random()), "J7": str(rng.random()), "J8": str(2e4 * rng.random()),
             **({} if g is None else {"gains": g})} for c in ctrls for g in sets for i in range(8)]


def test_boxplots_units(tmp_path, saved):
    ctrls = ["proposed", "smc"]
    plots.montecarlo_boxplots(tmp_path, _mc_rows(ctrls), ctrls)
    assert (tmp_path / "boxplots.png").stat().st_size > 1000
    fig = saved["boxplots.png"]
    check_all(fig)
    assert [_units(a.get_ylabel()) for a in _plain(fig)] == [[], ["m s"], ["m"], ["N s"]]
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ctrls


def _flat_lines(ax):
    """The horizontal lines across the whole axes (axhline)."""
    return [ln for ln in ax.get_lines() if list(ln.get_xdata()) == [0, 1] and len(set(ln.get_ydata())) == 1]


def test_boxplots_failure_threshold_and_gain_sets_side_by_side():
    """The J7 axes draws the failure threshold (J7 > 2 m) as a horizontal line named in the
    legend; two gain sets put two boxes per controller side by side, one colour per set."""
    ctrls, sets = ["proposed", "smc"], ["paper", "stiff"]
    fig = plots.boxplots_fig(_mc_rows(ctrls, sets), ctrls, {"J7": 2.0}, sets)
    check_all(fig)
    axes = _plain(fig)
    assert [ln.get_ydata()[0] for ln in _flat_lines(axes[2])] == [2.0] and axes[2].get_ylim()[1] > 2.0
    assert not [ln for a in axes[:2] + axes[3:] for ln in _flat_lines(a)]
    texts = [t.get_text() for t in _legends(fig)[0].get_texts()]
    assert texts == ["gains paper", "gains stiff", "failure threshold: J7 > 2 m"]
    for a in axes:
        assert len(a.patches) == 4 and len({tuple(p.get_facecolor()) for p in a.patches}) == 2
        centres = sorted(p.get_path().vertices[:, 0].mean() for p in a.patches)
        assert np.all(np.diff(centres) > 0.1)
        assert [t.get_text() for t in a.get_xticklabels()] == ctrls
