"""Mission health (`uvms_jax.health`): which actuators saturate, for how long, and whether a
mission settled — checked against the recorded trajectory of the same run, computed another way."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as u
from uvms_jax import health
from sweeps.columns import health_cells
from sweeps.engine.mission import build, run

MODEL = Path(__file__).parent / "models" / "phoenix_2link.toml"      # the two-link plumbing model


def two_link_model():
    return u.load_model_file(MODEL)


def test_box_limits_and_thrusters_saturate_where_the_command_passes_them():
    m = two_link_model()
    lim = np.asarray(m.actuators.tau_max)
    tau = lim * np.array([1.01, -1.01, 0.99, 0, 0, 0, -2.0, 0.5])
    sat = np.asarray(health.saturated(m, jnp.asarray(tau)))
    assert sat.tolist() == [True, True, False, False, False, False, True, False]
    assert health.actuator_names(m) == ["X", "Y", "Z", "K", "M", "N", "q1", "q2"]
    # the BlueROV2's 8 thrusters: f = T⁺ τ_v against [f_min, f_max]
    b = u.load_preset("bluerov2_heavy_alpha5")
    names = health.actuator_names(b)
    assert names[-8:] == [f"f{j}" for j in range(1, 9)] and len(names) == 6 + b.n_joints + 8
    T = np.asarray(b.actuators.allocation, np.float64)
    f_min, f_max = np.asarray(b.actuators.f_min, np.float64), np.asarray(b.actuators.f_max, np.float64)
    f = np.linalg.pinv(T) @ np.array([1.0, 0.2, 0.5, 0.0, 0.0, 0.3])     # thrusts in T's row space
    use = np.where(f > 0, f / f_max, f / f_min)                          # fraction of each thrust's limit
    j = int(np.argmax(use))
    for scale, want in ((0.9, False), (1.1, True)):
        tau = np.concatenate([T @ (f * scale / use[j]), np.zeros(b.n_joints)])
        thr = np.asarray(health.saturated(b, jnp.asarray(tau, jnp.float32)))[-8:]
        assert thr[j] == want and thr.tolist() == (use * scale / use[j] > 1).tolist()


def test_settled_rule():
    h = np.array([[0, 0.09, 0.04], [0, 0.11, 0.04], [0, 0.09, 0.06]]).T     # (n_act = 1) + 2, three runs
    assert health.settled(h, np.array([False, False, False])).tolist() == [True, False, False]
    assert health.settled(h, np.array([True, False, False])).tolist() == [False, False, False]


@pytest.fixture(scope="module")
def pid_run():
    """0.4 s of S1 with the PID on the two-link model: its position loops saturate (recorded)."""
    m = build(two_link_model(), "S1", "pid", None, 0.4, jnp.float32)
    J, carry, traj = run(m, record=True)
    return m, carry, traj


def test_accumulator_counts_the_recorded_saturated_periods(pid_run):
    m, carry, traj = pid_run
    tau_cmd = np.asarray(traj.tau_cmd, np.float64)                      # (T, 6 + n)
    lim = np.asarray(m.model.actuators.tau_max, np.float64)
    counts = (np.abs(tau_cmd) > lim).sum(0)
    h = np.asarray(carry.health, np.float64)
    np.testing.assert_array_equal(h[:-2], counts)
    assert counts[:3].min() > 0 and counts[3:6].max() == 0             # x, y, z at the limit, attitude not
    # the tail maxima: the last 10 % of the periods (4 of 40)
    e = np.asarray(traj.e_pose, np.float64)[-4:]
    np.testing.assert_allclose(h[-2], np.linalg.norm(e[:, :3], axis=1).max(), rtol=1e-6)
    np.testing.assert_allclose(h[-1], np.abs(e[:, 3:]).max(), rtol=1e-6)
    cells = health_cells(h, False, 40, health.actuator_names(m.model))
    assert cells["sat_X"] == counts[0] / 40 and cells["settled"] is False      # 1 m away after 0.4 s
