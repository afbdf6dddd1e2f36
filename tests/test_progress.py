"""Progress lines (`sweeps/progress.py`): a phase says what runs, how long it took and what it
compiled (as JAX reports it); the ETA of a loop; and `uvms tune`'s lines and its report's
starting point, on a run whose compiled programs are stand-ins (tuning programs compile for
minutes: tests/test_tuning.py runs the real ones)."""

import contextlib
import csv
import io
import json
import re
from pathlib import Path

import jax
import jax.monitoring
import jax.numpy as jnp
import numpy as np
import pytest

from sweeps.progress import Eta, Progress

MODEL = str(Path(__file__).parent / "models" / "phoenix_2link.toml")
BACKEND = "/jax/core/compile/backend_compile_duration"


def test_a_phase_says_what_it_compiled():
    lines = []
    progress = Progress(lines.append)
    with progress.phase("tiny"):
        jax.jit(lambda x: x * 3.0 + 1.0)(jnp.ones(3)).block_until_ready()
    with progress.phase("from the cache"):
        jax.monitoring.record_event("/jax/compilation_cache/compile_requests_use_cache")
        jax.monitoring.record_event("/jax/compilation_cache/cache_hits")
        jax.monitoring.record_event_duration_secs(BACKEND, 0.2)
    with progress.phase("written"):
        for name, seconds in (("/jax/compilation_cache/cache_misses", 7.5), (None, 0.5)):
            if name:
                jax.monitoring.record_event(name)
            jax.monitoring.record_event_duration_secs(BACKEND, seconds)
    with progress.phase("nothing"):
        pass
    # the suite's cache is off: no cache (or, before a command switched it off, JAX's own without a directory)
    assert lines[0] == "  tiny ..." and re.fullmatch(r"  tiny: done in \d+\.\d s \(compiled in \d+\.\d s(; not cached)?\)",
                                                     lines[1])
    assert lines[3].endswith("(loaded from the compilation cache)")
    assert lines[5].endswith("(compiled in 8.0 s; cached for later runs)")          # the longest: written
    assert re.fullmatch(r"  nothing: done in \d+\.\d s", lines[7])
    quiet = Progress(None)
    with quiet.phase("silent"):
        pass
    assert list(quiet.first(iter([1, 2]), "first")) == [1, 2] and len(lines) == 8


def test_eta_from_the_second_step():
    eta = Eta(5, limit_s=1e6)
    assert eta.tick() == ""                                    # the first step compiles: no pace yet
    assert re.fullmatch(r"ETA \d+ s", eta.tick())
    assert Eta(5, limit_s=0.0).tick() == "" and re.fullmatch(r"ETA 0 s", _ticks(Eta(5, limit_s=0.0), 2))


def _ticks(eta, n):
    return [eta.tick() for _ in range(n)][-1]


# --- uvms tune on stand-in programs ----------------------------------------------------------

def _fakes(monkeypatch, held):
    """Stand-ins for the compiled tuning programs (sweeps/engine/tuning_programs.py), with their
    signatures: the loss J = 1, a step θ ← 0.9 θ, the held-out J of gain set b = 1 + b (`held`
    collects the gain sets it is given); the hinge's starting margins m0 = 1 and the report's
    exact ones m_3 = 2 β λ_min(K_Θ), the others 1 (tests/test_tuning.py checks the real ones)."""
    from sweeps.commands import tune_report
    from sweeps.engine import tuning_programs
    from tuning import objective
    from uvms_jax import stability

    def loss(missions, tuning):
        n = len(tuning.problems)
        return lambda th, data, w, l_ref, m0: (jnp.sum(th ** 2), {"J_mean": jnp.ones((n, 8)),
                                                                   "diverged": jnp.zeros(n, int)})

    def step(missions, tuning, opt, settings, mode, checkpoint, multi=False):
        n = len(tuning.problems)

        def fn(th, state, data, w, l_ref, m0):
            aux = {"tracking": jnp.sum(th ** 2), "penalty": jnp.zeros(()), "J_mean": jnp.ones((n, 8)),
                   "diverged": jnp.zeros(n, int), "margins": jnp.ones(4), "grad": th}
            return 0.9 * th, state, jnp.sum(th ** 2), aux, jnp.linalg.norm(th), jnp.asarray(True)
        return fn

    def holdout(mission, prob):
        def fn(v, d):
            held.append(jax.tree_util.tree_map(np.asarray, v))
            B, H = np.shape(v.K_s)[0], np.shape(jax.tree_util.tree_leaves(d.dists)[0])[0]
            return np.ones((B, H, 8)) * (1.0 + np.arange(B))[:, None, None], np.zeros((B, H), bool)
        return fn
    monkeypatch.setattr(tuning_programs, "loss", loss)
    monkeypatch.setattr(tuning_programs, "step", step)
    monkeypatch.setattr(tuning_programs, "holdout", holdout)
    monkeypatch.setattr(objective, "margins_of", lambda space, theta, M_hat, eps: jnp.ones(4))   # the hinge's m0
    # the report's exact margins: m_3 = 2 β λ_min(K_Θ) of the gains it is given (the rest 1)
    m3 = lambda g: 2.0 * float(g.beta) * float(np.min(1.0 / np.asarray(g.K_theta_inv)))
    monkeypatch.setattr(tune_report, "_margins", lambda: lambda g, M_hat, eps: stability.Margins(
        m_1=1.0, m_2=1.0, m_3=m3(g), r_star=1.0))
    monkeypatch.setattr(tune_report, "plot_history", lambda *a: None)


@pytest.fixture(scope="module")
def tune_run(tmp_path_factory):
    """`uvms tune` on the stand-ins, β = 0 as given (the paper's) and free: (stdout lines, --out,
    the gain sets the held-out program was given)."""
    from sweeps.cli import main
    held, out, d = [], io.StringIO(), tmp_path_factory.mktemp("tune") / "t"
    with pytest.MonkeyPatch.context() as monkeypatch, contextlib.redirect_stdout(out):
        _fakes(monkeypatch, held)
        assert main(["tune", "--model", MODEL, "--duration", "0.05", "--seeds", "2", "--steps", "3", "--holdout", "2",
                     "--mode", "forward", "--free", "K_s,beta", "--tie", "identity", "--out", str(d)]) == 0
    return out.getvalue().splitlines(), d, held


def test_tune_steps_say_an_eta_from_the_second(tune_run):
    """The step lines gain an ETA from step 1 on; the first step (which compiles) and the
    held-out evaluation run inside phase lines."""
    out, _, _ = tune_run
    steps = [line for line in out if re.match(r"  step +\d+  loss ", line)]
    assert len(steps) == 3 and "ETA" not in steps[0] and all(re.search(r"ETA \d+ s$", s) for s in steps[1:])
    i = next(i for i, line in enumerate(out) if "tracing and compiling the tuning gradient" in line)
    assert out[i].endswith(" ...") and re.search(r": done in \d+\.\d s", out[i + 1]) and out[i + 2] == steps[0]
    assert any(line.startswith("  held-out evaluation of the given, starting and tuned gains") and "done in" in line
               for line in out)


def test_tune_report_initial_is_history_step_0(tune_run):
    """β = 0 as given with β free: the tuner starts at β = 1e-3, and report.json's "initial" is
    that point, history.csv's step 0 (its gains, margins and held-out evaluation), with the
    gains as given beside it (report.json, report.md, stdout)."""
    out, d, held = tune_run
    assert any("the tuner starts at beta 0 -> 0.001" in line for line in out)
    with open(d / "history.csv") as f:
        step0 = next(csv.DictReader(f))
    rep = json.loads((d / "report.json").read_text())
    start, given = rep["initial_gains"], rep["given_gains"]
    assert float(step0["beta"]) == pytest.approx(start["beta"]) and start["beta"] == pytest.approx(1e-3)
    assert start["K_s"] == pytest.approx([float(step0["K_s"])] * 6) and given["beta"] == 0.0
    assert rep["start_changes"] == {"beta": {"given": 0.0, "start": pytest.approx(1e-3)}}
    # the held-out program saw [start, tuned], then [given, given]: "initial" is the start's row
    assert [float(g.beta[0]) for g in held] == [pytest.approx(1e-3), 0.0]
    assert rep["scenarios"]["S2"]["initial"]["loss"] == 6.0 and rep["given"]["scenarios"]["S2"]["loss"] == 6.0
    assert rep["margins"]["initial"]["m_3"] == pytest.approx(2 * 1e-3 / 50)            # m_3 = 2 β λ_min(K_Θ)
    assert rep["given"]["margins"]["m_3"] == 0.0
    md = (d / "report.md").read_text()
    assert "| S2 | given |" in md and "| S2 | initial |" in md and "history.csv's step 0" in md
    assert "| given | " in md and "beta 0 -> 0.001" in md
