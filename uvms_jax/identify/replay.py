"""What drives the plant in a replay: the logged actuator input, not a controller.

The vehicle is driven by the logged thrusts f (m,) [N] (models with thrusters) or body wrench
(6,) [N, N m], replayed piecewise constant (zero-order hold on the simulation grid), scaled by
the fitted gains g (and reverse ratios r: c = g r u where u < 0) and passed through the
actuators' first-order lag:

    a_{k+1} = c_k + (a_k − c_k) e^{−h/T},   ā_k = c_k + (a_k − c_k) β,   c_k = g ∘ u_k
    τ_v,k = T_alloc ā_k (thrusters)  or  ā_k (wrench)          (`actuators.lag_factors`)

The arm either
  * "torques": is driven by the logged joint torques (full forward dynamics, q, q̇ in the state), or
  * "angles": follows the logged joint angles as prescribed motion (position-controlled servos):
    q(t), q̇(t), q̈(t) from a cubic spline (smoothing spline when the angles are noisy) of the
    samples, and the vehicle's acceleration from the partitioned dynamics
    (`prescribed.vehicle_acceleration`)

        M_vv(q) ν̇ = τ_v − M_vq(q) q̈ − h_v(q, ζ)          (rows 1..6 of M ζ̇ + h = τ)

Integration: classical RK4 with step h on the grid t_k = t_0 + k h; the prescribed motion
enters at the stage times t_k, t_k + h/2, t_k + h. The quaternion is renormalised every step.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .. import actuators, spatial as sp
from ..integrators import state_derivative
from ..types import Current, Model, State, _pytree
from .prescribed import vehicle_acceleration

ARM_MODES = ("angles", "torques")
STAGES = (0.0, 0.5, 0.5, 1.0)          # RK4 stage times c_s
WEIGHTS = (1 / 6, 1 / 3, 1 / 3, 1 / 6)


@_pytree
class Drive:
    """The inputs of one stretch of K grid steps of size h.

    u (K, k)          vehicle actuator input held over step k (thrusts [N] or wrench [N, N m])
    tau_q (K, n)      joint torques held over step k ("torques"; zeros otherwise) [N m]
    q, qd, qdd (K, 3, n)   prescribed joint motion at t_k, t_k + h/2, t_k + h ("angles") [rad, /s, /s^2]
    """
    u: jax.Array
    tau_q: jax.Array
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array


def _kinematics(state: State):
    """(ṗ, q̇uat) = (R ν_1, ½ quat ⊗ [0, ν_2])."""
    v, w = sp.halves(state.nu)
    return sp.matvec(sp.quat_to_rot(state.quat), v), sp.quat_rate(state.quat, w)


def derivative(model: Model, state: State, tau_v, tau_q, qdd, current, arm: str) -> State:
    """ẋ as a State-shaped pytree; with arm "angles" the q, q̇ entries are not integrated
    (they are prescribed) and come back as zeros."""
    if arm == "torques" or model.n_joints == 0:
        return state_derivative(model, state, jnp.concatenate([tau_v, tau_q]), current)
    p_dot, quat_dot = _kinematics(state)
    nu_dot = vehicle_acceleration(model, state, tau_v, qdd, current)     # M_vv ν̇ = τ_v − M_vq q̈ − h_v
    return State(p=p_dot, quat=quat_dot, nu=nu_dot, q=jnp.zeros_like(state.q), qd=jnp.zeros_like(state.qd))


def rk4_step(model: Model, x: State, tau_v, tau_q, q, qd, qdd, h, current, arm: str) -> State:
    """One RK4 step of size h; q, qd, qdd (3, n) the prescribed motion at t, t + h/2, t + h.
    The four stages run as a `lax.scan` (one copy of the dynamics in the program):
    k_s = f(x + c_s h k_{s−1}),  x⁺ = x + h Σ b_s k_s."""
    prescribed = arm == "angles" and model.n_joints > 0
    j = jnp.array([0, 1, 1, 2])                                   # stage -> prescribed sample
    cs, bs = jnp.asarray(STAGES, x.nu.dtype), jnp.asarray(WEIGHTS, x.nu.dtype)

    def stage(carry, inp):
        acc, k_prev = carry
        c_s, b_s, q_s, qd_s, qdd_s = inp
        xs = jax.tree_util.tree_map(lambda a, d: a + c_s * h * d, x, k_prev)
        if prescribed:
            xs = dataclasses.replace(xs, q=q_s, qd=qd_s)
        k = derivative(model, xs, tau_v, tau_q, qdd_s, current, arm)
        return (jax.tree_util.tree_map(lambda a, d: a + b_s * d, acc, k), k), None
    zero = jax.tree_util.tree_map(lambda a: a - a, x)
    (acc, _), _ = jax.lax.scan(stage, (zero, zero), (cs, bs, q[j], qd[j], qdd[j]))
    out = jax.tree_util.tree_map(lambda a, d: a + h * d, x, acc)
    out = dataclasses.replace(out, quat=sp.quat_normalize(out.quat))
    if prescribed:
        out = dataclasses.replace(out, q=q[2], qd=qd[2])
    return out


def _lag_factors(model: Model, h):
    T = model.actuators.time_constant
    Ts = jnp.where(T > 0, T, 1.0)                                  # no 0/0 in the unused branch
    e = jnp.where(T > 0, jnp.exp(-h / Ts), 0.0)                    # e = e^{−h/T}
    beta = jnp.where(T > 0, -(Ts / h) * jnp.expm1(-h / Ts), 0.0)    # β = (T/h)(1 − e^{−h/T})
    return e, beta


def scaled(u, gain):
    """The actuator commands c of held inputs u (K, k): g ∘ u with gains g (k,), or with
    (2, k) gains [g; r] the asymmetric g ∘ u (u ≥ 0), g ∘ r ∘ u (u < 0) (`params.gains`)."""
    if gain.ndim == 1:
        return u * gain[None, :]
    return u * gain[0][None, :] * jnp.where(u < 0, gain[1][None, :], 1.0)


def lag_start(model: Model, u, gain, h, k0):
    """The actuator state a (k,) at grid step k0 of a run whose held inputs are u (K, k): the
    lag run from a_0 = c_0 (settled) over steps 0..k0−1 (a masked scan over all K steps, so k0
    may be traced)."""
    e, _ = _lag_factors(model, h)
    c = scaled(u, gain)

    def step(a, x):
        k, c_k = x
        return jnp.where(k < k0, actuators.lag(a, c_k, e), a), None
    a, _ = jax.lax.scan(step, c[0], (jnp.arange(u.shape[0]), c))
    return a


def applied_force(model: Model, u, gain, h, a0=None):
    """τ_v (K, 6) of the vehicle over each step from the held inputs u (K, k) through gains
    g (k,) or (2, k) (`scaled`) and the actuators' lag (module notes), from the actuator state a0 (k,) (None: settled
    at the first command)."""
    e, beta = _lag_factors(model, h)
    c = scaled(u, gain)

    def step(a, c_k):
        return actuators.lag(a, c_k, e), actuators.lag(a, c_k, beta)
    _, a_mean = jax.lax.scan(step, c[0] if a0 is None else a0, c)
    if actuators.has_thrusters(model):
        return a_mean @ model.actuators.allocation.T              # τ_v = T ā
    return a_mean


def simulate(model: Model, x0: State, tau_v, drive: Drive, h, current: Current | None, arm: str):
    """States at the K + 1 grid points (a State with a leading time axis) from x0 under the
    applied vehicle forces τ_v (K, 6) and the drive's joint inputs (lax.scan over the steps)."""
    if arm not in ARM_MODES:
        raise ValueError(f"unknown arm mode {arm!r} (choose from {', '.join(ARM_MODES)})")

    def body(x, inp):
        tv, tq, q, qd, qdd = inp
        x = rk4_step(model, x, tv, tq, q, qd, qdd, h, current, arm)
        return x, x
    xs = (tau_v, drive.tau_q, drive.q, drive.qd, drive.qdd)
    _, traj = jax.lax.scan(body, x0, xs)
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), x0, traj)


# --- preparing a drive from logged signals (numpy, outside the traced program) ----------


def hold(t_sig, y_sig, t_grid, h=None):
    """The logged input (N,), (N, k) on the grid t_grid (K,) -> (K, k): each sample held until
    the next (zero-order hold, the first before the log starts), averaged over each grid step

        u_k = (1/h) ∫_{t_k}^{t_k + h} y(t) dt,   h the grid step (default t_grid[1] − t_grid[0])

    so a command logged faster than the grid enters with its mean over the step (not every
    other sample), and a stamp a rounding error off a grid time moves u_k by that error's
    share of the step only (float32 stamps are ~1e-6 s off the grid at t ~ 20 s)."""
    t_sig, y_sig = np.asarray(t_sig, float), np.asarray(y_sig, float)
    y_sig = y_sig[:, None] if y_sig.ndim == 1 else y_sig
    t_grid = np.asarray(t_grid, float)
    if h is None:
        h = float(t_grid[1] - t_grid[0]) if len(t_grid) > 1 else 1.0
    # I(t) = ∫_{t_0}^t y: piecewise linear, knots at the samples, y_0 held before t_0
    I_knots = np.concatenate([np.zeros((1, y_sig.shape[1])), np.cumsum(y_sig[:-1] * np.diff(t_sig)[:, None], 0)])

    def integral(t):
        i = np.clip(np.searchsorted(t_sig, t, side="right") - 1, 0, len(t_sig) - 1)
        return I_knots[i] + y_sig[i] * (t - t_sig[i])[:, None]
    return (integral(t_grid + h) - integral(t_grid)) / h


def joint_spline(t, q, smoothing=None):
    """The joint-angle interpolant, a callable s(t, nu) -> d^nu q / dt^nu (M, n): an interpolating
    cubic spline (smoothing None or 0), or a cubic smoothing spline with penalty `smoothing`
    ("gcv": chosen by generalised cross-validation)."""
    from scipy.interpolate import CubicSpline, make_smoothing_spline
    t, q = np.asarray(t, float), np.asarray(q, float)
    if not smoothing:
        cs = CubicSpline(t, q, axis=0)
        return lambda tt, nu=0: cs(tt, nu)
    lam = None if smoothing == "gcv" else float(smoothing)
    parts_ = [make_smoothing_spline(t, q[:, j], lam=lam) for j in range(q.shape[1])]
    return lambda tt, nu=0: np.stack([s.derivative(nu)(tt) if nu else s(tt) for s in parts_], axis=-1)


def stage_times(t0, h, K):
    """(K, 3) times t_k, t_k + h/2, t_k + h of the RK4 stages, t_k = t0 + k h."""
    tk = t0 + h * np.arange(K)
    return tk[:, None] + h * np.array([0.0, 0.5, 1.0])[None, :]


def make_drive(u, tau_q=None, spline=None, t0=0.0, h=0.02, n=0) -> Drive:
    """A Drive of K = len(u) steps from held inputs u (K, k), optional joint torques (K, n) and
    an optional joint spline (`joint_spline`) sampled at the stage times."""
    u = np.asarray(u, float)
    K = u.shape[0]
    z = np.zeros((K, 3, n))
    q = qd = qdd = z
    if spline is not None:
        ts = stage_times(t0, h, K)
        q, qd, qdd = (spline(ts.reshape(-1), nu).reshape(K, 3, n) for nu in (0, 1, 2))
    tq = np.zeros((K, n)) if tau_q is None else np.asarray(tau_q, float)
    return Drive(u=jnp.asarray(u), tau_q=jnp.asarray(tq), q=jnp.asarray(q), qd=jnp.asarray(qd),
                 qdd=jnp.asarray(qdd))
