"""The inverse-kinematics planner of S3: its reference configuration tracks the tip reference."""

import jax
import jax.numpy as jnp
import numpy as np

import uvms_jax as u
from uvms_jax import ik, kinematics, scenarios
from uvms_jax.controllers.base import Measurement
from uvms_jax.io import preset_spec, q0_of

TIP_TOL = 2e-3    # m: closed-loop IK with K_tip = 2/s lags a 1.5 m, 0.02 Hz sinusoid by ~ v/K


def test_ik_reference_tracks_tip_and_holds_attitude():
    m = u.load_preset()
    q0 = jnp.asarray(q0_of(preset_spec(m.name)))
    scn = scenarios.make("S3")
    x0 = scenarios.initial_state(scn, q0)
    _, ptip0 = kinematics.end_effector_pose(m, x0)
    planner, params = ik.make(), ik.IKParams.default(q0)
    meas = Measurement(x0, jnp.zeros(m.nv))
    ps = planner.init(params, m, meas, scenarios.reference(scn, 0.0, q0), scenarios.tip_reference(scn, 0.0, ptip0))

    def body(ps, t):
        ref = scenarios.reference(scn, t, q0)
        tr = scenarios.tip_reference(scn, t, ptip0)
        r, ps = planner.step(params, ps, m, meas, ref, tr, 0.01)
        _, pt = kinematics.end_effector_pose(m, u.State(r.p, r.quat, r.nu, r.q, r.qd))
        return ps, (jnp.linalg.norm(pt - tr.p), r.quat, r.nu, r.p_dot)

    _, (err, quat, nu, p_dot) = jax.jit(lambda ps: jax.lax.scan(body, ps, jnp.arange(1000) * 0.01))(ps)
    assert float(err.max()) < TIP_TOL, float(err.max())
    # the vehicle attitude is held: quaternion stays at the (level) reference, ω_r = 0
    assert np.allclose(np.asarray(quat), np.asarray(x0.quat), atol=1e-9)
    assert float(jnp.abs(nu[:, 3:]).max()) < 1e-9
    # both the vehicle and the arm take part in the motion (weighted pseudo-inverse)
    assert float(jnp.abs(p_dot).max()) > 1e-3


def test_tip_jacobian_equals_the_body_jacobian_construction():
    """The geometric tip Jacobian equals I_R_n [I, −S(tool_p)] J_n from the link body
    Jacobians (an independent construction), and its columns are ∂ṗ_tip/∂ζ."""
    from uvms_jax import spatial as sp
    m = u.load_preset()
    rng = np.random.default_rng(3)
    quat = rng.normal(size=4)
    x = u.State.make(p=rng.normal(size=3), quat=quat / np.linalg.norm(quat), nu=np.zeros(6),
                     q=rng.normal(size=m.n_joints), qd=np.zeros(m.n_joints))
    p_tip, J = ik._tip_jacobian(m, x)
    R_list, p_list = kinematics.link_poses(m, x)
    J_n = kinematics.link_jacobians(m, x)[-1]
    lin = J_n[:3] - sp.matmul(sp.skew(m.arm.tool_p), J_n[3:])
    ref = np.asarray(R_list[-1]) @ np.asarray(lin)
    np.testing.assert_allclose(np.asarray(J), ref, atol=1e-12)
    # ṗ_tip along a random ζ: the time derivative of the tip position (forward difference)
    zeta = rng.normal(size=m.nv)
    h = 1e-6
    R = np.asarray(sp.quat_to_rot(x.quat))
    quat_h = sp.quat_normalize(sp.quat_multiply(x.quat, sp.quat_exp(h * jnp.asarray(zeta[3:6]))))
    x2 = u.State.make(p=np.asarray(x.p) + h * R @ zeta[:3], quat=np.asarray(quat_h), nu=np.zeros(6),
                      q=np.asarray(x.q) + h * zeta[6:], qd=np.zeros(m.n_joints))
    fd = (np.asarray(kinematics.end_effector_pose(m, x2)[1]) - np.asarray(p_tip)) / h
    np.testing.assert_allclose(np.asarray(J) @ zeta, fd, rtol=1e-4, atol=1e-5)
