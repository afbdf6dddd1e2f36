"""Output-error multiple shooting: residuals and their Jacobian for Levenberg–Marquardt.

Every experiment is cut into segments of L grid steps (a few seconds). Segment s starts from

    x0_s = x̄_s ⊕ δ_s:   p = p̄ + δ_p,  quat = q̄ ⊗ exp(δ_φ),  ν = ν̄ + δ_ν  (+ q, q̇ with arm "torques")

where x̄_s is the measured (smoothed) state at its start and δ_s (d,) are free nuisance
parameters: with continuity residuals the starts must be free (a fixed noisy start could
never join its predecessor's end), and fitting them lets the segment absorb the noise of
the measured start instead of biasing θ. Unknown ν (no DVL) is then estimated as well.

Residuals (all divided by their standard deviation):

    measurement   r = (ŷ(t_j) − y_j) / σ     at every sensor's own sample times t_j, the
                  simulated state linearly interpolated between grid points; attitude as
                  2 vec(y_j* ⊗ q̂(t_j)) [rad]
    continuity    c_s = (x_end,s ⊖ x0_{s+1}) / σ_c   between consecutive segments

Segments are simulated independently (vmapped), so long, chaotic horizons never enter the
gradient. The Jacobian is block sparse: a segment's rows depend on θ (P) and on its own δ_s
(continuity also on δ_{s+1}); `normal_equations` builds N = JᵀWJ and g = JᵀWr of the whole
z = [u_θ; δ_1; ...; δ_S] from per-segment forward-mode Jacobians (P + d − 3 tangents through
the simulation, the δ_p columns in closed form: `_segment_jacobian`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .. import spatial as sp
from ..types import Current, Model, State, _pytree, static
from . import params, replay

LOSSES = ("l2", "huber", "cauchy")


@_pytree
class Obs:
    """One channel's samples, per segment, padded to M: the sample lies in grid step
    `step` (S, M) at fraction `frac` (S, M) of it; y (S, M, k) measured; weight (S, M, kr) = 1/σ
    per residual component (0 marks padding; kr = 3 for quat)."""
    step: jax.Array
    frac: jax.Array
    y: jax.Array
    weight: jax.Array


@_pytree
class Problem:
    """Everything a fit needs, as arrays (built by `identify.problem.build`).

    model            the prior model (θ is applied on top of it)
    u_exp (E, K, k)  every experiment's held actuator input on the grid (padded)
    seg_exp (S,), seg_k0 (S,)  experiment and first grid step of each segment
    drive            a `replay.Drive` with a leading segment axis (L steps each)
    x0               the measured start states, a `State` with a leading segment axis
    next_ok (S,)     1 where segment s + 1 continues segment s, else 0
    obs              channel -> Obs
    cont_weight (dc,)   1/σ_c of the continuity residual components
    prior, log, offset, lower, upper (P,)   the priors, transform and bounds of θ (`params.Spec`)
    free (P,)        1 for the parameters that move, 0 for those held (a held-out fit)
    h ()             grid step [s]
    """
    model: Model
    u_exp: jax.Array
    seg_exp: jax.Array
    seg_k0: jax.Array
    drive: replay.Drive
    x0: State
    next_ok: jax.Array
    obs: dict
    cont_weight: jax.Array
    prior: jax.Array
    log: jax.Array
    offset: jax.Array
    lower: jax.Array
    upper: jax.Array
    free: jax.Array
    h: jax.Array
    names: tuple = static(())
    experiments: tuple = static(())
    arm: str = static("angles")
    log_scale: bool = static(False)

    @property
    def n_params(self) -> int:
        return len(self.names)

    @property
    def n_segments(self) -> int:
        return int(self.seg_exp.shape[0])

    @property
    def n_local(self) -> int:
        """d: nuisance parameters per segment (12, + 2n with arm "torques")."""
        return 12 + (2 * self.model.n_joints if self.arm == "torques" else 0)

    def spec(self) -> params.Spec:
        return params.Spec(self.names, self.prior, self.lower, self.upper, self.log, self.offset)


def perturb(x: State, delta, arm: str) -> State:
    """x ⊕ δ (module notes)."""
    quat = sp.quat_multiply(x.quat, sp.quat_exp(delta[3:6]))
    out = State(p=x.p + delta[:3], quat=quat, nu=x.nu + delta[6:12], q=x.q, qd=x.qd)
    if arm == "torques":
        n = x.q.shape[0]
        out = State(p=out.p, quat=out.quat, nu=out.nu, q=x.q + delta[12:12 + n], qd=x.qd + delta[12 + n:])
    return out


def attitude_error(q_ref, q):
    """2 vec(q_ref* ⊗ q) (3,) with the sign of the scalar part taken positive [rad]."""
    conj = jnp.concatenate([q_ref[:1], -q_ref[1:]])
    e = sp.quat_multiply(conj, q)
    return 2.0 * jnp.where(e[0] < 0, -1.0, 1.0) * e[1:]


def difference(x: State, y: State, arm: str):
    """x ⊖ y (dc,): [p; attitude; ν] (+ [q; q̇] with arm "torques")."""
    parts = [x.p - y.p, attitude_error(y.quat, x.quat), x.nu - y.nu]
    if arm == "torques":
        parts += [x.q - y.q, x.qd - y.qd]
    return jnp.concatenate(parts)


def _interp(traj, step, frac):
    """The trajectory (leading axis L + 1) at samples (M,): (1 − w) x_i + w x_{i+1}."""
    def f(a):
        w = frac.reshape(frac.shape + (1,) * (a.ndim - 1))
        return (1 - w) * a[step] + w * a[step + 1]
    return jax.tree_util.tree_map(f, traj)


def predicted(channel: str, x: State):
    """The channel's value (M, k) of interpolated states x (leading axis M); a labelled key
    ("quat.imu") is its channel."""
    channel = channel.split(".")[0]
    if channel == "position":
        return x.p
    if channel == "quat":
        return x.quat / jnp.linalg.norm(x.quat, axis=-1, keepdims=True)
    if channel == "nu":
        return x.nu
    if channel == "omega":
        return x.nu[:, 3:]
    if channel == "depth":
        return x.p[:, 2:]
    if channel == "q":
        return x.q
    if channel == "qd":
        return x.qd
    raise ValueError(f"channel {channel!r} cannot be compared with the simulation")


def _residual(channel, yhat, obs_y, weight):
    if channel.split(".")[0] == "quat":
        return jax.vmap(attitude_error)(obs_y, yhat) * weight
    return (yhat - obs_y) * weight


def model_of(pb: Problem, u):
    """(model, gains (k,), currents (E, 3)) at the unconstrained θ u (P,)."""
    x = pb.spec().to_x(u)
    return (params.apply(pb.model, pb.names, x), params.gains(pb.model, pb.names, x),
            params.currents(pb.names, x, pb.experiments))


def simulate_segment(pb: Problem, u, delta, seg):
    """States (L + 1 grid points) of one segment; seg = (exp, k0, drive, x0) of that segment."""
    e, k0, drive, x0 = seg
    model, gain, cur = model_of(pb, u)
    L = drive.u.shape[0]
    u_e = pb.u_exp[e]
    a0 = replay.lag_start(model, u_e, gain, pb.h, k0)              # the lag's exact state at k0
    tau_v = replay.applied_force(model, jax.lax.dynamic_slice_in_dim(u_e, k0, L), gain, pb.h, a0)
    current = None                               # still water unless a current is fitted
    if any(n.startswith("current") for n in pb.names):
        current = Current(velocity=cur[e], acceleration=jnp.zeros(3, u.dtype), flow_forces=jnp.ones((), u.dtype))
    return replay.simulate(model, perturb(x0, delta, pb.arm), tau_v, drive, pb.h, current, pb.arm)


def _flat_state(x: State):
    return jnp.concatenate([x.p, x.quat, x.nu, x.q, x.qd])


def _unflat_state(v, n):
    return State(p=v[:3], quat=v[3:7], nu=v[7:13], q=v[13:13 + n], qd=v[13 + n:])


def _segment_outputs(pb: Problem, u, delta, seg, obs):
    """(measurement residuals (R,), end state flattened) of one segment."""
    return _outputs(simulate_segment(pb, u, delta, seg), obs)


def _outputs(traj, obs):
    """(measurement residuals (R,), end state flattened) of one segment's trajectory."""
    r = []
    for ch in sorted(obs):
        o = obs[ch]
        r.append(_residual(ch, predicted(ch, _interp(traj, o.step, o.frac)), o.y, o.weight).reshape(-1))
    end = jax.tree_util.tree_map(lambda a: a[-1], traj)
    return jnp.concatenate(r), _flat_state(end)


def _value_and_jacfwd(f, x):
    """(f(x), ∂f/∂x) by forward mode, the primal computed once; f returns a tuple of arrays."""
    basis = jnp.eye(x.shape[0], dtype=x.dtype)
    pushfwd = lambda t: jax.jvp(f, (x,), (t,))
    y, J = jax.vmap(pushfwd, out_axes=(None, -1))(basis)
    return y, J


def _segment_jacobian(pb: Problem, u, dl, seg, obs):
    """((r (R,), end (ns,)), (∂r/∂w (R, P + d), ∂end/∂w (ns, P + d))) of one segment, w = [u; δ].

    Forward mode, the primal once. The dynamics do not depend on the position p, so a start
    moved by δ_p gives the same trajectory moved by δ_p: x(t; δ_p) = x(t; 0) + [δ_p; 0].
    Only the P + d − 3 other directions go through the simulation; the three δ_p columns are
    the output map's derivative along a constant shift of p (exact, not an approximation)."""
    P = u.shape[0]
    sim = lambda w: simulate_segment(pb, w[:P], jnp.concatenate([dl[:3], w[P:]]), seg)
    w0 = jnp.concatenate([u, dl[3:]])
    basis = jnp.eye(w0.shape[0], dtype=w0.dtype)
    traj, dtraj = jax.vmap(lambda t: jax.jvp(sim, (w0,), (t,)), out_axes=(None, 0))(basis)
    eye3 = jnp.eye(3, dtype=w0.dtype)
    shift = jax.tree_util.tree_map(lambda a: jnp.zeros((3,) + a.shape, a.dtype), traj)
    shift = dataclasses.replace(shift, p=jnp.broadcast_to(eye3[:, None, :], shift.p.shape))
    lanes = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[:P], b, a[P:]]), dtraj, shift)
    return jax.vmap(lambda t: jax.jvp(lambda tr: _outputs(tr, obs), (traj,), (t,)), out_axes=(None, -1))(lanes)


def _seg_data(pb: Problem):
    return (pb.seg_exp, pb.seg_k0, pb.drive, pb.x0), pb.obs


def residuals(pb: Problem, z):
    """(measurement residuals (S, R), continuity residuals (S, dc)) at z = [u_θ; δ] (P + S d,)."""
    P, d, S = pb.n_params, pb.n_local, pb.n_segments
    u, delta = z[:P], z[P:].reshape(S, d)
    seg, obs = _seg_data(pb)
    r, xe = jax.vmap(lambda dl, sg, ob: _segment_outputs(pb, u, dl, sg, ob))(delta, seg, obs)
    return r, _continuity(pb, xe, delta)


def _continuity(pb: Problem, xe, delta):
    n = pb.model.n_joints
    nxt = jnp.minimum(jnp.arange(pb.n_segments) + 1, pb.n_segments - 1)
    x0n = jax.tree_util.tree_map(lambda a: a[nxt], pb.x0)

    def one(xe_s, x0_next, d_next):
        return difference(_unflat_state(xe_s, n), perturb(x0_next, d_next, pb.arm), pb.arm) * pb.cont_weight
    return jax.vmap(one)(xe, x0n, delta[nxt]) * pb.next_ok[:, None]


def robust_weights(r, loss: str, k):
    """IRLS weights w(r) = ψ(r)/r: Huber min(1, k/|r|), Cauchy 1/(1 + (r/k)²); l2: ones."""
    if loss == "l2":
        return jnp.ones_like(r)
    a = jnp.abs(r)
    if loss == "huber":
        return jnp.where(a <= k, 1.0, k / jnp.where(a <= k, 1.0, a))
    if loss == "cauchy":
        return 1.0 / (1.0 + (r / k) ** 2)
    raise ValueError(f"unknown loss {loss!r} (choose from {', '.join(LOSSES)})")


def rho(r, loss: str, k):
    """Robust cost ρ(r) of standardised residuals: ½r² (l2); Huber ½r² | k|r| − ½k²;
    Cauchy ½k² log(1 + (r/k)²)."""
    if loss == "l2":
        return 0.5 * r * r
    if loss == "huber":
        a = jnp.abs(r)
        return jnp.where(a <= k, 0.5 * r * r, k * a - 0.5 * k * k)
    return 0.5 * k * k * jnp.log1p((r / k) ** 2)


def cost(pb: Problem, z, loss="l2", k=1.345):
    """Σ ρ(r_meas) + ½ Σ c² at z."""
    r, c = residuals(pb, z)
    return jnp.sum(rho(r, loss, k)) + 0.5 * jnp.sum(c * c)


def normal_equations(pb: Problem, z, loss="l2", k=1.345):
    """(N, g, cost, r, c) at z: N = JᵀWJ (D, D), g = JᵀWr (D,), D = P + S d, W the IRLS weights
    of the measurement residuals (identity for the continuity rows); r (S, R) and c (S, dc) the
    measurement and continuity residuals."""
    P, d, S = pb.n_params, pb.n_local, pb.n_segments
    n = pb.model.n_joints
    u, delta = z[:P], z[P:].reshape(S, d)
    seg, obs = _seg_data(pb)

    (r, xe), (Jr, Jx) = jax.vmap(lambda dl, sg, ob: _segment_jacobian(pb, u, dl, sg, ob))(delta, seg, obs)
    nxt = jnp.minimum(jnp.arange(S) + 1, S - 1)
    x0n = jax.tree_util.tree_map(lambda a: a[nxt], pb.x0)

    def cont(xe_s, x0_next, d_next):
        return difference(_unflat_state(xe_s, n), perturb(x0_next, d_next, pb.arm), pb.arm) * pb.cont_weight
    c = jax.vmap(cont)(xe, x0n, delta[nxt]) * pb.next_ok[:, None]
    Jc_x, Jc_n = jax.vmap(jax.jacfwd(cont, argnums=(0, 2)))(xe, x0n, delta[nxt])
    Jc_own = jnp.einsum("sij,sjk->sik", Jc_x, Jx) * pb.next_ok[:, None, None]   # (S, dc, P + d)
    Jc_n = Jc_n * pb.next_ok[:, None, None]                                     # (S, dc, d)

    w = jax.lax.stop_gradient(robust_weights(r, loss, k))
    idx_own = jnp.concatenate([jnp.broadcast_to(jnp.arange(P), (S, P)),
                               P + d * jnp.arange(S)[:, None] + jnp.arange(d)[None]], axis=1)
    idx_c = jnp.concatenate([idx_own, P + d * nxt[:, None] + jnp.arange(d)[None]], axis=1)
    Jc = jnp.concatenate([Jc_own, Jc_n], axis=2)                                # (S, dc, P + 2d)
    D = P + S * d
    N = jnp.zeros((D, D), z.dtype)
    N = N.at[idx_own[:, :, None], idx_own[:, None, :]].add(jnp.einsum("sri,sr,srj->sij", Jr, w, Jr))
    N = N.at[idx_c[:, :, None], idx_c[:, None, :]].add(jnp.einsum("sri,srj->sij", Jc, Jc))
    g = jnp.zeros(D, z.dtype)
    g = g.at[idx_own].add(jnp.einsum("sri,sr->si", Jr, w * r))
    g = g.at[idx_c].add(jnp.einsum("sri,sr->si", Jc, c))
    return N, g, jnp.sum(rho(r, loss, k)) + 0.5 * jnp.sum(c * c), r, c


def split_residuals(pb: Problem, r):
    """channel -> residuals (S, M, kr) of the flat per-segment residuals r (S, R) (the order of
    `_segment_outputs`: channels sorted by name)."""
    out, i = {}, 0
    for ch in sorted(pb.obs):
        w = pb.obs[ch].weight
        n = w.shape[1] * w.shape[2]
        out[ch] = r[:, i:i + n].reshape(w.shape)
        i += n
    return out


def predictions(pb: Problem, z):
    """channel -> simulated values (S, M, k) at the samples' times, at z."""
    P, d, S = pb.n_params, pb.n_local, pb.n_segments
    u, delta = z[:P], z[P:].reshape(S, d)
    seg, obs = _seg_data(pb)

    def one(dl, sg, ob):
        traj = simulate_segment(pb, u, dl, sg)
        return {ch: predicted(ch, _interp(traj, o.step, o.frac)) for ch, o in ob.items()}
    return jax.vmap(one)(delta, seg, obs)
