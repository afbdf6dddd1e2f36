"""`uvms identify` end to end through `sweeps.api.identify` (the CLI in process) on two short
synthetic npz logs of the 2-link test model: the files it writes, the identified model read
back by `--model`, the held-out comparison and its exit status, and bad input as one line.
One free parameter and a few iterations: this checks the plumbing, tests/test_identify.py
the accuracy."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import jax
import numpy as np
import pytest

import uvms_jax as U
from sweeps import api
from sweeps.logs import experiment_to_npz
from uvms_jax.identify import excitation, params, replay

MODEL = Path(__file__).parent / "models" / "phoenix_2link.toml"
W_MINUS_B = 300.0                       # the true net weight [N] (the model's is another)
REVERSE = 0.8                           # the true actuators give 0.8 of a negative command


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Two 3 s logs (e1 fitted, e2 held out) of the model with W − B = 300 N whose actuators
    give REVERSE x a negative command; the logs carry the commands."""
    folder = tmp_path_factory.mktemp("id-logs")
    with jax.enable_x64(True):
        model = U.load_model_file(str(MODEL))
        truth = params.apply(model, ["buoyancy"], np.array([W_MINUS_B]))
        sensors = {"position": {"rate": 10.0, "noise": 0.01}, "quat": {"rate": 25.0, "noise": 0.002},
                   "q": {"rate": 25.0, "noise": 0.0}}
        paths, run = [], jax.jit(replay.simulate, static_argnames="arm")       # one compile for both
        for i in (1, 2):
            sch = excitation.schedule(model, duration=3.0, h=0.04, level=0.9, seed=i)
            plant = dataclasses.replace(sch, u=np.where(sch.u < 0, REVERSE * sch.u, sch.u))
            exp = excitation.synthesize(truth, plant, sensors, seed=10 + i, name=f"e{i}", run=run)
            exp.signals[sch.kind] = dataclasses.replace(exp[sch.kind], y=sch.u)
            paths.append(str(experiment_to_npz(exp, folder / f"e{i}.npz")))
    return paths


def test_identify_writes_a_model_the_other_commands_read(logs, tmp_path):
    out = tmp_path / "fit"
    r = api.identify(logs=logs, model=str(MODEL), free="buoyancy,thrust_asymmetry", holdout="e2", segment=1.2, max_iter=8,
                     compare_iter=2, out=str(out), quiet=True)
    assert r.argv[:3] == ("identify", "--logs", ",".join(logs))
    p = r.report["parameters"]["buoyancy"]
    assert abs(p["value"] - W_MINUS_B) < 5 * p["std"] + 1.0, p                     # the truth, within its error
    a = r.report["parameters"]["thrust_asymmetry"]
    assert abs(a["value"] - REVERSE) < 0.02 and a["ci95"][0] < REVERSE < a["ci95"][1], a
    assert r.report["info"]["dt"] == pytest.approx(0.04)                            # the commands' period
    assert r.better_than_prior is True                                              # exit status 0
    assert np.mean(list(r.report["fit"]["holdout"].values())) > np.mean(list(r.report["fit"]["holdout_prior"].values()))
    for f in ("identified.toml", "report.json", "report.md", "manifest.json"):
        assert (out / f).is_file(), f
    assert list((out / "plots").glob("*.png"))
    with open(r.model, "rb") as f:
        assert "vehicle" in tomllib.load(f)                                         # a model file
    ident = U.load_model_file(str(r.model))                                         # what --model reads
    assert params.prior_value(ident, "buoyancy") == pytest.approx(p["value"], rel=1e-5)


@pytest.mark.parametrize("flags, message", [
    (dict(free="nonsense"), "unknown parameter"),
    (dict(free="buoyancy", holdout="e9"), "--holdout e9: no experiment of that name"),
    (dict(free="buoyancy", dt=-1), "--dt must be > 0"),
])
def test_identify_bad_input_is_one_line(logs, tmp_path, flags, message):
    with pytest.raises(api.CommandError, match=message) as e:
        api.identify(logs=logs, model=str(MODEL), out=str(tmp_path / "x"), quiet=True, **flags)
    assert e.value.returncode == 2 and "\n" not in str(e.value)
