"""Time integration of the plant: RK4, Heun (RK2) and semi-implicit Euler, with sub-steps.

The state is x = (p, quat, ζ, q) with kinematics

    ṗ = R(quat) ν_1,   q̇uat = ½ quat ⊗ [0, ν_2],   q̇ = q̇,   ζ̇ = forward_dynamics(...)

A control period dt is split into `substeps` plant steps of dt / substeps; τ is held
over the period (zero-order hold). The current is either a `Current`, held over the
period, or a function t ↦ Current evaluated at every stage's own time t_0 + c_s h (so RK4
stays 4th order under a time-varying current). The quaternion is renormalised after every
sub-step. Every function is pure and differentiable.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import spatial as sp
from .dynamics import forward_dynamics
from .types import Current, Model, State

METHODS = ("rk4", "rk2", "euler")
# The default: Heun at one sub-step per 0.01 s control period. Over 20 s of free motion of
# the default preset its vehicle position stays within 0.01 mm of RK4 at 1 ms steps
# (tests/test_integrators.py), at half the cost of RK4 (which is 4e-7 mm off).
DEFAULT_METHOD = "rk2"
DEFAULT_SUBSTEPS = 1
UNROLL_STAGES = 0      # methods with at most this many stages are unrolled (see _chained_rk)


def state_derivative(model: Model, state: State, tau, current: Current | None = None) -> State:
    """ẋ as a `State`-shaped pytree (p -> ṗ, quat -> q̇uat, nu -> ν̇, q -> q̇, qd -> q̈)."""
    zd = forward_dynamics(model, state, tau, current)
    R = sp.quat_to_rot(state.quat)
    v, w = sp.halves(state.nu)
    nu_dot, qdd = jnp.split(zd, [6])
    return State(p=sp.matvec(R, v), quat=sp.quat_rate(state.quat, w), nu=nu_dot, q=state.qd, qd=qdd)


def _axpy(h, dx: State, x: State) -> State:
    return jax.tree_util.tree_map(lambda a, b: b + h * a, dx, x)


def _current_at(current):
    """A function t ↦ Current of a `Current` (held), a function (as is) or None."""
    return current if callable(current) else (lambda t: current)


def _chained_rk(model, state, tau, h, current, t, c, b):
    """Explicit Runge–Kutta whose stage s uses only the previous stage:

        k_s = f(t + c_s h, x + c_s h k_{s-1}),   x⁺ = x + h Σ b_s k_s

    The stages run as a `lax.scan`, so the compiled program holds ONE copy of the dynamics
    whatever the number of stages: Heun's program compiles in about 60 % of the time of
    the two stages unrolled, at the same speed in closed loop and for the tuning gradient
    (`benchmarks/compile_cost.py`). Methods with at most `UNROLL_STAGES` stages are
    unrolled instead (0: none)."""
    dtype = state.nu.dtype
    cb = (jnp.asarray(c, dtype), jnp.asarray(b, dtype))
    current_at = _current_at(current)

    def stage(carry, cb_s):
        acc, k_prev = carry
        c_s, b_s = cb_s
        k = state_derivative(model, _axpy(c_s * h, k_prev, state), tau, current_at(t + c_s * h))
        return (_axpy(b_s, k, acc), k), None

    # x − x = +0 (finite x), batched and differentiable like the state: see `uvms_jax.scan_init`
    zero = jax.tree_util.tree_map(lambda x: x - x, state)
    (dx, _), _ = jax.lax.scan(stage, (zero, zero), cb, unroll=len(c) <= UNROLL_STAGES)
    out = _axpy(h, dx, state)
    return State(p=out.p, quat=sp.quat_normalize(out.quat), nu=out.nu, q=out.q, qd=out.qd)


def rk4_step(model: Model, state: State, tau, h, current=None, t=0.0) -> State:
    """Classical Runge–Kutta (4th order): c = (0, ½, ½, 1), b = (1, 2, 2, 1)/6."""
    return _chained_rk(model, state, tau, h, current, t, (0.0, 0.5, 0.5, 1.0), (1 / 6, 1 / 3, 1 / 3, 1 / 6))


def rk2_step(model: Model, state: State, tau, h, current=None, t=0.0) -> State:
    """Heun's method (explicit trapezoid, 2nd order): k1 = f(t, x), k2 = f(t + h, x + h k1),
    x⁺ = x + h (k1 + k2) / 2."""
    return _chained_rk(model, state, tau, h, current, t, (0.0, 1.0), (0.5, 0.5))


def euler_step(model: Model, state: State, tau, h, current=None, t=0.0) -> State:
    """Semi-implicit Euler: velocities first, then the pose with the new velocities;
    the attitude update is the exact rotation quat ⊗ exp(h ω⁺)."""
    zd = forward_dynamics(model, state, tau, _current_at(current)(t))
    nu = state.nu + h * zd[:6]
    qd = state.qd + h * zd[6:]
    R = sp.quat_to_rot(state.quat)
    p = state.p + h * sp.matvec(R, nu[:3])
    quat = sp.quat_normalize(sp.quat_multiply(state.quat, sp.quat_exp(h * nu[3:])))
    return State(p=p, quat=quat, nu=nu, q=state.q + h * qd, qd=qd)


def step(model: Model, state: State, tau, dt, current=None,
         method: str = DEFAULT_METHOD, substeps: int = DEFAULT_SUBSTEPS, t=0.0) -> State:
    """Advance one control period [t, t + dt] with `substeps` plant steps of `method`
    ('rk4' | 'rk2' | 'euler'). current: None, a `Current` (held over the period) or a
    function t ↦ Current (evaluated at each stage's time).

    `method` and `substeps` are static (Python values): they shape the compiled program.
    """
    if method not in METHODS:
        raise ValueError(f"unknown integrator {method!r} (choose from {', '.join(METHODS)})")
    if int(substeps) < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    f = {"rk4": rk4_step, "rk2": rk2_step, "euler": euler_step}[method]
    h = dt / substeps
    for i in range(int(substeps)):
        state = f(model, state, tau, h, current, t + i * h)
    return state


def rollout(model: Model, state: State, tau, dt, steps: int, current=None,
            method: str = DEFAULT_METHOD, substeps: int = DEFAULT_SUBSTEPS, record: bool = False):
    """Open-loop `steps` control periods from t = 0 under a constant τ (lax.scan); current
    as for `step`.

    Returns the final state, and with record=True also the stacked states (leading time axis).
    """
    def body(x, k):
        x = step(model, x, tau, dt, current, method, substeps, t=k * dt)
        return x, (x if record else None)

    ks = jnp.arange(steps, dtype=jnp.result_type(state.nu))
    final, traj = jax.lax.scan(body, state, ks)
    return (final, traj) if record else final
