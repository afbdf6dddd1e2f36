"""`uvms montecarlo`: draws, perturbed models, outputs and bad input."""

import json
import re
import shutil
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as u
from conftest import check_golden, check_manifest_is_printed_job, slow
from sweeps.cli import main
from sweeps.config.uncertainty import DEFAULT_FAILURE, draw_model_values
from uvms_jax.uncertainty import perturb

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
    # and its second moment: the inertia about the link frame's origin is the scaled link's
    # plus the payload's as a point mass at the tool point (parallel axes, computed here)
    def about_origin(m, c, I_c):
        return I_c + m * (c @ c * np.eye(3) - np.outer(c, c))
    r = np.asarray(m.arm.tool_p)
    want = about_origin(1.1 * float(m.arm.mass[-1]), np.asarray(m.arm.com[-1]), 1.1 * np.asarray(m.arm.inertia[-1])) \
        + about_origin(10.0, r, np.zeros((3, 3)))
    got = about_origin(float(p.arm.mass[-1]), np.asarray(p.arm.com[-1]), np.asarray(p.arm.inertia[-1]))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    # no draw, no change
    q = perturb(m, {})
    np.testing.assert_array_equal(np.asarray(q.arm.inertia), np.asarray(m.arm.inertia))


MC_FLAGS = ["--model", MODEL, "--scenario", "S1", "--samples", "3", "--chunk", "2", "--duration", "0.1", "--quiet"]
VALUES = ["mass_scale", "added_mass_scale", "damping_scale", "com_shift_x", "com_shift_y", "com_shift_z", "payload"]


@pytest.fixture(scope="module")
def two_controllers(tmp_path_factory):
    """proposed and smc on the default uncertainty: 3 samples, chunks of 2 (one program)."""
    out = tmp_path_factory.mktemp("mc") / "two"
    assert main(["montecarlo", *MC_FLAGS, "--controllers", "proposed,smc", "--out", str(out)]) == 0
    return out


def _rows(path):
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    return header, [dict(zip(header, l.split(","))) for l in lines[1:]]


def test_montecarlo_two_controllers_same_draws(capsys, two_controllers, tmp_path):
    s = json.loads((two_controllers / "summary.json").read_text())
    for k in [f"J{i}" for i in range(1, 9)] + ["loss"]:
        assert set(s[k]) == {"mean", "std", "q05", "q50", "q95", "worst"}
    assert s["samples"] == 3 and set(s["by_controller"]) == {"proposed", "smc"}
    check_golden("samples.csv", two_controllers / "samples.csv")     # byte for byte, across refactorings
    check_manifest_is_printed_job(["montecarlo", *MC_FLAGS, "--controllers", "proposed,smc"], two_controllers)
    header, rows = _rows(two_controllers / "samples.csv")
    assert len(rows) == 2 * 3 and header[2:2 + len(VALUES)] == VALUES
    # the failure rate is the fraction of samples that diverged or broke a threshold (J7 > 2)
    for c in ("proposed", "smc"):
        sel = [r for r in rows if r["controller"] == c]
        failed = [r["diverged"] == "true" or any(float(r[j]) > t for j, t in DEFAULT_FAILURE.items()) for r in sel]
        assert [r["failed"] == "true" for r in sel] == failed
        assert s["by_controller"][c]["failure_rate"] == pytest.approx(np.mean(failed))
        ok = [r for r in sel if r["diverged"] != "true"]
        assert s["by_controller"][c]["loss"]["worst"] == pytest.approx(
            max(sum(float(r[f"J{i}"]) for i in range(1, 7)) for r in ok), rel=1e-12)
    # the same drawn values for both controllers, different J
    assert [[r[k] for k in VALUES] for r in rows[:3]] == [[r[k] for k in VALUES] for r in rows[3:]]
    assert [r["J1"] for r in rows[:3]] != [r["J1"] for r in rows[3:]]
    assert (two_controllers / "boxplots.png").stat().st_size > 5000
    # the same seed gives the same numbers
    rc, _, _ = run(capsys, "montecarlo", *MC_FLAGS, "--controllers", "proposed,smc", "--out", str(tmp_path / "again"))
    assert rc == 0
    assert (tmp_path / "again" / "samples.csv").read_text() == (two_controllers / "samples.csv").read_text()


@pytest.fixture(scope="module")
def two_gain_sets(tmp_path_factory, two_controllers):
    """The fixture's controllers under two gain files: paper.toml (the paper's gains, as the
    fixture runs) and stiff.toml; chunks of 1 sample x 2 sets = the fixture's 2 lanes, so its
    compiled program serves."""
    d = tmp_path_factory.mktemp("mc-gains")
    (d / "paper.toml").write_text("[proposed]\nK_s = 2000\n")
    (d / "stiff.toml").write_text("[proposed]\nK_s = 4000\n[smc]\nK6 = [1, 1, 1, 2, 2, 2]\n")
    flags = [*MC_FLAGS, "--chunk", "1", "--controllers", "proposed,smc",
             "--gains", f"{d / 'paper.toml'},{d / 'stiff.toml'}"]
    assert main(["montecarlo", *flags, "--out", str(d / "run")]) == 0
    return d, flags


def test_gain_sets_share_the_draws(capsys, two_controllers, two_gain_sets):
    """--gains A,B: a row per sample, controller and gain set (column gains, the files'
    stems); the same draws for every set, the paper's set gives the single run's J; by_gains
    in summary.json; a run cut mid-sample resumes to the same file."""
    d, flags = two_gain_sets
    header, rows = _rows(d / "run" / "samples.csv")
    _, single = _rows(two_controllers / "samples.csv")
    assert header[:3] == ["sample", "controller", "gains"] and len(rows) == 2 * 3 * 2
    assert [(r["controller"], r["sample"], r["gains"]) for r in rows] == [
        (c, str(i), g) for c in ("proposed", "smc") for i in range(3) for g in ("paper", "stiff")]
    by_set = {g: [r for r in rows if r["gains"] == g] for g in ("paper", "stiff")}
    assert [[r[k] for k in VALUES] for r in by_set["paper"]] == [[r[k] for k in VALUES] for r in by_set["stiff"]] \
        == [[r[k] for k in VALUES] for r in single]
    J = [f"J{i}" for i in range(1, 9)]
    np.testing.assert_allclose([[float(r[j]) for j in J] for r in by_set["paper"]],
                               [[float(r[j]) for j in J] for r in single], rtol=1e-12)
    for c in ("proposed", "smc"):
        assert [r["J1"] for r in by_set["stiff"] if r["controller"] == c] != \
            [r["J1"] for r in single if r["controller"] == c]
    s = json.loads((d / "run" / "summary.json").read_text())
    ref = json.loads((two_controllers / "summary.json").read_text())
    assert set(s["by_gains"]) == {"paper", "stiff"} and s["gains"] == "paper"
    for g, body in s["by_gains"].items():
        assert set(body) == set(ref) and set(body["by_controller"]) == {"proposed", "smc"}
    assert s["by_gains"]["paper"]["loss"] == pytest.approx(ref["loss"], rel=1e-12)
    assert s["by_gains"]["stiff"]["loss"] != pytest.approx(ref["loss"], rel=1e-6)
    # cut after 3 rows (sample 1 under paper only) and half a row: the rerun completes it
    part = d / "part"
    lines = (d / "run" / "samples.csv").read_text().splitlines(keepends=True)
    shutil.copytree(d / "run", part, ignore=shutil.ignore_patterns(".lock"))
    (part / "samples.csv").write_text("".join(lines[:4]) + lines[4][:10])
    rc, out, _ = run(capsys, "montecarlo", *[f for f in flags if f != "--quiet"], "--out", str(part))
    assert rc == 0 and (part / "samples.csv").read_text() == "".join(lines)
    # the console names the failure criterion and rounds its numbers
    assert "(0/3 diverged or J7 > 2 m)" in out and "smc / stiff: failure rate" in out, out
    assert not re.search(r"\d\.\d{6}", out), out


@pytest.mark.parametrize("files, needle", [
    ("{a},", "--gains: empty element"),
    ("{a},,{a}", "--gains: empty element"),
    ("{a},{d}/missing.toml", "missing.toml"),
    ("{a},{d}/../{dn}/a.toml", "named twice"),
])
def test_bad_gains_lists_exit_2(capsys, tmp_path, files, needle):
    (tmp_path / "a.toml").write_text("[proposed]\nK_s = 2000\n")
    text = files.format(a=tmp_path / "a.toml", d=tmp_path, dn=tmp_path.name)
    rc, _, err = run(capsys, "montecarlo", *MC_FLAGS, "--gains", text, "--out", str(tmp_path / "out"))
    lines = [l for l in err.splitlines() if l.strip()]
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err


def test_gain_set_names_are_stems_unless_they_collide():
    from sweeps.commands.montecarlo import gain_sets_of
    assert gain_sets_of(None) == ([None], [""])
    assert gain_sets_of("x/a.toml, y/b.toml")[1] == ["a", "b"]
    assert gain_sets_of("x/a.toml,y/a.toml,b.toml")[1] == ["x/a.toml", "y/a.toml", "b"]


def test_controller_flag_picks_the_controllers(capsys, two_controllers, tmp_path):
    """--controller (a synonym of --controllers) runs only the named controller(s), on the
    draws the same seed gives any other run."""
    _, both = _rows(two_controllers / "samples.csv")
    rc, _, err = run(capsys, "montecarlo", *MC_FLAGS, "--controller", "smc", "--out", str(tmp_path / "smc"))
    assert rc == 0, err
    s = json.loads((tmp_path / "smc" / "summary.json").read_text())
    assert s["controller"] == "smc" and set(s["by_controller"]) == {"smc"}
    _, rows = _rows(tmp_path / "smc" / "samples.csv")
    assert rows == [r for r in both if r["controller"] == "smc"]


def test_current_model_reaches_the_missions(capsys, tmp_path):
    """--current-model relative changes the samples (a drawn Gauss-Markov current flows) and
    is part of the run's identity (a rerun into the same directory with the other model is
    refused). S1 and the default model quantities keep the fixture's compiled program."""
    from sweeps.config.uncertainty import DEFAULT        # its model quantities: the fixture's program
    unc = "".join(f"[uncertainty.{k}]\n" + "".join(f"{kk} = {vv!r}\n" for kk, vv in v.items()) for k, v in DEFAULT.items())
    (tmp_path / "unc.toml").write_text(unc + "[uncertainty.gm_sigma]\nvalue = 0.3\n")
    flags = [*MC_FLAGS, "--uncertainty", str(tmp_path / "unc.toml")]
    J1 = {}
    for cm in ("relative", "fossen"):
        rc, _, err = run(capsys, "montecarlo", *flags, "--current-model", cm, "--out", str(tmp_path / cm))
        assert rc == 0, err
        J1[cm] = [r["J1"] for r in _rows(tmp_path / cm / "samples.csv")[1]]
    assert json.loads((tmp_path / "relative" / "manifest.json").read_text())["resolved"]["current_model"] == "relative"
    assert J1["relative"] != J1["fossen"]
    rc, _, err = run(capsys, "montecarlo", *flags, "--out", str(tmp_path / "relative"))
    assert rc == 2 and "other settings" in err


@pytest.mark.parametrize("flags, needle", [
    (["--controller", "lqr"], "--controller: unknown controller 'lqr'"),
    (["--controller", "pid,lqr"], "--controller: unknown controller 'lqr'"),
    (["--controllers", "smc,smc"], "named twice"),
    (["--controller", ","], "name at least one controller"),
    (["--controller", "pid", "--controllers", "smc"], "not both"),
])
def test_bad_controller_names_exit_2(capsys, tmp_path, flags, needle):
    rc, _, err = run(capsys, "montecarlo", *MC_FLAGS, *flags, "--out", str(tmp_path))
    lines = [l for l in err.splitlines() if l.strip()]
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err


def test_com_and_cob_shifts_are_drawn_per_axis():
    """Each axis of the COM and COB shifts is its own draw of the configured distribution:
    per-axis σ within 5 standard errors, axes uncorrelated (|r| < 5/√N), and perturb moves
    the vehicle's COM / COB by the drawn 3-vector."""
    import jax
    N = 20000
    unc = {"com_shift": ("normal", {"mean": 0.0, "std": 0.005}),
           "cob_shift": ("uniform", {"low": -0.01, "high": 0.01})}
    vals = draw_model_values(unc, N, np.random.default_rng(0))
    m = u.load_model_file(MODEL)
    p = jax.jit(jax.vmap(perturb, in_axes=(None, 0)))(m, {k: jnp.asarray(v) for k, v in vals.items()})
    for name, sigma in (("com", 0.005), ("cob", 0.02 / np.sqrt(12))):
        d = np.asarray(getattr(p.vehicle, name)) - np.asarray(getattr(m.vehicle, name))
        assert d.shape == (N, 3)
        np.testing.assert_allclose(d, vals[f"{name}_shift"], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(d.std(axis=0), sigma, rtol=5 * np.sqrt(0.5 / N))   # 5 SE of a normal σ (a uniform's is smaller)
        np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=5 * sigma / np.sqrt(N))
        r = np.corrcoef(d.T)
        assert np.abs(r[np.triu_indices(3, 1)]).max() < 5 / np.sqrt(N), r
    # a fixed shift moves all three axes by the value; no shift, no move
    q = perturb(m, {"com_shift": jnp.asarray(0.01)})
    np.testing.assert_allclose(np.asarray(q.vehicle.com) - np.asarray(m.vehicle.com), 0.01, rtol=1e-12)
    fixed = draw_model_values({"cob_shift": ("fixed", {"value": 0.02})}, 4, np.random.default_rng(0))
    np.testing.assert_array_equal(fixed["cob_shift"], np.full((4, 3), 0.02))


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
    assert rc == 2 and "other settings" in err


def test_two_runs_into_one_out_one_refused_one_complete(capsys, tmp_path):
    """A child `uvms montecarlo` holds --out; the same command started beside it exits 2 with
    one line naming the holder, and the child completes with exactly one row per sample and
    controller (its own compilation cache)."""
    import os
    import subprocess
    import sys
    import time
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "shared"
    argv = ["montecarlo", *MC_FLAGS, "--controllers", "proposed,smc", "--out", str(out)]
    env = {k: v for k, v in os.environ.items() if k != "UVMS_NO_CACHE"}
    env.update(JAX_COMPILATION_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(root))
    child = subprocess.Popen([sys.executable, "-m", "sweeps.cli", *argv], env=env, cwd=root,
                             stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.time()
        while not ((out / ".lock").exists() and str(child.pid) in (out / ".lock").read_text()):
            assert child.poll() is None and time.time() - t0 < 120, "the child never took the lock"
            time.sleep(0.05)
        rc, _, err = run(capsys, *argv)
        assert rc == 2 and len(err.strip().splitlines()) == 1 and f"pid {child.pid}" in err, err
        assert child.wait(timeout=300) == 0, child.stderr.read()
    finally:
        child.kill()
    _, rows = _rows(out / "samples.csv")
    assert sorted((r["controller"], r["sample"]) for r in rows) == sorted(
        (c, str(i)) for c in ("proposed", "smc") for i in range(3))


@slow("74 s of CI: two subprocesses compile the Monte Carlo program from nothing; a multi-host run")
def test_two_processes_with_jax_distributed(two_controllers, tmp_path):
    """`uvms montecarlo --distributed` on 2 processes (jax.distributed over loopback, 1 device
    each) gives the single-process samples.csv: the same draws and rows (process 0 writes
    --out, process 1 a scratch copy below it); J to float32 precision (the children run
    float32, this process float64)."""
    import os
    import socket
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[1]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {k: v for k, v in os.environ.items() if k != "UVMS_NO_CACHE"}
    env.update(JAX_COMPILATION_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(root),
               XLA_FLAGS="--xla_force_host_platform_device_count=1")
    out = tmp_path / "dist"
    argv = ["montecarlo", *MC_FLAGS, "--controllers", "proposed,smc", "--out", str(out), "--distributed",
            "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2"]
    procs = [subprocess.Popen([sys.executable, "-m", "sweeps.cli", *argv, "--process-id", str(i)], env=env, cwd=root)
             for i in range(2)]
    for p in procs:
        assert p.wait(timeout=300) == 0
    header, ref = _rows(two_controllers / "samples.csv")
    for path in (out / "samples.csv", out / ".process-1" / "samples.csv"):
        h, rows = _rows(path)
        assert h == header and len(rows) == len(ref)
        for a, b in zip(rows, ref):
            assert [a[k] for k in header[:2 + len(VALUES)]] == [b[k] for k in header[:2 + len(VALUES)]]
            np.testing.assert_allclose([float(a[f"J{i}"]) for i in range(1, 9)],
                                       [float(b[f"J{i}"]) for i in range(1, 9)], rtol=1e-5)
            assert (a["diverged"], a["settled"]) == (b["diverged"], b["settled"])
