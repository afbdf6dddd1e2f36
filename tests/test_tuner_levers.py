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
