"""Levers of the tuner on the clock: the batched line search of `uvms tune --line-search`
(`tuning.linesearch`) never takes a step that raises the loss and adapts its scale (no
compilation here; through `gradient.run`: tests/test_tuning.py::
test_line_search_moves_only_where_the_loss_falls); the gradient step compiled in a background
thread (`tuning_programs.Prepared`) gives the jitted results."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from tuning import linesearch
from tuning.linesearch import ALPHAS, LineSearch, choose


def test_choose_takes_the_lowest_loss_below_the_current_one_and_adapts_the_scale():
    assert choose(1.0, [0.9, 0.8, 0.7, 0.6], ALPHAS, 1.0) == (3, 2.0)           # longest best: grow
    assert choose(1.0, [0.5, 0.8, 0.9, 2.0], ALPHAS, 1.0) == (0, 0.5)           # shortest best: shrink
    assert choose(1.0, [0.9, 0.7, 0.8, 3.0], ALPHAS, 1.0) == (1, 1.0)
    assert choose(1.0, [1.0, 1.2, math.nan, math.inf], ALPHAS, 1.0) == (None, 0.25)   # none lower: stay
    assert choose(1.0, [2.0] * 4, ALPHAS, linesearch.S_MIN)[1] == linesearch.S_MIN
    assert choose(1.0, [0.9, 0.8, 0.7, 0.6], ALPHAS, linesearch.S_MAX)[1] == linesearch.S_MAX


def test_never_a_step_that_raises_the_loss():
    """On a loss with a cliff (a chattering region beyond |θ| > 1) every accepted point lowers
    the loss, whatever the proposal, and a proposal over the cliff is cut back or refused."""
    def loss(th):
        r = np.linalg.norm(th, axis=-1)
        return np.where(r > 1.0, 1e3, (th[..., 0] - 0.9) ** 2 + th[..., 1] ** 2)

    search = LineSearch(lambda cand, *a: loss(np.asarray(cand, np.float64)), dtype=np.float64)
    rng = np.random.default_rng(0)
    theta = np.array([0.0, 0.5])
    for _ in range(200):
        proposal = theta + rng.normal(scale=0.5, size=2)
        L0 = float(loss(theta))
        nxt, info = search(theta, proposal, L0, None, None, None, None)
        assert float(loss(nxt)) <= L0 and (info["alpha"] == 0.0) == np.array_equal(nxt, theta)
        assert info["loss"] == pytest.approx(float(loss(nxt)))
        theta = nxt
    assert float(loss(theta)) < 0.05


# gradient.run with the line search: tests/test_tuning.py (it reuses the CLI tests' programs)


def test_a_program_compiled_in_the_background_gives_the_jitted_results():
    """`tuning_programs.Prepared`: compiled ahead of time in a background thread (from shapes
    alone), then called, it returns the jitted function's results bit for bit; a call with
    other shapes compiles for them; a second start for the same shapes compiles nothing more."""
    import jax
    from sweeps.engine.tuning_programs import Prepared

    def f(theta, state, w):
        y = theta
        for _ in range(20):
            y = jnp.sin(y) * w + jnp.cos(y) @ jnp.ones((y.shape[0], y.shape[0]), y.dtype) * 0.01
        return y, {"n": state["n"] + 1}

    jitted = jax.jit(f)
    prog = Prepared(jax.jit(f))
    theta, state, w = jnp.linspace(0.0, 1.0, 5), {"n": jnp.zeros((), jnp.int32)}, jnp.asarray(0.7)
    assert not prog.ready(theta, state, w)                        # nothing started
    prog.start(jax.ShapeDtypeStruct(theta.shape, theta.dtype), {"n": jax.ShapeDtypeStruct((), jnp.int32)},
               jax.ShapeDtypeStruct((), w.dtype, weak_type=w.weak_type))
    prog.start(theta, state, w)                                   # the same shapes: already under way
    assert len(prog._pending) == 1
    a, b = prog(theta, state, w), jitted(theta, state, w)
    assert np.asarray(a[0]).tobytes() == np.asarray(b[0]).tobytes() and int(a[1]["n"]) == 1
    assert len(prog._compiled) == 1 and not prog._pending and prog.ready(theta, state, w)
    other = prog(jnp.linspace(0.0, 1.0, 7), state, w)             # another shape: compiled on the call
    assert other[0].shape == (7,) and len(prog._compiled) == 2


def test_the_auto_adjoint_bound_follows_the_loss_cotangent():
    """--adjoint-clip auto: 130 · Σw / S (⌈α S⌉ under CVaR: a tail seed's cotangent); a number
    is the bound itself, None the exact gradient; anything else is refused."""
    from tuning.objective import AUTO_ADJOINT, Objective
    from tuning.params import TuningError
    w = jnp.asarray([1.0] * 6 + [0.0, 0.0])
    assert float(Objective(adjoint_clip="auto").adjoint_bound(w, 8)) == pytest.approx(AUTO_ADJOINT * 6 / 8)
    assert float(Objective(adjoint_clip="auto").adjoint_bound(2 * w, 16)) == pytest.approx(AUTO_ADJOINT * 12 / 16)
    cvar = Objective(adjoint_clip="auto", risk="cvar", cvar_alpha=0.25)
    assert float(cvar.adjoint_bound(w, 10)) == pytest.approx(AUTO_ADJOINT * 6 / 3)       # ⌈2.5⌉ = 3 tail seeds
    assert Objective(adjoint_clip=100.0).adjoint_bound(w, 8) == 100.0
    assert Objective().adjoint_bound(w, 8) is None
    for bad in ("sometimes", -1.0, math.inf, True):
        with pytest.raises(TuningError):
            Objective(adjoint_clip=bad)


def _fake_cma(times, per_gen=32):
    """A stand-in for baselines.cma_es: generations at the given seconds, `per_gen` rollouts
    each, the loss falling by one per generation, honouring `budget` as the real one does."""
    def gen(*args, budget, **kw):
        for g, t in enumerate(times):
            if (g + 1) * per_gen > budget:
                return
            yield {"generation": g, "rollouts": (g + 1) * per_gen, "best_loss": 100.0 - g,
                   "best_theta": np.full(2, float(g)), "time_s": t}
    return gen


def test_baselines_run_past_their_rollout_budget_for_the_equal_budget_table(monkeypatch):
    """--baseline-seconds S: a baseline goes on past its rollout budget until S seconds; its
    wall time stays the rollout budget's (its last record within it); without S it stops at
    the budget."""
    from sweeps.commands import tune_report
    from tuning import baselines
    monkeypatch.setattr(baselines, "cma_es", _fake_cma([10, 20, 30, 40, 50, 60, 70]))
    cfg = {"baseline_seconds": None, "population": 16, "seed": 0}
    recs, wall = tune_report._baseline("cmaes", (), 64, cfg, np.float32)
    assert [r["rollouts"] for r in recs] == [32, 64]
    recs, wall = tune_report._baseline("cmaes", (), 64, {**cfg, "baseline_seconds": 45.0}, np.float32)
    assert [r["time_s"] for r in recs] == [10, 20, 30, 40, 50] and wall == 20


def test_equal_budgets_hold_out_each_method_s_best_gains_when_its_budget_ran_out(monkeypatch):
    from sweeps.commands import tune_report
    seen = []

    def heldout(missions, holdout, gain_sets, weights):
        seen.extend(gain_sets)
        return [(float(g[0]), 0) for g in gain_sets]
    monkeypatch.setattr(tune_report, "heldout_losses", heldout)
    space = type("S", (), {"gains": staticmethod(lambda th: np.asarray(th))})()
    timed = {"gradient": [(50.0, 9.0, np.array([7.0, 0.0])), (100.0, 5.0, np.array([3.0, 0.0]))],
             "cmaes": [(30.0, 12.0, np.array([11.0, 0.0])), (80.0, 10.0, np.array([8.0, 0.0])),
                       (200.0, 6.0, np.array([4.0, 0.0]))]}
    out = tune_report.equal_budgets({"baseline_seconds": 160.0, "weights": None}, None, None, space, timed,
                                    np.float32)
    assert sorted(out) == ["160", "40", "80"]
    assert out["40"]["gradient"]["holdout_loss"] is None and out["40"]["cmaes"]["holdout_loss"] == 11.0
    assert out["80"]["gradient"] == {"time_s": 50.0, "best_loss": 9.0, "holdout_loss": 7.0, "holdout_diverged": 0}
    assert out["80"]["cmaes"]["holdout_loss"] == 8.0                # its record at 80 s counts
    assert out["160"]["gradient"]["holdout_loss"] == 3.0 and out["160"]["cmaes"]["holdout_loss"] == 8.0
    assert len(seen) == 5
