"""`uvms montecarlo`: draws, perturbed models, outputs and bad input."""

import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as u
from sweeps.cli import main
from sweeps.montecarlo import perturb

MODEL = str(Path(__file__).parent / "models" / "phoenix_2link.toml")   # plumbing: the two-link test model


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_perturb_scales_and_payload():
    m = u.load_preset()
    p = perturb(m, {"mass_scale": jnp.asarray(1.1), "payload": jnp.asarray(10.0)})
    assert float(p.vehicle.mass) == pytest.approx(1.1 * float(m.vehicle.mass))
    assert float(p.arm.mass[-1]) == pytest.approx(1.1 * float(m.arm.mass[-1]) + 10.0)
    # total first moment of the last link is conserved by folding the payload at the tool point
    mom = float(p.arm.mass[-1]) * np.asarray(p.arm.com[-1])
    ref = 1.1 * float(m.arm.mass[-1]) * np.asarray(m.arm.com[-1]) + 10.0 * np.asarray(m.arm.tool_p)
    np.testing.assert_allclose(mom, ref, rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(np.asarray(p.arm.inertia[-1])) > 0)
    # no draw, no change
    q = perturb(m, {})
    np.testing.assert_array_equal(np.asarray(q.arm.inertia), np.asarray(m.arm.inertia))


def test_montecarlo_two_controllers_same_draws(capsys, tmp_path):
    rc, _, err = run(capsys, "montecarlo", "--model", MODEL, "--scenario", "S1", "--controllers", "proposed,smc",
                     "--samples", "3", "--chunk", "2", "--duration", "0.1", "--out", str(tmp_path), "--quiet")
    assert rc == 0, err
    s = json.loads((tmp_path / "summary.json").read_text())
    for k in [f"J{i}" for i in range(1, 9)] + ["loss"]:
        assert set(s[k]) == {"mean", "std", "q05", "q50", "q95", "worst"}
    assert s["samples"] == 3 and 0.0 <= s["failure_rate"] <= 1.0 and set(s["by_controller"]) == {"proposed", "smc"}
    lines = (tmp_path / "samples.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 * 3
    rows = [l.split(",") for l in lines[1:]]
    # the same drawn values for both controllers
    assert [r[2:7] for r in rows[:3]] == [r[2:7] for r in rows[3:]]
    assert (tmp_path / "boxplots.png").stat().st_size > 5000
    # the same seed gives the same numbers
    rc, _, _ = run(capsys, "montecarlo", "--model", MODEL, "--scenario", "S1", "--controllers", "proposed,smc",
                   "--samples", "3", "--chunk", "2", "--duration", "0.1", "--out", str(tmp_path / "again"),
                   "--quiet")
    assert (tmp_path / "again" / "samples.csv").read_text() == "\n".join(lines) + "\n"


@pytest.mark.parametrize("toml, needle", [
    ("[uncertainty.mass_scale]\ndist = 'uniform'\nlow = 1.1\nhigh = 0.9\n", "low must be < high"),
    ("[uncertainty.mass]\nvalue = 1\n", "unknown quantity"),
    ("[uncertainty.mass_scale]\ndist = 'beta'\n", "unknown distribution"),
    ("[uncertainty.noise_pos]\ndist = 'normal'\nmean = 0\nstd = 1\n", "spread is given as value"),
    ("[montecarlo.failure]\nJ9 = 1\n", "J1..J8"),
    ("[uncertainty\n", "malformed TOML"),
])
def test_bad_uncertainty_exits_2(capsys, tmp_path, toml, needle):
    path = tmp_path / "unc.toml"
    path.write_text(toml)
    rc, _, err = run(capsys, "montecarlo", "--uncertainty", str(path), "--samples", "2", "--duration", "0.05")
    lines = [l for l in err.splitlines() if l.strip()]
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err


def test_zero_samples_exits_2(capsys):
    rc, _, err = run(capsys, "montecarlo", "--samples", "0")
    assert rc == 2 and "--samples must be a positive integer" in err


def test_current_yaw_turns_the_current_about_the_vertical():
    import jax
    from uvms_jax import scenarios
    scn = scenarios.make("S2")
    d0 = scenarios.draw(scn, jax.random.PRNGKey(0))
    d1 = scenarios.draw(scn, jax.random.PRNGKey(0), scenarios.DisturbanceSpec(current_yaw=0.5))
    v0 = np.asarray(scenarios.current(scn, 3.0, d0).velocity)
    v1 = np.asarray(scenarios.current(scn, 3.0, d1).velocity)
    yaw = float(d1.current_yaw)
    assert abs(yaw) > 1e-3
    c, s = np.cos(yaw), np.sin(yaw)
    np.testing.assert_allclose(v1, [c * v0[0] - s * v0[1], s * v0[0] + c * v0[1], v0[2]], rtol=1e-12, atol=1e-15)


def test_montecarlo_resumes_after_interruption(capsys, tmp_path):
    argv = ["montecarlo", "--model", MODEL, "--scenario", "S1", "--samples", "5", "--chunk", "2", "--duration", "0.1",
            "--quiet"]
    assert run(capsys, *argv, "--out", str(tmp_path / "full"))[0] == 0
    full = (tmp_path / "full" / "samples.csv").read_text()
    assert len(full.splitlines()) == 6
    # an interrupted run: the first chunk written, the second half-written
    part = tmp_path / "part"
    assert run(capsys, *argv, "--out", str(part))[0] == 0
    lines = full.splitlines(keepends=True)
    (part / "samples.csv").write_text("".join(lines[:3]) + lines[3][:10])
    assert run(capsys, *argv, "--out", str(part))[0] == 0
    assert (part / "samples.csv").read_text() == full
    # a different run into the same directory is refused
    rc, _, err = run(capsys, *argv[:-1], "--seed", "9", "--quiet", "--out", str(part))
    assert rc == 2 and "different Monte Carlo run" in err
