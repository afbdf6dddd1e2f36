"""The notebooks run top to bottom (short missions): every code cell is executed in order in
one namespace, with the non-interactive matplotlib backend, in a scratch directory; then a
number that each notebook shows is checked against the library computing it another way:

* quickstart: the mission's J (printed; float32, as `sweeps.api.mission` builds it) against J1
  integrated from its own recorded trajectory, and against the S2/proposed row of the Table 1 it prints (`uvms table`'s
  batched program, float32, 6 significant digits);
* sweep_and_montecarlo: the printed best set's loss_mean against one mission per seed
  (`mission.run`, the sweep's seeds PRNGKey(s) and disturbance spreads);
* tune_s2: the printed held-out loss, initial and tuned gains, against one mission per
  held-out seed (PRNGKey(10⁶ + i), montecarlo's default disturbance spreads).

The missions of the last two are float32, record=False and the same structure: one
compiled program serves both."""

import dataclasses
import json
from pathlib import Path

import matplotlib
import numpy as np
import pytest

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))
F32 = dict(rtol=2e-4, atol=1e-6)       # float32 missions of 30 steps vs another program / float64


def _missions_loss(gains_vehicle, scenario, duration, seeds, spec, model=None, **plant):
    """Mean over seeds of J1 + ... + J6 (and the J's) of one proposed mission per seed on the
    default preset (or the model file `model`, with the `plant` settings control_dt,
    substeps, delay, sensors of `config.job.build`), float32, through `sweeps.engine.mission.run`
    (not the batch/tuning engines)."""
    import jax
    import jax.numpy as jnp
    import uvms_jax as u
    from uvms_jax import scenarios
    from sweeps.engine.mission import run
    from sweeps.config.job import build
    m = build(u.load_preset() if model is None else u.load_model_file(model), scenario, "proposed", None,
              duration, jnp.float32, **plant)
    if gains_vehicle is not None:
        vehicle = dataclasses.replace(m.gains.vehicle, **{k: jnp.broadcast_to(jnp.asarray(v, jnp.float32),
                                                                             jnp.shape(getattr(m.gains.vehicle, k)))
                                                          for k, v in gains_vehicle.items()})
        m = dataclasses.replace(m, gains=dataclasses.replace(m.gains, vehicle=vehicle))
    Js = []
    for s in seeds:
        J, carry, _ = run(m, record=False, dist=scenarios.draw(m.scenario, jax.random.PRNGKey(s), spec))
        assert not bool(carry.diverged)
        Js.append(np.asarray(J, np.float64))
    Js = np.array(Js)
    return float(Js[:, :6].sum(axis=1).mean()), Js


def check_quickstart(ns, tmp_path):
    J, traj, dt = np.asarray(ns["J"]), ns["traj"], float(ns["mission"].scenario.dt)
    assert J.shape == (8,) and ns["diverged"] is False
    # J1 = ∫|e_x| dt, a left Riemann sum over the recorded samples (float32, as the CLI)
    np.testing.assert_allclose(J[0], np.sum(np.abs(np.asarray(traj.e_pose, np.float64)[:, 0])) * dt, **F32)
    rows = {(r["scenario"], r["controller"]): r for r in ns["table"].rows}
    assert ns["table"].out == Path("runs/notebook-table")
    assert (tmp_path / "runs" / "notebook-table" / "table1.csv").exists()
    row = rows[("S2", "proposed")]
    table_J = np.array([float(row[f"J{i}"]) for i in range(1, 9)])
    assert row["diverged"] is False
    np.testing.assert_allclose(table_J, J, **F32)


def check_sweep_and_montecarlo(ns, tmp_path):
    from sweeps.config.design import parse
    best, seeds = ns["best"], ns["SEEDS"]
    from uvms_jax.scenarios import DisturbanceSpec
    design = parse(ns["out"] / "design.toml")
    spec = DisturbanceSpec(**design.disturbance)
    assert design.disturbance                      # the notebook's spreads: seeds differ
    loss, Js = _missions_loss({"K_s": float(best["K_s"]), "K_d": float(best["K_d"])}, "S2", ns["DURATION"],
                              range(design.seed, design.seed + seeds), spec)
    assert Js[0, 0] != Js[1, 0]
    np.testing.assert_allclose(float(best["loss_mean"]), loss, **F32)
    np.testing.assert_allclose(float(best["J1_mean"]), Js[:, 0].mean(), **F32)


def check_tune_s2(ns, tmp_path):
    from sweeps.config.uncertainty import DEFAULT, DIST_KEYS
    from sweeps.commands.tune import HOLDOUT_OFFSET
    from uvms_jax.scenarios import DisturbanceSpec
    rep = ns["rep"]
    s2 = rep["scenarios"]["S2"]
    spec = DisturbanceSpec(**{k: DEFAULT[k]["value"] for k in DIST_KEYS if k in DEFAULT})
    seeds = range(HOLDOUT_OFFSET, HOLDOUT_OFFSET + rep["holdout_seeds"])
    for which in ("initial", "tuned"):
        assert s2[which]["diverged"] == 0
        loss, Js = _missions_loss(rep[f"{which}_gains"], "S2", ns["DURATION"], seeds, spec)
        np.testing.assert_allclose(s2[which]["loss"], loss, **F32, err_msg=which)
        np.testing.assert_allclose(s2[which]["J8"], Js[:, 7].mean(), **F32, err_msg=which)
    assert rep["tuned_gains"]["K_s"] != rep["initial_gains"]["K_s"]      # the tuner moved the gains


def check_realistic_plant(ns, tmp_path):
    """The realistic-plant tuning's held-out losses are those of one realistic mission per
    held-out seed (lag, 20 Hz, delay, sensors through `config.job.build`); every Monte Carlo ran
    on the realistic plant."""
    from sweeps.config.uncertainty import DEFAULT, DIST_KEYS
    from sweeps.commands.tune import HOLDOUT_OFFSET
    from uvms_jax.scenarios import DisturbanceSpec
    plant = dict(ns["REALISTIC"])
    model = plant.pop("model")
    rep = ns["real"].report
    spec = DisturbanceSpec(**{k: DEFAULT[k]["value"] for k in DIST_KEYS if k in DEFAULT})
    seeds = range(HOLDOUT_OFFSET, HOLDOUT_OFFSET + rep["holdout_seeds"])
    losses = {}
    for which in ("initial", "tuned"):
        losses[which], _ = _missions_loss(rep[f"{which}_gains"], "S2", ns["DURATION"], seeds, spec, model, **plant)
        np.testing.assert_allclose(rep["scenarios"]["S2"][which]["loss"], losses[which], **F32, err_msg=which)
    ideal_plant, _ = _missions_loss(rep["initial_gains"], "S2", ns["DURATION"], seeds, spec)
    assert abs(ideal_plant - losses["initial"]) > 1e-3 * ideal_plant      # the realistic plant is another plant
    for name, mc in ns["mc"].items():
        man = json.loads((mc.out / "manifest.json").read_text())
        assert (man["control_dt"], man["substeps"], man["delay"]) == (0.05, 5, 1), name
        assert man["sensors"] is not None and man["model"] == "phoenix_realistic", name
        assert len(mc.samples) == ns["SAMPLES"]


def check_ardusub_bluerov2(ns, tmp_path):
    """The ArduSub study's held-out losses (Sub defaults and tuned parameters, the station
    mission) are those of one ardusub mission per held-out seed (`config.job.build` with the
    mission file, 100 Hz, the sensors file; `sweeps.engine.mission.run`, not the tuning engine);
    the Monte Carlo ran both parameter sets on the same draws; the exported .params file
    reads back to the tuned parameters (float32)."""
    import jax
    import jax.numpy as jnp
    import uvms_jax as u
    from uvms_jax import scenarios
    from sweeps.commands.tune import HOLDOUT_OFFSET
    from sweeps.config.job import build
    from sweeps.config.mission import load
    from sweeps.config.params_file import ardusub_values, read
    from sweeps.config.uncertainty import DEFAULT, DIST_KEYS
    from sweeps.engine.mission import run
    from uvms_jax.scenarios import DisturbanceSpec
    rep, plant = ns["rep"], ns["PLANT"]
    name, path = "bluerov2_station", ns["MISSIONS"]["bluerov2_station"]
    spec = DisturbanceSpec(**{k: DEFAULT[k]["value"] for k in DIST_KEYS if k in DEFAULT})
    m = build(u.load_preset(plant["preset"]), load(path).scenario(jnp.float32), "ardusub", None,
              ns["TUNE"].get("duration", plant["duration"]),
              jnp.float32, control_dt=plant["control_dt"], sensors=plant["sensors"])
    for which in ("initial", "tuned"):
        g = rep[f"{which}_gains"]
        vehicle = dataclasses.replace(m.gains.vehicle, **{k: jnp.asarray(g[k], jnp.float32) for k in ns["TUNE"]["free"]})
        mw = dataclasses.replace(m, gains=dataclasses.replace(m.gains, vehicle=vehicle))
        losses = []
        for i in range(rep["holdout_seeds"]):
            key = jax.random.PRNGKey(HOLDOUT_OFFSET + i)
            J, carry, _ = run(mw, record=False, dist=scenarios.draw(mw.scenario, key, spec))
            assert not bool(carry.diverged)
            losses.append(float(np.asarray(J, np.float64)[:6].sum()))
        np.testing.assert_allclose(rep["scenarios"][name][which]["loss"], np.mean(losses), **F32, err_msg=which)
    by = ns["mc"][name]
    assert set(by) == {"defaults", "tuned"} and all(len(r.samples) == ns["SAMPLES"] for r in by.values())
    draws = [[{k: row[k] for k in list(row)[:list(row).index("J1")]} for row in by[g].samples]    # sample, drawn values
             for g in ("defaults", "tuned")]
    assert draws[0] == draws[1]                                                # the same draws for both sets
    exported = ardusub_values(read(ns["out"] / "tuned.params"))
    for k in ns["TUNE"]["free"]:
        assert np.float32(exported[k]) == np.float32(rep["tuned_gains"][k]), k


def check_identify_tune(ns, tmp_path):
    """The identify-then-tune study (benchmarks/identify_study.py computes, the notebook reads
    its results): the failure rates and loss quantiles the notebook prints are those of the
    Monte Carlo's per-sample rows (numpy quantiles of samples.csv's losses, the failure flags
    against uncertainty.toml's thresholds); every set ran on the same draws, on the true vehicle
    file; the identified parameters' errors it prints follow from the truth of that file."""
    import tomllib
    import uvms_jax
    from uvms_jax.identify.params import prior_value
    res = ns["res"]
    assert not res["quick"] and res["montecarlo"]["same_draws"]
    root = Path(__file__).parent.parent / "docs" / "examples" / "identify_study"
    with open(root / "uncertainty.toml", "rb") as f:
        thresholds = tomllib.load(f)["montecarlo"]["failure"]
    for name, s in res["montecarlo"]["sets"].items():
        loss = np.asarray(s["loss_per_sample"], float)
        assert len(loss) == s["samples"] == ns["TABLE"][name]["samples"]
        np.testing.assert_allclose(ns["TABLE"][name]["loss_q50"], np.quantile(loss, 0.5), rtol=1e-12)
        np.testing.assert_allclose(ns["TABLE"][name]["loss_q90"], np.quantile(loss, 0.9), rtol=1e-12)
        assert ns["TABLE"][name]["failure_rate"] == s["failure_rate"] == np.mean(s["failed_per_sample"])
        over = np.any([np.asarray(s["J_per_sample"][j]) > v for j, v in thresholds.items()], axis=0)
        assert list(over | np.asarray(s["diverged_per_sample"])) == s["failed_per_sample"], name
    true_model = uvms_jax.load_model_file(root / "bluerov2_true.toml")
    prior = uvms_jax.load_preset("bluerov2_heavy_alpha5")
    for name, p in res["identify"]["parameters"].items():
        np.testing.assert_allclose(p["true"], float(prior_value(true_model, name)), rtol=1e-5, atol=1e-4, err_msg=name)   # float32 loads
        np.testing.assert_allclose(p["prior"], float(prior_value(prior, name)), rtol=1e-5, atol=1e-4, err_msg=name)   # float32 loads
    # the 40-step variant reused the flights and the fit, and ran on the same draws: the Sub
    # defaults' samples are the main run's, sample for sample
    long = json.loads((Path(__file__).parent.parent / "benchmarks" / "results" / "identify_study_tune40.json").read_text())
    assert long["montecarlo"]["same_draws"] and long["tune"]["prior"]["steps"] == 40
    assert long["montecarlo"]["sets"]["Sub defaults"]["loss_per_sample"] == res["montecarlo"]["sets"]["Sub defaults"]["loss_per_sample"]
    assert long["identify"]["parameters"] == res["identify"]["parameters"]


CHECKS = {"quickstart.ipynb": check_quickstart, "sweep_and_montecarlo.ipynb": check_sweep_and_montecarlo,
          "tune_s2.ipynb": check_tune_s2, "realistic_plant.ipynb": check_realistic_plant,
          "ardusub_bluerov2.ipynb": check_ardusub_bluerov2, "identify_tune.ipynb": check_identify_tune}


# Notebooks whose run is left out of the default test command (conftest.SLOW_TESTS; CI's
# 20-minute budget): ardusub_bluerov2 compiles four ArduSub programs of the BlueROV2 (171 s on
# the shared 2-core machine), realistic_plant its tuning and Monte Carlo of the realistic plant
# (244 s in CI), sweep_and_montecarlo its sweep and Monte Carlo (73 s; the sweep and Monte Carlo
# programs are checked by test_sweep.py and test_montecarlo.py), tune_s2 its tuning of S2 (123 s
# in CI; the tuning programs and the CLI's outputs are checked by test_tuning.py). quickstart and
# identify_tune run. UVMS_SLOW_TESTS=1 runs them all.
SLOW = {"ardusub_bluerov2.ipynb", "realistic_plant.ipynb", "sweep_and_montecarlo.ipynb", "tune_s2.ipynb"}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    import os
    if path.name in SLOW and os.environ.get("UVMS_SLOW_TESTS") != "1":
        pytest.skip(f"{path.name}: a slow notebook (tests/test_notebooks.py SLOW); UVMS_SLOW_TESTS=1 runs it")
    matplotlib.use("Agg")
    monkeypatch.setenv("UVMS_NOTEBOOK_DURATION", "0.3")
    monkeypatch.chdir(tmp_path)
    nb = json.loads(path.read_text())
    ns = {"__name__": "__notebook__"}
    cells = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert cells, f"{path.name} has no code cells"
    for i, cell in enumerate(cells):
        src = "".join(cell["source"])
        exec(compile(src, f"{path.name}[cell {i}]", "exec"), ns)
    assert path.name in CHECKS, f"{path.name}: add a check of what it shows to CHECKS"
    CHECKS[path.name](ns, tmp_path)


PUBLIC = {"os", "json", "csv", "math", "pathlib", "numpy", "matplotlib", "matplotlib.pyplot", "jax", "jax.numpy",
          "uvms_jax", "sweeps.api"}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_uses_the_public_api(path):
    """Code cells import only the library (`uvms_jax`), `sweeps.api` and general packages;
    the first cell says how to install and start Jupyter."""
    import ast
    nb = json.loads(path.read_text())
    first = "".join(nb["cells"][0]["source"])
    assert nb["cells"][0]["cell_type"] == "markdown" and "pip install jupyterlab" in first and "jupyter lab" in first
    for cell in nb["cells"]:
        if cell["cell_type"] != "code":
            continue
        tree = ast.parse("".join(cell["source"]))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [f"{node.module}.{a.name}" if node.module == "sweeps" else node.module for a in node.names]
            else:
                continue
            assert set(names) <= PUBLIC, f"{path.name}: imports {names}"
        assert "sweeps.engine.mission" not in ast.unparse(tree) and "sweeps.cli" not in ast.unparse(tree)


def test_there_are_notebooks():
    assert {p.name for p in NOTEBOOKS} == set(CHECKS)
