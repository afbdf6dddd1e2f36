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
