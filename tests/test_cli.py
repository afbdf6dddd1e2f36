"""The `uvms` command line: outputs of each command, and bad input -> exit 2 with one line."""

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import check_manifest_is_printed_job

from sweeps.cli import main

MODEL = str(Path(__file__).parent / "models" / "phoenix_2link.toml")   # plumbing: the two-link test model


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("argv, needle", [
    (["simulate", "--preset", "nope"], "unknown preset 'nope'"),
    (["simulate", "--duration", "-1"], "--duration must be a positive number"),
    (["simulate", "--duration", "nan"], "--duration must be a positive number"),
    (["bench", "--substeps", "0"], "--substeps must be >= 1"),
    (["bench", "--integrator", "leapfrog"], "invalid choice"),
    (["simulate", "--bogus"], "unrecognized arguments"),
    (["bench", "--batches", "0"], "--batches needs positive integers"),
    (["bench", "--batches", "a,b"], "--batches must be comma-separated integers"),
    (["bench", "--dtypes", "float16"], "unknown dtype"),
    (["export-urdf"], "needs --out"),
    (["simulate", "--preset", "phoenix_smart3s", "--model", "x.toml"], "not both"),
    (["simulate", "--model", "/nonexistent/model.toml"], "no such file"),
])
def test_bad_input_exits_2_with_one_line(capsys, argv, needle):
    rc, out, err = run(capsys, *argv)
    assert rc == 2
    lines = [l for l in err.splitlines() if l.strip()]
    assert len(lines) == 1 and needle in lines[0], err
    assert "Traceback" not in err


def test_malformed_model_file_exits_2(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\nmass = -3\n")
    rc, _, err = run(capsys, "simulate", "--model", str(bad), "--duration", "0.05")
    assert rc == 2 and "mass: must be > 0" in err
    bad.write_text("[vehicle\nmass = 3\n")
    rc, _, err = run(capsys, "simulate", "--model", str(bad), "--duration", "0.05")
    assert rc == 2 and "malformed TOML" in err


def test_simulate_writes_outputs(capsys, tmp_path):
    rc, out, err = run(capsys, "simulate", "--model", MODEL, "--scenario", "S1", "--controller", "proposed",
                       "--duration", "0.2", "--out", str(tmp_path), "--quiet")
    assert rc == 0, err
    met = json.loads((tmp_path / "metrics.json").read_text())
    traj = np.load(tmp_path / "trajectory.npz")
    assert traj["p"].shape == (20, 3) and traj["q"].shape == (20, 2) and traj["tau_applied"].shape == (20, 8)
    assert traj["theta_hat"].shape == (20, 4)
    # J1 is the integral of |e_x| over the recorded samples (left Riemann sum, dt = 0.01)
    assert met["J1"] == pytest.approx(np.sum(np.abs(traj["e_pose"][:, 0])) * 0.01, rel=1e-4)
    for fig in ("tracking.png", "errors_forces.png", "adaptive_parameters.png"):
        assert (tmp_path / fig).stat().st_size > 10_000
    man = json.loads((tmp_path / "manifest.json").read_text())
    assert man["versions"]["jax"] and man["model_file"] == MODEL and man["preset"] is None
    assert man["gains"]["proposed"]["K_s"] == [2000.0] * 6 and len(man["gains"]["joints"]["Kp_q"]) == 2
    job = check_manifest_is_printed_job(["simulate", "--model", MODEL, "--scenario", "S1", "--controller", "proposed",
                                         "--duration", "0.2", "--quiet"], tmp_path)
    assert job["missions"][0]["gains"] == man["gains"] and job["model"]["model_file"] == MODEL
    # health and units beside J: every key has its unit; flags are JSON booleans
    assert met["diverged"] is False and isinstance(met["settled"], bool)
    assert set(met["units"]) == set(met) - {"units"} and met["units"]["J8"] == "N s"
    assert met["units"]["sat_Z"].startswith("1 (fraction") and 0 <= met["sat_Z"] <= 1


UNC = "[uncertainty.init_pos]\nvalue = 0.1\n[uncertainty.noise_pos]\nvalue = 0.01\n"


def test_simulate_seed_draws_the_uncertainty_spreads(capsys, tmp_path):
    """--seed s with --uncertainty FILE runs the disturbance draw PRNGKey(s) of those spreads
    (as uvms sweep's seed s): the metrics equal the library's mission on that draw, not on
    another seed's. The mission is test_simulate_writes_outputs' (one compiled program)."""
    import jax
    import jax.numpy as jnp
    import uvms_jax
    from uvms_jax import scenarios
    from sweeps.engine.mission import run as run_mission
    from sweeps.config.job import build
    unc = tmp_path / "unc.toml"
    unc.write_text(UNC)
    rc, _, err = run(capsys, "simulate", "--model", MODEL, "--scenario", "S1", "--duration", "0.2",
                     "--uncertainty", str(unc), "--seed", "4", "--out", str(tmp_path), "--quiet")
    assert rc == 0, err
    met = json.loads((tmp_path / "metrics.json").read_text())
    man = json.loads((tmp_path / "manifest.json").read_text())
    assert man["seed"] == 4 and man["disturbance"]["init_pos"] == 0.1 and man["disturbance"]["noise_pos"] == 0.01
    m = build(uvms_jax.load_model_file(MODEL), "S1", "proposed", None, 0.2, jnp.float32)
    spec = scenarios.DisturbanceSpec(init_pos=0.1, noise_pos=0.01)
    J = {s: np.asarray(run_mission(m, record=True, dist=scenarios.draw(m.scenario, jax.random.PRNGKey(s), spec))[0],
                       float) for s in (3, 4)}
    got = [met[f"J{i}"] for i in range(1, 9)]
    assert got == pytest.approx(J[4].tolist(), rel=1e-6)
    assert got != pytest.approx(J[3].tolist(), rel=1e-3)          # the seed matters


def test_simulate_current_model_reaches_the_mission(capsys, tmp_path):
    """--current-model relative runs the mission with the relative-velocity current model:
    the library's J for that model, not the default's. The current is a drawn Gauss-Markov
    one on S1 (test_simulate_writes_outputs' program: a scenario name is static)."""
    import jax
    import jax.numpy as jnp
    import uvms_jax
    from uvms_jax import scenarios
    from sweeps.engine.mission import run as run_mission
    from sweeps.config.job import build
    (tmp_path / "unc.toml").write_text("[uncertainty.gm_sigma]\nvalue = 0.3\n")
    rc, _, err = run(capsys, "simulate", "--model", MODEL, "--scenario", "S1", "--duration", "0.2",
                     "--uncertainty", str(tmp_path / "unc.toml"), "--current-model", "relative",
                     "--out", str(tmp_path), "--quiet")
    assert rc == 0, err
    got = [json.loads((tmp_path / "metrics.json").read_text())[f"J{i}"] for i in range(1, 9)]
    assert json.loads((tmp_path / "manifest.json").read_text())["current_model"] == "relative"
    J = {}
    for c in ("relative", "fossen"):
        m = build(uvms_jax.load_model_file(MODEL), "S1", "proposed", None, 0.2, jnp.float32, c)
        dist = scenarios.draw(m.scenario, jax.random.PRNGKey(0), scenarios.DisturbanceSpec(gm_sigma=0.3))
        J[c] = np.asarray(run_mission(m, record=True, dist=dist)[0], float)
    assert got == pytest.approx(J["relative"].tolist(), rel=1e-6)
    assert got != pytest.approx(J["fossen"].tolist(), rel=1e-6)


@pytest.mark.parametrize("body, flags, needle", [
    (None, ["--seed", "1"], "--seed needs --uncertainty FILE"),
    ("[uncertainty.mass_scale]\ndist = 'uniform'\nlow = 0.9\nhigh = 1.1\n", [],
     "uvms simulate samples disturbances only; mass_scale is for uvms montecarlo"),
    ("[uncertainty.noise_pos]\ndist = 'normal'\nmean = 0\nstd = 1\n", [], "spread is given as value"),
    ("[uncertainty.noise_xyz]\nvalue = 1\n", [], "unknown quantity"),
])
def test_simulate_bad_uncertainty_exits_2(capsys, tmp_path, body, flags, needle):
    argv = ["simulate", "--model", MODEL, "--scenario", "S1", "--duration", "0.2", "--out", str(tmp_path / "o")]
    if body is not None:
        (tmp_path / "unc.toml").write_text(body)
        argv += ["--uncertainty", str(tmp_path / "unc.toml")]
    rc, _, err = run(capsys, *argv, *flags)
    lines = [l for l in err.splitlines() if l.strip()]
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err


def test_export_urdf_round_trips(capsys, tmp_path):
    import uvms_jax
    from uvms_jax import urdf
    path = tmp_path / "m.urdf"
    rc, _, err = run(capsys, "export-urdf", "--preset", "romeo_maris", "--out", str(path), "--quiet")
    assert rc == 0, err
    m = urdf.load_urdf(path)
    assert m.n_joints == 7
    ref = uvms_jax.load_preset("romeo_maris")
    assert np.allclose(m.arm.mass, ref.arm.mass) and np.allclose(m.vehicle.added_mass, ref.vehicle.added_mass)


def test_bench_writes_contract_json(capsys, tmp_path):
    rc, out, err = run(capsys, "bench", "--batches", "2", "--dtypes", "float32", "--steps", "2",
                       "--repeats", "1", "--baseline-steps", "1", "--integrator", "euler", "--out", str(tmp_path))
    assert rc == 0, err
    b = json.loads((tmp_path / "bench.json").read_text())
    assert b["device"] and b["baseline"]["steps_per_s"] > 0
    assert b["baseline"]["agreement_rel"] < 1e-10       # the two implementations agree (float64)
    row = b["results"][0]
    assert row["what"] == "plant" and row["batch"] == 2 and row["steps_per_s"] > 0 and row["compile_s"] > 0


@pytest.mark.parametrize("body, needle", [
    ('<joint name="j1" type="prismatic"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>'
     '<limit effort="1" velocity="1" lower="0" upper="1"/></joint>', "prismatic"),
    ('<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>'
     '<limit effort="1" velocity="1" lower="0" upper="1"/></joint>', "inertial"),
])
def test_bad_urdf_exits_2(capsys, tmp_path, body, needle):
    base = ('<link name="base"><inertial><mass value="10"/>'
            '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>')
    l1 = '<link name="l1"/>' if needle == "inertial" else (
        '<link name="l1"><inertial><mass value="1"/>'
        '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>')
    path = tmp_path / "bad.urdf"
    path.write_text(f'<robot name="r">{base}{l1}{body}</robot>')
    rc, _, err = run(capsys, "simulate", "--model", str(path), "--duration", "0.05")
    lines = [l for l in err.splitlines() if l.strip()]
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err


@pytest.mark.parametrize("toml, needle", [
    ("[proposed]\nK_s = [1, 2, 3]\n", "[proposed].K_s: expected 6 values"),
    ("[proposed]\nK_s = -5\n", "[proposed].K_s: gains must be >= 0"),
    ("[proposed]\nbeta = nan\n", "[proposed].beta: gains must be finite"),
    ("[proposed]\nK_q = 1\n", "[proposed].K_q: unknown gain"),
    ("[pidd]\nK1 = 1\n", "unknown table [pidd]"),
    ("[joints]\nKp_q = [1, 2]\n", "[joints].Kp_q: expected 6 values"),
    ("[proposed\n", "malformed TOML"),
])
def test_bad_gains_file_exits_2_naming_the_field(capsys, tmp_path, toml, needle):
    path = tmp_path / "gains.toml"
    path.write_text(toml)
    rc, _, err = run(capsys, "simulate", "--gains", str(path), "--duration", "0.05")
    lines = [l for l in err.splitlines() if l.strip()]
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err


@pytest.mark.parametrize("argv, needle", [
    (["simulate", "--scenario", "S9"], "unknown scenario 'S9'"),
    (["simulate", "--controller", "lqr"], "unknown controller 'lqr'"),
    (["table", "--scenarios", "S1,S7"], "unknown name 'S7'"),
    (["table", "--beta-grid", "-1"], "finite numbers >= 0"),
])
def test_bad_mission_names_exit_2(capsys, argv, needle):
    rc, _, err = run(capsys, *argv)
    assert rc == 2 and needle in err, err


def test_simulate_s3_with_gains_file_writes_metrics_and_figures(capsys, tmp_path):
    gains = tmp_path / "g.toml"
    gains.write_text("[smc]\nK6 = [0.5, 0.5, 0.5, 1, 1, 1]\n[joints]\nKp_q = 1500\n")
    rc, _, err = run(capsys, "simulate", "--model", MODEL, "--scenario", "S3", "--controller", "smc", "--gains",
                     str(gains), "--duration", "0.3", "--out", str(tmp_path), "--quiet")
    assert rc == 0, err
    met = json.loads((tmp_path / "metrics.json").read_text())
    flags = {"loss", "diverged", "settled", "tail_pos_error", "tail_att_error", "units"}
    sat = {f"sat_{a}" for a in ("X", "Y", "Z", "K", "M", "N", "q1", "q2")}
    assert set(met) == {f"J{i}" for i in range(1, 9)} | flags | sat and met["diverged"] is False
    assert all(np.isfinite(met[f"J{i}"]) for i in range(1, 9))
    for fig in ("tracking.png", "errors_forces.png", "tip_path.png"):
        assert (tmp_path / fig).stat().st_size > 10_000
