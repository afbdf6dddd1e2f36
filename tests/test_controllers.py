"""Controllers (paper eqs. 4–22) and the stability margins (eqs. 15–17), closed loop on the
vehicle-only Phoenix (`phoenix_smart3s` without its arm, n = 0 joints): RK4 plant at
dt = 0.01 s, τ through the actuator limits (|τ_i| ≤ 2000), references frozen or smooth.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import uvms_jax as u
from uvms_jax import integrators, stability
from uvms_jax import spatial as sp
from uvms_jax.controllers import (Measurement, Reference, common, joint_pid, pid, proposed, robust,
                                  smc)

DT = 0.01
SETPOINT = (1.0, 1.0, 1.0)            # 1 m in each axis from the origin (scenario S1's default)


@pytest.fixture(scope="module")
def model():
    spec = u.io.preset_spec("phoenix_smart3s")
    spec.pop("arm")
    return u.build_model(spec)


@pytest.fixture(scope="module")
def paper_nominal(model):
    return common.nominal_from_model(model)                      # M̂ = 0.9 M_v, Ĉ = D̂ = 0


@pytest.fixture(scope="module")
def exact_nominal(model):
    return common.nominal_from_model(model, scale=1.0, coriolis=True, damping=True)


def fixed_ref(p=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0), n=0):
    z3, z6, zn = jnp.zeros(3), jnp.zeros(6), jnp.zeros(n)
    return Reference(p=jnp.asarray(p, float), quat=jnp.asarray(quat, float), nu=z6, nu_dot=z6,
                     p_dot=z3, q=zn, qd=zn, qdd=zn)


def attitude_ref(roll_amp, roll_freq):
    """Fixed position, roll φ_d = A sin(2π f t); ω_d, ω̇_d exact (forward-mode derivatives)."""
    def quat(t):
        return sp.euler_to_quat(jnp.stack([roll_amp * jnp.sin(2 * jnp.pi * roll_freq * t), 0 * t, 0 * t]))

    def omega(t):
        q, qd = jax.jvp(quat, (t,), (jnp.ones_like(t),))
        return 2.0 * sp.quat_multiply(q * jnp.array([1.0, -1.0, -1.0, -1.0]), qd)[1:]   # ω = 2 vec(q⁻¹ q̇)

    def ref(t):
        t = jnp.asarray(t, float)
        w, wd = jax.jvp(omega, (t,), (jnp.ones_like(t),))
        z3, z0 = jnp.zeros(3), jnp.zeros(0)
        return Reference(p=z3, quat=quat(t), nu=jnp.concatenate([z3, w]), nu_dot=jnp.concatenate([z3, wd]),
                         p_dot=z3, q=z0, qd=z0, qdd=z0)
    return ref


def closed_loop(ctrl, plant, ref_fn, steps, record, disturbance=None, smooth_sat=False):
    """jit(gains, nominal, x0) -> (final carry, records): a lax.scan of controller + plant,
    τ through the actuator stage, an optional constant generalised force added in the plant
    only (unknown to the controller)."""
    dist = jnp.zeros(6) if disturbance is None else jnp.asarray(disturbance, float)
    sat = u.saturate_smooth if smooth_sat else u.saturate

    def run(gains, nominal, x0):
        cs0 = ctrl.init(gains, nominal, Measurement(state=x0, tau_applied=jnp.zeros(6)), ref_fn(0.0))

        def body(carry, k):
            x, cs, tau_prev = carry
            meas = Measurement(state=x, tau_applied=tau_prev)
            tau, cs = ctrl.step(gains, cs, nominal, meas, ref_fn(k * DT), DT)
            tau = sat(plant, tau)
            x_next = integrators.step(plant, x, tau + dist, DT)
            return (x_next, cs, tau), record(x, cs, tau, meas)

        return jax.lax.scan(body, (x0, cs0, jnp.zeros(6)), jnp.arange(steps, dtype=float))
    return jax.jit(run)


# --- building blocks -------------------------------------------------------------------

def test_attitude_error_and_regressor(model):
    rng = np.random.default_rng(0)
    q = sp.quat_normalize(jnp.asarray(rng.normal(size=4)))
    qd = sp.quat_normalize(jnp.asarray(rng.normal(size=4)))
    a_t, eps_t = common.attitude_error(q, qd)
    qe = sp.quat_multiply(q * jnp.array([1.0, -1, -1, -1]), qd)             # q⁻¹ ⊗ q_d
    np.testing.assert_allclose(np.r_[a_t, eps_t], qe, atol=1e-14)
    # g(η) = Φ_g Θ_g equals the plant's restoring term (bias forces at rest)
    x = u.State.make(quat=q)
    g = u.bias_forces(model, x)
    np.testing.assert_allclose(sp.matvec(common.restoring_regressor(q), common.restoring_params(model)), g,
                               atol=1e-9)
    np.testing.assert_allclose(common.system_restoring_params(model), common.restoring_params(model), atol=1e-9)
    # the whole UVMS: Θ_g read off at two attitudes reproduces g at any attitude
    with_arm = u.load_preset("phoenix_smart3s")
    x = u.State.make(quat=q, q=rng.uniform(-1, 1, 6))
    th = common.system_restoring_params(with_arm, x.q)
    np.testing.assert_allclose(sp.matvec(common.restoring_regressor(q), th), u.bias_forces(with_arm, x)[:6],
                               atol=1e-8)


def test_pose_error_rate_is_the_time_derivative():
    """ė of `pose_error_rate` equals d/dt e(state(t), ref(t)) along consistent motions."""
    def state(t):
        quat = sp.quat_normalize(sp.euler_to_quat(jnp.stack([0.3 * jnp.sin(t), 0.2 * t, 1.0 - 0.5 * t])))
        p = jnp.stack([jnp.sin(t), 0.3 * t * t, jnp.cos(2 * t)])
        return quat, p

    def consistent(t):
        (quat, p), (dq, dp) = jax.jvp(state, (t,), (1.0,))
        Q = sp.quat_to_rot(quat)
        w = 2.0 * sp.quat_multiply(quat * jnp.array([1.0, -1, -1, -1]), dq)[1:]
        return u.State(p=p, quat=quat, nu=jnp.concatenate([sp.matTvec(Q, dp), w]), q=jnp.zeros(0), qd=jnp.zeros(0))

    def ref(t):
        quat_d = sp.euler_to_quat(jnp.stack([0.1 * t, -0.4 * jnp.cos(t), 0.7 * t]))
        p_d = jnp.stack([2 * t, jnp.sin(3 * t), -t * t])
        (qd_, pd_), (dqd, dpd) = jax.jvp(lambda s: (sp.euler_to_quat(jnp.stack([0.1 * s, -0.4 * jnp.cos(s), 0.7 * s])),
                                                    jnp.stack([2 * s, jnp.sin(3 * s), -s * s])), (t,), (1.0,))
        w_d = 2.0 * sp.quat_multiply(quat_d * jnp.array([1.0, -1, -1, -1]), dqd)[1:]
        z0 = jnp.zeros(0)
        return Reference(p=p_d, quat=quat_d, nu=jnp.concatenate([jnp.zeros(3), w_d]), nu_dot=jnp.zeros(6),
                         p_dot=dpd, q=z0, qd=z0, qdd=z0)

    @jax.jit
    def both(t):
        e_dot = jax.jvp(lambda s: common.pose_error(consistent(s), ref(s))[0], (t,), (jnp.ones_like(t),))[1]
        return common.pose_error_rate(consistent(t), ref(t)), e_dot

    for t in (0.0, 0.7, 1.9):
        analytic, e_dot = both(jnp.asarray(t))
        np.testing.assert_allclose(analytic, e_dot, atol=1e-12)


# --- the disturbance observer: paper eq. 14 ------------------------------------------------

OBS_TOL = 0.02   # explicit Euler on h vs the continuous exp: ≤ k (λ dt)²/2 ≈ 0.7 % at 0.5 s, plus
                 # ZOH / RK4 effects (K_w Δν vs dt K_w ν̇) of the same order; 2 % of ‖τ_d‖


def test_observer_error_decays_as_eq14(model, exact_nominal):
    """Constant τ_d in the plant only, frozen reference, exact nominal model (Θ̂_g = Θ_g frozen,
    K_Θ⁻¹ = 0) and K_d = 1e9 (K_d⁻¹ s coupling ≈ 0): τ̃_d(t) = expm(−K_w M̂⁻¹ t) τ_d."""
    tau_d = jnp.array([600.0, -400.0, 800.0, 150.0, -250.0, 200.0])
    g = dataclasses.replace(proposed.paper_gains(), K_theta_inv=jnp.zeros(4), K_d=jnp.full(6, 1e9))
    ctrl = proposed.make(theta_init="nominal")
    steps = 50                                                    # 0.5 s
    rec = lambda x, cs, tau, meas: proposed.disturbance_estimate(g, cs, meas)
    _, tau_hat = closed_loop(ctrl, model, lambda t: fixed_ref(), steps, rec, disturbance=tau_d)(
        g, exact_nominal, u.State.make())
    err = np.asarray(tau_d)[None] - np.asarray(tau_hat)           # τ̃_d(t_k)
    A = np.diag(np.asarray(g.K_w)) @ np.linalg.inv(np.asarray(exact_nominal.M_hat))   # K_w M̂⁻¹
    t = np.arange(steps) * DT
    pred = np.stack([scipy.linalg.expm(-A * tk) @ np.asarray(tau_d) for tk in t])
    assert np.abs(err - pred).max() < OBS_TOL * np.linalg.norm(tau_d)
    # per eigenmode: measured rate −log(z_i(T)/z_i(0))/T vs λ_i(K_w M̂⁻¹)
    lam, V = np.linalg.eig(A)
    z = np.linalg.solve(V, err.T).real
    rate = -np.log(z[:, -1] / z[:, 0]) / t[-1]
    np.testing.assert_allclose(rate, lam.real, rtol=OBS_TOL)


# --- the adaptive law ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def offset_plant(model):
    """The Phoenix with its COB moved to (−2, 1, 0) cm and 1 % more volume: every component of
    Θ_g = [B − W, W r_g − B r_b] is non-zero (≈ [534, 1079, −539, 3257])."""
    v = model.vehicle
    return dataclasses.replace(model, vehicle=dataclasses.replace(v, cob=jnp.array([-0.02, 0.01, 0.0]),
                                                                   volume=v.volume * 1.01))


THETA_TOL = 0.01          # relative, after 30 s


@pytest.mark.parametrize("excited", [False, True], ids=["level", "roll_excited"])
def test_adaptive_law_converges_to_true_theta(model, offset_plant, exact_nominal, excited):
    """Observer off, β = 0, exact nominal model. At level attitude k = e_z, so
    Φ_g Θ_g = [0, 0, θ_1, −θ_3, θ_2, 0]: θ_1..θ_3 are observable, θ_4 = W z_g − B z_b is not
    (it only acts through a tilt). A roll reference (0.3 rad, 0.1 Hz) makes θ_4 observable
    (roll moment θ_4 sin φ − θ_3 cos φ). Faster-than-paper gains so that 30 s suffice."""
    theta = np.asarray(common.restoring_params(offset_plant))
    g = dataclasses.replace(proposed.paper_gains(), K_s=jnp.full(6, 2e4), beta=jnp.asarray(0.0),
                            K_theta_inv=jnp.array([5e3, 5e3, 5e3, 1e5]))
    ref = attitude_ref(0.3, 0.1) if excited else (lambda t: fixed_ref())
    (xf, cs, _), _ = closed_loop(proposed.make(observer=False), offset_plant, ref, 3000,
                                 lambda *a: None)(g, exact_nominal, u.State.make())
    th = np.asarray(cs.theta_hat)
    np.testing.assert_allclose(th[:3], theta[:3], rtol=THETA_TOL)
    if excited:
        np.testing.assert_allclose(th[3], theta[3], rtol=THETA_TOL)
    else:
        assert abs(th[3] - theta[3]) > 0.9 * theta[3]  # unobservable at level: Θ̂_4 stays near Θ̂_4(0) = 0


# --- set-point holding with the paper's gains -------------------------------------------------

def _setpoint(model, nominal, ctrl, gains, steps=2000):
    rec = lambda x, cs, tau, meas: (x.p, sp.quat_to_euler(x.quat), tau)
    _, (p, eul, tau) = closed_loop(ctrl, model, lambda t: fixed_ref(SETPOINT), steps, rec)(
        gains, nominal, u.State.make())
    err = np.linalg.norm(np.asarray(p) - np.asarray(SETPOINT), axis=1)
    return err, np.abs(np.asarray(eul)), np.asarray(tau)


# (controller, factory, final error bound at 20 s [m], attitude bound [rad]); measured values in
# the report: proposed 0.147, smc < 1e-3, robust 0.78 (K_4 = 0.1: a 10 s time constant),
# pid 0.65 (bounded swing: the paper's PD is barely damped on the Phoenix). PID attitude bound:
# with the preset's 5 kN / 5 kN m actuator limits (raised from 2 kN, which kept the PID
# saturated 92 % of the time and its roll below 0.48 rad) the PID swings to 0.87 rad in roll
# (the Phoenix has no roll damping at hover) and recovers; the 'dt'/'sum' readings capsize (π).
SETPOINT_CASES = [("proposed", proposed, {}, 0.2, 0.02), ("smc", smc, {}, 0.01, 0.1),
                  ("robust", robust, {}, 0.9, 0.1), ("pid", pid, {}, 1.4, 1.0)]


@pytest.mark.parametrize("name,mod,kw,final_bound,att_bound", SETPOINT_CASES, ids=[c[0] for c in SETPOINT_CASES])
def test_setpoint_with_paper_gains(model, paper_nominal, name, mod, kw, final_bound, att_bound):
    err, att, tau = _setpoint(model, paper_nominal, mod.make(**kw), mod.paper_gains())
    e0 = np.linalg.norm(SETPOINT)
    assert np.all(np.isfinite(err))
    assert err.max() < 1.5 * e0                       # bounded
    assert att.max() < att_bound                      # upright
    assert err[-1] < final_bound                      # converging (20 s)
    assert err[-1] < err[1000]                        # still decreasing after 10 s


def test_pid_readings_matter(model, paper_nominal):
    """The continuous-time reading 'dt' of the paper's K_2 (and the running sum 'sum', an
    effective K_2/dt) capsize the Phoenix within 20 s; the default 'k2dt' does not (above)."""
    for reading in ("dt", "sum"):
        err, att, _ = _setpoint(model, paper_nominal, pid.make(integral=reading), pid.paper_gains())
        assert att.max() > 2.5 or not np.all(np.isfinite(att))         # capsized (measured ≈ π)
        assert err[-1] > 3.0


# --- jit, batching, gradients ------------------------------------------------------------------

def _all_controllers():
    return [("proposed", proposed.make(), proposed.paper_gains()),
            ("proposed_diff", proposed.make(derivative="difference"), proposed.paper_gains()),
            ("pid", pid.make(), pid.paper_gains()), ("smc", smc.make(), smc.paper_gains()),
            ("smc_smooth", smc.make(smooth=True), smc.paper_gains()),
            ("robust", robust.make(), robust.paper_gains())]


def _sample_state(rng, n=0):
    return u.State.make(p=rng.normal(size=3), quat=rng.normal(size=4), nu=0.1 * rng.normal(size=6),
                        q=rng.normal(size=n) if n else None, n=n)


def _three_steps(ctrl, gains, nominal, states, ref, taus):
    cs = ctrl.init(gains, nominal, Measurement(states[0], taus[0]), ref)
    out = []
    for x, ta in zip(states, taus):
        tau, cs = ctrl.step(gains, cs, nominal, Measurement(x, ta), ref, DT)
        out.append(tau)
    return jnp.stack(out), cs


def test_jit_equals_eager(paper_nominal):
    rng = np.random.default_rng(1)
    states = [_sample_state(rng) for _ in range(3)]
    taus = [jnp.asarray(rng.normal(size=6) * 100) for _ in range(3)]
    ref = fixed_ref(SETPOINT, sp.quat_normalize(jnp.array([0.9, 0.1, -0.2, 0.3])))
    for name, ctrl, gains in _all_controllers():
        eager, cs_e = _three_steps(ctrl, gains, paper_nominal, states, ref, taus)
        jitted, cs_j = jax.jit(lambda g, n: _three_steps(ctrl, g, n, states, ref, taus))(gains, paper_nominal)
        np.testing.assert_allclose(jitted, eager, rtol=1e-12, atol=1e-9, err_msg=name)
        jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9), cs_j, cs_e)
    # gains are arguments: new gain values reuse the compiled program
    traces = []

    def counted(g, n):
        traces.append(1)
        return _three_steps(proposed.make(), g, n, states, ref, taus)
    f = jax.jit(counted)
    g = proposed.paper_gains()
    f(g, paper_nominal)
    f(jax.tree_util.tree_map(lambda x: 2.0 * x, g), paper_nominal)
    assert len(traces) == 1


def test_batch_axis_equals_loop(paper_nominal):
    """Gains, states and applied forces stacked on a trailing axis (nominal and reference
    shared, unbatched) give the per-sample results."""
    rng = np.random.default_rng(2)
    B = 3
    ref = fixed_ref(SETPOINT, sp.quat_normalize(jnp.array([0.9, 0.1, -0.2, 0.3])))
    stack = lambda xs: jax.tree_util.tree_map(lambda *a: jnp.stack(a, axis=-1), *xs)
    for name, ctrl, gains in _all_controllers():
        gs = [jax.tree_util.tree_map(lambda x: x * (1.0 + 0.3 * b), gains) for b in range(B)]
        runs = [[_sample_state(rng) for _ in range(3)] for _ in range(B)]
        taus = [[jnp.asarray(rng.normal(size=6) * 100) for _ in range(3)] for _ in range(B)]
        loop = [_three_steps(ctrl, gs[b], paper_nominal, runs[b], ref, taus[b]) for b in range(B)]
        batched, cs_b = _three_steps(ctrl, stack(gs), paper_nominal, [stack([runs[b][k] for b in range(B)])
                                     for k in range(3)], ref, [stack([taus[b][k] for b in range(B)]) for k in range(3)])
        np.testing.assert_allclose(batched, jnp.stack([l[0] for l in loop], axis=-1), rtol=1e-12, atol=1e-9,
                                   err_msg=name)
        jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9),
                               cs_b, stack([l[1] for l in loop]))


def test_joint_pid_and_combine(paper_nominal):
    rng = np.random.default_rng(3)
    n = 6
    x = _sample_state(rng, n)
    ref = dataclasses.replace(fixed_ref(SETPOINT, n=n), q=jnp.asarray(rng.normal(size=n)))
    ctrl = common.combine(proposed.make(), joint_pid.make(integral="dt"))
    gains = common.Combined(vehicle=proposed.paper_gains(), joints=joint_pid.paper_gains(n))
    meas = Measurement(x, jnp.zeros(6 + n))
    cs0 = ctrl.init(gains, paper_nominal, meas, ref)
    tau, cs = ctrl.step(gains, cs0, paper_nominal, meas, ref, DT)
    # the vehicle rows are the vehicle controller's own step from the same state
    tau_v, cs_v = proposed.make().step(gains.vehicle, cs0.vehicle, paper_nominal, meas, ref, DT)
    np.testing.assert_allclose(tau[:6], tau_v, rtol=1e-12)
    jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-12), cs.vehicle, cs_v)
    q_e = ref.q - x.q
    np.testing.assert_allclose(tau[6:], gains.joints.Kp_q * q_e + gains.joints.Ki_q * q_e * DT
                               + gains.joints.Kd_q * (-x.qd), rtol=1e-12)
    np.testing.assert_allclose(joint_pid.paper_gains(6).Kd_q, [500, 500, 500, 200, 200, 200])
    with pytest.raises(ValueError):
        pid.make(integral="trapezoid")


def test_gradients_wrt_gains(model, paper_nominal):
    """Derivatives of a 1 s closed-loop loss (smooth actuator limits, smooth SMC) w.r.t. the
    gains: the proposed controller's reverse-mode gradient is finite and matches central
    differences; for the others a forward-mode derivative along all gains at once is finite
    (a NaN in any partial would show)."""
    steps = 100
    rec = lambda x, cs, tau, meas: (jnp.sum((x.p - jnp.asarray(SETPOINT)) ** 2) + jnp.sum(x.nu ** 2))
    x0 = u.State.make(p=[0.8, 0.9, 0.7], quat=[1.0, 0.05, -0.03, 0.02])

    def loss_of(ctrl):
        run = closed_loop(ctrl, model, lambda t: fixed_ref(SETPOINT), steps, rec, smooth_sat=True)
        return lambda g: jnp.sum(run(g, paper_nominal, x0)[1]) * DT

    # proposed: reverse mode vs central differences along d
    from sweeps.engine.compile_options import fast              # the compile-bound programs' options
    gains = proposed.paper_gains()
    loss = loss_of(proposed.make())
    value, grad = jax.jit(jax.value_and_grad(loss), compiler_options=fast())(gains)
    leaves = jax.tree_util.tree_leaves(grad)
    assert np.isfinite(value) and all(np.all(np.isfinite(l)) for l in leaves)
    d = jax.tree_util.tree_map(lambda x: 1e-3 * jnp.abs(x) + 1e-3, gains)     # ≈ relative direction
    h = 1e-4
    step_by = lambda t: jax.tree_util.tree_map(lambda a, b: a + t * b, gains, d)
    fd = (loss(step_by(h)) - loss(step_by(-h))) / (2 * h)
    ad = sum(jnp.sum(a * b) for a, b in zip(leaves, jax.tree_util.tree_leaves(d)))
    np.testing.assert_allclose(ad, fd, rtol=1e-5)
    # the others: forward mode along every gain at once
    for name, ctrl, gains in [("pid", pid.make(), pid.paper_gains()),
                              ("smc", smc.make(smooth=True, smooth_width=0.05), smc.paper_gains()),
                              ("robust", robust.make(), robust.paper_gains())]:
        _, dl = jax.jit(lambda g, t: jax.jvp(loss_of(ctrl), (g,), (t,)), compiler_options=fast())(gains, gains)
        assert np.isfinite(dl) and dl != 0, name


# --- stability margins ---------------------------------------------------------------------------

def test_margins_hand_computed():
    """Diagonal M̂ = diag(5000, 8000, 20000, 4000, 40000, 20000), paper gains:
    m_1 = 2000; K_d K_w M̂⁻¹ = diag(5e4/5000, 5e4/8000, 5e4/20000, 2.5e4/4000, 2.5e4/40000,
    2.5e4/20000) → m_2 = 0.625; K_Θ = I/50 → m_3 = 2β/50; with ε_Θ = 1e8:
    β = 0 → m_3 = 0, r* = sqrt(cond(K_Θ) ε_Θ) = 1e4 (the β → 0⁺ limit);
    β = 20 → m_3 = 0.8, r* = sqrt(2·20·(1/50)·1e8 / 0.625) = sqrt(1.28e8)."""
    M = jnp.diag(jnp.array([5000.0, 8000, 20000, 4000, 40000, 20000]))
    g = proposed.paper_gains()
    m = stability.margins(g, M, eps_theta=1e8)
    np.testing.assert_allclose([m.m_1, m.m_2, m.m_3, m.r_star], [2000.0, 0.625, 0.0, 1e4], rtol=1e-12)
    m = stability.margins(dataclasses.replace(g, beta=jnp.asarray(20.0)), M, eps_theta=1e8)
    np.testing.assert_allclose([m.m_1, m.m_2, m.m_3, m.r_star], [2000.0, 0.625, 0.8, np.sqrt(1.28e8)],
                               rtol=1e-12)
    # small β: m_3 is the minimum and r* is the limit value
    m = stability.margins(dataclasses.replace(g, beta=jnp.asarray(1e-3)), M, eps_theta=1e8)
    np.testing.assert_allclose([m.m_3, m.r_star], [4e-5, 1e4], rtol=1e-12)


def test_margins_phoenix_and_batch(paper_nominal):
    """m_2 on the Phoenix's full M̂ (couplings) equals numpy's λ_min; gains stacked on a trailing
    axis give per-sample margins; the soft form is differentiable."""
    g = proposed.paper_gains()
    Mh = np.asarray(paper_nominal.M_hat)
    Minv = np.linalg.inv(Mh)
    D = np.diag(np.asarray(g.K_d * g.K_w))
    lam = np.linalg.eigvalsh(0.5 * (D @ Minv + Minv @ D))
    margins = jax.jit(stability.margins)
    m = margins(g, paper_nominal.M_hat)
    np.testing.assert_allclose(m.m_2, lam.min(), rtol=1e-10)
    np.testing.assert_allclose(np.sort(jax.jit(stability.eigvalsh_jacobi)(jnp.asarray(0.5 * (D @ Minv + Minv @ D)))),
                               lam, rtol=1e-10)
    betas = jnp.array([0.0, 1.0, 50.0])
    gb = jax.tree_util.tree_map(lambda x: jnp.stack([x] * 3, axis=-1), g)
    gb = dataclasses.replace(gb, beta=betas, K_d=gb.K_d * jnp.array([1.0, 2.0, 3.0]))
    mb = margins(gb, paper_nominal.M_hat)
    for i in range(3):
        gi = jax.tree_util.tree_map(lambda x: x[..., i], gb)
        mi = margins(gi, paper_nominal.M_hat)
        np.testing.assert_allclose([mb.m_1[i], mb.m_2[i], mb.m_3[i], mb.r_star[i]],
                                   [mi.m_1, mi.m_2, mi.m_3, mi.r_star], rtol=1e-12)
    dr = jax.grad(lambda b: stability.margins(dataclasses.replace(g, beta=b), paper_nominal.M_hat,
                                              softness=0.01).r_star)(jnp.asarray(5.0))
    assert np.isfinite(dr) and dr > 0                 # larger β enlarges r*
