"""Every figure the commands write.

One builder per figure returns the matplotlib Figure (so tests can inspect its Axes); the
writers the commands call (`simulate_figures`, `sweep_figure`, `sweep_figures_extra`,
`tune_history`, `baselines_figure`, `pareto_figure`, `montecarlo_boxplots`) build, save
the PNG under the same file name as before and close. Conventions: every axes carries one
physical unit, written in brackets in its label ("[m]", "[deg]", "[N]", "[N·m]", "[m s]",
...); at most one legend per axes, placed outside the data (or a figure legend); single
samples are drawn with markers so a one-step history shows; log axes get few, plainly
formatted ticks (no overlapping minor labels). matplotlib is imported on first use with the
non-interactive Agg backend, so importing this package stays cheap.

Modules: `common` (the shared helpers), one per command family: `mission` (uvms simulate),
`sweep`, `tune`, `montecarlo`.
"""

from __future__ import annotations

from .common import DEG
from .mission import adaptive_fig, errors_forces_fig, simulate_figures, tip_path_fig, tracking_fig
from .montecarlo import BOX_METRICS, boxplots_fig, montecarlo_boxplots
from .sweep import (BEST_K, HIGHLIGHT_K, best_sets_fig, parallel_coordinates_fig, read_results,
                    sweep_fig, sweep_figure, sweep_figures_extra)
from .tune import (MARGIN_LABELS, baselines_fig, baselines_figure, loss_fig, margins_fig,
                   non_dominated, pareto_fig, pareto_figure, tune_history)

__all__ = [
    "DEG", "BEST_K", "HIGHLIGHT_K", "MARGIN_LABELS", "BOX_METRICS",
    "tracking_fig", "errors_forces_fig", "adaptive_fig", "tip_path_fig", "simulate_figures",
    "read_results", "sweep_fig", "sweep_figure", "parallel_coordinates_fig", "best_sets_fig",
    "sweep_figures_extra",
    "loss_fig", "margins_fig", "tune_history", "baselines_fig", "baselines_figure",
    "non_dominated", "pareto_fig", "pareto_figure",
    "boxplots_fig", "montecarlo_boxplots",
]
