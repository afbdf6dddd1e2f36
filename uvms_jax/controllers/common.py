"""Shared pieces of the vehicle controllers (paper-method §2, §5): pose errors, their
rates, the restoring regressor Φ_g, the nominal model, and `combine`.

Frames. `quat` maps body to inertial (`Q = quat_to_rot(quat)`); the paper's R = R_IB maps
inertial vectors into the body frame, so R = Qᵀ. Position errors are inertial
(η̃_1 = p_d − p) and enter the controllers in the body frame, R η̃_1 = Qᵀ (p_d − p).

Reference velocities. `ref.nu` is used as ν_d exactly as the paper writes ν̃ = ν_d − ν;
`ref.nu_dot` is its rate. The exact rates of the pose error below need the reference's
inertial velocity ṗ_d (`ref.p_dot`) and its body angular velocity ω_d = `ref.nu[3:]`
(in the desired frame: q̇_d = ½ q_d ⊗ [0, ω_d]).

Batching. Components lead, batch axes trail (see `uvms_jax.spatial`). Gains and the
nominal model may be unbatched while the measured state carries trailing batch axes:
`lead` appends singleton axes so they broadcast.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .. import hydro
from .. import spatial as sp
from ..types import Model, _pytree, vehicle_mass_matrix
from .base import Controller, Nominal

INTEGRAL_READINGS = ("k2dt", "sum", "dt")
DERIVATIVES = ("analytic", "difference")


# --- layout helpers -------------------------------------------------------------

def batch_ndim(meas) -> int:
    """Number of trailing batch axes of a measurement (from ν, shape (6, *b))."""
    return meas.state.nu.ndim - 1


def lead(x, base_ndim: int, nb: int):
    """Append singleton axes to x (base_ndim component axes, maybe already batched) so it
    broadcasts against arrays with `nb` trailing batch axes."""
    x = jnp.asarray(x)
    return x.reshape(x.shape + (1,) * (base_ndim + nb - x.ndim))


def lead_gains(gains, nb: int, scalars=("beta",)):
    """`lead` on every field of a gains dataclass: vectors are diagonals (one component
    axis), the fields named in `scalars` are scalars (no component axis)."""
    return dataclasses.replace(gains, **{
        f.name: lead(getattr(gains, f.name), 0 if f.name in scalars else 1, nb)
        for f in dataclasses.fields(gains)})


def lead_nominal(nominal: Nominal, nb: int) -> Nominal:
    """`lead` on a `Nominal` (matrices 2 component axes, scales 0, θ_g 1)."""
    th = nominal.theta_g
    return Nominal(M_hat=lead(nominal.M_hat, 2, nb), c_hat=lead(nominal.c_hat, 0, nb),
                   d_hat=lead(nominal.d_hat, 0, nb), D_L_hat=lead(nominal.D_L_hat, 2, nb),
                   D_Q_hat=lead(nominal.D_Q_hat, 2, nb),
                   theta_g=None if th is None else lead(th, 1, nb))


def lead_ref(ref, nb: int):
    """`lead` on every field of a `Reference` (all vectors), so one reference can serve a
    batch of states."""
    return jax.tree_util.tree_map(lambda x: lead(x, 1, nb), ref)


def check_option(name, value, allowed):
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}, got {value!r}")


# --- errors ---------------------------------------------------------------------

def attitude_error(quat, quat_d):
    """Quaternion attitude error (paper eq. 4), scalar-first q = {a, ε}, q_d = {a_d, ε_d}:

        ã = a a_d + εᵀ ε_d,   ε̃ = a ε_d − a_d ε + S(ε_d) ε     (= q⁻¹ ⊗ q_d)

    ε̃ is in the body frame and ≈ ½ (rotation vector from q to q_d) for small errors.
    Returns (ã, ε̃) with shapes (*b) and (3, *b)."""
    a, eps = quat[0], quat[1:]
    a_d, eps_d = quat_d[0], quat_d[1:]
    a_t = a * a_d + sp.dot(eps, eps_d)                               # ã = a a_d + εᵀε_d
    eps_t = a * eps_d - a_d * eps + sp.cross(eps_d, eps)             # ε̃ = a ε_d − a_d ε + S(ε_d) ε
    return a_t, eps_t


def position_error_body(state, ref):
    """R η̃_1 = Qᵀ (p_d − p): the inertial position error in body coordinates (3, *b)."""
    Q = sp.quat_to_rot(state.quat)
    return sp.matTvec(Q, ref.p - state.p)


def pose_error(state, ref):
    """e = [R η̃_1; ε̃] (6, *b) and ã (*b): the body-frame pose error every vehicle
    controller here uses (the sliding-surface term of paper eq. 5)."""
    a_t, eps_t = attitude_error(state.quat, ref.quat)
    return jnp.concatenate([position_error_body(state, ref), eps_t]), a_t


def pose_error_rate(state, ref):
    """Exact time derivative ė of e = [R η̃_1; ε̃] along the measured motion ν and the
    reference motion (ṗ_d, ω_d):

        d/dt (Qᵀ η̃_1) = −ω × (Qᵀ η̃_1) + Qᵀ ṗ_d − ν_1        (Q̇ = Q S(ω), ṗ = Q ν_1)
        d/dt ε̃       = ½ (ã (ω_d − ω) + ε̃ × (ω_d + ω))      (q_e = q⁻¹ ⊗ q_d,
                         q̇_e = −½ [0, ω] ⊗ q_e + ½ q_e ⊗ [0, ω_d])
    """
    Q = sp.quat_to_rot(state.quat)
    e_p = sp.matTvec(Q, ref.p - state.p)
    a_t, eps_t = attitude_error(state.quat, ref.quat)
    w, w_d = state.nu[3:], ref.nu[3:]
    de_p = -sp.cross(w, e_p) + sp.matTvec(Q, ref.p_dot) - state.nu[:3]   # −ω×(Rη̃_1) + Rṗ_d − ν_1
    de_o = 0.5 * (a_t[None] * (w_d - w) + sp.cross(eps_t, w_d + w))       # ½(ã ω̃ + ε̃×(ω_d+ω))
    return jnp.concatenate([de_p, de_o])


# --- restoring forces -----------------------------------------------------------

def down_vector(quat):
    """k = R p = Qᵀ e_z, the inertial 'down' axis in body coordinates (3, *b)."""
    return sp.quat_to_rot(quat)[2]


def restoring_regressor(quat):
    """Φ_g(R) = [[k, 0_3x3], [0_3x1, S(k)]] (6, 4, *b), k = Qᵀ e_z (paper eq. 1), so that
    g(η) = Φ_g Θ_g with Θ_g = [B − W, W r_g − B r_b]."""
    k = down_vector(quat)
    z = jnp.zeros_like(k)
    top = jnp.concatenate([k[:, None], jnp.stack([z, z, z], axis=1)], axis=1)      # [k, 0]
    bottom = jnp.concatenate([z[:, None], sp.skew(k)], axis=1)                    # [0, S(k)]
    return jnp.concatenate([top, bottom], axis=0)


def restoring_params(model: Model):
    """Θ_g = [B − W, W x_g − B x_b, W y_g − B y_b, W z_g − B z_b] of the vehicle alone (4,)."""
    v = model.vehicle
    W = v.weight
    B = model.rho * model.gravity * v.volume
    return jnp.concatenate([jnp.reshape(B - W, (1,)), W * v.com - B * v.cob])


def system_restoring_params(model: Model, q=None):
    """Θ_g of the whole UVMS (vehicle + arm at joint angles q, default the zero pose): the
    four numbers with g(η, q) = Φ_g Θ_g, read off the bias forces at rest at two attitudes.
    Level (k = e_z): g = [0, 0, θ_1, −θ_3, θ_2, 0]; rolled by +90° (k = e_y): g_K = θ_4."""
    from ..dynamics import bias_forces
    from ..types import State
    dtype = model.vehicle.mass.dtype
    n = model.n_joints
    q = jnp.zeros(n, dtype) if q is None else jnp.asarray(q, dtype)
    zero = jnp.zeros(n, dtype)
    level = State(p=jnp.zeros(3, dtype), quat=jnp.asarray([1.0, 0.0, 0.0, 0.0], dtype),
                  nu=jnp.zeros(6, dtype), q=q, qd=zero)
    h = jnp.sqrt(jnp.asarray(0.5, dtype))
    rolled = State(p=level.p, quat=jnp.stack([h, h, 0.0 * h, 0.0 * h]), nu=level.nu, q=q, qd=zero)
    g0 = bias_forces(model, level)
    g1 = bias_forces(model, rolled)
    return jnp.stack([g0[2], g0[4], -g0[3], g1[3]])


# --- the nominal model ------------------------------------------------------------

def nominal_from_model(model: Model, scale=0.9, coriolis: bool = False, damping: bool = False) -> Nominal:
    """What the controllers believe (paper §4 / paper-method §6): M̂ = scale · M_v (vehicle
    rigid body + added mass), Ĉ and D̂ compensated only if asked (the paper: neither),
    D̂ = the model's D_L, D_Q, and θ_g = the vehicle-only Θ_g (the SMC's ĝ; the proposed
    controller's optional initial Θ̂_g)."""
    M = vehicle_mass_matrix(model)
    dt = M.dtype
    v = model.vehicle
    return Nominal(M_hat=jnp.asarray(scale, dt) * M,
                   c_hat=jnp.asarray(1.0 if coriolis else 0.0, dt),
                   d_hat=jnp.asarray(1.0 if damping else 0.0, dt),
                   D_L_hat=jnp.asarray(v.damping_linear, dt), D_Q_hat=jnp.asarray(v.damping_quadratic, dt),
                   theta_g=restoring_params(model).astype(dt))


def nominal_forces(nominal: Nominal, nu):
    """Ĉ(ν)ν + D̂(ν)ν of the nominal model, each scaled by c_hat, d_hat (Kirchhoff Coriolis
    of M̂; damping D̂_L ν + D̂_Q |ν|∘ν). Paper: Ĉ = D̂ = 0."""
    c = hydro.coriolis(nominal.M_hat, nu)                            # Ĉ(ν)ν = ν ×* (M̂ ν)
    d = -hydro.vehicle_damping(nominal.D_L_hat, nominal.D_Q_hat, nu)  # D̂(ν)ν
    return nominal.c_hat * c + nominal.d_hat * d


def solve_M(nominal: Nominal, x):
    """M̂⁻¹ x (unrolled Cholesky; M̂ SPD). The matrix is broadcast to x's batch."""
    M = nominal.M_hat * jnp.ones_like(x[0])
    return sp.solve_spd(M, x)


def sign(x, smooth: bool = False, width=0.01):
    """sign(x) exactly, or its smooth form tanh(x / width)."""
    return jnp.tanh(x / width) if smooth else jnp.sign(x)


def integrate(acc, e, dt, reading: str):
    """One step of the running integral I of e for the three readings of a PID's
    K_2 ∫e dt (paper-method §7); the controller applies K_2 I.

    'dt'   I += e dt      the continuous-time ∫e dt (K_2 as printed);
    'sum'  I += e         the running sum Σe without dt: K_2 Σe = (K_2 / dt) ∫e dt,
                          i.e. an effective integral gain K_2 / dt (100 K_2 at dt = 0.01);
    'k2dt' I += e dt²     an effective integral gain K_2 dt: K_2 I = (K_2 dt) ∫e dt.
    """
    if reading == "dt":
        return acc + e * dt
    if reading == "sum":
        return acc + e
    return acc + e * (dt * dt)


# --- vehicle + joints -------------------------------------------------------------

@_pytree
class Combined:
    """Gains or controller state of a vehicle controller and a joint controller."""
    vehicle: object
    joints: object


def combine(vehicle: Controller, joints: Controller) -> Controller:
    """Run a vehicle controller (kind "vehicle", τ_v (6,)) and a joint controller (τ_q (n,))
    side by side: gains and state are `Combined(vehicle=..., joints=...)`, τ = [τ_v; τ_q]
    (6 + n,). A vehicle controller of kind "whole" returns all of τ itself: the joint
    controller is not run (its gains are carried, unused; its state is its initial one)."""
    whole = vehicle.kind == "whole"

    def init(gains, nominal, meas, ref):
        return Combined(vehicle=vehicle.init(gains.vehicle, nominal, meas, ref),
                        joints=joints.init(gains.joints, nominal, meas, ref))

    def step(gains, cs, nominal, meas, ref, dt):
        tau_v, sv = vehicle.step(gains.vehicle, cs.vehicle, nominal, meas, ref, dt)
        if whole:
            return tau_v, Combined(vehicle=sv, joints=cs.joints)
        tau_q, sq = joints.step(gains.joints, cs.joints, nominal, meas, ref, dt)
        return jnp.concatenate([tau_v, tau_q]), Combined(vehicle=sv, joints=sq)

    return Controller(init, step, kind="whole", name=f"{vehicle.name}+{joints.name}")
