"""Tests run in float64 (the validation path); test_float32.py checks the fast path.

The commands that tests call in process (`sweeps.cli.main`) switch the persistent
compilation cache on by default; the suite turns it off for its own process
(UVMS_NO_CACHE=1): one long process that compiles hundreds of programs and loads others
back from disk crashed once inside XLA's deserialization (jaxlib 0.10.2), and a test run
must not depend on the user's cache. Subprocess tests (tests/test_cache.py,
tests/test_sweep.py) give each child its own cache directory."""
import os

import jax
import jax.numpy as jnp

from uvms_jax import spatial as sp
from uvms_jax.controllers.base import Controller
from uvms_jax.types import _pytree

jax.config.update("jax_enable_x64", True)
os.environ["UVMS_NO_CACHE"] = "1"


GOLDEN = os.path.join(os.path.dirname(__file__), "golden")

# The test files, longest first (seconds of one worker, measured with --durations on the
# 2-core machine; the rest follow in collection order). `--dist loadfile` hands whole files
# to the workers, and with `--no-loadscope-reorder` (the README's test command) it hands them
# out in this order: longest processing time first, so the ~900 s of test_tuning.py does not
# start last and finish alone.
LONGEST_FIRST = ("test_tuning.py", "test_notebooks.py", "test_sweep.py", "test_physics.py", "test_montecarlo.py",
                 "test_cache.py", "test_table.py", "test_missions.py", "test_plugins.py", "test_integrators.py", "test_cli_plant.py",
                 "test_plant_realism.py", "test_bench.py", "test_cli.py", "test_regression.py",
                 "test_controllers.py", "test_float32.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))     # stable: file order kept inside


# The adaptive estimate's end-of-mission error (`uvms_jax.health`, columns theta_*): Θ̂_g is an
# integral over the whole mission differenced against the truth in float32, so its last digits
# follow XLA's fusion of each program shape (sharding, chunk padding, worker process): measured
# up to 5e-6 relative between shapes whose J's agree to the bit. Compared to THETA_RTOL, far
# below the drift flag's tolerance of 1.
THETA_RTOL = 1e-4


def is_theta(column: str) -> bool:
    return column.startswith("theta_")


def check_golden(name, path, drop_columns=()):
    """The file at `path` equals tests/golden/NAME byte for byte (CSV columns named in
    `drop_columns`, e.g. wall times, left out of the comparison; the theta_* columns to
    THETA_RTOL): outputs that a refactoring must not change (fixed seeds, float64, this
    machine's XLA). UVMS_WRITE_GOLDEN=1 rewrites the golden copy instead: do that only for a
    change that is meant to move the numbers, and say why in the commit."""
    import shutil
    golden = os.path.join(GOLDEN, name)
    if os.environ.get("UVMS_WRITE_GOLDEN") == "1":
        os.makedirs(GOLDEN, exist_ok=True)
        shutil.copyfile(path, golden)
        return

    def split(f):
        with open(f, "rb") as fh:
            data = fh.read()
        lines = [l.split(",") for l in data.decode().splitlines()]
        if not name.endswith(".csv") or not any(is_theta(c) for c in lines[0]) and not drop_columns:
            return data, []
        keep = [i for i, c in enumerate(lines[0]) if c not in drop_columns and not is_theta(c)]
        close = [i for i, c in enumerate(lines[0]) if is_theta(c)]
        return ("\n".join(",".join(l[i] for i in keep) for l in lines).encode(),
                [[l[i] for i in close] for l in lines[1:]])
    (a, ta), (b, tb) = split(path), split(golden)
    assert a == b, f"{path} differs from tests/golden/{name}"
    assert len(ta) == len(tb)
    for ra, rb in zip(ta, tb):
        for x, y in zip(ra, rb):
            assert (x == y) if "" in (x, y) or x in ("true", "false") else abs(float(x) - float(y)) <= THETA_RTOL * abs(float(y)), \
                f"{path}: a theta_* cell {x} differs from tests/golden/{name}'s {y}"


# --- a tiny PD controller (test-only) -------------------------------------------------------


@_pytree
class PDGains:
    kp: jax.Array   # (6,) on [R^T (p_d - p); 2 sign(w) vec(q^-1 ⊗ q_d)]
    kd: jax.Array   # (6,) on ν_d - ν
    ki: jax.Array   # (6,) on the integral of the pose error (the controller state)
    kpq: jax.Array  # (n,)
    kdq: jax.Array  # (n,)


def _pd_error(meas, ref):
    x = meas.state
    e_p = sp.matTvec(sp.quat_to_rot(x.quat), ref.p - x.p)
    qe = sp.quat_multiply(jnp.concatenate([x.quat[:1], -x.quat[1:]]), ref.quat)
    return jnp.concatenate([e_p, 2.0 * jnp.where(qe[0] < 0, -1.0, 1.0) * qe[1:]])


def _pd_init(gains, nominal, meas, ref):
    return {"integral": jnp.zeros_like(meas.state.nu)}


def _pd_step(gains, ctrl, nominal, meas, ref, dt):
    x = meas.state
    e = _pd_error(meas, ref)
    integral = ctrl["integral"] + e * dt
    tau_v = gains.kp * e + gains.kd * (ref.nu - x.nu) + gains.ki * integral
    tau_q = gains.kpq * (ref.q - x.q) + gains.kdq * (ref.qd - x.qd)
    return jnp.concatenate([tau_v, tau_q]), {"integral": integral}


PD = Controller(_pd_init, _pd_step)


def pd_gains(n, kp=2000.0, kd=5000.0, ki=10.0):
    f = lambda v, k: jnp.full(k, v, jnp.float64)
    return PDGains(kp=f(kp, 6), kd=f(kd, 6), ki=f(ki, 6), kpq=f(500.0, n), kdq=f(200.0, n))


def check_manifest_is_printed_job(argv, out_dir):
    """The manifest of the run of `argv` (which wrote `out_dir`) records, under "job", exactly
    the job description that `argv --print-job` prints (sweeps.config.describe): what ran is
    what is recorded. --print-job compiles nothing and writes no directory."""
    import contextlib
    import io
    import json
    from pathlib import Path
    from sweeps.cli import main
    out_dir = Path(out_dir)
    argv = [str(a) for a in argv]
    if "--out" in argv:                      # the printed job does not depend on --out: a fresh path
        i = argv.index("--out")
        argv = argv[:i] + argv[i + 2:]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(argv + ["--print-job", "--out", str(out_dir.parent / (out_dir.name + "-printed-job"))])
    assert rc == 0
    assert not (out_dir.parent / (out_dir.name + "-printed-job")).exists()
    printed = json.loads(buf.getvalue())
    assert json.loads((out_dir / "manifest.json").read_text())["job"] == printed
    return printed


# Slow tests: left out of the README's test command to keep CI within its 20-minute budget on
# the 2-core machine (measured at this commit: 23 m 44 s with them, cold), each with its cost;
# `UVMS_SLOW_TESTS=1 python -m pytest ...` runs them. What they check is also reached by
# faster tests (named in each reason), not replaced.
SLOW_TESTS = os.environ.get("UVMS_SLOW_TESTS") == "1"


def slow(reason: str):
    """skipif(not UVMS_SLOW_TESTS) with the test's cost and what covers it meanwhile."""
    import pytest
    return pytest.mark.skipif(not SLOW_TESTS, reason=f"slow test (UVMS_SLOW_TESTS=1 runs it): {reason}")
