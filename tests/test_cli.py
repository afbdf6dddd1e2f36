"""The `uvms` command line: outputs of each command, and bad input -> exit 2 with one line."""

import json

import numpy as np
import pytest

from sweeps.cli import main


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("argv, needle", [
    (["simulate", "--preset", "nope"], "unknown preset 'nope'"),
    (["simulate", "--duration", "-1"], "--duration must be a positive number"),
    (["simulate", "--duration", "nan"], "--duration must be a positive number"),
    (["simulate", "--substeps", "0"], "--substeps must be >= 1"),
    (["simulate", "--integrator", "leapfrog"], "invalid choice"),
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
    rc, out, err = run(capsys, "simulate", "--duration", "0.2", "--out", str(tmp_path), "--quiet")
    assert rc == 0, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["steps"] == 20 and summary["diverged"] is False
    traj = np.load(tmp_path / "trajectory.npz")
    assert traj["p"].shape == (20, 3) and traj["q"].shape == (20, 6) and traj["tau"].shape == (20, 12)
    # the hold controller pulls the vehicle back towards the set-point
    err0 = np.linalg.norm(traj["p"][0]); err1 = np.linalg.norm(traj["p"][-1])
    assert err1 < err0
    assert (tmp_path / "simulate.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "manifest.json").read_text())["versions"]["jax"]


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


def test_cli_integrator_defaults_match_the_library():
    # the CLI keeps copies so that it need not import JAX before configuring host devices
    from sweeps import cli
    from uvms_jax import integrators
    assert cli.METHODS == integrators.METHODS
    assert (cli.DEFAULT_METHOD, cli.DEFAULT_SUBSTEPS) == (integrators.DEFAULT_METHOD, integrators.DEFAULT_SUBSTEPS)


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
