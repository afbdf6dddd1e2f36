"""uvms_jax.adjoint: the cotangent clip is the identity forward and scales the cotangent to
the bound backward (only when above it), per lane under vmap; float0 leaves pass."""

import jax
import jax.numpy as jnp
import numpy as np

from uvms_jax.adjoint import clip_cotangent, cotangent_norm


def _grad(a, b, max_norm):
    """∂/∂(x, y) of a·x + b·y through the clip: the cotangent (a, b), clipped."""
    f = lambda t: jnp.sum(a * t["x"]) + jnp.sum(b * t["y"])
    return jax.grad(lambda t: f(clip_cotangent(t, max_norm)))({"x": jnp.zeros(3), "y": jnp.zeros(2)})


def test_clip_scales_a_large_cotangent_to_the_bound_and_keeps_a_small_one():
    a, b = jnp.array([3.0, 0.0, 4.0]), jnp.array([0.0, 12.0])          # ‖(a, b)‖ = 13
    g = _grad(a, b, 1.3)
    np.testing.assert_allclose(g["x"], a / 10, rtol=1e-6)
    np.testing.assert_allclose(g["y"], b / 10, rtol=1e-6)
    g = _grad(a, b, 13.5)
    np.testing.assert_array_equal(g["x"], a)
    np.testing.assert_array_equal(g["y"], b)
    assert float(clip_cotangent(jnp.float32(2.5), 1.0)) == 2.5          # forward: the identity


def test_norm_does_not_overflow_and_lanes_clip_alone():
    big = jnp.full(4, 1e30, jnp.float32)                                 # its squares overflow float32
    assert float(cotangent_norm({"a": big})) == np.float32(2e30)
    xs = jnp.zeros((2, 3))
    w = jnp.array([[30.0, 40.0, 0.0], [0.3, 0.4, 0.0]])                  # norms 50 and 0.5
    g = jax.vmap(jax.grad(lambda x, wi: jnp.dot(wi, clip_cotangent(x, 5.0))))(xs, w)
    np.testing.assert_allclose(g, [[3.0, 4.0, 0.0], [0.3, 0.4, 0.0]], rtol=1e-6)


def test_integer_and_boolean_leaves_pass_through():
    def f(x):
        c = clip_cotangent({"v": x, "k": jnp.int32(3), "flag": jnp.bool_(True)}, 1.0)
        return jnp.sum(10.0 * c["v"]) * jnp.where(c["flag"], 1.0, 0.0)
    np.testing.assert_allclose(jax.grad(f)(jnp.zeros(2)), [1 / np.sqrt(2)] * 2, rtol=1e-6)


def test_simulate_clips_the_carry_of_every_period_only_when_asked():
    """`simulate(adjoint_clip=X)` puts the clip around the carry inside the scan body (so it
    acts at every period), and without X there is none. A trace, not a run: compiling the
    reverse programs of a rollout costs ~2 min of CI, and op by op as much; the clip's
    arithmetic is tested above, its effect on S2 in docs/howto/tune.md (benchmarks/adjoint_norm.py)."""
    from pathlib import Path
    import uvms_jax as U
    from sweeps.engine.batch import draws
    from sweeps.config.job import build
    from tuning.objective import problem_from_mission, rollouts
    from tuning.params import GainOption, GainSpace
    model = U.load_model_file(str(Path(__file__).parent / "models" / "phoenix_2link.toml"))
    m = build(model, "S2", "proposed", None, 0.02, jnp.float64)
    space = GainSpace.make(m.gains.vehicle, {}, ["K_s", "K_lambda"], GainOption(tie="identity"))
    prob = problem_from_mission(m, draws(m, 1, 0))
    th = jnp.asarray(space.theta0)

    def clips_in_scan(clip):
        jaxpr = jax.make_jaxpr(lambda t: rollouts(space, prob, t, prob.data, checkpoint=1, adjoint_clip=clip))(th)
        scans = [e for e in _eqns(jaxpr.jaxpr) if e.primitive.name == "scan"]
        assert len(scans) == 1
        return sum(e.primitive.name.startswith("custom_vjp") for e in _eqns(scans[0].params["jaxpr"].jaxpr))
    assert clips_in_scan(100.0) == 1 and clips_in_scan(None) == 0


def _eqns(jaxpr):
    """Every equation of a jaxpr and of the jaxprs nested in it (not into scans)."""
    for e in jaxpr.eqns:
        yield e
        if e.primitive.name == "scan":
            continue
        for p in e.params.values():
            inner = getattr(p, "jaxpr", p)
            if hasattr(inner, "eqns"):
                yield from _eqns(inner)
