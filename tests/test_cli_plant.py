"""The plant flags of every mission command (--control-dt, --substeps, --delay, --sensors):
bad input exits 2 with one line before anything is compiled; `uvms simulate` records the
actuator and measurement arrays and the settings, and the same seed gives the same run."""

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from sweeps.cli import main

TESTS = Path(__file__).parent
ROOT = TESTS.parent
MODEL = str(TESTS / "models" / "phoenix_2link.toml")          # plumbing: the two-link test model
SENSORS = str(ROOT / "docs" / "examples" / "sensors_bluerov2.toml")
DESIGN = str(ROOT / "docs" / "examples" / "sweep_small.toml")
PLANT = ["--control-dt", "0.05", "--substeps", "5", "--delay", "1", "--sensors", SENSORS]


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(capsys, argv, needle):
    rc, _, err = run(capsys, *argv)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err
    assert "Traceback" not in err


# --- bad input: exit 2, one line naming the flag or the file's field ----------------------

def _command(cmd, tmp_path):
    """The argv prefix of a mission command that is otherwise fine (the 2-link model)."""
    out = str(tmp_path / "out")
    return {"simulate": ["simulate", "--model", MODEL, "--duration", "0.1", "--out", out],
            "table": ["table", "--model", MODEL, "--duration", "0.1", "--beta", "0", "--out", out],
            "sweep": ["sweep", DESIGN, "--model", MODEL, "--duration", "0.1", "--out", out],
            "montecarlo": ["montecarlo", "--model", MODEL, "--duration", "0.1", "--out", out],
            "tune": ["tune", "--model", MODEL, "--duration", "0.1", "--out", out]}[cmd]


@pytest.mark.parametrize("cmd", ["simulate", "table", "sweep", "montecarlo", "tune"])
@pytest.mark.parametrize("flags, needle", [
    (["--control-dt", "0"], "--control-dt must be a positive number"),
    (["--control-dt", "-0.01"], "--control-dt must be a positive number"),
    (["--control-dt", "nan"], "--control-dt must be a positive number"),
    (["--control-dt", "inf"], "--control-dt must be a positive number"),
    (["--control-dt", "0.2"], "--control-dt 0.2 s is longer than the mission"),
    (["--substeps", "0"], "--substeps must be a whole number >= 1"),
    (["--substeps", "1.5"], "--substeps: invalid int value"),
    (["--delay", "-1"], "--delay must be a whole number >= 0"),
    (["--sensors", "/nonexistent/sensors.toml"], "no such sensors file"),
])
def test_bad_plant_flags_exit_2_on_every_mission_command(capsys, tmp_path, cmd, flags, needle):
    one_line(capsys, _command(cmd, tmp_path) + flags, needle)


def test_control_period_longer_than_the_default_mission_exits_2(capsys, tmp_path):
    one_line(capsys, ["simulate", "--model", MODEL, "--control-dt", "60", "--out", tmp_path],
             "--control-dt 60 s is longer than the mission (50 s")


@pytest.mark.parametrize("body, flags, needle", [
    ("[sensors.position\nnoise = 1\n", [], "malformed TOML"),
    ("[sensor.position]\nnoise = 1\n", [], "unknown top-level key 'sensor'"),
    ("notes = 3\n", [], "notes must be a string"),
    ("[sensors.sonar]\nnoise = 1\n", [], "sensors.sonar: unknown channel"),
    ("[sensors.position]\nsigma = 1\n", [], "sensors.position.sigma: unknown key"),
    ("[sensors.velocity]\nnoise = -0.1\n", [], "sensors.velocity.noise: must be finite and >= 0"),
    ("[sensors.rate]\nbias = nan\n", [], "sensors.rate.bias: must be finite and >= 0"),
    ("[sensors.position]\nnoise = [0.1, 0.1]\n", [], "sensors.position.noise: expected a number or 3 numbers"),
    ("[sensors.joints]\nnoise = [0.1, 0.1, 0.1]\n", [], "sensors.joints.noise: expected a number or 2 numbers"),
    ("[sensors.attitude]\nnoise = true\n", [], "sensors.attitude.noise: expected a number or a list"),
    ("[sensors.position]\ndelay = [0.1]\n", [], "sensors.position.delay: expected one number"),
    ("[sensors.position]\ndelay = -0.5\n", [], "sensors.position.delay: must be finite and >= 0"),
    ("[sensors.velocity]\nperiod = 0.02\n", ["--control-dt", "0.05"],
     "sensors.velocity.period: 0.02 s is shorter than the control period 0.05 s"),
])
def test_bad_sensors_file_exits_2_naming_file_and_field(capsys, tmp_path, body, flags, needle):
    f = tmp_path / "sensors.toml"
    f.write_text(body)
    argv = ["simulate", "--model", MODEL, "--duration", "0.1", "--sensors", f, "--out", tmp_path / "o"] + flags
    rc, _, err = run(capsys, *argv)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and needle in lines[0] and str(f) in lines[0], err


def test_tune_config_carries_the_plant_settings(tmp_path):
    from sweeps.cli import UsageError, build_parser
    from sweeps.commands.tune import resolve
    cfg = tmp_path / "tune.toml"
    cfg.write_text(f'[tune]\ncontrol_dt = 0.05\nsubsteps = 2\ndelay = 1\nsensors = "{SENSORS}"\n')
    r = resolve(build_parser().parse_args(["tune", "--config", str(cfg), "--delay", "2"]))
    assert (r["control_dt"], r["substeps"], r["delay"], r["sensors"]) == (0.05, 2, 2, SENSORS)   # flags win
    cfg.write_text("[tune]\nsubsteps = 0\n")
    with pytest.raises(UsageError, match="--substeps must be a whole number >= 1"):
        resolve(build_parser().parse_args(["tune", "--config", str(cfg)]))


# --- plumbing without compiling ---------------------------------------------------------

def test_build_and_api_take_the_settings_and_a_sensors_spec():
    import jax.numpy as jnp
    import uvms_jax
    from uvms_jax import sensors
    from sweeps import api
    from sweeps.cli import UsageError
    from sweeps.engine import batch
    from sweeps.config.job import build
    model = uvms_jax.load_model_file(MODEL)
    spec = sensors.make(2, position=dict(noise=0.1, delay=0.1))
    m = api.mission(model=model, scenario="S1", controller="pid", duration=0.1, control_dt=0.05, substeps=3,
                    delay=2, sensors=spec)
    assert (m.scenario.dt, m.scenario.substeps, m.scenario.delay, m.scenario.steps) == (0.05, 3, 2, 2)
    assert m.sensors.position.noise.dtype == jnp.float32 and sensors.delays(m.sensors, 0.05)[0] == 2
    with pytest.raises(UsageError, match="sensors.joints: the spec has 6 joints, the model 2"):
        api.mission(model=model, scenario="S1", sensors=sensors.make(6))
    # the batch program's cache key follows what shapes the program: sensors present, their delays
    key = lambda **kw: batch._key(build(model, "S1", "pid", None, 0.1, jnp.float32, **kw), 2, 2, False)
    plain, noisy = key(), key(sensors=SENSORS)
    assert plain != noisy and noisy == key(sensors=SENSORS) and key(sensors=SENSORS, control_dt=0.05) != noisy
    assert key(substeps=2) != plain and key(delay=1) != plain


def test_trajectory_has_thrust_arrays_with_thrusters(tmp_path):
    """_save_trajectory adds thrust, thrust_cmd (T, m): the first m actuator columns."""
    import uvms_jax
    from uvms_jax import actuators
    from sweeps.commands.simulate import _save_trajectory
    model = uvms_jax.load_preset("bluerov2_heavy_alpha5")
    m, n, T = actuators.n_vehicle_actuators(model), model.n_joints, 4
    assert actuators.has_thrusters(model)
    z = lambda *s: np.random.default_rng(len(s)).normal(size=(T,) + s)
    tr = SimpleNamespace(t=z(), p=z(3), quat=z(4), euler=z(3), nu=z(6), q=z(n), qd=z(n), ref_p=z(3),
                         ref_euler=z(3), ref_q=z(n), tip_p=z(3), e_pose=z(6), current=z(3), tau_cmd=z(6 + n),
                         tau_applied=z(6 + n), actuator=z(m + n), actuator_cmd=z(m + n) + 1, meas_p=z(3),
                         meas_euler=z(3), meas_nu=z(6), meas_q=z(n))
    _save_trajectory(tmp_path, tr, "pid", model)
    f = np.load(tmp_path / "trajectory.npz")
    assert f["thrust"].shape == (T, m) and np.array_equal(f["thrust_cmd"], tr.actuator_cmd[:, :m])
    assert "theta_hat" not in f.files and f["actuator"].shape == (T, m + n)


# --- one compiled mission, run three times ----------------------------------------------------

def test_simulate_records_actuators_measurements_and_settings(capsys, tmp_path):
    base = ["simulate", "--model", MODEL, "--scenario", "S1", "--controller", "pid", "--duration", "0.1",
            "--quiet", "--seed", "3"] + PLANT
    for name in ("a", "b"):
        rc, _, err = run(capsys, *base, "--out", tmp_path / name)
        assert rc == 0, err
    rc, _, err = run(capsys, *base[:-len(PLANT) - 1], "4", *PLANT, "--out", tmp_path / "c")
    assert rc == 0, err
    a, b, c = (np.load(tmp_path / d / "trajectory.npz") for d in "abc")
    T, n = 2, 2                                           # 0.1 s / 0.05 s; two joints
    shapes = {"t": (T,), "p": (T, 3), "actuator": (T, 6 + n), "actuator_cmd": (T, 6 + n), "meas_p": (T, 3),
              "meas_euler": (T, 3), "meas_nu": (T, 6), "meas_q": (T, n), "tau_cmd": (T, 6 + n)}
    for k, s in shapes.items():
        assert a[k].shape == s, (k, a[k].shape)
    assert "thrust" not in a.files                        # the 2-link model has no thrusters
    assert np.allclose(a["t"], [0.0, 0.05])
    assert not np.allclose(a["meas_p"], a["p"]) and not np.allclose(a["meas_q"], a["q"])
    assert set(a.files) == set(b.files)
    for k in a.files:                                     # the same seed: the same run, bit for bit
        assert np.array_equal(a[k], b[k]), k
    assert not np.array_equal(a["meas_p"], c["meas_p"])  # another seed: another sensor draw
    man = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert (man["control_dt"], man["substeps"], man["delay"], man["steps"]) == (0.05, 5, 1, 2)
    pos = man["sensors"]["position"]
    assert pos["noise"] == [0.2, 0.2, 0.02] and pos["period"] == 1.0 and pos["delay_periods"] == 6
    assert len(man["sensors"]["joints"]["noise"]) == n and man["seed"] == 3
