"""Integrators: convergence order, jit/vmap/trailing-batch equivalence, unit quaternions,
gradients through a rollout against finite differences, and the default integrator's
accuracy against a fine RK4 reference (float64)."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as U
from uvms_jax import integrators

# --- named tolerances --------------------------------------------------------------
# jit vs eager / vmap / trailing batch: the same float64 arithmetic up to XLA's
# re-association and fusion; a single step differs by a few ulps of the state.
REL_SAME = 1e-12
# Quaternions are renormalised after every (sub-)step: |q| - 1 is round-off only.
QUAT_UNIT = 1e-13
# Central differences with relative step 1e-5 in float64: truncation ~1e-10 relative,
# round-off ~1e-16 / 1e-5 ~ 1e-11 of the loss; the requirement of the brief is 1e-5.
FD_REL = 1e-5
# Default integrator vs RK4 at 1 ms over 20 s of free motion: vehicle position [m].
DEFAULT_POS_ERR = 1e-3

CHUNK = 250                # steps per compiled rollout call (dt traced: one compile per method)
_rollout = jax.jit(integrators.rollout, static_argnames=("steps", "method", "substeps", "record"))


def run(model, state, dt, duration, method="rk4", substeps=1):
    """Free motion (τ = 0, still water) for `duration` s in chunks of CHUNK steps of dt.
    Returns the final state and the recorded trajectory (leading time axis)."""
    n = int(round(duration / (dt * CHUNK)))
    assert abs(n * dt * CHUNK - duration) < 1e-9 * duration
    tau = jnp.zeros(model.nv, state.nu.dtype)
    trajs, x = [], state
    for _ in range(n):
        x, tr = _rollout(model, x, tau, dt, steps=CHUNK, method=method, substeps=substeps, record=True)
        trajs.append(tr)
    return x, jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *trajs)


def flat(state):
    return np.concatenate([np.ravel(np.asarray(x)) for x in jax.tree_util.tree_leaves(state)])


def smooth(model):
    """The preset without its non-smooth terms (quadratic damping |ν|ν, quadratic drag,
    Coulomb friction), so that high-order convergence is not capped by kinks in f."""
    v, a = model.vehicle, model.arm
    z = jnp.zeros_like
    v = dataclasses.replace(v, damping_quadratic=z(v.damping_quadratic))
    a = dataclasses.replace(a, drag_quadratic=z(a.drag_quadratic), drag_quadratic_norm=z(a.drag_quadratic_norm),
                            friction_coulomb=z(a.friction_coulomb))
    return dataclasses.replace(model, vehicle=v, arm=a)


def initial_state(n, seed=7, dtype=None):
    rng = np.random.default_rng(seed)
    return U.State.make(p=[0.0, 0.0, 10.0], quat=np.asarray(U.spatial.euler_to_quat(jnp.array([0.3, -0.2, 0.5]))),
                        nu=[0.5, -0.2, 0.3, 0.1, -0.15, 0.2], q=rng.uniform(-1.0, 1.0, n),
                        qd=rng.normal(size=n) * 0.6, dtype=dtype)


def random_states(rng, n, batch):
    out = []
    for _ in range(batch):
        quat = rng.normal(size=4)
        out.append(U.State.make(p=rng.normal(size=3), quat=quat / np.linalg.norm(quat),
                                nu=rng.normal(size=6) * 0.4, q=rng.uniform(-np.pi, np.pi, n),
                                qd=rng.normal(size=n) * 0.6))
    return out


@pytest.fixture(scope="module")
def model():
    return U.load_preset()


# --- convergence ---------------------------------------------------------------------

def _orders(model, state, method, hs, h_ref, duration):
    ref, _ = run(model, state, h_ref, duration, "rk4")
    errs, trajs = [], []
    for h in hs:
        x, tr = run(model, state, h, duration, method)
        errs.append(np.max(np.abs(flat(x) - flat(ref))))
        trajs.append(tr)
    orders = [np.log2(errs[i] / errs[i + 1]) for i in range(len(errs) - 1)]
    return errs, orders, trajs


def test_rk4_fourth_order(model):
    m = smooth(model)
    s0 = initial_state(m.n_joints)
    hs = [0.02, 0.01, 0.005]
    errs, orders, trajs = _orders(m, s0, "rk4", hs, 0.02 / 16, duration=5.0)
    print("RK4 errors", ["%.2e" % e for e in errs], "observed orders", ["%.2f" % o for o in orders])
    for o in orders:
        assert 3.7 < o < 4.3
    for tr in trajs:
        assert np.max(np.abs(np.linalg.norm(np.asarray(tr.quat), axis=1) - 1.0)) < QUAT_UNIT


def _sinusoidal_current(t):
    """A fast, strong sinusoidal current (inertial frame) and its exact derivative."""
    amp, w, phase = jnp.array([0.6, -0.4, 0.5]), 2 * np.pi * jnp.array([0.5, 0.7, 0.3]), jnp.array([0.3, 1.0, 2.0])
    return U.Current(velocity=amp * jnp.sin(w * t + phase), acceleration=amp * w * jnp.cos(w * t + phase))


@functools.partial(jax.jit, static_argnames="held")
def _chunk_in_current(model, x, dt, t0, held):
    """CHUNK RK4 steps from t0 in the sinusoidal current: evaluated at each stage's time, or
    (held=True) held at its value at the start of each step."""
    tau = jnp.zeros(model.nv, x.nu.dtype)

    def body(x, k):
        t = t0 + k * dt
        current = _sinusoidal_current(t) if held else _sinusoidal_current
        return integrators.step(model, x, tau, dt, current, "rk4", t=t), None
    return jax.lax.scan(body, x, jnp.arange(CHUNK, dtype=x.nu.dtype))[0]


def test_rk4_fourth_order_in_a_sinusoidal_current(model):
    """A time-varying current is evaluated at every RK4 stage's own time, so RK4 keeps its
    4th order (measured ≥ 3.8); held over each step (the old zero-order hold) it drops to
    1st order, which shows the test can fail."""
    m = smooth(model)
    s0 = initial_state(m.n_joints)
    duration = 5.0

    def final(h, held):
        x = s0
        for i in range(int(round(duration / (h * CHUNK)))):
            x = _chunk_in_current(m, x, h, i * CHUNK * h, held)
        return flat(x)

    ref = final(0.02 / 16, False)
    for held, bounds in ((False, (3.8, 4.3)), (True, (0.8, 1.3))):
        errs = [np.max(np.abs(final(h, held) - ref)) for h in (0.02, 0.01, 0.005)]
        orders = [np.log2(errs[i] / errs[i + 1]) for i in range(2)]
        print("held" if held else "stage times", ["%.2e" % e for e in errs], ["%.2f" % o for o in orders])
        assert all(bounds[0] < o < bounds[1] for o in orders), orders


def test_semi_implicit_euler_first_order(model):
    m = smooth(model)
    s0 = initial_state(m.n_joints)
    hs = [0.01, 0.005, 0.0025]
    # reference: RK4 at the finest h (its error ~1e-9 is 1e-7 of Euler's)
    errs, orders, trajs = _orders(m, s0, "euler", hs, hs[-1], duration=2.5)
    print("Euler errors", ["%.2e" % e for e in errs], "observed orders", ["%.2f" % o for o in orders])
    for o in orders:
        assert 0.8 < o < 1.2
    for tr in trajs:
        assert np.max(np.abs(np.linalg.norm(np.asarray(tr.quat), axis=1) - 1.0)) < QUAT_UNIT


# --- jit, vmap, trailing batch -----------------------------------------------------------

_step = jax.jit(integrators.step, static_argnames=("method", "substeps"))


def _close(a, b):
    a, b = flat(a), flat(b)
    assert np.max(np.abs(a - b)) <= REL_SAME * np.max(np.abs(b))


def test_jit_equals_eager(model):
    """One RK4 control period (with a current): jit against op-by-op execution."""
    rng = np.random.default_rng(0)
    s = random_states(rng, model.n_joints, 1)[0]
    tau = jnp.asarray(rng.normal(size=model.nv) * 100.0)
    cur = U.Current(velocity=jnp.asarray(rng.normal(size=3) * 0.5), acceleration=jnp.asarray(rng.normal(size=3) * 0.1))
    with jax.disable_jit():                       # op by op, RK4 stage loop in Python
        eager = integrators.step(model, s, tau, 0.01, cur, method="rk4")
    _close(_step(model, s, tau, 0.01, cur, method="rk4"), eager)


def test_vmap_and_trailing_batch_equal_loop():
    """The same RK4 control period for 4 states: jax.vmap and the trailing-batch layout
    (states stacked on a new last axis, broadcast_model(model, 1)) against a Python loop. On
    the default preset cut to two links (the layouts do not depend on the arm's length; the
    6-link arm cost 53 s of CI, mostly the eager loop)."""
    model = two_link_model()
    rng = np.random.default_rng(2)
    states = random_states(rng, model.n_joints, 4)
    tau = jnp.asarray(rng.normal(size=(4, model.nv)) * 100.0)
    cur = U.Current(velocity=jnp.asarray(rng.normal(size=(4, 3)) * 0.5),
                    acceleration=jnp.asarray(rng.normal(size=(4, 3)) * 0.1),
                    flow_forces=jnp.asarray([1.0, 0.0, 1.0, 0.0]))         # both current models
    loop = [_step(model, s, tau[j], 0.01, jax.tree_util.tree_map(lambda x: x[j], cur), method="rk4")
            for j, s in enumerate(states)]

    # jax.vmap over the leading axis of stacked states, τ and currents (model shared)
    stacked = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *states)
    f = jax.vmap(lambda m, s, t, c: integrators.step(m, s, t, 0.01, c, method="rk4"),
                 in_axes=(None, 0, 0, 0))
    vm = jax.jit(f)(model, stacked, tau, cur)
    for j in range(4):
        _close(jax.tree_util.tree_map(lambda x: x[j], vm), loop[j])

    # trailing-batch layout
    trailing = jax.tree_util.tree_map(lambda *a: jnp.stack(a, axis=-1), *states)
    cur_t = jax.tree_util.tree_map(lambda x: x.T, cur)
    tb = _step(U.broadcast_model(model, 1), trailing, tau.T, 0.01, cur_t, method="rk4")
    for j in range(4):
        _close(jax.tree_util.tree_map(lambda x: x[..., j], tb), loop[j])


# --- gradients through a rollout --------------------------------------------------------

PARAMS = ("vehicle mass", "link 2 mass", "D_Q[w,w]", "rho")


def with_params(model, theta):
    v, a = model.vehicle, model.arm
    v = dataclasses.replace(v, mass=theta[0], damping_quadratic=v.damping_quadratic.at[2, 2].set(theta[2]))
    a = dataclasses.replace(a, mass=a.mass.at[1].set(theta[1]))
    return dataclasses.replace(model, vehicle=v, arm=a, rho=theta[3])


def params_of(model):
    v = model.vehicle
    return jnp.stack([v.mass, model.arm.mass[1], v.damping_quadratic[2, 2], model.rho])


def two_link_model():
    """The default preset cut to its first two links. Reverse mode through the RK4 scan
    compiles slowly on CPU (measured ~130 s for the 6-link arm on 2 shared cores, ~25 s
    for 2 links); two links still exercise the vehicle-arm coupling and the link-to-link
    recursion in the backward pass."""
    spec = U.io.preset_spec(U.DEFAULT_PRESET)
    spec["arm"]["link"] = spec["arm"]["link"][:2]
    return U.build_model(spec)


def test_gradient_matches_finite_differences():
    """d/dθ of a scalar of the final state of a 200-step RK4 rollout (dt 0.01) by jax.grad,
    against central differences, for four physical parameters."""
    model = two_link_model()
    s0 = initial_state(model.n_joints)
    tau = jnp.zeros(model.nv)
    w = jnp.asarray(np.random.default_rng(3).normal(size=(6 + 2 * model.n_joints)))

    def loss(theta):
        x = integrators.rollout(with_params(model, theta), s0, tau, 0.01, 200, method="rk4")
        return x.p[2] + x.p[0] + jnp.dot(w, jnp.concatenate([x.nu, x.q, x.qd]))

    from sweeps.engine.compile_options import fast              # the compile-bound programs' options
    theta0 = params_of(model)
    grad = np.asarray(jax.jit(jax.grad(loss), compiler_options=fast())(theta0))
    f = jax.jit(loss, compiler_options=fast())
    for i, name in enumerate(PARAMS):
        eps = 1e-5 * float(abs(theta0[i]))
        e = jnp.zeros(4).at[i].set(eps)
        fd = (float(f(theta0 + e)) - float(f(theta0 - e))) / (2 * eps)
        rel = abs(grad[i] - fd) / abs(fd)
        print(f"d loss / d {name}: grad {grad[i]:.6e}, FD {fd:.6e}, rel {rel:.1e}")
        assert rel <= FD_REL


# --- accuracy of the default integrator ---------------------------------------------------

def test_default_integrator_vs_fine_rk4(model):
    """20 s of free motion: default integrator at dt 0.01 against RK4 at 1 ms."""
    s0 = initial_state(model.n_joints)
    x_def, _ = run(model, s0, 0.01, 20.0, integrators.DEFAULT_METHOD, integrators.DEFAULT_SUBSTEPS)
    x_ref, _ = run(model, s0, 0.001, 20.0, "rk4")
    err = float(np.linalg.norm(np.asarray(x_def.p) - np.asarray(x_ref.p)))
    travel = float(np.linalg.norm(np.asarray(x_ref.p) - np.asarray(s0.p)))
    print(f"default ({integrators.DEFAULT_METHOD} x{integrators.DEFAULT_SUBSTEPS} at dt 0.01) vs RK4 1 ms, "
          f"20 s: vehicle position error {err * 1e3:.4f} mm (travel {travel:.2f} m)")
    assert err <= DEFAULT_POS_ERR
