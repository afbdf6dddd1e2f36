"""Scenarios of the paper (§8) as data, and a seeded disturbance model.

    scn = scenarios.make("S2", hold_time=30.0)      # registry + overrides
    ref = scenarios.reference(scn, t, q0)           # controllers.base.Reference at t
    cur = scenarios.current(scn, t)                 # uvms_jax.Current at t
    x0  = scenarios.initial_state(scn, q0)
    dist = scenarios.draw(scn, key, DisturbanceSpec(noise_pos=0.01))

`Scenario` is a frozen pytree: every number is a traced leaf (so amplitudes, phases,
set-points... can be vmapped or differentiated without recompiling); only the name,
the kind ("vehicle" | "tip"), dt (the control period), the duration, `substeps` (plant
steps per control period) and `delay` (whole control periods between the measurement a
command is computed from and the period it acts in) are static.

References (inertial NED frame, zyx Euler angles Θ = [φ, θ, ψ], R = Rz(ψ) Ry(θ) Rx(φ)):

    p_d(t) = p_offset + p_amp ∘ sin(2π p_freq t_h + p_phase),   t_h = min(t, hold_time)
    Θ_d(t) = att_offset + att_amp ∘ sin(2π att_freq t_h + att_phase)

held after `hold_time` (rates zero from then on; inf = never held). The body-frame
velocity reference uses the rotation R_d of the DESIRED attitude:

    ν_d = [R_dᵀ ṗ_d ; E(Θ_d) Θ̇_d],   ν̇_d = [R_dᵀ p̈_d − ω_d × R_dᵀ ṗ_d ; Ė Θ̇_d + E Θ̈_d]

with E(Θ) the zyx Euler-rate-to-body-rate matrix (ν̇_d is the plain time derivative of
the body components, all analytic). Joints: q_d = q0 + q_amp ∘ sin(2π q_freq t_q + q_phase)
with t_q = min(t, q_hold): centred on q0 (the caller's nominal pose, so no step at
t = 0); pass q0 = 0 for the paper's absolute reading. Per-joint arrays hold 6 entries
and are cut or zero-padded to the arm's n joints.

S3 (kind "tip"): the tip reference is `tip_reference(scn, t, p_tip0)`; the vehicle
reference stays at its set-point (= the initial pose by default, attitude held) and the
joints at q0 until an inverse-kinematics layer replaces them.

Currents (inertial frame): v_c = s · cur_amp ∘ sin(2π cur_freq t + cur_phase + δφ) + cur_bias + x_gm,
with s, δφ from a `Disturbance` (1 and 0 by default) and x_gm a Gauss–Markov state. How
the current acts on the bodies is the scenario's current model (`make(current_model=...)`,
leaf flow_forces): "fossen" (default) or "relative".

A mission file's paths and bounded Gauss–Markov current (`route`, `gm`; None by default,
`uvms_jax.missions`) replace the sinusoids they cover; `draw` hands the process to the run.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from jax.ad_checkpoint import checkpoint_name

from . import missions
from . import spatial as sp
from .controllers.base import Reference
from .types import CURRENT_MODELS, Current, State, _pytree, flow_forces_of, static

NOISE = "noise"          # checkpoint name of the measurement-noise draws (see `measure`)

TWO_PI = 2.0 * math.pi
N_JOINT_PARAMS = 6     # per-joint scenario arrays hold this many entries


@_pytree
class Scenario:
    """A mission: references, arm motion, currents and initial state (see module doc)."""
    p_offset: jax.Array       # (3,) position set-point / sinusoid centre [m]
    p_amp: jax.Array          # (3,) [m]
    p_freq: jax.Array         # (3,) [Hz]
    p_phase: jax.Array        # (3,) [rad]
    att_offset: jax.Array     # (3,) attitude set-point [φ, θ, ψ] [rad]
    att_amp: jax.Array        # (3,)
    att_freq: jax.Array       # (3,)
    att_phase: jax.Array      # (3,)
    hold_time: jax.Array      # () vehicle references frozen for t > hold_time [s]
    q_amp: jax.Array          # (6,) joint motion amplitudes [rad]
    q_freq: jax.Array         # (6,)
    q_phase: jax.Array        # (6,)
    q_hold: jax.Array         # () joint references frozen for t > q_hold [s]
    tip_offset: jax.Array     # (3,) S3 tip reference centre [m]
    tip_amp: jax.Array        # (3,)
    tip_freq: jax.Array       # (3,)
    tip_phase: jax.Array      # (3,)
    tip_relative: jax.Array   # () 1: tip reference anchored at the initial tip; 0: absolute
    cur_amp: jax.Array        # (3,) current amplitudes [m/s], inertial frame
    cur_freq: jax.Array       # (3,)
    cur_phase: jax.Array      # (3,)
    cur_bias: jax.Array       # (3,) constant current [m/s]
    p0: jax.Array             # (3,) initial position [m]
    att0: jax.Array           # (3,) initial Euler angles [rad]
    nu0: jax.Array            # (6,) initial body velocity
    dq0: jax.Array            # (6,) initial joint offset from q0 [rad]
    qd0: jax.Array            # (6,) initial joint rates
    tip_task: jax.Array       # () 1 for kind "tip", 0 for "vehicle": what kind "mixed" reads
    flow_forces: jax.Array    # () 1: current model "fossen", 0: "relative" (`make`'s current_model)
    name: str = static("")
    kind: str = static("vehicle")     # "vehicle" (J_1..J_3 on the vehicle) | "tip" (on the tip)
                                      # | "mixed" (`stack`: each lane's tip_task decides)
    dt: float = static(0.01)          # control period [s]
    duration: float = static(50.0)    # horizon [s]
    substeps: int = static(1)         # plant steps per control period
    delay: int = static(0)            # control periods between a measurement and its command's action
    route: missions.Route | None = None      # a mission file's paths: replace the sinusoids they cover
    gm: missions.GaussMarkov | None = None   # a mission file's bounded Gauss–Markov current

    @property
    def steps(self) -> int:
        """Number of control periods in the horizon."""
        return int(round(self.duration / self.dt))


STATIC_FIELDS = ("name", "kind", "dt", "duration", "substeps", "delay")
DEFAULT_CURRENT_MODEL = "fossen"
KINDS = ("vehicle", "tip")
MIXED = "mixed"


def _defaults():
    z3, z6 = [0.0] * 3, [0.0] * 6
    return dict(p_offset=z3, p_amp=z3, p_freq=z3, p_phase=z3, att_offset=z3, att_amp=z3,
                att_freq=z3, att_phase=z3, hold_time=math.inf, q_amp=z6, q_freq=z6, q_phase=z6,
                q_hold=math.inf, tip_offset=z3, tip_amp=z3, tip_freq=z3, tip_phase=z3,
                tip_relative=1.0, cur_amp=z3, cur_freq=z3, cur_phase=z3, cur_bias=z3, p0=z3,
                att0=z3, nu0=z6, dq0=z6, qd0=z6)


# Paper §8. Arm motion (our reading of the garbled text): joints 2 and 3 reciprocate.
ARM_MOTION = dict(q_amp=[0.0, 2 * math.pi / 3, math.pi, 0.0, 0.0, 0.0],
                  q_freq=[0.0, 0.1, 0.2, 0.0, 0.0, 0.0])
PAPER_CURRENT = dict(cur_amp=[0.3, 0.1, 0.5], cur_freq=[0.1, 0.1, 0.1], cur_phase=[1.0, 3.0, 5.0])

REGISTRY = {
    # S1 dynamic positioning: set-point [1, 1, 1] m, level, from rest at the origin (our choice)
    "S1": dict(kind="vehicle", p_offset=[1.0, 1.0, 1.0], **ARM_MOTION),
    # S2 tracking for t <= 25 s, then held; psi_d = pi/9; currents
    "S2": dict(kind="vehicle", p_amp=[1.0, 1.5, 2.0], p_freq=[0.03, 0.02, 0.01], hold_time=25.0,
               att_offset=[0.0, 0.0, math.pi / 9], **ARM_MOTION, **PAPER_CURRENT),
    # S3 end-effector tracking, vehicle holds its (initial) pose; currents
    "S3": dict(kind="tip", tip_offset=[0.0, 0.0, 0.5], tip_amp=[1.0, 1.5, 0.5],
               tip_freq=[0.025, 0.02, 0.033], **PAPER_CURRENT),
}


def register(name: str, **defaults):
    """Add a scenario to the registry (fields as for `make`; unspecified ones default)."""
    _check_keys(name, defaults)
    REGISTRY[name] = dict(defaults)


def _check_keys(name, kw):
    fields = [f.name for f in dataclasses.fields(Scenario)]
    for k in kw:
        if k not in fields:
            raise ValueError(f"unknown override {k!r} for scenario {name} (fields: {', '.join(fields)})")


def make(name: str, dtype=None, current_model: str = DEFAULT_CURRENT_MODEL, **overrides) -> Scenario:
    """The registered scenario `name` ("S1" | "S2" | "S3") with field overrides.

    Overrides replace defaults (scalars broadcast to the field's shape); an unknown name
    or field, a bad kind or a wrong shape is a one-line ValueError. current_model: how the
    current acts (`types.Current`): "fossen" (relative velocity plus the added-mass and
    Froude–Krylov forces of the flow's acceleration) or "relative" (the paper's reading:
    through the relative velocity only).
    """
    key = name.upper() if isinstance(name, str) else name
    if key not in REGISTRY:
        raise ValueError(f"unknown scenario {name!r} (choose from {', '.join(REGISTRY)})")
    _check_keys(key, overrides)
    kw = {"name": key, "kind": "vehicle", "dt": 0.01, "duration": 50.0, "substeps": 1, "delay": 0,
          **_defaults(), **REGISTRY[key], **overrides}
    if kw["kind"] not in KINDS:
        raise ValueError(f"unknown scenario kind {kw['kind']!r} (choose from {', '.join(KINDS)})")
    if not (math.isfinite(float(kw["dt"])) and float(kw["dt"]) > 0 and float(kw["duration"]) > 0):
        raise ValueError(f"scenario {key}: dt and duration must be positive")
    for k, lo in (("substeps", 1), ("delay", 0)):
        v = kw[k]
        if isinstance(v, bool) or int(v) != v or int(v) < lo:
            raise ValueError(f"scenario {key}: {k} must be a whole number >= {lo}, got {v!r}")
        kw[k] = int(v)
    dtype = dtype or jnp.zeros(()).dtype
    if "tip_task" in overrides:
        raise ValueError(f"scenario {key}: tip_task follows the kind; set kind instead")
    if "flow_forces" in overrides:
        raise ValueError(f"scenario {key}: flow_forces follows current_model; set current_model instead")
    kw["tip_task"] = 1.0 if kw["kind"] == "tip" else 0.0
    kw["flow_forces"] = flow_forces_of(current_model)
    ref = {**_defaults(), "tip_task": 0.0, "flow_forces": 1.0}
    for k, v in ref.items():
        shape = jnp.shape(jnp.asarray(v))
        a = jnp.asarray(kw[k], dtype)
        if a.shape != shape:
            try:
                a = jnp.broadcast_to(a, shape)
            except ValueError:
                raise ValueError(f"scenario {key}: {k} must have shape {shape}, got {a.shape}") from None
        kw[k] = a
    kw["dt"], kw["duration"] = float(kw["dt"]), float(kw["duration"])
    return Scenario(**kw)


def current_model_of(scn: Scenario) -> str:
    """The current model name of an unbatched scenario ("fossen" | "relative")."""
    return CURRENT_MODELS[0] if float(scn.flow_forces) > 0.5 else CURRENT_MODELS[1]


def stack(scns) -> Scenario:
    """Scenarios of any kinds as one Scenario of kind "mixed" with a leading lane axis on
    every leaf (for vmap): one compiled program runs them all, each lane on the task its
    tip_task names. dt, duration, substeps and delay must agree (they
    shape the program)."""
    scns = list(scns)
    if not scns:
        raise ValueError("stack needs at least one scenario")
    dts = {(s.dt, s.duration, s.substeps, s.delay) for s in scns}
    if len(dts) > 1:
        raise ValueError(f"stacked scenarios need one dt, duration, substeps and delay, got {sorted(dts)}")
    leaves = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *[dataclasses.replace(s, name="", kind=MIXED)
                                                                  for s in scns])
    return dataclasses.replace(leaves, name="+".join(s.name for s in scns))


# --- references ----------------------------------------------------------------------

def _fit(a, n):
    """Per-joint array (6, *b) cut or zero-padded to n entries."""
    if n <= a.shape[0]:
        return a[:n]
    return jnp.concatenate([a, jnp.zeros((n - a.shape[0],) + a.shape[1:], a.dtype)])


def _held_sine(offset, amp, freq, phase, t, hold):
    """y = offset + amp sin(w t_h + phase) with t_h = min(t, hold), and ẏ, ÿ (zero once held)."""
    t = jnp.asarray(t, amp.dtype)
    th = jnp.minimum(t, hold)[None]
    live = (t <= hold)[None].astype(amp.dtype)
    w = TWO_PI * freq
    s, c = jnp.sin(w * th + phase), jnp.cos(w * th + phase)
    return offset + amp * s, live * amp * w * c, -live * amp * w * w * s


def euler_rate_matrix(att):
    """E(Θ) with ω = E(Θ) Θ̇ for zyx Euler angles (3, *b) -> (3, 3, *b):
    p = φ̇ − sθ ψ̇,  q = cφ θ̇ + sφ cθ ψ̇,  r = −sφ θ̇ + cφ cθ ψ̇."""
    sf, cf, st, ct = jnp.sin(att[0]), jnp.cos(att[0]), jnp.sin(att[1]), jnp.cos(att[1])
    o, z = jnp.ones_like(sf), jnp.zeros_like(sf)
    return jnp.stack([jnp.stack([o, z, -st]), jnp.stack([z, cf, sf * ct]), jnp.stack([z, -sf, cf * ct])])


def _euler_rate_matrix_dot(att, att_dot):
    """Ė(Θ, Θ̇), the time derivative of `euler_rate_matrix`."""
    sf, cf, st, ct = jnp.sin(att[0]), jnp.cos(att[0]), jnp.sin(att[1]), jnp.cos(att[1])
    fd, td = att_dot[0], att_dot[1]
    z = jnp.zeros_like(sf)
    return jnp.stack([jnp.stack([z, z, -ct * td]),
                      jnp.stack([z, -sf * fd, cf * ct * fd - sf * st * td]),
                      jnp.stack([z, -cf * fd, -sf * ct * fd - cf * st * td])])


def euler_reference(scn: Scenario, t):
    """Θ_d, Θ̇_d, Θ̈_d (3,) at t (a mission's pose path where it has one)."""
    sine = _held_sine(scn.att_offset, scn.att_amp, scn.att_freq, scn.att_phase, t, scn.hold_time)
    return missions.pose(scn.route, t, (None, sine))[1]


def reference(scn: Scenario, t, q0) -> Reference:
    """Vehicle and joint references at time t (see the module doc for frames); q0 (n,) is
    the centre of the joint motion."""
    p, p_dot, p_ddot = _held_sine(scn.p_offset, scn.p_amp, scn.p_freq, scn.p_phase, t, scn.hold_time)
    (p, p_dot, p_ddot), _ = missions.pose(scn.route, t, ((p, p_dot, p_ddot), None))
    att, att_dot, att_ddot = euler_reference(scn, t)
    quat = sp.euler_to_quat(att)
    R = sp.quat_to_rot(quat)
    E = euler_rate_matrix(att)
    v = sp.matTvec(R, p_dot)                                       # ν_d,1 = R_dᵀ ṗ_d
    w = sp.matvec(E, att_dot)                                      # ω_d = E Θ̇_d
    v_dot = sp.matTvec(R, p_ddot) - sp.cross(w, v)                 # d/dt(R_dᵀ ṗ_d), Ṙ_d = R_d S(ω_d)
    w_dot = sp.matvec(_euler_rate_matrix_dot(att, att_dot), att_dot) + sp.matvec(E, att_ddot)
    q0 = jnp.asarray(q0, p.dtype)
    n = q0.shape[0]
    q, qd, qdd = _held_sine(q0, _fit(scn.q_amp, n), _fit(scn.q_freq, n), _fit(scn.q_phase, n),
                            t, scn.q_hold)
    q, qd, qdd = missions.joints(scn.route, t, q0, (q, qd, qdd))
    return Reference(p=p, quat=quat, nu=jnp.concatenate([v, w]), nu_dot=jnp.concatenate([v_dot, w_dot]),
                     p_dot=p_dot, q=q, qd=qd, qdd=qdd)


@_pytree
class TipReference:
    """End-effector position reference in the inertial frame: p, p_dot, p_ddot (3,)."""
    p: jax.Array
    p_dot: jax.Array
    p_ddot: jax.Array


def tip_reference(scn: Scenario, t, p_tip0=None) -> TipReference:
    """S3 tip reference f(t) = tip_offset + tip_amp ∘ sin(2π tip_freq t + tip_phase), shifted by
    tip_relative · (p_tip0 − f(0)) when the initial tip position p_tip0 is given: by default
    (tip_relative = 1) the reference starts at the initial tip and moves as the paper's;
    tip_relative = 0 reads the paper's coordinates as absolute."""
    inf = jnp.asarray(jnp.inf, scn.tip_amp.dtype)
    p, v, a = _held_sine(scn.tip_offset, scn.tip_amp, scn.tip_freq, scn.tip_phase, t, inf)
    p0 = scn.tip_offset + scn.tip_amp * jnp.sin(scn.tip_phase)                  # f(0)
    p, v, a, p0 = missions.tip(scn.route, t, (p, v, a, p0))
    if p_tip0 is not None:
        p = p + scn.tip_relative * (p_tip0 - p0)
    return TipReference(p=p, p_dot=v, p_ddot=a)


def initial_state(scn: Scenario, q0, dist: "Disturbance | None" = None) -> State:
    """Plant state at t = 0: pose (p0, att0) (+ the disturbance's initial-pose perturbation),
    nu0, q = q0 + dq0, qd0."""
    p, att = scn.p0, scn.att0
    if dist is not None:
        p, att = p + dist.init_dp, att + dist.init_datt
    q0 = jnp.asarray(q0, p.dtype)
    n = q0.shape[0]
    return State(p=p, quat=sp.euler_to_quat(att), nu=scn.nu0, q=q0 + _fit(scn.dq0, n), qd=_fit(scn.qd0, n))


# --- currents and disturbances ---------------------------------------------------------

@_pytree
class DisturbanceSpec:
    """Spreads of a Monte Carlo draw (all zero: the paper's deterministic case).

    current_scale: σ of log(s) (s = exp(σ N(0,1)) multiplies the current amplitudes)
    current_phase: σ of the phase offsets δφ (3,) [rad]
    gm_sigma: stationary σ (3,) of a first-order Gauss–Markov current [m/s]; gm_tau its time
      constant [s] (inf: a random constant current)
    noise_pos, noise_att, noise_lin_vel, noise_ang_vel, noise_q, noise_qd: white sensor-noise σ
      (each sample per control period) on p [m], attitude [rad, body rotation vector],
      ν_1 [m/s], ν_2 [rad/s], q, q̇
    init_pos, init_att: σ of the initial-pose perturbation [m], [rad, Euler angles]
    current_yaw: σ of a rotation of the current (periodic part and bias) about the vertical [rad]
    """
    current_scale: jax.Array = 0.0
    current_phase: jax.Array = 0.0
    gm_sigma: jax.Array = 0.0
    gm_tau: jax.Array = 10.0
    noise_pos: jax.Array = 0.0
    noise_att: jax.Array = 0.0
    noise_lin_vel: jax.Array = 0.0
    noise_ang_vel: jax.Array = 0.0
    noise_q: jax.Array = 0.0
    noise_qd: jax.Array = 0.0
    init_pos: jax.Array = 0.0
    init_att: jax.Array = 0.0
    current_yaw: jax.Array = 0.0


@_pytree
class Disturbance:
    """One drawn realisation (see `DisturbanceSpec`): current_scale (), current_phase (3,),
    gm_tau (), gm_sigma (3,), gm_x0 (3,) initial Gauss–Markov current, sensor σ noise_p (3,),
    noise_att (3,), noise_nu (6,), noise_q (), noise_qd (), initial-pose offsets init_dp (3,),
    init_datt (3,), the PRNG key of the per-step noise, and current_yaw () the heading
    rotation of the current."""
    current_scale: jax.Array
    current_phase: jax.Array
    gm_tau: jax.Array
    gm_sigma: jax.Array
    gm_x0: jax.Array
    noise_p: jax.Array
    noise_att: jax.Array
    noise_nu: jax.Array
    noise_q: jax.Array
    noise_qd: jax.Array
    init_dp: jax.Array
    init_datt: jax.Array
    key: jax.Array
    current_yaw: jax.Array


def draw(scn: Scenario, key, spec: DisturbanceSpec | None = None) -> Disturbance:
    """A seeded realisation of the disturbances; the default spec gives the deterministic case
    exactly (scale 1, zero phases, zero Gauss–Markov current, noise and offsets)."""
    spec = DisturbanceSpec() if spec is None else spec
    dt = scn.p0.dtype
    c = lambda x, shape=(3,): jnp.broadcast_to(jnp.asarray(x, dt), shape)
    k = jax.random.split(key, 6)
    n3 = lambda kk: jax.random.normal(kk, (3,), dt)
    gm_sigma, gm_tau = c(spec.gm_sigma), c(spec.gm_tau, ())
    if scn.gm is not None:          # the mission's own process; a spec with gm_sigma > 0 replaces it
        own = jnp.any(gm_sigma > 0)
        gm_sigma, gm_tau = jnp.where(own, gm_sigma, scn.gm.sigma), jnp.where(own, gm_tau, scn.gm.tau)
    return Disturbance(
        current_scale=jnp.exp(c(spec.current_scale, ()) * jax.random.normal(k[0], (), dt)),
        current_phase=c(spec.current_phase) * n3(k[1]),
        gm_tau=gm_tau, gm_sigma=gm_sigma, gm_x0=missions.gm_clip(scn.gm, scn.cur_bias, gm_sigma * n3(k[2])),
        noise_p=c(spec.noise_pos), noise_att=c(spec.noise_att),
        noise_nu=jnp.concatenate([c(spec.noise_lin_vel), c(spec.noise_ang_vel)]),
        noise_q=c(spec.noise_q, ()), noise_qd=c(spec.noise_qd, ()),
        init_dp=c(spec.init_pos) * n3(k[3]), init_datt=c(spec.init_att) * n3(k[4]), key=k[5],
        # a separate stream (fold_in) so that adding this draw left the others unchanged
        current_yaw=c(spec.current_yaw, ()) * jax.random.normal(jax.random.fold_in(key, 7), (), dt))


def current(scn: Scenario, t, dist: Disturbance | None = None, gm=None) -> Current:
    """Water current at t (inertial frame) with its time derivative. `gm` (3,) is the
    Gauss–Markov state (from the rollout carry); its derivative is taken as the drift
    −x_gm / τ (the white-noise part has no derivative)."""
    amp, phase = scn.cur_amp, scn.cur_phase
    if dist is not None:
        amp, phase = dist.current_scale * amp, phase + dist.current_phase
    inf = jnp.asarray(jnp.inf, amp.dtype)
    v, a, _ = _held_sine(scn.cur_bias, amp, scn.cur_freq, phase, t, inf)
    if dist is not None:      # direction: rotate the current about the vertical by current_yaw
        R = sp.rot_z(dist.current_yaw)
        v, a = sp.matvec(R, v), sp.matvec(R, a)
    if gm is not None:
        v, a = v + gm, a - gm / dist.gm_tau
    return Current(velocity=v, acceleration=a, flow_forces=scn.flow_forces)


def gm_step(dist: Disturbance, x, key, dt, scn: Scenario | None = None):
    """Exact discretisation of dx = −x/τ dt + σ sqrt(2/τ) dW over dt:
    x⁺ = a x + σ sqrt(1 − a²) N(0, 1),  a = exp(−dt/τ)  (stationary std σ); with a
    scenario whose `gm` has bounds, x⁺ is clipped to lo ≤ cur_bias + x⁺ ≤ hi."""
    a = jnp.exp(-dt / dist.gm_tau)
    b = jnp.sqrt(-jnp.expm1(-2.0 * dt / dist.gm_tau))
    x = a * x + dist.gm_sigma * b * jax.random.normal(key, jnp.shape(x), x.dtype)
    return x if scn is None else missions.gm_clip(scn.gm, scn.cur_bias, x)     # a mission's bounds


def measure(state: State, dist: Disturbance, key) -> State:
    """The measured state: white Gaussian noise on p, ν, q, q̇ and a small body rotation
    exp(σ n) on the attitude (quat ⊗ exp(σ_att ∘ n)). Zero σ returns the state exactly.
    The draws n are named "noise" (`jax.ad_checkpoint.checkpoint_name`) so that a
    checkpoint policy can keep them rather than rerun the random generator."""
    k = jax.random.split(key, 5)
    nrm = lambda kk, x: checkpoint_name(jax.random.normal(kk, jnp.shape(x), x.dtype), NOISE)
    sh = lambda s, x: jnp.reshape(s, jnp.shape(s) + (1,) * (x.ndim - jnp.ndim(s)))
    quat = sp.quat_multiply(state.quat, sp.quat_exp(sh(dist.noise_att, state.p) * nrm(k[1], state.p)))
    return State(p=state.p + sh(dist.noise_p, state.p) * nrm(k[0], state.p), quat=quat,
                 nu=state.nu + sh(dist.noise_nu, state.nu) * nrm(k[2], state.nu),
                 q=state.q + dist.noise_q * nrm(k[3], state.q),
                 qd=state.qd + dist.noise_qd * nrm(k[4], state.qd))
