"""Sanity values of the three shipped presets against docs/models.md §2-§5.

Reference numbers come from docs/models.md (a numpy re-implementation of Simurv's recursion
for Phoenix and Romeo, hand-derived values for BlueROV2 + Alpha 5). Tolerances:

* restoring vector tau_n = g(q) at rest: independent of the added-mass form, so it must
  match to the printed digits (5 significant digits -> rtol 2e-4, atol 1e-3 N / N m);
* joint diagonal of M: the joint rows see the link inertias and link added mass only,
  identical in our Kirchhoff form and Simurv's; printed to 6 digits -> rtol 1e-4;
* vehicle diagonal of M: Phoenix's M_RB + M_A differs from Simurv's constant M_v by up to
  0.07 % (docs/models.md §2.1) -> rtol 1e-3; Romeo's M_v is reproduced exactly -> rtol 1e-5;
* full-matrix tables are printed to 4 significant digits -> rtol 1e-3 plus an atol of
  half a unit in the 4th digit of the largest entry in that block.
"""
import dataclasses

import jax
import numpy as np
import pytest

import uvms_jax
from uvms_jax import io
from uvms_jax.types import vehicle_mass_matrix

D2R = np.pi / 180.0
# the shipped presets, named here (not read from io.PRESETS): a preset that is dropped from
# the registry or whose file does not load fails these tests; none is skipped
SHIPPED = ("phoenix_smart3s", "romeo_maris", "bluerov2_heavy_alpha5")


@pytest.fixture(scope="module")
def models():
    return {name: uvms_jax.load_preset(name) for name in SHIPPED}


def _rest(model, q):
    s = uvms_jax.State.make(q=np.asarray(q, float))
    return np.asarray(uvms_jax.bias_forces(model, s)), np.asarray(uvms_jax.mass_matrix(model, s))


def _rot(axis, q):
    k = np.asarray(axis, float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(q) * K + (1 - np.cos(q)) * K @ K


def _fk(model, q):
    """End-effector pose in B (= inertial at eta = 0), and the arm-base pose, from the
    model leaves (joint_R, joint_p, axis, tool_R, tool_p) only."""
    a = model.arm
    R, p = np.eye(3), np.zeros(3)
    for i in range(model.n_joints):
        p = p + R @ np.asarray(a.joint_p[i])
        R = R @ np.asarray(a.joint_R[i]) @ _rot(a.axis[i], q[i])
    p = p + R @ np.asarray(a.tool_p)
    return R @ np.asarray(a.tool_R), p


# --- every preset -------------------------------------------------------------------

def test_all_presets_load_and_are_finite(models):
    assert set(io.PRESETS) == set(SHIPPED)
    joints = {"phoenix_smart3s": 6, "romeo_maris": 7, "bluerov2_heavy_alpha5": 4}
    for name, m in models.items():
        assert m.name == name
        assert m.n_joints == joints[name]
        for leaf in jax.tree_util.tree_leaves(m):
            assert np.all(np.isfinite(np.asarray(leaf))), name


@pytest.mark.parametrize("name", SHIPPED)
def test_mass_matrix_spd_at_q0(models, name):
    m = models[name]
    q0 = io.q0_of(io.preset_spec(name))
    _, M = _rest(m, q0)
    assert M.shape == (m.nv, m.nv)
    np.testing.assert_allclose(M, M.T, atol=1e-12 * np.abs(M).max())
    assert np.linalg.eigvalsh(M)[0] > 0


@pytest.mark.parametrize("name", ["romeo_maris", "bluerov2_heavy_alpha5"])
def test_q0_within_joint_limits(name):
    links = io.preset_spec(name)["arm"]["link"]
    for l in links:
        assert l["notes"]["q_min"] <= l["q0"] <= l["notes"]["q_max"]


# --- Phoenix + Smart 3S -------------------------------------------------------------

PHX_Q = {"q0": np.zeros(6), "qnom": np.array([0, -45, 0, 0, 0, 0]) * D2R,
         "q45": np.array([0, -45, -45, 0, 0, 0]) * D2R}
PHX_TAU = {"q0": [0, 0, -823.43, 20.429, 645.95, 0, 0, 482.97, 58.527, 0, 0, 0],
           "qnom": [0, 0, -823.43, 20.429, 626.02, 0, 0, 463.05, 162.92, 14.445, -5.4021, 0]}
PHX_DIAG = {
    "q0": [6481.65, 10013.79, 23680.19, 5035.10, 50202.41, 20952.06,
           262.059, 252.172, 89.7674, 18.1785, 9.32168, 3.4],
    "qnom": [6479.83, 10013.79, 23682.01, 5356.30, 50513.86, 20945.90,
             255.896, 252.172, 89.7674, 18.1785, 9.32168, 3.4],
    "q45": [6466.30, 10013.79, 23695.54, 5479.94, 50674.72, 20976.20,
            286.195, 299.959, 89.7674, 18.1785, 9.32168, 3.4]}
# derived as docs/models.md §5.1 (4 significant digits): joint block of the full M at q_nominal
PHX_MQQ = [[255.9, 0.1878, -1.962, -12.85, 0.1375, -2.404],
           [0.1878, 252.2, 99.07, 3.324, 8.272, 0],
           [-1.962, 99.07, 89.77, 3.324, 8.272, 0],
           [-12.85, 3.324, 3.324, 18.18, -0.1945, 3.4],
           [0.1375, 8.272, 8.272, -0.1945, 9.322, 0],
           [-2.404, 0, 0, 3.4, 0, 3.4]]


@pytest.mark.parametrize("cfg", ["q0", "qnom"])
def test_phoenix_restoring(models, cfg):
    tau, _ = _rest(models["phoenix_smart3s"], PHX_Q[cfg])
    np.testing.assert_allclose(tau, PHX_TAU[cfg], rtol=2e-4, atol=1e-3)


@pytest.mark.parametrize("cfg", ["q0", "qnom", "q45"])
def test_phoenix_mass_matrix_diagonal(models, cfg):
    _, M = _rest(models["phoenix_smart3s"], PHX_Q[cfg])
    d, ref = np.diag(M), np.array(PHX_DIAG[cfg])
    np.testing.assert_allclose(d[6:], ref[6:], rtol=1e-4)
    np.testing.assert_allclose(d[:6], ref[:6], rtol=1e-3)   # M_RB + M_A vs Simurv's M_v


def test_phoenix_mass_matrix_joint_block_and_eigenvalue(models):
    _, M = _rest(models["phoenix_smart3s"], PHX_Q["qnom"])
    np.testing.assert_allclose(M[6:, 6:], PHX_MQQ, rtol=1e-3, atol=0.05)
    np.testing.assert_allclose(np.linalg.eigvalsh(M)[0], 2.646, rtol=1e-3)


def test_phoenix_end_effector(models):
    R, p = _fk(models["phoenix_smart3s"], PHX_Q["q0"])
    np.testing.assert_allclose(p, [0.870, -0.113, 0.787], atol=5e-4)
    np.testing.assert_allclose(R, np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    _, p = _fk(models["phoenix_smart3s"], PHX_Q["qnom"])
    np.testing.assert_allclose(p, [1.16328, -0.113, 1.50495], atol=1e-5)


# --- Romeo + MARIS --------------------------------------------------------------------

ROM_Q = {"theta0": np.array([0, 40, 0, -10, 0, -15, 0]) * D2R,
         "qnom": np.array([0, 45, 0, 0, 0, 0, 0]) * D2R, "zero": np.zeros(7)}
ROM_TAU = {"theta0": [0, 0, 157.93, 0, 23.665, 0, 0, 23.665, 0, 6.0302, 0, 0.51052, 0],
           "qnom": [0, 0, 157.93, 0, 28.600, 0, 0, 28.600, 0, 9.2007, 0, 1.3948, 0],
           "zero": [0, 0, 157.93, 0, 0, 0] + [0] * 7}
ROM_DIAG = {
    "theta0": [741.320, 943.969, 1034.768, 137.392, 139.568, 96.3615,
               3.36146, 9.77818, 0.124763, 2.02741, 0.0224530, 0.0969720, 0.0027],
    "qnom": [739.361, 943.969, 1036.728, 133.846, 136.499, 98.0518,
             5.05181, 10.0325, 0.0336600, 2.05869, 0.0165600, 0.0969720, 0.0027],
    "zero": [743.969, 943.969, 1032.120, 144.935, 144.935, 93.0565,
             0.0564600, 10.0325, 0.0336600, 2.05869, 0.0165600, 0.0969720, 0.0027]}
ROM_EE = {"theta0": [0.52407, 0, 1.55162], "qnom": [0.70711, 0, 1.42011], "zero": [0, 0, 1.713]}
# derived as docs/models.md §5.1: full M of Romeo + MARIS at theta0 (4 significant digits)
ROM_M = np.array([
    [741.3, 0, -3.937, 0, 40.37, 0, 0, 11.95, 0, 4.149, 0, 0.4433, 0],
    [0, 944.0, 0, -42.00, 0, 8.598, 8.598, 0, -0.9283, 0, -0.1188, 0, 0],
    [-3.937, 0, 1035, 0, -10.73, 0, 0, -7.922, 0, -2.072, 0, -0.1188, 0],
    [0, -42.00, 0, 137.4, 0, -10.77, -10.77, 0, 1.361, 0, 0.197, 0, 6.988e-4],
    [40.37, 0, -10.73, 0, 139.6, 0, 0, 18.30, 0, 6.911, 0, 0.7768, 0],
    [0, 8.598, 0, -10.77, 0, 96.36, 3.361, 0, -0.4236, 0, -0.0491, 0, 2.608e-3],
    [0, 8.598, 0, -10.77, 0, 3.361, 3.361, 0, -0.4236, 0, -0.0491, 0, 2.608e-3],
    [11.95, 0, -7.922, 0, 18.30, 0, 0, 9.778, 0, 3.953, 0, 0.4608, 0],
    [0, -0.9283, 0, 1.361, 0, -0.4236, -0.4236, 0, 0.1248, 0, 0.03459, 0, 2.447e-3],
    [4.149, 0, -2.072, 0, 6.911, 0, 0, 3.953, 0, 2.027, 0, 0.2832, 0],
    [0, -0.1188, 0, 0.197, 0, -0.0491, -0.0491, 0, 0.03459, 0, 0.02245, 0, 2.608e-3],
    [0.4433, 0, -0.1188, 0, 0.7768, 0, 0, 0.4608, 0, 0.2832, 0, 0.09697, 0],
    [0, 0, 0, 6.988e-4, 0, 2.608e-3, 2.608e-3, 0, 2.447e-3, 0, 2.608e-3, 0, 2.7e-3]])


def test_romeo_vehicle_total_inertia_exact(models):
    """M_RB + M_A of the vehicle reproduces Simurv's total M_v = diag(700, ..., 93)."""
    Mv = np.asarray(vehicle_mass_matrix(models["romeo_maris"]))
    np.testing.assert_allclose(Mv, np.diag([700.0, 900.0, 1000.0, 93.0, 93.0, 93.0]), atol=1e-10)
    assert np.linalg.eigvalsh(np.asarray(models["romeo_maris"].vehicle.added_mass))[0] > 0


@pytest.mark.parametrize("cfg", ["theta0", "qnom", "zero"])
def test_romeo_restoring(models, cfg):
    tau, _ = _rest(models["romeo_maris"], ROM_Q[cfg])
    np.testing.assert_allclose(tau, ROM_TAU[cfg], rtol=2e-4, atol=1e-3)
    np.testing.assert_allclose(tau[2], 157.928, atol=1e-3)      # §5.3: +157.928 N net buoyant


@pytest.mark.parametrize("cfg", ["theta0", "qnom", "zero"])
def test_romeo_mass_matrix_diagonal(models, cfg):
    _, M = _rest(models["romeo_maris"], ROM_Q[cfg])
    np.testing.assert_allclose(np.diag(M), ROM_DIAG[cfg], rtol=1e-5, atol=1e-7)
    assert 0.00215 < np.linalg.eigvalsh(M)[0] < 0.00232           # §5.1: 0.00218-0.00229


def test_romeo_full_mass_matrix(models):
    _, M = _rest(models["romeo_maris"], ROM_Q["theta0"])
    np.testing.assert_allclose(M[:6, :6], ROM_M[:6, :6], rtol=1e-3, atol=0.05)
    np.testing.assert_allclose(M[:6, 6:], ROM_M[:6, 6:], rtol=1e-3, atol=5e-3)
    np.testing.assert_allclose(M[6:, 6:], ROM_M[6:, 6:], rtol=1e-3, atol=5e-4)


@pytest.mark.parametrize("cfg", ["theta0", "qnom", "zero"])
def test_romeo_end_effector(models, cfg):
    _, p = _fk(models["romeo_maris"], ROM_Q[cfg])
    np.testing.assert_allclose(p, ROM_EE[cfg], atol=1e-5)


def test_romeo_q0_is_dh_theta_column():
    np.testing.assert_allclose(io.q0_of(io.preset_spec("romeo_maris")), ROM_Q["theta0"], atol=1e-15)


# --- BlueROV2 Heavy + Alpha 5 ---------------------------------------------------------

BLUE = "bluerov2_heavy_alpha5"
# docs/models.md §4.2, T (6x8)
BLUE_T = [[0.70711, 0.70711, -0.70711, -0.70711, 0, 0, 0, 0],
          [-0.70711, 0.70711, -0.70711, 0.70711, 0, 0, 0, 0],
          [0, 0, 0, 0, -1, 1, 1, -1],
          [0.060104, -0.060104, 0.060104, -0.060104, -0.218, -0.218, 0.218, 0.218],
          [0.060104, 0.060104, -0.060104, -0.060104, 0.12, -0.12, 0.12, -0.12],
          [-0.18879, 0.18879, 0.18879, -0.18879, 0, 0, 0, 0]]
# §4.4 m3_inline (base link) and §4.5 mount, to undo / redo the folding independently
BASE_M, BASE_C = 0.341, np.array([-0.075, -0.006, -0.003]) + np.array([0.19, 0.0, 0.12])
BASE_I = 1e-6 * np.array([[83.66, 14.45, -38.27], [14.45, 998.81, 3.14], [-38.27, 3.14, 1003.60]])
BASE_V = 2.02e-4
# §5.5 jaws_base in the arm-base frame
BLUE_JAWS = [((0, 0, 0, 0), (-0.08, 0, 0.03445)),
             ((3.1, 0.7, 0.4, 2.1), (0.12397, -0.00516, 0.09437)),
             ((np.pi, np.pi / 2, np.pi / 2, 0), (0.1853, 0, 0.21975))]


def test_bluerov_thruster_allocation(models):
    m = models[BLUE]
    np.testing.assert_allclose(np.asarray(m.actuators.allocation), BLUE_T, atol=1e-4)
    assert np.linalg.matrix_rank(np.asarray(m.actuators.allocation)) == 6
    np.testing.assert_allclose(np.asarray(m.actuators.f_min), -40.03)
    np.testing.assert_allclose(np.asarray(m.actuators.f_max), 49.95)


def test_bluerov_hull_alone_mass_matrix():
    """Undo the base-link folding (§4.1 hull numbers) and check the hull's M at the origin."""
    spec = io.preset_spec(BLUE)
    spec.pop("arm")
    v = spec["vehicle"]
    v.update(mass=13.5, com=[0.0, 0.0, 0.0], inertia_origin=[0.26, 0.23, 0.37],
             volume=0.0134, cob=[0.0, 0.0, -0.01])
    M = np.asarray(vehicle_mass_matrix(uvms_jax.build_model(spec)))
    np.testing.assert_allclose(np.diag(M), [19.857, 20.621, 32.186, 0.44651, 0.36544, 0.59150],
                               rtol=5e-5)
    ref_off = np.zeros((6, 6))
    ref_off[0, 4] = ref_off[4, 0] = -0.063567
    ref_off[1, 3] = ref_off[3, 1] = 0.071206
    np.testing.assert_allclose(M - np.diag(np.diag(M)), ref_off, atol=1e-9)


def test_bluerov_base_link_folded_into_vehicle(models):
    """Folded vehicle = hull (§4.1) + m3_inline rigid body at r_B0_B (§4.4, §4.5)."""
    veh = models[BLUE].vehicle
    m = 13.5 + BASE_M
    np.testing.assert_allclose(float(veh.mass), m, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(veh.com), BASE_M * BASE_C / m, atol=1e-11)
    I_o = np.diag([0.26, 0.23, 0.37]) + BASE_I + BASE_M * (BASE_C @ BASE_C * np.eye(3) - np.outer(BASE_C, BASE_C))
    c = np.asarray(veh.com)
    I_o_model = np.asarray(veh.inertia) + float(veh.mass) * (c @ c * np.eye(3) - np.outer(c, c))
    np.testing.assert_allclose(I_o_model, I_o, atol=1e-9)
    np.testing.assert_allclose(float(veh.volume), 0.0134 + BASE_V, rtol=1e-12)
    np.testing.assert_allclose(float(veh.volume) * np.asarray(veh.cob),
                               0.0134 * np.array([0, 0, -0.01]) + BASE_V * BASE_C, atol=1e-12)


def test_bluerov_net_weight(models):
    """§5.3: 9.60 N net heavy with KOL volumes, jaw included (hull 0.98 N + arm 8.62 N)."""
    m = models[BLUE]
    for q in ([0.0] * 4, io.q0_of(io.preset_spec(BLUE))):
        tau, _ = _rest(m, q)
        np.testing.assert_allclose(tau[2], -9.60, atol=5e-3)
        # joint e rotates about the vertical axis of the level arm base: no gravity torque
        np.testing.assert_allclose(tau[6], 0.0, atol=1e-12)
    arm_mass = float(np.sum(np.asarray(m.arm.mass))) + BASE_M
    arm_vol = float(np.sum(np.asarray(m.arm.volume))) + BASE_V
    np.testing.assert_allclose(arm_mass, 1.462, atol=1e-12)
    np.testing.assert_allclose(arm_vol, 5.83e-4, atol=1e-12)


@pytest.mark.parametrize("q, ref", BLUE_JAWS)
def test_bluerov_alpha5_forward_kinematics(models, q, ref):
    m = models[BLUE]
    _, p = _fk(m, np.asarray(q, float))
    np.testing.assert_allclose(p - np.array([0.19, 0.0, 0.12]), ref, atol=2e-5)


def test_bluerov_mass_matrix_q0(models):
    m = models[BLUE]
    q0 = io.q0_of(io.preset_spec(BLUE))
    _, M = _rest(m, q0)
    # the translational block is the folded vehicle's plus the links' (rigid: each link's mass
    # times I, as the links translate with the vehicle; added mass: computed without it)
    rigid = dataclasses.replace(m, arm=dataclasses.replace(m.arm, added_mass=0 * m.arm.added_mass))
    _, M_rigid = _rest(rigid, q0)
    Mv = np.asarray(vehicle_mass_matrix(m))
    np.testing.assert_allclose(M_rigid[:3, :3] - Mv[:3, :3], float(np.sum(np.asarray(m.arm.mass))) * np.eye(3),
                               atol=1e-10)
    # joint inertias are of the order of the links' m d^2 (1e-4 .. 3e-2 kg m^2)
    assert np.all((np.diag(M)[6:] > 5e-5) & (np.diag(M)[6:] < 0.05))
