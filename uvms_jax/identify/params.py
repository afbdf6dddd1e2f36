"""The identifiable parameters: a flat vector θ (P,) of named physical numbers mapped onto a
`Model`, with priors (the model's own values), bounds and the transform the fit works in.

    spec  = params.spec(model, names, experiments=("pool-1", "pool-2"))
    model = params.apply(model, names, theta)        # pure: θ (P,) -> Model
    v_c   = params.currents(names, theta, ("pool-1", "pool-2"))    # (E, 3) NED [m/s]

Names (axes u v w p q r = body X Y Z K M N, FRD; joints and thrusters 1-based):

    added_mass.u ... .r        M_A[i, i] [kg | kg m^2]; fitted as the lumped inertia
                               M_RB[i, i] + M_A[i, i] on a log scale (mass stays the model's)
    damping_linear.u ... .r    D_L[i, i]      (tau_d = -D_L nu_r)
    damping_quadratic.u ... .r D_Q[i, i]      (tau_d = -D_Q |nu_r| o nu_r)
        (each the diagonal entry about the origin of B. Hydrodynamics given at a point r
        (added_mass_point, damping_point: M = Xᵀ diag(d) X, X = [[1, −S(r)], [0, 1]]) have
        couplings that follow the translational entries: a translational parameter moves the
        matrix along h hᵀ, h = M_prior[t, :] / M_prior[t, t] (= row t of X), so that
        Xᵀ diag(d') X is reached exactly; a rotational one, or any entry of a matrix not of
        that form, sets its diagonal entry alone)
    buoyancy                   W - B [N], the net weight (> 0 sinks); set through the volume
    cob.x | cob.y | cob.z      r_b [m] (with r_g fixed: the restoring moment arms r_g - r_b)
    thrust_gain | thrust_gain.j   scale of all / one thruster's force (or of the logged wrench
                               without thrusters) [-]
    thrust_asymmetry[.j]       reverse / forward gain of all / one thruster: a negative command
                               gives g r u, a positive one g u [-] (1 symmetric; a T200 at 16 V
                               gives ~0.8 in reverse)
    time_constant | time_constant.j   first-order lag of all / one vehicle actuator [s]
    friction.j | friction_coulomb.j   viscous [N m s] / Coulomb [N m] friction of joint j
    payload                    a point mass at the tool frame [kg]
    current.x@EXP (.y, .z)     constant water current of experiment EXP, NED [m/s]

Transform: by default x = u (linear) with box bounds that the solver projects on (damping,
gains, time constants, friction, payload >= 0; the lumped inertia M_RB + M_A > 0; W − B <= W).
With log_scale=True a positive quantity whose prior is > 0 is fitted on a log scale,
x = offset + exp(u) (the lumped inertia: offset = −M_RB[i, i]). Linear is the default because
it converged better: on the 2-link test model (8 parameters, noise-free, 10 s) Levenberg–
Marquardt reached the truth to 1e-13 in 13 iterations in x, and stalled in u = log x, where a
damping coefficient that an early step pushes towards 0 loses its gradient (dx/du = x).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .. import spatial
from ..types import Model

AXES = "uvwpqr"
XYZ = "xyz"
_LOG_IF_POSITIVE = ("damping_linear", "damping_quadratic", "thrust_gain", "thrust_asymmetry", "time_constant",
                    "friction", "friction_coulomb")


@dataclasses.dataclass(frozen=True)
class Spec:
    """Per parameter (P,): prior (the model's value), lower/upper bounds, the log flag and
    offset of the transform x = offset + exp(u); `names` the parameter names (tuple)."""
    names: tuple
    prior: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    log: np.ndarray
    offset: np.ndarray

    def to_u(self, x):
        """Physical x (P,) -> unconstrained u (P,)."""
        x = jnp.asarray(x)
        return jnp.where(self.log, jnp.log(jnp.where(self.log, x - self.offset, 1.0)), x)

    def to_x(self, u):
        """Unconstrained u (P,) -> physical x (P,); dx/du = x - offset on the log scale."""
        return jnp.where(self.log, self.offset + jnp.exp(jnp.where(self.log, u, 0.0)), u)

    def u_bounds(self):
        """Bounds (P,), (P,) on u (the log ones unbounded)."""
        return (jnp.where(self.log, -jnp.inf, self.lower), jnp.where(self.log, jnp.inf, self.upper))


def _split(name: str):
    """'damping_linear.w' -> ('damping_linear', 'w', None); 'current.x@pool-1' -> ('current', 'x', 'pool-1')."""
    base, _, exp = name.partition("@")
    kind, _, sub = base.partition(".")
    return kind, (sub or None), (exp or None)


def _index(name, sub, letters=None, n=None):
    """Axis letter -> index, or 1-based number -> 0-based index (ValueError naming `name`)."""
    if letters is not None:
        if sub is None or len(sub) != 1 or sub not in letters:
            raise ValueError(f"parameter {name!r}: expected one of {', '.join(k for k in letters)} after the dot")
        return letters.index(sub)
    if sub is None:
        return None
    if not sub.isdigit() or not 1 <= int(sub) <= n:
        raise ValueError(f"parameter {name!r}: expected a number 1..{n} after the dot")
    return int(sub) - 1


def _n_vehicle_actuators(model: Model) -> int:
    m = model.actuators.allocation.shape[-1]
    return m if m > 0 else 6


def rigid_diagonal(model: Model):
    """diag(M_RB) of the vehicle about the origin of B (6,)."""
    v = model.vehicle
    return jnp.diagonal(spatial.rigid_inertia(v.mass, v.com, v.inertia))


def prior_value(model: Model, name: str) -> float:
    """The model's value of one parameter (the prior); ValueError for an unknown name."""
    kind, sub, exp = _split(name)
    v, arm, act = model.vehicle, model.arm, model.actuators
    if (exp is not None) != (kind == "current"):
        raise ValueError(f"parameter {name!r}: only current.x|y|z takes @EXPERIMENT (e.g. current.x@pool-1)")
    if kind in ("added_mass", "damping_linear", "damping_quadratic"):
        i = _index(name, sub, AXES)
        return float(getattr(v, kind)[i, i])
    if kind == "buoyancy" and sub is None:
        return float(v.weight - model.rho * model.gravity * v.volume)
    if kind == "cob":
        return float(v.cob[_index(name, sub, XYZ)])
    if kind == "current":
        _index(name, sub, XYZ)
        return 0.0
    if kind in ("thrust_gain", "thrust_asymmetry"):
        _index(name, sub, n=_n_vehicle_actuators(model))
        return 1.0
    if kind == "time_constant":
        j = _index(name, sub, n=_n_vehicle_actuators(model))
        tc = np.asarray(act.time_constant)
        return float(tc.mean() if j is None else tc[j])
    if kind in ("friction", "friction_coulomb"):
        if model.n_joints == 0:
            raise ValueError(f"parameter {name!r}: this model has no arm")
        j = _index(name, sub, n=model.n_joints)
        if j is None:
            raise ValueError(f"parameter {name!r}: name the joint, e.g. {kind}.1")
        f = arm.friction_viscous if kind == "friction" else arm.friction_coulomb
        return float(f[j])
    if kind == "payload" and sub is None:
        if model.n_joints == 0:
            raise ValueError(f"parameter {name!r}: this model has no arm")
        return 0.0
    raise ValueError(f"unknown parameter {name!r} (added_mass.u, damping_linear.w, damping_quadratic.p, buoyancy, "
                     f"cob.z, thrust_gain, thrust_asymmetry, time_constant, friction.1, friction_coulomb.1, payload, current.x@EXP)")


def spec(model: Model, names, experiments=(), log_scale=False) -> Spec:
    """The Spec of `names` on `model`; a current name must name one of `experiments`;
    log_scale: fit the positive parameters on a log scale (module notes)."""
    names = tuple(names)
    if len(set(names)) != len(names):
        raise ValueError(f"parameters named twice: {sorted({n for n in names if names.count(n) > 1})}")
    P = len(names)
    prior, lo, hi = np.zeros(P), np.full(P, -np.inf), np.full(P, np.inf)
    log, off = np.zeros(P, bool), np.zeros(P)
    diag_rb = np.asarray(rigid_diagonal(model))
    weight = float(model.vehicle.weight)
    for k, name in enumerate(names):
        prior[k] = prior_value(model, name)
        kind, sub, exp = _split(name)
        if exp is not None and exp not in experiments:
            raise ValueError(f"parameter {name!r}: no experiment named {exp!r} (experiments: {', '.join(experiments)})")
        if kind == "added_mass":                       # the lumped inertia M_RB + M_A > 0
            i = AXES.index(sub)
            log[k], off[k], lo[k] = log_scale, -diag_rb[i], -diag_rb[i]
        elif kind in _LOG_IF_POSITIVE or kind == "payload":
            lo[k] = 0.0
            log[k] = log_scale and prior[k] > 0 and kind != "payload"
        elif kind == "buoyancy":                       # volume >= 0:  W - B <= W
            hi[k] = weight
    return Spec(names, prior, lo, hi, log, off)


def typical(model: Model, names) -> np.ndarray:
    """A scale (P,) of each parameter, for multi-start perturbations: |prior| where it is not 0,
    else by kind: damping 0.1 M_ii, W − B 1 % of W, r_b 1 cm, current 0.1 m/s, payload 1 % of
    the vehicle mass, time constant 0.1 s, friction 1, gain 1."""
    diag = np.asarray(rigid_diagonal(model)) + np.diag(np.asarray(model.vehicle.added_mass))
    out = []
    for name in names:
        kind, sub, _ = _split(name)
        x = abs(prior_value(model, name))
        if x > 0:
            out.append(x)
        elif kind in ("damping_linear", "damping_quadratic", "added_mass"):
            out.append(0.1 * diag[AXES.index(sub)])
        else:
            out.append({"buoyancy": 0.01 * float(model.vehicle.weight), "cob": 0.01, "current": 0.1,
                        "payload": 0.01 * float(model.vehicle.mass), "time_constant": 0.1}.get(kind, 1.0))
    return np.asarray(out, float)


def _set(a, idx, value):
    return a.at[idx].set(jnp.asarray(value, a.dtype))


HYDRO = ("added_mass", "damping_linear", "damping_quadratic")


def _coupled_step(M, t, x, tol=1e-6):
    """ΔM (6, 6) that moves the translational diagonal entry M[t, t] to x: (x − M[t, t]) h hᵀ
    with h = e_t + A[t] in the rotational slots, A[t] = M[t, 3:] / M[t, t], where M has the
    form Xᵀ D X of hydrodynamics given at a point (symmetric, and A = −S(r) skew on the
    translational rows with M[t, t] ≠ 0); h = e_t otherwise (a full matrix: the entry alone).
    Works on traced M (the choice is a `jnp.where`)."""
    d3 = jnp.diagonal(M)[:3]
    known = d3 != 0
    A = jnp.where(known[:, None], M[:3, 3:] / jnp.where(known, d3, 1.0)[:, None], 0.0)
    scale = jnp.max(jnp.abs(M)) + 1e-300
    pair = known[:, None] & known[None, :]
    shift_form = (jnp.all(jnp.abs(M - M.T) <= tol * scale)
                  & jnp.all(jnp.where(pair, jnp.abs(A + A.T) <= tol * (1.0 + jnp.abs(A)), True)))
    h = jnp.zeros(6, M.dtype).at[t].set(1.0).at[3:].set(jnp.where(shift_form, A[t], 0.0))
    return (x - M[t, t]) * jnp.outer(h, h)


def apply(model: Model, names, theta) -> Model:
    """The model with the named parameters set to θ (P,) (physical values; the currents and
    the thrust gains are inputs of the replay, left to `currents` and `gains`). Pure and
    differentiable in θ."""
    v, arm, act = model.vehicle, model.arm, model.actuators
    V, A, C = {}, {}, {}
    get = lambda d, src, f: d.get(f, getattr(src, f))
    hydro = [(k, name) for k, name in enumerate(names) if _split(name)[0] in HYDRO]
    for k, name in sorted(hydro, key=lambda kn: AXES.index(_split(kn[1])[1]) >= 3):   # translations first
        kind, sub, _ = _split(name)
        i = AXES.index(sub)
        if i < 3:
            V[kind] = get(V, v, kind) + _coupled_step(getattr(v, kind), i, theta[k])
        else:
            V[kind] = _set(get(V, v, kind), (i, i), theta[k])
    for k, name in enumerate(names):
        kind, sub, exp = _split(name)
        x = theta[k]
        if kind in HYDRO:
            continue
        elif kind == "buoyancy":
            # B = rho g V = W - (W - B)
            V["volume"] = (v.weight - x) / (model.rho * model.gravity)
        elif kind == "cob":
            V["cob"] = _set(get(V, v, "cob"), XYZ.index(sub), x)
        elif kind == "time_constant":
            j = _index(name, sub, n=_n_vehicle_actuators(model))
            tc = get(C, act, "time_constant")
            C["time_constant"] = jnp.full_like(tc, 1.0) * x if j is None else _set(tc, j, x)
        elif kind in ("friction", "friction_coulomb"):
            f = "friction_viscous" if kind == "friction" else "friction_coulomb"
            A[f] = _set(get(A, arm, f), int(sub) - 1, x)
        elif kind == "payload":
            A.update(_with_payload(arm, x))
    return dataclasses.replace(model, vehicle=dataclasses.replace(v, **V), arm=dataclasses.replace(arm, **A),
                               actuators=dataclasses.replace(act, **C))


def gains(model: Model, names, theta):
    """Input gains (2, k) of the vehicle actuators: row 0 the gains g from the thrust_gain
    entries of θ, row 1 the reverse ratios r from the thrust_asymmetry entries (ones where not
    named); the replay applies g u (u ≥ 0) or g r u (u < 0) to the logged thrusts (m,) or
    wrench (6,) (`replay.scaled`)."""
    k = _n_vehicle_actuators(model)
    g = jnp.ones((2, k), theta.dtype)
    for i, name in enumerate(names):
        kind, sub, _ = _split(name)
        if kind in ("thrust_gain", "thrust_asymmetry"):
            row = 0 if kind == "thrust_gain" else 1
            j = _index(name, sub, n=k)
            g = g.at[row].multiply(theta[i]) if j is None else g.at[row, j].multiply(theta[i])
    return g


def _with_payload(arm, m_p):
    """Link n with a point mass m_p at the tool point p_t (last link frame): mass m' = m + m_p,
    com c' = (m c + m_p p_t)/m', inertia about c' by parallel axes:
    I' = I + m (|d|^2 1 - d d^T) + m_p (|e|^2 1 - e e^T), d = c - c', e = p_t - c'."""
    m, c, I, pt = arm.mass[-1], arm.com[-1], arm.inertia[-1], arm.tool_p
    m2 = m + m_p
    c2 = (m * c + m_p * pt) / m2
    d, e = c - c2, pt - c2
    eye = jnp.eye(3, dtype=I.dtype)
    I2 = I + m * (jnp.dot(d, d) * eye - jnp.outer(d, d)) + m_p * (jnp.dot(e, e) * eye - jnp.outer(e, e))
    return {"mass": arm.mass.at[-1].set(m2), "com": arm.com.at[-1].set(c2), "inertia": arm.inertia.at[-1].set(I2)}


def currents(names, theta, experiments):
    """Constant currents (E, 3) in NED [m/s] of the experiments, from the current.*@EXP entries
    of θ (zero where not named)."""
    out = jnp.zeros((len(experiments), 3), theta.dtype)
    for k, name in enumerate(names):
        kind, sub, exp = _split(name)
        if kind == "current":
            out = out.at[list(experiments).index(exp), XYZ.index(sub)].set(theta[k])
    return out
