"""Gradient tuning (tuning/ and `uvms tune`): the gain parameterisation, gradients of the
tuning loss against finite differences (float64; reverse mode with jax.checkpoint over a
300-step horizon, forward mode), the optimiser loop, multi-start descent (descent, resume after an
interruption, NaN guard), and the CLI (outputs readable by other commands, bad input).

The reverse-mode programs compile slowly on CPU for the 6-link arm (~90 s), so the
reverse-mode check uses the default preset cut to its first two links (as
test_integrators.py does). The forward-mode check, the loop, multi-start and the CLI tests
share one problem (`cli_problem`: the two-link model file, forward mode on two tied gains)
whose compiled programs `uvms tune` reuses within the process
(sweeps/engine/tuning_programs.py)."""

import csv
import dataclasses
import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as U
from conftest import check_golden, check_manifest_is_printed_job, slow
from sweeps.engine.batch import draws
from sweeps.cli import main
from sweeps.config.gains import read_gains_file
from sweeps.config.job import build
from tuning import gradient
from tuning.objective import Objective, Tuning, margins_of, problem_from_mission
from tuning.params import GainOption, GainSpace, TuningError
from uvms_jax import scenarios
from uvms_jax.controllers import proposed

MODEL = str(Path(__file__).parent / "models" / "phoenix_2link.toml")   # CLI plumbing: the two-link test model
SPEC = scenarios.DisturbanceSpec(current_scale=0.2, current_phase=0.5, current_yaw=0.3, noise_pos=0.005,
                                 noise_att=0.002, init_pos=0.1)


def two_link_model():
    spec = U.io.preset_spec(U.DEFAULT_PRESET)
    spec["arm"]["link"] = spec["arm"]["link"][:2]
    spec["model"]["name"] = "phoenix_two_links"
    return U.build_model(spec)


# --- parameterisation ------------------------------------------------------------

def test_theta0_reproduces_the_starting_gains_and_ties_share_parameters():
    g0 = proposed.paper_gains(jnp.float64)
    space = GainSpace.make(g0, {"K_s": GainOption(tie="block"), "K_w": GainOption(tie=[0, 0, 0, 1, 1, 2])})
    labels = space.labels()
    assert "K_s[0,1,2]" in labels and "K_s[3,4,5]" in labels and "K_w[5]" in labels
    assert GainSpace.make(g0, default=GainOption(tie="identity")).labels()[:2] == ["K_lambda", "K_s"]
    assert space.size == 6 + 2 + 4 + 1 + 6 + 3
    g = space.gains(jnp.asarray(space.theta0))
    for f in dataclasses.fields(g0):
        want = np.asarray(getattr(g0, f.name))
        if f.name == "beta":
            assert float(g.beta) == pytest.approx(1e-3)      # β = 0 cannot live in log space: lifted
        else:
            np.testing.assert_allclose(np.asarray(getattr(g, f.name)), want, rtol=1e-12)
    # a move of one tied parameter moves its whole group, and only it
    j = labels.index("K_s[3,4,5]")
    g2 = space.gains(jnp.asarray(space.theta0).at[j].add(math.log(2.0)))
    np.testing.assert_allclose(np.asarray(g2.K_s), [2000, 2000, 2000, 4000, 4000, 4000], rtol=1e-12)


@pytest.mark.parametrize("opt", [GainOption(lower=10.0, upper=5000.0), GainOption(lower=10.0),
                                 GainOption(upper=5000.0), GainOption(transform="softplus", lower=1.0)])
def test_bounds_hold_for_any_theta(opt):
    g0 = proposed.paper_gains(jnp.float64)
    space = GainSpace.make(g0, {"K_s": opt}, free=["K_s"])
    assert space.size == 6
    for th in (np.full(6, -50.0), np.full(6, 50.0), np.random.default_rng(0).normal(0, 10, 6)):
        K = np.asarray(space.gains(jnp.asarray(th)).K_s)
        lo = 0.0 if opt.lower is None else opt.lower          # None: from a spec (none here: 0, inf)
        hi = math.inf if opt.upper is None else opt.upper
        assert np.all(K >= lo) and np.all(K <= hi) and np.all(np.isfinite(K))
    np.testing.assert_allclose(np.asarray(space.gains(jnp.asarray(space.theta0)).K_s), 2000.0, rtol=1e-9)


@pytest.mark.parametrize("options, free, needle", [
    ({"K_s": GainOption(lower=-1.0)}, None, "lower bound must be finite and >= 0"),
    ({"K_s": GainOption(lower=5.0, upper=1.0)}, None, "upper bound must be > lower bound"),
    ({"K_w": GainOption(tie=[0, 0, 1])}, None, "tie has 3 labels, the gain has 6 entries"),
    ({"K_w": GainOption(tie="pairs")}, None, "unknown tie 'pairs'"),
    ({"K_bogus": GainOption()}, None, "unknown gain 'K_bogus'"),
    ({}, ["K_s", "Kp"], "unknown gain 'Kp'"),
    ({"beta": GainOption(tie=[0])}, None, "is a scalar"),
    ({"K_s": GainOption(transform="exp")}, None, "unknown transform"),
])
def test_bad_gain_options_raise_one_line(options, free, needle):
    with pytest.raises(TuningError, match=needle.replace("[", r"\[").replace("(", r"\(")):
        GainSpace.make(proposed.paper_gains(jnp.float64), options, free)


def test_bad_optimiser_settings():
    for kw, needle in [({"lr": 0.0}, "learning rate"), ({"lr": math.nan}, "learning rate"),
                       ({"name": "rmsprop"}, "unknown optimizer"), ({"schedule": "step"}, "unknown schedule")]:
        with pytest.raises(TuningError, match=needle):
            gradient.optimizer(**kw)
    with pytest.raises(TuningError, match="weights"):
        Objective(weights=(0.0,) * 8)


# --- gradients ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def small():
    """S2 on the two-link model, 300 steps (3 s), 2 seeds, every gain per axis (29 parameters)."""
    m = build(two_link_model(), "S2", "proposed", None, 3.0, jnp.float64)
    space = GainSpace.make(m.gains.vehicle)
    tun = Tuning(space, (problem_from_mission(m, draws(m, 2, 0, SPEC)),), Objective(), True)
    th0 = jnp.asarray(space.theta0)
    m0 = margins_of(space, th0, m.nominal.M_hat, 1e8)
    args = (tun.data(), jnp.asarray(tun.objective.weights), jnp.ones(1), m0)
    return tun, th0, args


def _fd(f, th0, h=1e-3):
    """Fourth-order central differences (truncation O(h⁴) ~ 1e-12 in log-gain space)."""
    out = []
    for i in range(th0.shape[0]):
        e = jnp.zeros_like(th0).at[i].set(h)
        out.append((8 * (f(th0 + e) - f(th0 - e)) - (f(th0 + 2 * e) - f(th0 - 2 * e))) / (12 * h))
    return np.asarray(out, np.float64)


@pytest.fixture(scope="module")
def fd_grad(small):
    tun, th0, args = small
    from sweeps.engine.compile_options import fast
    f = jax.jit(lambda th: tun.loss(th, *args)[0], compiler_options=fast())
    return _fd(f, th0)


def test_reverse_gradient_matches_finite_differences(small, fd_grad):
    """Reverse mode at the default checkpoint level (1: each period), every one of the 29
    gain parameters (the penalty included): rel ≤ 1e-4 of each component, with a floor of
    1e-6 of the gradient's largest component for the ones that are ~0 (where differences of
    a loss ~0.3 lose digits: its rounding is ~1e-13). The other levels (0: none; 2-4 nested,
    with padding) give the same values and gradients as level 0 in tests/test_checkpoint.py,
    which tests `checkpointed_scan` on its own (compiling them here for the UVMS cost ~120 s
    of CI each); forward mode: test_forward_gradient_matches_finite_differences."""
    tun, th0, args = small
    from sweeps.engine.compile_options import fast          # as `uvms tune` compiles it (and faster)
    (L, aux), g = jax.jit(gradient.value_and_grad(tun, "reverse", 1), compiler_options=fast())(th0, *args)
    g = np.asarray(g)
    scale = np.max(np.abs(fd_grad))
    err = np.abs(g - fd_grad) / np.maximum(np.abs(fd_grad), 1e-6 * scale)
    print(f"reverse: worst relative error {err.max():.2e} over {g.size} parameters")
    assert np.isfinite(float(L)) and err.max() <= 1e-4, (err, tun.space.labels())


# --- the loop ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def cli_problem():
    """The tuning problem of the CLI tests below (two-link model file, 0.2 s of S2, K_s and
    K_lambda tied, forward mode, 3 steps), built as `uvms tune` builds it, so that its
    programs (sweeps/engine/tuning_programs.py) are the ones the CLI runs reuse."""
    from sweeps.engine import tuning_programs
    m = build(U.load_model_file(MODEL), "S2", "proposed", None, 0.2, jnp.float64)
    space = GainSpace.make(m.gains.vehicle, {}, ["K_s", "K_lambda"], GainOption(tie="identity"))
    tun = Tuning(space, (problem_from_mission(m, draws(m, 2, 0, SPEC)),), Objective(), True)
    settings = (0.1, 3, "adam", "cosine", 1.0)
    opt = gradient.optimizer(*settings)
    m0 = np.asarray(margins_of(space, jnp.asarray(space.theta0), m.nominal.M_hat, 1e8))
    step = tuning_programs.step([m], tun, opt, settings, "forward", 1)
    multi = tuning_programs.step([m], tun, opt, settings, "forward", 1, multi=True)
    loss = tuning_programs.loss([m], tun)
    return tun, opt, step, multi, m0, loss


def test_forward_gradient_matches_finite_differences(cli_problem):
    """Forward mode (one jvp per parameter): the gradient inside the CLI's compiled step
    (aux["grad"]) on the CLI tests' problem, both parameters, against fourth-order
    differences of its loss (the program `uvms tune` compiles for its starting loss), rel ≤ 1e-6."""
    tun, opt, step, multi, m0, loss = cli_problem
    th0 = jnp.asarray(tun.space.theta0)
    args = (tun.data(), jnp.asarray(tun.objective.weights), jnp.ones(1), jnp.asarray(m0))
    _, _, L, aux, gnorm, finite = step(th0, opt.init(th0), *args)
    g = np.asarray(aux["grad"])
    fd = _fd(lambda th: loss(th, *args)[0], th0)
    np.testing.assert_allclose(g, fd, rtol=1e-6)
    assert bool(finite) and float(gnorm) == pytest.approx(np.linalg.norm(g), rel=1e-12) and np.all(np.abs(fd) > 0)


def test_the_saved_trace_of_the_tuning_loss_exports_and_loads(cli_problem, tmp_path):
    """`sweeps/engine/trace_cache.py` on a real tuning program (the CLI problem's loss): it
    exports (no callback or effect stops `jax.export`) and loads back with the arguments'
    avals and the loss's output tree (tracing and lowering only; that a loaded program gives
    the jitted outputs and skips the trace: tests/test_trace_cache.py)."""
    from sweeps.engine import trace_cache
    tun, _, _, _, m0, loss = cli_problem
    args = (jnp.asarray(tun.space.theta0), tun.data(), jnp.asarray(tun.objective.weights), jnp.ones(1),
            jnp.asarray(m0))
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    path = tmp_path / "trace-test-cache"
    assert trace_cache._export(loss.jitted.__wrapped__, in_tree, leaves, path) is not None
    exported, out_tree = trace_cache._load(path)
    assert out_tree == jax.tree_util.tree_structure(loss(*args))        # (compiled by the tests above)
    assert [(a.shape, a.dtype) for a in exported.in_avals] == [(x.shape, x.dtype) for x in leaves]


def test_time_limit_counts_the_steps_after_the_first_and_says_so(cli_problem):
    """The first step compiles and is not counted: a zero limit still runs it and stops after
    it, on the time limit."""
    tun, opt, step, _, m0, _ = cli_problem
    recs = list(gradient.run(tun, opt, step, tun.space.theta0, tun.data(), tun.objective.weights, np.ones(1), m0,
                             steps=6, patience=100, time_limit=0.0, dtype=jnp.float64))
    assert [r["stop"] for r in recs] == ["time_limit"]


def test_gains_files_carry_the_precision_of_the_gains(tmp_path):
    """float32 gains are written as their shortest float32 decimal (2000.0002, not
    2000.000244140625) and read back to the same float32; float64 ones exactly."""
    from sweeps.config.gains import write_gains_file
    from uvms_jax.controllers import pid
    g32 = dataclasses.replace(pid.paper_gains(), K1=jnp.full(6, 2000.0002, jnp.float32))
    write_gains_file(tmp_path / "g.toml", {"pid": g32})
    text = (tmp_path / "g.toml").read_text()
    assert "K1 = [2000.0002, 2000.0002" in text and "2000.000244" not in text
    back = read_gains_file(tmp_path / "g.toml", 2)["pid"]
    assert np.array_equal(np.asarray(back.K1, np.float32), np.asarray(g32.K1))
    g64 = dataclasses.replace(pid.paper_gains(), K1=jnp.full(6, 0.1 + 0.2, jnp.float64))
    write_gains_file(tmp_path / "h.toml", {"pid": g64})
    assert float(np.asarray(read_gains_file(tmp_path / "h.toml", 2)["pid"].K1)[0]) == 0.1 + 0.2


def test_loop_descends_and_resumes_exactly(cli_problem, tmp_path):
    tun, opt, step, _, m0, _ = cli_problem
    kw = dict(steps=6, patience=100, dtype=jnp.float64)
    w, lref = tun.objective.weights, np.ones(1)
    full = list(gradient.run(tun, opt, step, tun.space.theta0, tun.data(), w, lref, m0, **kw))
    assert full[-1]["best_loss"] < full[0]["loss"]
    path = tmp_path / "checkpoint.npz"
    first = []
    for rec in gradient.run(tun, opt, step, tun.space.theta0, tun.data(), w, lref, m0, state_path=path, **kw):
        first.append(rec)
        if len(first) == 3:
            break             # "killed" after the caller had record 2, before the state of step 2 was saved
    rest = list(gradient.run(tun, opt, step, tun.space.theta0, tun.data(), w, lref, m0, state_path=path,
                             resume=True, **kw))
    assert [r["step"] for r in rest] == [2, 3, 4, 5]          # the state's count wins: no step lost
    assert [r["stop"] for r in full] == [None] * 5 + ["steps"]
    for a, b in zip(full, first[:2] + rest, strict=True):
        np.testing.assert_array_equal(a["theta"], b["theta"])
        assert a["loss"] == b["loss"]


def test_multistart_lanes_are_single_start_runs(cli_problem):
    """K = 3 starts in one vmapped program: lane k follows the single-start run from Θ[k]
    step for step (same seeds, l_ref and m0; float64, equal up to rounding: vmap may order
    the seed reductions differently), and the record keeps each start's best."""
    tun, opt, step, multi, m0, _ = cli_problem
    thetas = tun.space.starts(3, sigma=0.3, seed=1)
    np.testing.assert_array_equal(thetas[0], tun.space.theta0)
    assert np.all(thetas[1:] != thetas[0])
    kw = dict(steps=3, patience=100, dtype=jnp.float64)
    args = (tun.data(), tun.objective.weights, np.ones(1), m0)
    recs = list(gradient.run(tun, opt, multi, thetas, *args, **kw))
    assert recs[0]["loss"].shape == (3,) and recs[0]["J"].shape == (3, 1, 8)
    for k in range(3):
        single = list(gradient.run(tun, opt, step, thetas[k], *args, **kw))
        assert len(single) == len(recs) == 3
        for a, b in zip(single, recs):
            np.testing.assert_allclose(b["theta"][k], a["theta"], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(b["J"][k], a["J"], rtol=1e-10)
            assert b["loss"][k] == pytest.approx(a["loss"], rel=1e-10)
            assert b["best_loss"][k] == pytest.approx(a["best_loss"], rel=1e-10)
            np.testing.assert_allclose(b["best_theta"][k], a["best_theta"], rtol=1e-12, atol=1e-12)
    assert len({float(b) for b in recs[-1]["best_loss"]}) == 3          # the starts went their own ways


def test_non_finite_steps_are_guarded(cli_problem):
    """A NaN J (here: a NaN weight) costs the divergence loss, finite; a NaN that reaches
    the loss anyway (here: a NaN reference loss L_ref, which scales the divergence loss and
    the penalty) skips the update."""
    tun, opt, step, _, m0, _ = cli_problem
    th = jnp.asarray(tun.space.theta0)
    state = opt.init(th)
    bad_w = jnp.asarray(tun.objective.weights).at[0].set(jnp.nan)
    _, _, L, aux, g, finite = step(th, state, tun.data(), bad_w, jnp.ones(1), jnp.asarray(m0))
    # every seed costs D·L_ref (L_ref = 1); the stability penalty (β = 0 here: m_3 = 0) adds to it
    want = tun.objective.divergence_factor * 1.0 + float(aux["penalty"])
    assert bool(finite) and float(L) == pytest.approx(want, rel=1e-3)
    new, _, L, _, _, finite = step(th, state, tun.data(), jnp.asarray(tun.objective.weights),
                                   jnp.full(1, jnp.nan, th.dtype), jnp.asarray(m0))    # not weak-typed: no recompile
    assert not bool(finite)
    np.testing.assert_array_equal(np.asarray(new), np.asarray(th))     # θ unchanged


def test_non_finite_step_backs_off_halfway():
    """`run`: after a step with a non-finite gradient θ goes halfway back to the last point
    whose step was finite (that point's update is not retried: a deterministic NaN would
    skip forever); per start with several starts. A stand-in step (θ + 1, non-finite from
    θ ≥ 2.5) keeps this free of rollouts."""
    def fake_step(theta, state, data, w, l_ref, m0):
        finite = theta[..., 0] < 2.5
        lanes = theta.shape[:-1]
        aux = {"tracking": jnp.zeros(lanes), "penalty": jnp.zeros(lanes), "J_mean": jnp.zeros(lanes + (1, 8)),
               "diverged": jnp.zeros(lanes + (1,), int), "margins": jnp.zeros(lanes + (4,))}
        return theta + 1.0, state, jnp.sum(theta, -1), aux, jnp.ones(lanes), finite

    opt = gradient.optimizer(0.1, 6, schedule="constant")
    tun = None
    kw = dict(steps=6, patience=100)
    single = [float(r["theta"][0]) for r in gradient.run(tun, opt, fake_step, np.zeros(1), None, np.ones(8),
                                                          np.ones(1), np.zeros(4), **kw)]
    assert single == [0.0, 1.0, 2.0, 3.0, 2.5, 2.25]
    multi = [r["theta"][:, 0].tolist() for r in gradient.run(tun, opt, fake_step, np.array([[0.0], [10.0]]), None,
                                                              np.ones(8), np.ones(1), np.zeros(4), **kw)]
    assert [m[0] for m in multi] == single and all(m[1] == 10.0 for m in multi)   # no finite point to go back to


def test_baselines_curve_skips_non_finite_steps():
    """The gradient's curve in baselines.csv: the best loss over the steps whose gradient was
    finite (a NaN loss or a skipped step's loss does not count, nor poison what follows)."""
    from sweeps.commands.tune_report import best_so_far
    rows = [{"loss": 5.0, "skipped": False}, {"loss": 3.0, "skipped": True}, {"loss": 4.0, "skipped": False},
            {"loss": math.nan, "skipped": True}, {"loss": 4.5, "skipped": False}]
    assert best_so_far(rows).tolist() == [5.0, 5.0, 4.0, 4.0, 4.0]
    assert np.isnan(best_so_far([{"loss": math.nan, "skipped": True}])[0])


# --- CLI -------------------------------------------------------------------------------

def run_cli(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_tune_writes_readable_outputs(capsys, tmp_path):
    out = tmp_path / "t"
    rc, so, err = run_cli(capsys, "tune", "--model", MODEL, "--duration", "0.2", "--seeds", "2", "--steps", "3",
                          "--holdout", "3", "--lr", "0.1",       # the golden gains were written at this rate
                          "--mode", "forward", "--free", "K_s,K_lambda", "--tie", "identity", "--out", str(out),
                          "--x64", "--baselines", "random,cmaes", "--budget-factor", "2", "--population", "4")
    assert rc == 0, err
    with open(out / "history.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 and {"loss", "J1", "margin_2", "r_star", "grad_norm", "K_s", "K_lambda"} <= set(rows[0])
    check_manifest_is_printed_job(["tune", "--model", MODEL, "--duration", "0.2", "--seeds", "2", "--steps", "3",
                                   "--holdout", "3", "--lr", "0.1", "--mode", "forward", "--free", "K_s,K_lambda", "--tie", "identity",
                                   "--x64", "--baselines", "random,cmaes", "--budget-factor", "2", "--population", "4"],
                                  out)
    rep = json.loads((out / "report.json").read_text())
    s2 = rep["scenarios"]["S2"]
    assert set(s2) == {"initial", "tuned", "loss_change"} and rep["rollouts"] == 3 * 2
    assert rep["stopped"]["reason"] == "steps" and "after 3 steps" in rep["stopped"]["message"]
    assert "stopped: reached --steps after 3 steps" in so
    check_golden("gains.toml", out / "gains.toml")                  # byte for byte, across refactorings
    check_golden("history.csv", out / "history.csv", drop_columns=("time_s",))
    tables = read_gains_file(out / "gains.toml", 2)
    assert set(tables) == {"proposed", "joints"}
    np.testing.assert_allclose(np.asarray(tables["proposed"].K_s), rep["tuned_gains"]["K_s"])
    # the reported margins are those of the written gains (eqs. 15-17, computed here with numpy)
    g = tables["proposed"]
    M_hat = np.asarray(build(U.load_model_file(MODEL), "S2", "proposed", None, 0.2, jnp.float64).nominal.M_hat)
    Minv = np.linalg.inv(M_hat)
    D = np.diag(np.asarray(g.K_d) * np.asarray(g.K_w))
    want = {"m_1": np.min(g.K_s), "m_2": np.linalg.eigvalsh(0.5 * (D @ Minv + (D @ Minv).T)).min(),
            "m_3": 2 * float(g.beta) * np.min(1.0 / np.asarray(g.K_theta_inv))}
    for k, v in want.items():
        assert rep["margins"]["tuned"][k] == pytest.approx(float(v), rel=1e-9), k
    assert (out / "loss.png").stat().st_size > 5000 and (out / "margins.png").stat().st_size > 5000
    # baselines: same loss, 2 x the gradient's 6 rollouts, counted the same way
    with open(out / "baselines.csv") as f:
        base = list(csv.DictReader(f))
    for method in ("random", "cmaes"):
        rows_m = [r for r in base if r["method"] == method]
        assert rows_m and int(rows_m[-1]["rollouts"]) <= 12
        assert rep["baselines"][method]["final_best_loss"] == pytest.approx(float(rows_m[-1]["best_loss"]))
    # the gradient run's best is the lowest loss of its history
    assert rep["baselines"]["gradient"]["final_best_loss"] == pytest.approx(min(float(r["loss"]) for r in rows))
    assert rep["baselines"]["random"]["rollouts"] <= 12 and (out / "baselines.png").exists()
    # the clock: from each method's start, compilation included; held-out losses of every method's best
    grad_rows = [r for r in base if r["method"] == "gradient"]
    pre_s = rep["baselines"]["gradient"]["before_first_step_s"]      # the starting loss's compile and run
    assert pre_s > 0
    np.testing.assert_allclose([float(r["time_s"]) for r in grad_rows],
                               pre_s + np.cumsum([float(r["time_s"]) for r in rows]), rtol=1e-6)
    assert rep["baselines"]["gradient"]["holdout_loss"] == pytest.approx(s2["tuned"]["loss"], rel=1e-12)
    for method in ("random", "cmaes"):
        b = rep["baselines"][method]
        assert b["wall_s"] >= float([r for r in base if r["method"] == method][-1]["time_s"]) > 0
        assert math.isfinite(b["holdout_loss"]) and b["holdout_diverged"] >= 0
    # another command reads the tuned gains
    rc, _, err = run_cli(capsys, "simulate", "--model", MODEL, "--gains", str(out / "gains.toml"), "--duration", "0.05",
                         "--out", str(tmp_path / "sim"), "--quiet")
    assert rc == 0, err


def test_line_search_moves_only_where_the_loss_falls(cli_problem):
    """gradient.run with `--line-search` on the CLI tests' problem (its step program, and the
    population program of the CLI's baselines: 4 candidates, so nothing new compiles): each
    record's loss is below the previous one's wherever the search moved, equal where it stayed."""
    from sweeps.engine import tuning_programs
    from tuning.linesearch import LineSearch
    tun, opt, step, _, m0, _ = cli_problem
    m = build(U.load_model_file(MODEL), "S2", "proposed", None, 0.2, jnp.float64)
    search = LineSearch(tuning_programs.batch_loss([m], tun), dtype=jnp.float64)
    recs = list(gradient.run(tun, opt, step, tun.space.theta0, tun.data(), tun.objective.weights, np.ones(1), m0,
                             steps=6, patience=100, dtype=jnp.float64, line_search=search))
    assert len(recs) == 6 and any(r["alpha"] > 0 for r in recs)
    for a, b in zip(recs, recs[1:]):
        if a["alpha"] > 0:
            assert b["loss"] < a["loss"]
        else:
            assert b["loss"] == pytest.approx(a["loss"], rel=1e-12)


@slow("~45 s of CI on the critical worker; --presearch is off by default, its CMA-ES is the baselines' "
      "(test_cli_tune_writes_readable_outputs) and the background compile's bit-for-bit check is "
      "tests/test_tuner_levers.py's")
def test_cli_presearch_starts_the_descent_from_its_best_point(capsys, tmp_path):
    """--presearch 2 (the CLI tests' problem; --population 4: the baselines' population program,
    so nothing new compiles): two CMA-ES generations of 4 candidates before the descent, in the
    manifest; the descent's first row is at the point found when it beat the start (else at the
    start); history.csv's and report.json's rollouts count the presearch's 2 x 4 x 2; and the
    same command again (a fresh --out, float64, the same seeds) gives the same gains bit for bit
    (the background compile changes when the step is ready, not what it computes)."""
    argv = ["tune", "--model", MODEL, "--duration", "0.2", "--seeds", "2", "--steps", "3", "--holdout", "3",
            "--mode", "forward", "--free", "K_s,K_lambda", "--tie", "identity", "--x64",
            "--presearch", "2", "--population", "4"]
    outs = [tmp_path / "p1", tmp_path / "p2"]
    for out in outs:
        rc, so, err = run_cli(capsys, *argv, "--out", str(out))
        assert rc == 0, err
    assert "presearch: 2 generations, 16 rollouts" in so
    pre = json.loads((outs[0] / "manifest.json").read_text())["presearch"]
    assert pre["generations"] == 2 and pre["rollouts"] == 2 * 4 * 2 and pre["loss"] <= pre["start_loss"]
    with open(outs[0] / "history.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["rollouts"]) for r in rows] == [16 + (k + 1) * 2 for k in range(3)]
    assert json.loads((outs[0] / "report.json").read_text())["rollouts"] == 16 + 3 * 2
    start = [float(rows[0]["K_s"]), float(rows[0]["K_lambda"])]
    if pre["improved"]:
        assert float(rows[0]["loss"]) == pytest.approx(pre["loss"], rel=1e-9)
    else:
        assert float(rows[0]["loss"]) == pytest.approx(pre["start_loss"], rel=1e-9)
    assert all(np.isfinite(start))
    assert (outs[0] / "gains.toml").read_bytes() == (outs[1] / "gains.toml").read_bytes()


def test_cli_multistart(capsys, tmp_path):
    """--starts 3: starts.csv has every start's row per step, history.csv the lowest of them,
    gains.toml the best start's best gains, and the rollouts count every start."""
    out = tmp_path / "m"
    rc, so, err = run_cli(capsys, "tune", "--model", MODEL, "--duration", "0.2", "--seeds", "2", "--steps", "3",
                          "--holdout", "3", "--mode", "forward", "--free", "K_s,K_lambda", "--tie", "identity",
                          "--starts", "3", "--start-spread", "0.3", "--out", str(out), "--x64")
    assert rc == 0, err
    assert "(best of 3 starts)" in so
    with open(out / "starts.csv") as f:
        starts = list(csv.DictReader(f))
    with open(out / "history.csv") as f:
        hist = list(csv.DictReader(f))
    assert [(int(r["step"]), int(r["start"])) for r in starts] == [(k, j) for k in range(3) for j in range(3)]
    for k, h in enumerate(hist):
        losses = [float(r["loss"]) for r in starts if int(r["step"]) == k]
        assert float(h["loss"]) == min(losses) and int(h["rollouts"]) == (k + 1) * 2 * 3
    rep = json.loads((out / "report.json").read_text())
    assert rep["rollouts"] == 3 * 2 * 3
    best = min(starts, key=lambda r: float(r["loss"]))
    g = read_gains_file(out / "gains.toml", 2)["proposed"]
    assert float(np.asarray(g.K_s)[0]) == pytest.approx(float(best["K_s"]), rel=1e-12)
    units = json.loads((out / "units.json").read_text())
    assert units["starts.csv"]["start"].startswith("index")


def test_cli_pareto_front(capsys, tmp_path):
    out = tmp_path / "p"
    # the settings of test_cli_tune_writes_readable_outputs but the weights: the same compiled programs
    rc, _, err = run_cli(capsys, "tune", "--model", MODEL, "--duration", "0.2", "--seeds", "2", "--steps", "3",
                         "--holdout", "3",
                         "--mode", "forward", "--free", "K_s,K_lambda", "--tie", "identity", "--pareto", "2",
                         "--weights", "J1=1,J2=1,J3=1", "--out", str(out), "--x64", "--quiet")
    assert rc == 0, err
    with open(out / "pareto.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["point"] for r in rows] == ["initial", "lambda=0.250", "lambda=0.750", "paper"]
    # without --gains the starting gains are the paper's: two lanes of the held-out program, one result
    for k in ("tracking", "J8", "diverged"):
        assert float(rows[0][k]) == pytest.approx(float(rows[-1][k]), rel=1e-12), k
    assert (out / "pareto.png").stat().st_size > 5000


def test_tuning_programs_are_shared_by_structure_only():
    """Two tuning problems share compiled programs when they differ only in numbers that are
    arguments (seeds, model values, weights); the starting gains, the free set and the
    controller are closed over and part of the key."""
    from sweeps.engine.tuning_programs import structure
    model = U.load_model_file(MODEL)

    def key(seeds=2, seed=0, weights=(1.0,) * 6 + (0.0, 0.0), free=None, duration=0.2, scale=1.0, controller="proposed"):
        m = build(model, "S2", controller, None, duration, jnp.float64)
        if scale != 1.0:
            vehicle = dataclasses.replace(m.gains.vehicle, K_s=m.gains.vehicle.K_s * scale)
            m = dataclasses.replace(m, gains=dataclasses.replace(m.gains, vehicle=vehicle))
        space = GainSpace.make(m.gains.vehicle, free=free)
        prob = problem_from_mission(m, draws(m, seeds, seed, SPEC))
        return structure([m], Tuning(space, (prob,), Objective(weights=weights), controller == "proposed"))
    k0 = key()
    assert key(seeds=3, seed=5, weights=(1.0,) * 8, duration=0.3) == k0
    for other in (key(free=["K_s"]), key(scale=2.0), key(controller="pid")):
        assert other != k0


@pytest.mark.parametrize("argv, needle", [
    (["--lr", "0"], "--lr must be a positive number"),
    (["--free", "K_s,K_bogus"], "unknown gain 'K_bogus'"),
    (["--weights", "J9=1"], "unknown index 'J9'"),
    (["--weights", "J1=-1"], "J1 must be finite and >= 0"),
    (["--tie", "pairs"], "unknown tie 'pairs'"),
    (["--mode", "sideways"], "unknown gradient mode"),
    (["--baselines", "pso"], "unknown method 'pso'"),
    (["--pareto", "1"], "--pareto must be 0"),
    (["--seeds", "0"], "--seeds must be a positive integer"),
    (["--population", "2"], "--population must be at least 4"),
    (["--presearch", "-1"], "--presearch must be auto or a number of generations >= 0"),
    (["--presearch", "soon"], "--presearch must be auto or a number of generations >= 0"),
    (["--presearch", "2", "--starts", "2"], "--presearch runs before one descent"),
    (["--checkpoint", "-1"], "--checkpoint must be an integer from 0 to 8"),
    (["--starts", "0"], "--starts must be a positive integer"),
    (["--start-spread", "-1"], "--start-spread must be a positive number"),
    (["--adjoint-clip", "0"], "--adjoint-clip must be a positive number"),
    (["--mode", "forward", "--adjoint-clip", "1e4"], "--adjoint-clip bounds the adjoint of reverse mode"),
])
def test_cli_bad_input_exits_2(capsys, tmp_path, argv, needle):
    rc, _, err = run_cli(capsys, "tune", "--duration", "0.05", "--out", str(tmp_path), *argv)
    lines = [l for l in err.splitlines() if l.strip()]
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err


@pytest.mark.parametrize("body, needle", [
    ("[tune.gains.K_s]\nmin = -1.0\n", "lower bound must be finite and >= 0"),
    ("[tune.gains.K_w]\ntie = [0, 1]\n", "tie has 2 labels, the gain has 6 entries"),
    ("[tune.gains.K_x]\ntie = 'axis'\n", "unknown gain 'K_x'"),
    ("[tune]\nlr = 0.0\n", "--lr must be a positive number"),
    ("[tune]\nsteps = 'many'\n", "--steps must be a positive integer"),
    ("[tune]\nlearning_rate = 0.1\n", "unknown setting"),
    ("[tune\n", "malformed TOML"),
])
def test_cli_bad_config_exits_2(capsys, tmp_path, body, needle):
    cfg = tmp_path / "tune.toml"
    cfg.write_text(body)
    rc, _, err = run_cli(capsys, "tune", "--config", str(cfg), "--duration", "0.05", "--out", str(tmp_path / "o"))
    lines = [l for l in err.splitlines() if l.strip()]
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err


# --- robust tuning: one plant draw per seed ---------------------------------------------

def test_robust_seeds_run_their_own_plant():
    """With model draws, seed s of the tuning loss runs the plant perturb(model, draw_s) under
    the controller's nominal model: seed 1 on the draw (mass × 1.1, 5 kg payload) equals seed 1
    on a problem whose model is that plant (with identity draws: the same compiled program),
    and differs from seed 1 on the nominal plant (float64)."""
    from tuning.objective import rollouts
    from uvms_jax.uncertainty import perturb
    m = build(U.load_model_file(MODEL), "S2", "proposed", None, 0.2, jnp.float64)
    space = GainSpace.make(m.gains.vehicle, {}, ["K_s", "K_lambda"], GainOption(tie="identity"))
    d = draws(m, 2, 0, SPEC)
    th = jnp.asarray(space.theta0)
    f = jax.jit(lambda prob, data: rollouts(space, prob, th, data), static_argnums=0)
    identity = {"mass_scale": jnp.ones(2), "payload": jnp.zeros(2)}
    robust = problem_from_mission(m, d, {"mass_scale": jnp.array([1.0, 1.1]), "payload": jnp.array([0.0, 5.0])})
    prob = dataclasses.replace(robust, data=None)
    J_r, _ = f(prob, robust.data)
    plant1 = dataclasses.replace(robust.data, model=perturb(m.model, {"mass_scale": 1.1, "payload": 5.0}),
                                 model_draws=identity)
    J_1, _ = f(prob, plant1)
    J_n, _ = f(prob, dataclasses.replace(robust.data, model_draws=identity))
    np.testing.assert_allclose(J_r[1], J_1[1], rtol=1e-10)
    np.testing.assert_allclose(J_r[0], J_n[0], rtol=1e-10)
    assert np.all(np.abs(np.asarray(J_r[1, :6] - J_n[1, :6])) > 1e-6 * np.abs(np.asarray(J_n[1, :6])))


def test_robust_tune_draws_one_plant_per_seed(tmp_path):
    """`uvms tune --uncertainty FILE` with model quantities: every tuning seed and every
    held-out seed gets a plant draw (fixed over the run, other values for the held-out seeds);
    without model quantities every seed runs the nominal plant."""
    from sweeps.cli import build_parser
    from sweeps.commands import tune
    spec = Path(__file__).parent.parent / "docs" / "examples" / "robust_tune.toml"
    for path, robust in ((spec, True), (None, False)):
        argv = ["tune", "--model", MODEL, "--duration", "0.05", "--seeds", "4", "--holdout", "6", "--x64"]
        args = build_parser().parse_args(argv + (["--uncertainty", str(path)] if path else []))
        tuning, held = tune._setup(args, tune.resolve(args), lambda *a: None)[4:6]
        tv, hv = tuning.problems[0].data.model_draws, held[0].data.model_draws
        if not robust:
            assert tv is None and hv is None
            continue
        assert set(tv) == {"mass_scale", "added_mass_scale", "damping_scale", "payload"}
        assert tv["payload"].shape == (4,) and hv["payload"].shape == (6,)
        assert np.all((np.asarray(tv["payload"]) >= 0) & (np.asarray(tv["payload"]) <= 20))
        assert not np.allclose(np.asarray(tv["payload"]), np.asarray(hv["payload"])[:4])
        again = tune._setup(args, tune.resolve(args), lambda *a: None)[4]
        np.testing.assert_array_equal(again.problems[0].data.model_draws["mass_scale"], tv["mass_scale"])
