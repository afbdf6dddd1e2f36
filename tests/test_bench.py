"""`uvms bench`'s NumPy + Pinocchio baseline and its output (small model, tiny runs).

The baseline must step exactly like `uvms_jax.integrators.step` (same integrator, sub-steps,
current model, Froude–Krylov force included), bench.json must carry the baseline's
integrator and cores and the pinocchio.aba bound, the closed-loop seeds must be distinct
draws, and without Pinocchio the command must still run its JAX rows and exit 0.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio  # noqa: F401  (in the [test] extra: a missing install fails, not skips)
import pytest

import uvms_jax as u
from sweeps.commands import bench
from sweeps.cli import build_parser, main

MODEL = str(Path(__file__).parent / "models" / "phoenix_2link.toml")
ROOT = Path(__file__).resolve().parents[1]


def _jax_steps(model, s, tau, current, method, substeps, steps):
    """`steps` control periods of integrators.step (jitted once per method)."""
    f = jax.jit(lambda s, c, t: u.integrators.step(model, s, tau, bench.DT, c, method, substeps, t))
    for k in range(steps):
        s = f(s, current, k * bench.DT)
    return s


@pytest.mark.parametrize("method", ["rk2", "rk4", "euler"])
def test_baseline_steps_like_the_jax_integrator(method):
    from sweeps.engine.baseline import NumpyPinocchioPlant
    model = u.load_model_file(MODEL)
    plant = NumpyPinocchioPlant(model)
    x, s = bench.baseline_state(model)
    tau = np.linspace(-20.0, 20.0, model.nv)
    vc, ac = np.array([0.3, -0.2, 0.4]), np.array([0.5, 0.3, -0.4])     # a_c ≠ 0: Froude–Krylov acts
    for flow in (1.0, 0.0):                                             # current models fossen, relative
        cur = u.Current(jnp.asarray(vc), jnp.asarray(ac), jnp.asarray(flow))
        ours = _jax_steps(model, s, jnp.asarray(tau), cur, method, 2, 3)
        y = x
        for k in range(3):
            y = plant.step(y, tau, bench.DT, (vc, ac, flow), method, 2, k * bench.DT)
        want = np.concatenate([ours.p, ours.quat, ours.nu, ours.qd, ours.q])
        got = np.concatenate(y)                                         # (p, quat, ζ = [ν; q̇], q)
        assert np.abs(got - want).max() < 1e-12 * max(1.0, np.abs(want).max()), (method, flow)
        assert np.abs(y[2] - x[2]).max() > 1e-3                        # it moved


def test_baseline_includes_the_froude_krylov_force():
    # a still, neutrally placed body in water accelerating at a_c: the baseline's ζ̇ changes by
    # M⁻¹ Σ J_iᵀ (ρ V_i [a_ci; r_b,i × a_ci] + M_A,i a_flow,i) between current models
    from sweeps.engine.baseline import NumpyPinocchioPlant
    model = u.load_model_file(MODEL)
    plant = NumpyPinocchioPlant(model)
    x, _ = bench.baseline_state(model)
    zeta = np.zeros_like(x[2])
    ac = np.array([0.4, 0.0, 0.0])
    d = [plant.forward_dynamics(x[0], x[1], zeta, x[3], np.zeros(model.nv), np.zeros(3), ac, w) for w in (1.0, 0.0)]
    assert np.abs(d[0] - d[1]).max() > 1e-3
    # with the flow forces alone the vehicle accelerates with the water, in the +x direction
    assert d[0][0] - d[1][0] > 0


def test_bench_json_has_the_new_fields(capsys, tmp_path):
    rc = main(["bench", "--model", MODEL, "--batches", "2", "--dtypes", "float32", "--steps", "2", "--repeats", "1",
               "--baseline-steps", "3", "--aba-evals", "50", "--integrator", "rk4", "--substeps", "2",
               "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0
    b = json.loads((tmp_path / "bench.json").read_text())
    base, aba, row = b["baseline"], b["pinocchio_aba"], b["results"][0]
    assert base["integrator"] == "rk4" and base["substeps"] == 2 and base["cores"] == 1
    assert base["agreement_rel"] < 1e-10 and base["steps_per_s"] > 0
    assert base["evals_per_s"] == pytest.approx(base["steps_per_s"] * 8)
    assert aba["evals_per_s"] > 0 and aba["steps_per_s"] == pytest.approx(aba["evals_per_s"] / 8)
    assert b["jax_cores"] == bench.host_cores() and row["cores"] == b["jax_cores"]
    assert row["speedup_vs_baseline"] == pytest.approx(row["steps_per_s"] / base["steps_per_s"])
    assert row["speedup_vs_baseline_per_core"] == pytest.approx(row["speedup_vs_baseline"] / row["cores"])
    assert row["speedup_vs_aba"] == pytest.approx(row["steps_per_s"] / aba["steps_per_s"])
    assert "rk4" in out and "per core" in out and "pinocchio.aba" in out


def test_bench_help_states_its_defaults():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    text = " ".join(sub.choices["bench"].format_help().split())
    for needle in ("default rk2 (Heun)", "default 1,64,1024,8192", "default 200", "default 5", "default 500",
                   "default 20000", "default 1)"):
        assert needle in text, needle


def test_closed_loop_seeds_are_distinct_draws():
    from sweeps.engine import batch
    from sweeps.config.job import build
    m = build(u.load_model_file(MODEL), "S2", "proposed", None, 1.0, jnp.float32)
    d = batch.draws(m, 4, 0, bench.cl_spec())
    phases, scales = np.asarray(d.current_phase), np.asarray(d.current_scale)
    assert len({tuple(p) for p in phases.round(6)}) == 4 and len(set(scales.round(6))) == 4


def test_bench_without_pinocchio_runs_the_jax_rows(tmp_path):
    code = ("import sys; sys.modules['pinocchio'] = None; from sweeps.cli import main; "
            f"sys.exit(main(['bench', '--model', {MODEL!r}, '--batches', '1', '--dtypes', 'float32', "
            f"'--steps', '1', '--repeats', '1', '--out', {str(tmp_path)!r}]))")
    env = {**os.environ, "UVMS_NO_CACHE": "1", "JAX_PLATFORMS": "cpu"}
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stdout.splitlines() if "skipped" in ln or "install" in ln]
    assert len(lines) == 1 and "pip install pin" in lines[0] and "Pinocchio" in lines[0], r.stdout
    b = json.loads((tmp_path / "bench.json").read_text())
    assert b["baseline"] is None and b["pinocchio_aba"] is None
    assert b["results"][0]["steps_per_s"] > 0 and "speedup_vs_baseline" not in b["results"][0]
