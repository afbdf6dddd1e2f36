"""`uvms table` as one compiled program: every lane equals the same mission run alone, the
β choice reads the lanes, and the command writes its outputs (two-link test model)."""

import csv
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as u
from conftest import check_golden, check_manifest_is_printed_job
from sweeps.config import job as config_job
from sweeps.engine import mission
from sweeps.commands import table
from sweeps.cli import main

MODEL = str(Path(__file__).parent / "models" / "phoenix_2link.toml")
DURATION = 0.3
BETAS = [0.0, 0.1]


@pytest.fixture(scope="module")
def job_results():
    model = u.load_model_file(MODEL)
    job = config_job.table_job(model, ("S1", "S2", "S3"), mission.CONTROLLERS, BETAS, None, DURATION, jnp.float32)
    return model, job, job.run()


def test_lanes_are_the_table(job_results):
    _, job, lanes = job_results
    # reported: 3 baselines x 3 scenarios, the proposed controller once per β on each scenario;
    # the β choice: S1 and S2 x β x the perturbed draws
    choice = len(table.BETA_SCENARIOS) * len(BETAS) * len(table.BETA_SEEDS)
    assert len(lanes) == 3 * 3 + 3 * len(BETAS) + choice
    assert {(s, c) for s, c, *_ in lanes} == {(s, c) for s in ("S1", "S2", "S3") for c in mission.CONTROLLERS}
    assert sum(len(k) == 4 for k in lanes) == choice


@pytest.mark.parametrize("scn, ctrl", [("S1", "smc"), ("S2", "pid"), ("S3", "robust"), ("S3", "proposed")])
def test_a_lane_equals_the_mission_run_alone(job_results, scn, ctrl):
    """The switch controller and the stacked (mixed-kind) scenario change nothing: each lane
    gives the J's of its mission compiled on its own (S3: the planner and the tip metrics)."""
    model, _, lanes = job_results
    m = config_job.build(model, scn, ctrl, None, DURATION, jnp.float32)
    J_alone, carry, _ = mission.run(m, record=False)
    J_lane, diverged, h_lane = lanes[(scn, ctrl, 0.0 if ctrl == "proposed" else None)]
    assert not diverged
    np.testing.assert_allclose(J_lane, np.asarray(J_alone, float), rtol=2e-5, atol=1e-7)
    # the health accumulator too: saturated periods (±1 at a limit crossing), tail errors
    h = np.asarray(carry.health, float)
    assert np.abs(h_lane[:-2] - h[:-2]).max() <= 1
    np.testing.assert_allclose(h_lane[-2:], h[-2:], rtol=2e-5, atol=1e-7)


def test_beta_lanes_differ_and_the_choice_minimises_the_score(job_results):
    _, _, lanes = job_results
    assert not np.allclose(lanes[("S1", "proposed", 0.0)][0], lanes[("S1", "proposed", 0.1)][0])
    # β is chosen on perturbed missions, not on the reported ones
    seed = table.BETA_SEEDS[0]
    assert not np.allclose(lanes[("S1", "proposed", 0.0, seed)][0], lanes[("S1", "proposed", 0.0)][0])
    beta, info = table.choose_beta(lanes, BETAS, lambda *a: None)
    assert beta == BETAS[int(np.argmin(info["score"]))]
    # β0 normalised by itself: 6 J's x 2 scenarios x the draws
    assert info["score"][0] == pytest.approx(12.0 * len(table.BETA_SEEDS))


def test_a_diverged_run_is_never_the_best_and_never_the_chosen_beta(job_results):
    rows = {"pid": [1.0] * 8, "smc": [2.0] * 8}
    assert table._best(rows, 0) == ["pid"]
    assert table._best(rows, 0, {"pid": True}) == ["smc"]
    _, _, lanes = job_results
    lanes = dict(lanes)
    key = ("S2", "proposed", BETAS[0], table.BETA_SEEDS[0])
    lanes[key] = (lanes[key][0] * 0.0, True)         # β0 "best" on one draw, but diverged there
    assert table.choose_beta(lanes, BETAS, lambda *a: None)[0] == BETAS[1]


def test_table_command_writes_csv_and_markdown(capsys, tmp_path, job_results):
    """The command writes table1.csv/md from the same program (loaded, not recompiled)."""
    _, _, lanes = job_results
    rc = main(["table", "--model", MODEL, "--duration", str(DURATION), "--beta-grid", "0,0.1",
               "--out", str(tmp_path), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    check_golden("table1.csv", tmp_path / "table1.csv")          # byte for byte, across refactorings
    check_manifest_is_printed_job(["table", "--model", MODEL, "--duration", str(DURATION), "--beta-grid", "0,0.1",
                                   "--quiet"], tmp_path)
    rows = list(csv.DictReader((tmp_path / "table1.csv").open()))
    assert [(r["scenario"], r["controller"]) for r in rows] == [
        (s, c) for s in ("S1", "S2", "S3") for c in ("pid", "smc", "robust", "proposed")]
    beta, _ = table.choose_beta(lanes, BETAS, lambda *a: None)
    # the command's rows are the job's lanes
    for r in rows:
        key = (r["scenario"], r["controller"], beta if r["controller"] == "proposed" else None)
        np.testing.assert_allclose([float(r[f"J{i}"]) for i in range(1, 9)], lanes[key][0], rtol=1e-5)
        assert r["diverged"] == "false" and r["settled"] in ("true", "false")
        assert r["paper_J1"] == (f"{table.PAPER[(r['scenario'], r['controller'])][0]:.6g}")
    units = json.loads((tmp_path / "units.json").read_text())["table1.csv"]
    assert list(units) == list(rows[0]) and units["paper_J1"] == units["J1"] == "m s"
    assert units["paper_J8"] == "not stated by the paper"
    md = (tmp_path / "table1.md").read_text()
    assert "| diverged | settled | saturated |" in md
    assert "## S3" in md and "current model fossen" in md
    # every column where our best is not the paper's names its measured loops
    n_wrong = md.count("✘")
    assert md.count("\n- S") == n_wrong
    if n_wrong:
        assert "Where our best differs" in md


def test_table_fixed_beta_and_current_model(capsys, tmp_path):
    rc = main(["table", "--model", MODEL, "--duration", str(DURATION), "--beta", "0.1", "--scenarios", "S1",
               "--current-model", "relative", "--out", str(tmp_path), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    md = (tmp_path / "table1.md").read_text()
    assert "β (not given in the paper) = 0.1, fixed" in md and "current model relative" in md
