"""Closed-loop missions: a `lax.scan` over control periods with running metrics in the carry.

    J, carry, traj = simulate(model, controller, gains, nominal, scn, dist, record=True)

One control period at t_k = k dt (dt = scn.dt, the control period; the state x_k is the
one at t_k):

    ref_k   = scenarios.reference(scn, t_k, q0)         (a planner, if given, may rewrite it)
    meas_k  = Measurement(sensed(x_k), τ̄_k−1)          (the Disturbance's white noise, then the
              `sensors` stage: delay, sample and hold, bias, noise; x_k itself without either)
    τ_cmd,k = controller.step(gains, c_k, nominal, meas_k, ref_k, dt)
    c_k     = actuators.command(model, τ_cmd,k−K)       (K = scn.delay whole periods, τ_cmd = 0
              before the first command arrives; smooth clips when smooth=True)
    x_k+1, a_k+1, τ̄_k = plant.period(model, x_k, a_k, c_k, dt, t ↦ current(t), scn.substeps)
              (actuator lag, the current at every integrator stage's own time; its
              Gauss–Markov part held over dt)
    acc     = metrics_update(acc, e(x_k, ref_k), τ̄_k[:6])            (J_8 uses the APPLIED τ_v)
    h       = health.update(h, τ_cmd,k, e(x_k, ref_k), in the tail?) (saturation time, tail errors;
              exact path only: with smooth=True h stays zero; after the last period
              `health.finish` inserts the adaptive estimate's error Θ̂_g − Θ_g)

a (k + n, *b) are the actuator states (thrusts, or the vehicle wrench without thrusters, then
the joint torques; zero at t = 0). With the paper's plant (no lag, no delay, one sub-step, no
sensors) this is x_k+1 = integrators.step(x_k, saturate(τ_cmd,k)), bit for bit.

e is the vehicle pose error (kind "vehicle") or [tip position error; vehicle attitude
error] (kind "tip", tip from `kinematics.end_effector_pose`); a stacked scenario of kind
"mixed" (`scenarios.stack`, for vmap) takes either per lane by its tip_task, and on its
vehicle lanes the planner's reference is not used (its state is held). The Gauss–Markov current
state lives in the carry; dist.key splits into a measurement and a current stream, and
step k uses `fold_in(stream, k + 1)` resp. `fold_in(stream, k)` (measurement 0 is the
controller's initial one), so a run is a pure function of its key and a longer horizon
extends, not reshuffles, the noise sequence.

Divergence: when the new state is non-finite or any |p|, |ν|, |q|, |q̇| exceeds `bound`,
or τ_cmd / the controller state is non-finite, the carry's `diverged` flag latches and
from then on the plant and controller states, τ and the metrics are frozen (jnp.where),
so every output stays finite; `t_diverged` is the time of that step (the horizon if
never). Frozen metrics UNDER-state the cost of a diverged run: check the flag.

Everything is pure with no jit inside; gains, model, scenario, disturbance and sensors are
arguments (traced), only `steps`, `method`, the scenario's static fields (dt, substeps,
delay), the sensors' delays, `record` and `smooth` shape the compiled program.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from . import actuators, health, kinematics, plant, scenarios, sensors
from . import spatial as sp
from .actuators import SMOOTH_WIDTH
from .adjoint import clip_cotangent
from .checkpoint import checkpointed_scan
from .controllers.base import Controller, Measurement
from .integrators import DEFAULT_METHOD
from .metrics import DELTA, WIDTH_MAX, metrics_final, metrics_init, metrics_update, pose_error
from .scan_init import with_tangents
from .types import Model, State, _pytree, cast

DIVERGE_BOUND = 1e3     # |p| [m], |ν| [m/s, rad/s], |q|, |q̇| beyond this count as divergence
SAT_WIDTH = SMOOTH_WIDTH   # smooth saturation: its gap at the limit, relative to the limit


class Planner(NamedTuple):
    """Optional reference layer (e.g. inverse kinematics for S3), an (init, step) pair:

        pstate = init(params, model, meas, ref, tip_ref)
        ref, pstate = step(params, pstate, model, meas, ref, tip_ref, dt)

    `ref` is the scenario's Reference at t, `tip_ref` a scenarios.TipReference (None for
    kind "vehicle"); the returned Reference goes to the controller and the metrics."""
    init: Callable[..., Any]
    step: Callable[..., Any]


@_pytree
class Carry:
    """Scan carry. state: plant state at t; ctrl, plan: controller / planner states;
    tau: τ̄ applied over the last period (6 + n,); act: actuator states a (k + n,) at t;
    queue: the last K controller outputs (K, 6 + n) newest first (None for K = 0);
    sens: `sensors.SensorState` (None without sensors); acc: metric accumulator (9,);
    health: `uvms_jax.health` accumulator (n_act + 2,): saturated time per actuator, tail errors; in
    the final Carry `simulate` returns, the estimate's error inserted (n_act + 7,: `health.finish`);
    gm: Gauss–Markov current (3,); t: time (); diverged: latched flag; t_diverged ()."""
    state: State
    ctrl: Any
    plan: Any
    tau: jax.Array
    act: jax.Array
    queue: Any
    sens: Any
    acc: jax.Array
    health: jax.Array
    gm: jax.Array
    t: jax.Array
    diverged: jax.Array
    t_diverged: jax.Array


@_pytree
class Trajectory:
    """Recorded run, time-major (T, ...), sampled at t_k before each step: t; state p, quat,
    euler (zyx), nu, q, qd; reference ref_p, ref_quat, ref_euler, ref_nu, ref_q; tip_p (end-effector
    position; the vehicle origin without an arm); e_pose (6,) the error the metrics used;
    current (3,) inertial current velocity; tau_cmd (6 + n,) the controller's output at t_k
    (acting in period k + K), tau_applied (6 + n,) the mean force applied over period k;
    actuator, actuator_cmd (k + n,) the actuator states a_k at t_k and the commands c_k they
    follow over period k (thrusts first with thrusters); meas_p (3,), meas_euler (3,), meas_nu
    (6,), meas_q (n,) what the controller was given at t_k; ctrl the controller state after
    its step (leaves as the controller defines them); diverged.
    Values are as computed at t_k (tau_cmd unfrozen: a non-finite controller output shows)."""
    t: jax.Array
    p: jax.Array
    quat: jax.Array
    euler: jax.Array
    nu: jax.Array
    q: jax.Array
    qd: jax.Array
    ref_p: jax.Array
    ref_quat: jax.Array
    ref_euler: jax.Array
    ref_nu: jax.Array
    ref_q: jax.Array
    tip_p: jax.Array
    e_pose: jax.Array
    current: jax.Array
    tau_cmd: jax.Array
    tau_applied: jax.Array
    actuator: jax.Array
    actuator_cmd: jax.Array
    meas_p: jax.Array
    meas_euler: jax.Array
    meas_nu: jax.Array
    meas_q: jax.Array
    ctrl: Any
    diverged: jax.Array


def _batch_ndim(state):
    return state.nu.ndim - 1


def _reduce_ok(leaf_ok, nb):
    return jnp.all(leaf_ok, axis=tuple(range(max(leaf_ok.ndim - nb, 0))))


def _tree_finite(tree, nb):
    ok = jnp.asarray(True)
    for x in jax.tree_util.tree_leaves(tree):
        if jnp.issubdtype(jnp.result_type(x), jnp.inexact):
            ok = ok & _reduce_ok(jnp.isfinite(x), nb)
    return ok


def _state_ok(x: State, bound, nb):
    ok = _reduce_ok(jnp.isfinite(x.quat), nb)
    for a in (x.p, x.nu, x.q, x.qd):
        ok = ok & _reduce_ok(jnp.abs(a) <= bound, nb)      # False for NaN and inf too
    return ok


def _keep(flag, old, new):
    """old where flag else new, leafwise (flag (*b) broadcasts against trailing axes)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(flag, a, b), old, new)


def _error(model, scn, x, ref, tip_ref):
    """The pose error of the metrics: on the vehicle, on the tip, or (kind "mixed") the one
    the lane's tip_task names."""
    if scn.kind == "vehicle":
        return pose_error(ref.p, ref.quat, x.p, x.quat)
    _, p_tip = kinematics.end_effector_pose(model, x)
    e_tip = pose_error(tip_ref.p, ref.quat, p_tip, x.quat)
    if scn.kind == "tip":
        return e_tip
    return jnp.where(scn.tip_task > 0.5, e_tip, pose_error(ref.p, ref.quat, x.p, x.quat))


@dataclasses.dataclass(frozen=True)
class _Loop:
    """The closed loop of one `simulate` call (host-side; the arrays inside are traced):
    the problem and options as `simulate` takes them, in the model's dtype, and what is
    derived once: dt (), q0 (n,), p_tip0 (3, *b) the tip position at t = 0 (inertial
    frame; None for kind "vehicle"), nb the number of batch axes, mixed (kind "mixed"),
    key_meas / key_gm the measurement and current noise streams (None without dist),
    key_sens the sensors' stream (None without sensors)."""
    model: Model
    controller: Controller
    gains: Any
    nominal: Any
    scn: scenarios.Scenario
    dist: scenarios.Disturbance | None
    sensors: sensors.Sensors | None
    planner: Planner | None
    planner_params: Any
    method: str
    record: bool
    smooth: bool
    sat_width: Any
    delta: Any
    width_max: Any
    bound: Any
    dtype: Any
    dt: jax.Array
    q0: jax.Array
    p_tip0: jax.Array | None
    nb: int
    mixed: bool
    key_meas: jax.Array | None
    key_gm: jax.Array | None
    key_sens: jax.Array | None

    def refs(self, t):
        """(Reference, TipReference or None) of the scenario at t."""
        ref = scenarios.reference(self.scn, t, self.q0)
        return ref, (scenarios.tip_reference(self.scn, t, self.p_tip0) if self.p_tip0 is not None else None)

    def measured(self, x, k):
        """x plus draw k of the Disturbance's white noise (x itself without dist)."""
        if self.dist is None:
            return x
        return scenarios.measure(x, self.dist, jax.random.fold_in(self.key_meas, k))

    def sense(self, sens, x, k):
        """(the State the controller is given at period k ≥ 0 of x_k, the new sensor state)."""
        xm = self.measured(x, k + 1)
        if self.sensors is None:
            return xm, sens
        sens = sensors.read(self.sensors, sens, xm, k, self.key_sens, self.scn.dt)
        return sensors.as_state(sens.held, self.model.n_joints), sens

    def actuate(self, c, tau_cmd, x, t, current_at):
        """Period k of the actuated plant: (x_k+1, a_k+1, τ̄_k, c_k, queue) from the Carry at t_k
        and the controller's output τ_cmd,k (acting K = scn.delay periods later)."""
        K, width = self.scn.delay, (self.sat_width if self.smooth else None)
        acting, queue = tau_cmd, c.queue
        if K > 0:
            acting, queue = c.queue[K - 1], jnp.concatenate([tau_cmd[None], c.queue[:-1]])
        cmd = actuators.command(self.model, acting, width)
        x_new, act, tau = plant.period(self.model, x, c.act, cmd, self.dt, current_at, self.method,
                                       self.scn.substeps, t, width)
        return x_new, act, tau, cmd, queue

    def plan_step(self, plan, meas, ref, tip_ref):
        """The planner's reference; on a mixed program's vehicle lanes the scenario's, with
        the planner state held."""
        ref_p, plan_new = self.planner.step(self.planner_params, plan, self.model, meas, ref, tip_ref, self.dt)
        if not self.mixed:
            return ref_p, plan_new
        on = self.scn.tip_task > 0.5
        return _keep(~on, ref, ref_p), _keep(~on, plan, plan_new)


def _check_sensors(spec, dt):
    """`sensors.check_rates` when the spec is concrete (a traced spec is the caller's to check)."""
    try:
        sensors.check_rates(spec, dt)
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        pass


def _setup(model: Model, scn, dist, steps, q0, state0, planner, sensor_spec, **problem):
    """The problem in the model's dtype: (_Loop, initial state x0 (leaves (..., *b)),
    steps). `problem`: the other fields of _Loop that `simulate` passes through."""
    dtype = jnp.result_type(model.vehicle.mass)
    scn = cast(scn, dtype)
    dist = None if dist is None else cast(dist, dtype)
    steps = scn.steps if steps is None else int(steps)
    dt = jnp.asarray(scn.dt, dtype)
    q0 = jnp.zeros(model.n_joints, dtype) if q0 is None else jnp.asarray(q0, dtype)
    x0 = scenarios.initial_state(scn, q0, dist) if state0 is None else cast(state0, dtype)
    nb = _batch_ndim(x0)
    tip = scn.kind != "vehicle"              # "tip", or "mixed" (each lane's tip_task decides)
    mixed = scn.kind == scenarios.MIXED
    if mixed and planner is None:
        raise ValueError('a scenario of kind "mixed" needs the planner of its tip lanes')
    p_tip0 = kinematics.end_effector_pose(model, x0)[1] if tip else None
    key_meas = key_gm = key_sens = None
    if dist is not None:
        key_meas, key_gm = jax.random.split(dist.key)
    if sensor_spec is not None:
        _check_sensors(sensor_spec, scn.dt)
        sensor_spec = cast(sensor_spec, dtype)
        key_sens = sensor_spec.key if dist is None else jax.random.fold_in(dist.key, sensors.SENSOR_STREAM)
    loop = _Loop(model=model, scn=scn, dist=dist, sensors=sensor_spec, planner=planner, dtype=dtype, dt=dt,
                 q0=q0, p_tip0=p_tip0, nb=nb, mixed=mixed, key_meas=key_meas, key_gm=key_gm,
                 key_sens=key_sens, **problem)
    return loop, x0, steps


def _initial_carry(lp: _Loop, x0: State, steps: int) -> Carry:
    """The Carry at t = 0: x0, the controller's (and planner's) initial state from
    measurement 0 with τ_applied = 0 (6 + n, *b), actuators at rest (a = 0) and an empty
    command queue (zeros), zero metrics and health, the current's Gauss–Markov state gm_x0
    (3,), not diverged (t_diverged = the horizon)."""
    model, dist, dtype = lp.model, lp.dist, lp.dtype
    nv, batch = model.nv, x0.nu.shape[1:]
    tau0 = jnp.zeros((nv,) + batch, dtype)
    act0 = jnp.zeros((actuators.n_vehicle_actuators(model) + model.n_joints,) + batch, dtype)
    queue0 = jnp.zeros((lp.scn.delay, nv) + batch, dtype) if lp.scn.delay > 0 else None
    t0 = jnp.zeros((), dtype)
    ref0, tip0 = lp.refs(t0)
    xm0, sens0 = lp.measured(x0, 0), None
    if lp.sensors is not None:
        sens0, m0 = sensors.init(lp.sensors, xm0, lp.key_sens, lp.scn.dt)
        xm0 = sensors.as_state(m0, model.n_joints)
    meas0 = Measurement(state=xm0, tau_applied=tau0)
    plan0 = None if lp.planner is None else lp.planner.init(lp.planner_params, model, meas0, ref0, tip0)
    if lp.planner is not None:
        ref0, _ = lp.plan_step(plan0, meas0, ref0, tip0)
    ctrl0 = lp.controller.init(lp.gains, lp.nominal, meas0, ref0)
    gm0 = jnp.zeros(3, dtype) if dist is None else dist.gm_x0
    false = jnp.zeros(x0.nu.shape[1:], bool)
    return Carry(state=x0, ctrl=ctrl0, plan=plan0, tau=tau0, act=act0, queue=queue0, sens=sens0,
                 acc=metrics_init(like=x0.p),
                 health=health.init(model, x0.p), gm=gm0,
                 t=t0, diverged=false, t_diverged=jnp.full(false.shape, steps * lp.scn.dt, dtype))


def _sample(model: Model, x: State, ref, e, cur, tau_cmd, tau, act, cmd, meas, ctrl, div, t) -> Trajectory:
    """The Trajectory sample of period t: x and ref (inertial frame, quaternions also as
    zyx Euler angles), the tip position (3,), e (6,), the current velocity (3,), τ_cmd and
    τ applied (6 + n,), the actuator states and commands (k + n,), the measured state `meas`,
    the controller state and the divergence flag."""
    R_E_p = kinematics.end_effector_pose(model, x)[1]
    return Trajectory(t=t, p=x.p, quat=x.quat, euler=sp.quat_to_euler(x.quat), nu=x.nu, q=x.q,
                      qd=x.qd, ref_p=ref.p, ref_quat=ref.quat, ref_euler=sp.quat_to_euler(ref.quat),
                      ref_nu=ref.nu,
                      ref_q=ref.q, tip_p=R_E_p, e_pose=e, current=cur.velocity, tau_cmd=tau_cmd,
                      tau_applied=tau, actuator=act, actuator_cmd=cmd, meas_p=meas.p,
                      meas_euler=sp.quat_to_euler(meas.quat), meas_nu=meas.nu, meas_q=meas.q,
                      ctrl=ctrl, diverged=div)


def _scan_body(lp: _Loop, tail0: int):
    """The scan body (Carry at t_k, (k, t_k)) -> (Carry at t_k+1, Trajectory sample or
    None): one control period as in the module docstring, with the divergence latch;
    periods k >= tail0 are the health tail."""
    model, scn, dist, dt, nb = lp.model, lp.scn, lp.dist, lp.dt, lp.nb

    def body(c: Carry, xs):
        k, t = xs
        x = c.state
        ref, tip_ref = lp.refs(t)
        xm, sens = lp.sense(c.sens, x, k)
        meas = Measurement(state=xm, tau_applied=c.tau)
        plan = c.plan
        if lp.planner is not None:
            ref, plan = lp.plan_step(c.plan, meas, ref, tip_ref)
        tau_cmd, ctrl = lp.controller.step(lp.gains, c.ctrl, lp.nominal, meas, ref, dt)
        gm_k = c.gm if dist is not None else None
        current_at = lambda s: scenarios.current(scn, s, dist, gm_k)
        cur = current_at(t)
        x_new, act, tau, cmd, queue = lp.actuate(c, tau_cmd, x, t, current_at)
        gm = c.gm
        if dist is not None:
            gm = scenarios.gm_step(dist, c.gm, jax.random.fold_in(lp.key_gm, k), dt, scn)    # scn.gm: bounds
        e = _error(model, scn, x, ref, tip_ref)
        acc = metrics_update(c.acc, e, None, tau[:6], dt, smooth=lp.smooth, delta=lp.delta,
                             width_max=lp.width_max)
        # health is an exact-form report: the smooth (gradient) path leaves it at zero
        h = c.health if lp.smooth else health.update(c.health, model, tau_cmd, e, k >= tail0)
        tau_bad = ~_tree_finite(tau_cmd, nb)
        bad = tau_bad | ~_state_ok(x_new, lp.bound, nb) | ~_tree_finite((ctrl, plan), nb)
        div = c.diverged | bad
        new = Carry(state=_keep(div, x, x_new), ctrl=_keep(div, c.ctrl, ctrl), plan=_keep(div, c.plan, plan),
                    tau=_keep(div, c.tau, tau), act=_keep(div, c.act, act), queue=_keep(div, c.queue, queue),
                    sens=_keep(div, c.sens, sens), acc=_keep(c.diverged | tau_bad, c.acc, acc),
                    health=_keep(c.diverged | tau_bad, c.health, h),
                    gm=_keep(div, c.gm, gm), t=t + dt, diverged=div,
                    t_diverged=jnp.where(bad & ~c.diverged, t, c.t_diverged))
        out = (_sample(model, x, ref, e, cur, tau_cmd, tau, c.act, cmd, xm, ctrl, div, t)
               if lp.record else None)
        return new, out

    return body


def simulate(model: Model, controller: Controller, gains, nominal, scn: scenarios.Scenario,
             dist: scenarios.Disturbance | None = None, *, steps: int | None = None,
             method: str = DEFAULT_METHOD, substeps: int | None = None, record: bool = False,
             smooth: bool = False, q0=None, state0: State | None = None, sat_width=SAT_WIDTH,
             delta=DELTA, width_max=WIDTH_MAX, bound=DIVERGE_BOUND, planner: Planner | None = None,
             planner_params=None, checkpoint: bool | int = False, sensors: sensors.Sensors | None = None,
             adjoint_clip: float | None = None):
    """Run `steps` (default scn.steps) control periods of the closed loop.

    substeps: plant steps per control period (default scn.substeps). sensors: a
    `uvms_jax.sensors` spec (None: the controller sees the state, plus the Disturbance's
    white noise if any).

    q0 (n,): centre of the joint references and the initial joint angles before scn.dq0
    (default zeros; e.g. `model.arm.q0`, the model file's nominal pose). state0 replaces
    the scenario's initial state. smooth=True uses saturate_smooth(sat_width) and the
    smooth metrics (delta, width_max). checkpoint: levels of nested jax.checkpoint for
    reverse mode (False/0 none, True/1 each period, L ≥ 2 nested segments: see
    `uvms_jax.checkpoint`). adjoint_clip: in reverse mode, clip the norm of the carry's
    cotangent to this at every period (`uvms_jax.adjoint`; None: the exact gradient).
    Returns (J (8,), final Carry, Trajectory or None).
    """
    if substeps is not None and int(substeps) != scn.substeps:
        scn = dataclasses.replace(scn, substeps=int(substeps))
    lp, x0, steps = _setup(model, scn, dist, steps, q0, state0, planner, sensors, controller=controller,
                           gains=gains, nominal=nominal, planner_params=planner_params, method=method,
                           record=record, smooth=smooth, sat_width=sat_width,
                           delta=delta, width_max=width_max, bound=bound)
    # every leaf of the carry has a tangent from t = 0 when an input has one: differentiating
    # the loop then linearizes the body once (`uvms_jax.scan_init`)
    carry0 = with_tangents(_initial_carry(lp, x0, steps),
                           (x0, lp.model, lp.gains, lp.nominal, lp.scn, lp.dist, lp.planner_params, lp.sensors))
    body = _scan_body(lp, health.tail_start(steps))
    if adjoint_clip is not None:
        period, clip = body, jnp.asarray(adjoint_clip, lp.dtype)
        body = lambda c, xs: period(clip_cotangent(c, clip), xs)
    xs = (jnp.arange(steps, dtype=jnp.int32), jnp.arange(steps, dtype=lp.dtype) * lp.dt)
    # keep the measurement-noise draws of each period: rerunning the random generator in the
    # backward pass costs more kernels than reading a few saved floats
    keep_noise = jax.checkpoint_policies.save_only_these_names(scenarios.NOISE)
    final, traj = checkpointed_scan(body, carry0, xs, int(checkpoint), policy=keep_noise)
    est = (None, None) if smooth else (lp.gains, final.ctrl)    # h is exact-path only: zero rows when smooth
    final = dataclasses.replace(final, health=health.finish(final.health, lp.model, final.state, *est))
    return metrics_final(final.acc, smooth=smooth, width_max=width_max), final, traj
