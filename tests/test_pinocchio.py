"""Rigid-body terms against Pinocchio on the same model (the exported URDF).

On `uvms_jax.dry(model)` (vacuum, gravity only) our CRBA, RNEA bias forces and ABA must
match Pinocchio's `crba`, `rnea(q, v, 0)` and `aba` with a free-flyer root, at random
states. Pinocchio's free-flyer configuration is [x, y, z, qx, qy, qz, qw] (scalar last)
and its velocity [v_local, ω_local] equals our ν (body frame, linear first); the world
is our NED frame, so gravity is [0, 0, +g].
"""

import numpy as np
import pytest

import uvms_jax as u
from uvms_jax.io import PRESETS
from uvms_jax.urdf_export import export_urdf

import pinocchio as pin             # in the [test] extra: a missing install fails, not skips

N_STATES = 20
# float64 round-off through a 13-body recursion on bodies of 5 t next to links of 20 kg:
# differences are ~1e-14 relative; 1e-9 leaves room without hiding a convention error
# (those show up at 1e-3 or worse).
REL_TOL = 1e-9
AVAILABLE = list(PRESETS)          # every shipped preset: a missing data file fails, not skips


def _rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.mark.parametrize("preset", AVAILABLE)
def test_dynamics_match_pinocchio(preset, tmp_path):
    model = u.load_preset(preset)
    path = tmp_path / f"{preset}.urdf"
    export_urdf(model, path)
    pm = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    pm.gravity.linear = np.array([0.0, 0.0, float(model.gravity)])
    pd = pm.createData()
    n = model.n_joints
    assert pm.nq == 7 + n and pm.nv == 6 + n
    # joint order: ours joint_1..joint_n must be Pinocchio's velocity indices 6..5+n
    for i in range(n):
        jid = pm.getJointId(f"joint_{i + 1}")
        assert jid < pm.njoints and pm.joints[jid].idx_v == 6 + i and pm.joints[jid].idx_q == 7 + i

    dry = u.dry(model)
    rng = np.random.default_rng(1234)
    quat = rng.normal(size=(N_STATES, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    p = rng.normal(scale=5.0, size=(N_STATES, 3))
    nu = rng.normal(size=(N_STATES, 6))
    q = rng.uniform(-np.pi, np.pi, size=(N_STATES, n))
    qd = rng.normal(size=(N_STATES, n))
    tau_scale = np.where(np.isfinite(np.asarray(model.actuators.tau_max)), np.asarray(model.actuators.tau_max), 1e3)
    tau = rng.uniform(-1, 1, size=(N_STATES, 6 + n)) * tau_scale

    # eager, batch on trailing axes (the library's layout): far cheaper than compiling
    states = u.State(p=p.T, quat=quat.T, nu=nu.T, q=q.T, qd=qd.T)
    dry_b = u.broadcast_model(dry, 1)
    M_all = np.moveaxis(np.asarray(u.mass_matrix(dry_b, states)), -1, 0)
    h_all = np.asarray(u.bias_forces(dry_b, states)).T
    a_all = np.asarray(u.forward_dynamics(dry_b, states, tau.T)).T

    worst = {"M": 0.0, "h": 0.0, "aba": 0.0}
    for k in range(N_STATES):
        w, x, y, z = quat[k]
        qp = np.concatenate([p[k], [x, y, z, w], q[k]])
        vp = np.concatenate([nu[k], qd[k]])
        Mu = pin.crba(pm, pd, qp).copy()
        Mp = np.triu(Mu) + np.triu(Mu, 1).T
        hp = pin.rnea(pm, pd, qp, vp, np.zeros(pm.nv)).copy()
        ap = pin.aba(pm, pd, qp, vp, tau[k]).copy()
        worst["M"] = max(worst["M"], _rel(M_all[k], Mp))
        worst["h"] = max(worst["h"], _rel(h_all[k], hp))
        worst["aba"] = max(worst["aba"], _rel(a_all[k], ap))
    msg = f"{preset}: worst relative errors vs Pinocchio over {N_STATES} states: " + ", ".join(
        f"{k} {v:.2e}" for k, v in worst.items())
    print("\n" + msg)
    assert max(worst.values()) <= REL_TOL, msg
