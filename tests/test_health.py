"""Mission health (`uvms_jax.health`): which actuators saturate, for how long, whether a mission
settled and how far the adaptive estimate ended from the truth — checked against the recorded
trajectory of the same run, computed another way; and `uvms simulate`'s progress lines and
health outputs on the same compiled mission."""

import dataclasses
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as u
from uvms_jax import health, scenarios
from sweeps.columns import health_cells
from sweeps.engine.mission import run
from sweeps.config.job import build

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


STIFF = "[proposed]\nK_s = 20000\n"     # the proposed controller, 10x the paper's K_s: x, y, z saturate


@pytest.fixture(scope="module")
def stiff_run(tmp_path_factory):
    """0.4 s of S1 with the proposed controller at K_s = 20000 on the two-link model (recorded),
    built and run as `uvms simulate --gains FILE` runs it (its draw of seed 0), so that the
    command below reuses this compiled program: its position loops saturate."""
    gains = tmp_path_factory.mktemp("gains") / "stiff.toml"
    gains.write_text(STIFF)
    m = build(two_link_model(), "S1", "proposed", str(gains), 0.4, jnp.float32)
    J, carry, traj = run(m, record=True, dist=scenarios.draw(m.scenario, jax.random.PRNGKey(0), None))
    return m, carry, traj, gains


def test_accumulator_counts_the_recorded_saturated_periods(stiff_run):
    m, carry, traj, _ = stiff_run
    tau_cmd = np.asarray(traj.tau_cmd, np.float64)                      # (T, 6 + n)
    lim = np.asarray(m.model.actuators.tau_max, np.float64)
    counts = (np.abs(tau_cmd) > lim).sum(0)
    h = np.asarray(carry.health, np.float64)
    np.testing.assert_array_equal(health.saturation_fraction(h, 40) * 40, counts)
    assert counts[:3].min() > 0 and counts[3:6].max() == 0             # x, y, z at the limit, attitude not
    # the tail maxima: the last 10 % of the periods (4 of 40)
    e = np.asarray(traj.e_pose, np.float64)[-4:]
    np.testing.assert_allclose(h[-2], np.linalg.norm(e[:, :3], axis=1).max(), rtol=1e-6)
    np.testing.assert_allclose(h[-1], np.abs(e[:, 3:]).max(), rtol=1e-6)
    cells = health_cells(h, False, 40, health.actuator_names(m.model))
    assert cells["sat_X"] == counts[0] / 40 and cells["settled"] is False      # 1 m away after 0.4 s


def _restoring_numpy(model, q):
    """Θ_g = [B − W, W r_g − B r_b] of the UVMS at joint angles q by a NumPy chain of the link
    frames (R_i = R_i−1 joint_R_i Rz(q_i), p_i = p_i−1 + R_i−1 joint_p_i; every joint turns about z)."""
    f = lambda x: np.asarray(x, np.float64)
    v, arm, g, rho = model.vehicle, model.arm, float(model.gravity), float(model.rho)
    R, p = np.eye(3), np.zeros(3)
    bodies = [(float(v.weight), f(v.com), rho * g * float(v.volume), f(v.cob))]
    for i in range(model.n_joints):
        c, s_ = np.cos(q[i]), np.sin(q[i])
        p = p + R @ f(arm.joint_p[i])
        R = R @ f(arm.joint_R[i]) @ np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]])
        bodies.append((float(arm.mass[i]) * g, p + R @ f(arm.com[i]), rho * g * float(arm.volume[i]),
                       p + R @ f(arm.cob[i])))
    return np.r_[sum(B - W for W, _, B, _ in bodies), sum(W * r_g - B * r_b for W, r_g, B, r_b in bodies)]


def test_estimate_error_is_the_final_estimate_against_the_truth(stiff_run):
    """The estimate rows: θ̃ = Θ̂_g at the end (the last recorded controller state) less Θ_g of the
    whole UVMS at the final joint angles (NumPy), and its drift from the definition with the final
    attitude's down axis k; drifted iff drift > DRIFT_TOL. Without the arm the truth is the
    vehicle's `restoring_params`, which tests/test_controllers.py checks against the bias forces."""
    from uvms_jax.controllers import common
    m, carry, traj, _ = stiff_run
    model = m.model
    assert model.joint_axes_z
    q_T = np.asarray(carry.state.q, np.float64)
    truth = _restoring_numpy(model, q_T)
    bare = dataclasses.replace(model, arm=dataclasses.replace(model.arm, mass=model.arm.mass * 0,
                                                              volume=model.arm.volume * 0))
    np.testing.assert_allclose(_restoring_numpy(bare, q_T), np.asarray(common.restoring_params(bare)), atol=0.1)
    theta_hat = np.asarray(traj.ctrl.vehicle.theta_hat, np.float64)[-1]
    np.testing.assert_array_equal(theta_hat, np.asarray(carry.ctrl.vehicle.theta_hat, np.float64))
    err, drift = (np.asarray(x, np.float64) for x in health.estimate_error(carry.health))
    np.testing.assert_allclose(err, theta_hat - truth, rtol=1e-5, atol=0.1)      # float32: B − W of ~5e4 N
    w, x, y, z = np.asarray(carry.state.quat, np.float64)
    k = np.array([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)])   # Rᵀ e_z, R body -> NED
    W = float(model.vehicle.weight) + float(model.gravity) * float(np.sum(model.arm.mass))
    want = max(abs(err[0]) / max(abs(truth[0]), 0.01 * W),
               np.linalg.norm(np.cross(k, err[1:])) / max(np.linalg.norm(np.cross(k, truth[1:])), 0.01 * W))
    assert float(drift) == pytest.approx(want, rel=1e-5) and drift > 0
    cells = health_cells(carry.health, False, 40, health.actuator_names(model), adaptive=True)
    assert cells["theta_error_1"] == pytest.approx(err[0]) and cells["theta_drifted"] == (drift > health.DRIFT_TOL)
    assert "theta_drift" not in health_cells(carry.health, False, 40, health.actuator_names(model))


def test_switch_estimate_is_the_acting_members():
    """In a `controllers.switch` the estimate acts where its member does (the rows of another
    member's lanes stay as a run of that controller alone leaves them: tests/test_table.py); a
    controller state without Θ̂_g has none."""
    from uvms_jax.controllers import common, proposed, switch
    th = jnp.arange(1.0, 5.0)
    member = proposed.State(theta_hat=th, h=jnp.zeros(6), h_rate=jnp.zeros(6), nu_a_prev=jnp.zeros(6),
                            started=jnp.zeros(()))
    ctrl = common.Combined(vehicle=(jnp.zeros(6), member), joints=None)
    for index in (1, 0):
        gains = common.Combined(vehicle=switch.Gains(index=jnp.asarray(index), members=(None, None)), joints=None)
        theta_hat, acting = health.estimate(gains, ctrl)
        np.testing.assert_array_equal(theta_hat, th)
        assert bool(acting) == (index == 1)
    assert health.estimate(common.Combined(vehicle=None, joints=None), common.Combined(vehicle=jnp.zeros(6),
                                                                                        joints=None)) is None


def test_simulate_says_what_it_compiles_and_reports_the_estimate(capsys, monkeypatch, tmp_path, stiff_run):
    """`uvms simulate` (the fixture's compiled mission; figures left out): a phase line before
    the mission and one after with its elapsed time; metrics.json holds the estimate's health
    (the accumulator's), the manifest its tolerance; --quiet prints nothing."""
    import json
    from sweeps.cli import main
    from sweeps.commands import simulate
    m, carry, _, gains = stiff_run
    monkeypatch.setattr(simulate, "_plots", lambda *a: None)
    argv = ["simulate", "--model", str(MODEL), "--scenario", "S1", "--controller", "proposed", "--gains", str(gains),
            "--duration", "0.4"]
    assert main(argv + ["--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out.splitlines()
    what = "phoenix_2link S1 proposed, 40 periods: compiling and running the mission"
    assert any(line.startswith(f"  {what} (") and line.endswith(" ...") for line in out), out
    assert any(re.fullmatch(rf"  {re.escape(what)}: done in \d+\.\d s( \(.*\))?", line) for line in out), out
    met = json.loads((tmp_path / "a" / "metrics.json").read_text())
    want = health_cells(carry.health, False, 40, health.actuator_names(m.model), adaptive=True)
    assert {k: met[k] for k in want} == pytest.approx(want)
    assert met["units"]["theta_error_1"].startswith("N (") and isinstance(met["theta_drifted"], bool)
    man = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert man["drift_tolerance"]["drift"] == health.DRIFT_TOL
    assert main(argv + ["--out", str(tmp_path / "b"), "--quiet"]) == 0
    assert capsys.readouterr().out == ""
