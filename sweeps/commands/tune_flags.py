"""`uvms tune`'s parser: its flags, grouped (gradient, multi-start, ArduPilot parameters), with
the help texts that teach them; `sweeps.commands.tune` runs it."""

from __future__ import annotations

import argparse

from .flags import CONTROLLER_HELP, common, current_model_flag, mission_file_flag, params_flag, plant_flags, print_job_flag


def add_parser(sub):
    """The `uvms tune` subcommand and its flags."""
    t = sub.add_parser(
        "tune", help="gradient tuning under the stability condition: gains.toml, history.csv, report",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Tune a controller's gains by gradient descent (optax Adam) through the whole\n"
                    "closed-loop mission: the loss is a weighted sum of the smooth J-indices averaged\n"
                    "over disturbance seeds (and scenarios), plus, for the proposed controller, a\n"
                    "smooth hinge keeping the paper's stability margins m_1..m_3 positive and the\n"
                    "ultimate bound r* below --r-max. Reports tuned vs initial gains on held-out\n"
                    "seeds. Writes gains.toml, history.csv, report.json and report.md to --out\n"
                    "(default runs/tune-SCENARIO-CONTROLLER).",
        epilog="Example (2 steps on 2 seeds of S1, 2 s missions; then the paper's S2 run):\n"
               "  uvms tune --config docs/examples/tune.toml --out runs/example-tune\n"
               "  uvms tune --scenario S2 --steps 60 --out runs/tune\n"
               "Four starting points descended at once (one program), and the baselines on the clock:\n"
               "  uvms tune --scenario S2 --starts 4 --baselines cmaes,random --out runs/tune-4\n"
               "Tuning for a 20 Hz controller with one period of delay and noisy sensors:\n"
               "  uvms tune --config docs/examples/tune.toml --control-dt 0.05 --delay 1 "
               "--sensors docs/examples/sensors_bluerov2.toml --out runs/example-tune-sensors\n\n"
               "Input files (config, gains, disturbance spreads, sensors, model): docs/formats.md")
    t.add_argument("--config", default=None, metavar="FILE",
                   help="TOML with a [tune] table of these flags' settings and [tune.gains.NAME] tables "
                        "(docs/formats.md#tune); flags win")
    t.add_argument("--scenario", default=None, help="S1 | S2 | S3, or several comma-separated (default S2)")
    mission_file_flag(t)                           # several comma-separated; with --scenario: both sets
    t.add_argument("--controller", default=None, help=CONTROLLER_HELP)
    t.add_argument("--gains", default=None, metavar="FILE",
                   help="starting gains TOML (docs/formats.md#gains; default: the paper's)")
    t.add_argument("--duration", type=float, default=None, help="mission length [s] (default 50)")
    current_model_flag(t)
    t.add_argument("--seeds", type=int, default=None, help="disturbance seeds per step (default 8)")
    t.add_argument("--seed", type=int, default=None, help="first tuning seed (default 0)")
    t.add_argument("--steps", type=int, default=None, help="optimiser steps at most (default 60)")
    t.add_argument("--lr", type=float, default=None,
                   help="learning rate in log-gain space (default 0.3: about 35 %% per step at first, "
                        "decaying to 0.03; with the default --adjoint-clip auto its loss on S2 is below 22.37 "
                        "at step 8, where 0.1 gets there at step 18; docs/howto/tune.md, 'Tuners on the "
                        "clock')")
    t.add_argument("--optimizer", default=None, help="adam (default) | sgd")
    t.add_argument("--schedule", default=None, help="cosine (default, to lr/10) | exponential | constant")
    t.add_argument("--clip", type=float, default=None, help="gradient global-norm clip (default 1)")
    _gradient_flags(t)
    t.add_argument("--free", default=None, help="comma-separated gains to tune (default: all of the controller's)")
    t.add_argument("--tie", default=None, help="default tie of a free gain: axis (default) | block | identity")
    t.add_argument("--weights", default=None, help="J weights, e.g. J1=1,J2=1,J8=1e-5 (default J1..J6 = 1)")
    t.add_argument("--risk", default=None, help="mean (default) | cvar over the seeds")
    t.add_argument("--cvar-alpha", type=float, default=None, help="CVaR tail fraction (default 0.25)")
    t.add_argument("--stability-weight", type=float, default=None, help="penalty weight μ (default 10)")
    t.add_argument("--margin-fraction", type=float, default=None,
                   help="each margin keeps at least this fraction of its start (default 0.1)")
    t.add_argument("--r-max", type=float, default=None, help="bound on r* (default 2 sqrt(eps_theta))")
    t.add_argument("--eps-theta", type=float, default=None, help="ε_Θ >= |Θ_g|² (default 1e8)")
    t.add_argument("--patience", type=int, default=None,
                   help="early stop after N steps without improvement (default 15)")
    t.add_argument("--time-limit", type=float, default=None,
                   help="stop the gradient loop once the steps after the first have taken N seconds "
                        "(the first step compiles, or loads from the cache, and is not counted; "
                        "default: no limit). report.json says why the loop stopped")
    _multistart_flags(t)
    t.add_argument("--holdout", type=int, default=None, help="held-out seeds of the final report (default 64)")
    _baseline_flags(t)
    t.add_argument("--pareto", type=int, default=None,
                   help="K > 1: tracking vs J8 front of K weights (default 0: off)")
    t.add_argument("--uncertainty", default=None, metavar="FILE",
                   help="uncertainty TOML (docs/formats.md#uncertainty): its disturbance spreads, and for "
                        "robust tuning its model quantities (mass_scale, payload, ...), one plant draw per "
                        "tuning seed (e.g. --seeds 16 for 16 plants) and per held-out seed. Default: the "
                        "disturbance spreads of uvms montecarlo's default spec on the nominal plant")
    plant_flags(t)
    params_flag(t)
    _params_flags(t)
    print_job_flag(t)
    common(t)
    return t


def _params_flags(t):
    """--export-params, --params-format, --firmware: the ardusub controller's parameter file out."""
    t.add_argument("--export-params", default=None, metavar="OUT.params",
                   help="also write the tuned gains of the ardusub controller as an ArduPilot parameter file "
                        "to load in QGroundControl or MAVProxy: only the tuned parameters, sorted, with a # "
                        "header (mission, loss, date); values outside ArduSub's declared ranges are warned about "
                        "(docs/formats.md#params)")
    t.add_argument("--params-format", default=None, choices=("mp", "mavproxy", "qgc"),
                   help="layout of --export-params: mp (Mission Planner NAME,VALUE; default) | mavproxy "
                        "(NAME VALUE) | qgc (QGroundControl's tab-separated vehicle component NAME VALUE type)")
    t.add_argument("--firmware", default=None,
                   help="ArduSub version the exported names and units are for: 4.5 (default) | 4.7 (PSC_* "
                        "renamed, e.g. PSC_POSZ_P -> PSC_D_POS_P, and the acceleration-loop gains x 0.1)")


def _gradient_flags(t):
    t.add_argument("--mode", default=None, help="reverse (default, checkpointed) | forward (few parameters)")
    t.add_argument("--checkpoint", type=int, default=None, metavar="L",
                   help="reverse-mode memory: 0 keeps every residual, 1 (default) checkpoints each control "
                        "period (T carries), L >= 2 nests L levels of segments (about L*T^(1/L) carries, "
                        "L forward sweeps)")
    t.add_argument("--no-checkpoint", dest="checkpoint", action="store_const", const=0,
                   help="the same as --checkpoint 0 (most memory)")
    t.add_argument("--adjoint-clip", default=None, metavar="X|auto|off",
                   help="reverse mode: clip the norm of each rollout's adjoint (the cotangent of the scan "
                        "carry) to X at every control period, so that an adjoint growing exponentially "
                        "backward through a chattering loop stays finite instead of overflowing to NaN; "
                        "where it acts the step follows a biased gradient, where the adjoint stays below X "
                        "it is exact. auto (default): X = 130 x sum(weights) / seeds, the rollout's loss "
                        "cotangent times 10x the adjoint's largest norm at the paper's gains on S2 (97.5 "
                        "on S2 at 8 seeds: acts only where the loop expands; with --risk cvar, "
                        "ceil(alpha x seeds) in place of seeds); off: the exact gradient; forward mode "
                        "takes no clip (docs/howto/tune.md, 'Tuners on the clock')")


def _baseline_flags(t):
    t.add_argument("--baselines", default=None,
                   help="also run random,cmaes (either or both) at the same loss and budget (default: none)")
    t.add_argument("--baseline-seconds", type=float, default=None, metavar="S",
                   help="the baselines run at least S seconds each, past their rollout budget, and the "
                        "report compares every method at equal wall-clock budgets S/4, S/2 and S: the "
                        "held-out loss of its best gains when each budget ran out (report.json "
                        "baselines.budgets; their final loss, for the time-to-reach figures, stays the "
                        "one at the rollout budget; default: off)")
    t.add_argument("--budget-factor", type=float, default=None,
                   help="baseline rollouts = this x the gradient run's (default 5)")
    t.add_argument("--population", type=int, default=None,
                   help="baseline candidates per generation (default 16, at least 4)")


def _multistart_flags(t):
    t.add_argument("--line-search", action="store_const", const=True, default=None,
                   help="search along each update: the loss at 0.5, 1, 2 and 4 times it (times an adaptive "
                        "scale) in one batched forward call, and move to the best point only if it lowers "
                        "the loss (never a step into a chattering region); one start only (default: off)")
    t.add_argument("--presearch", default=None, metavar="N|auto",
                   help="before the descent, N generations of CMA-ES (--population candidates each, the batched forward "
                        "loss) around the starting gains while the gradient program compiles in the background; "
                        "the descent starts from the best point found if it beats the start. auto: as many "
                        "generations as the compile leaves time for (at least 1, at most 50; the point found then "
                        "depends on the machine's speed). One start only; the rollouts count in history.csv "
                        "(default 0: off)")
    t.add_argument("--starts", type=int, default=None, metavar="K",
                   help="multi-start descent: K starting points descended in parallel in one program "
                        "(the starting gains and K-1 log-normal perturbations of them, --start-spread); "
                        "the best loss of any start wins (default 1)")
    t.add_argument("--start-spread", type=float, default=None, metavar="SIGMA",
                   help="σ of the log-normal perturbations of the extra starts: g0·exp(σ z) (default 0.5)")


# --- the run ----------------------------------------------------------------------------
