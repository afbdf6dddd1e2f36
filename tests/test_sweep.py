"""`uvms sweep`: designs, bad input, chunking with one compiled program, resume after an
interruption (truncation and a real kill -9), and the sharded path on 2 host devices.

Tiny missions (0.1 s of S2, proposed controller, 5 gain sets x 2 seeds) keep it cheap;
the subprocess runs share a persistent compilation cache."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import THETA_RTOL, check_golden, is_theta, check_manifest_is_printed_job, slow
from sweeps.cli import main
from sweeps.config.design import parse_text

ROOT = Path(__file__).resolve().parents[1]
DESIGN = """
[sweep]
scenario = "S2"
controller = "proposed"
seeds = 2
method = "grid"
[sweep.gains.K_s]
values = [500, 1000, 2000, 4000, 8000]
"""
MODEL = str(Path(__file__).parent / "models" / "phoenix_2link.toml")   # plumbing: the two-link test model
FLAGS = ["--model", MODEL, "--duration", "0.1", "--chunk", "2", "--quiet"]


def _one_line_error(capsys, argv, needle):
    rc = main(argv)
    err = capsys.readouterr().err
    lines = [l for l in err.splitlines() if l.strip()]
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err
    assert "Traceback" not in err


# --- designs -----------------------------------------------------------------------------

def test_grid_product_log_spacing_and_index():
    d = parse_text("""[sweep]
method = "grid"
samples = 64
[sweep.gains.K_s]
values = [1, 2]
[sweep.gains."K_d[2]"]
min = 1
max = 100
n = 3
scale = "log"
""")
    assert d.columns == ["K_s", "K_d[2]"] and d.table.shape == (6, 2)
    np.testing.assert_allclose(d.table[:3, 1], [1, 10, 100])
    np.testing.assert_allclose(d.table[:, 0], [1, 1, 1, 2, 2, 2])
    assert d.params[1].gain == "K_d" and d.params[1].index == 2


@pytest.mark.parametrize("method", ["random", "lhs"])
def test_random_and_lhs_counts_bounds(method):
    d = parse_text(f"""[sweep]
method = "{method}"
samples = 20
seed = 3
[sweep.gains.beta]
min = 0.001
max = 10
scale = "log"
[sweep.gains."K_s[0]"]
min = 100
max = 200
""")
    t = d.table
    assert t.shape == (20, 2)
    # back to the unit cube (beta in log space): u in [0, 1)
    u = np.stack([(np.log(t[:, 0]) - np.log(0.001)) / (np.log(10) - np.log(0.001)), (t[:, 1] - 100) / 100], axis=1)
    if method == "random":   # uniform draws of numpy's default_rng(seed)
        np.testing.assert_allclose(u, np.random.default_rng(3).random((20, 2)), rtol=1e-12, atol=1e-12)
    else:                    # one point per stratum of each dimension
        for j in range(2):
            assert sorted(np.floor(u[:, j] * 20).astype(int)) == list(range(20))
    again = parse_text(f"[sweep]\nmethod = '{method}'\nsamples = 20\nseed = 3\n"
                       "[sweep.gains.beta]\nmin = 0.001\nmax = 10\nscale = 'log'\n"
                       "[sweep.gains.'K_s[0]']\nmin = 100\nmax = 200\n")
    np.testing.assert_array_equal(again.table, t)


BAD = [
    ("[sweep]\n[sweep.gains.K_zz]\nvalues = [1]\n", "unknown parameter 'K_zz'"),
    ("[sweep]\n[sweep.gains.K_s]\nvalues = []\n", "empty range"),
    ("[sweep]\n[sweep.gains.K_s]\nmin = 1\nmax = 2\nn = 0\n", "must be >= 1"),
    ("[sweep]\n[sweep.gains.K_s]\nmin = 5\nmax = 2\nn = 3\n", "min must be < max"),
    ("[sweep]\n[sweep.gains.K_s]\nmin = 0\nmax = 2\nn = 3\nscale = 'log'\n", "log scale needs min > 0"),
    ("[sweep]\nmethod = 'lhs'\nsamples = 0\n[sweep.gains.K_s]\nmin = 1\nmax = 2\n", "samples: must be >= 1"),
    ("[sweep]\n[sweep.gains.K_s]\nvalues = [-1, 2]\n", "gains must be >= 0"),
    ("[sweep]\n[sweep.gains.K_s]\nvalues = [nan]\n", "must be finite"),
    ("[sweep]\n[sweep.gains.K_s]\nvalues = [1, \n", "malformed TOML"),
    ("[sweep]\nmethod = 'sobol'\n[sweep.gains.K_s]\nvalues = [1]\n", "unknown method 'sobol'"),
    ("[sweep]\nsamplez = 3\n[sweep.gains.K_s]\nvalues = [1]\n", "unknown key 'samplez'"),
    ("[sweep]\n[sweep.gains.K_s]\nvalues = [1]\nstep = 2\n", "unknown key 'step'"),
    ("[sweep]\n[sweep.gains.'K_s[6]']\nvalues = [1]\n", "out of range"),
    ("[sweep]\n", "no parameters"),
]


@pytest.mark.parametrize("text, needle", BAD)
def test_bad_design_exits_2_one_line(capsys, tmp_path, text, needle):
    path = tmp_path / "d.toml"
    path.write_text(text)
    out = tmp_path / "out"
    _one_line_error(capsys, ["sweep", str(path), "--out", str(out)], needle)
    assert not out.exists()          # nothing partial that a rerun would trust


def test_bad_flags_exit_2(capsys, tmp_path):
    path = tmp_path / "d.toml"
    path.write_text(DESIGN)
    _one_line_error(capsys, ["sweep", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")],
                    "no such design file")
    _one_line_error(capsys, ["sweep", str(path), "--out", str(tmp_path / "o"), "--chunk", "0"],
                    "--chunk must be >= 1")


# --- the engine, in process --------------------------------------------------------------

def _csv_rows(path):
    return Path(path).read_text().splitlines()


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    """One uninterrupted in-process sweep (5 sets, chunk 2: 3 chunks, the last padded)."""
    from sweeps.engine import batch
    d = tmp_path_factory.mktemp("sweep")
    (d / "d.toml").write_text(DESIGN)
    before = batch.TRACES["count"]
    assert main(["sweep", str(d / "d.toml"), "--out", str(d / "full")] + FLAGS) == 0
    return d, batch.TRACES["count"] - before


def test_chunks_one_program_padding_and_stats(full_run):
    import jax.numpy as jnp
    from sweeps.engine import batch
    from sweeps.config.job import build
    import uvms_jax
    d, traces = full_run
    assert traces == 1                               # 3 chunks, one trace / compile
    check_golden("results.csv", d / "full" / "results.csv")         # byte for byte, across refactorings
    lines = _csv_rows(d / "full" / "results.csv")
    assert len(lines) == 6 and lines[0].startswith("K_s,J1_mean,")
    cols = lines[0].split(",")
    assert cols[cols.index("diverged"):] == (["diverged", "settled"] + [f"sat_{a}_mean" for a in
                                             ("X", "Y", "Z", "K", "M", "N", "q1", "q2")]
                                             + ["margin_1", "margin_2", "margin_3", "r_star"])
    assert (d / "full" / "scatter_loss.png").exists()
    # the design asks for 2 seeds but has no [sweep.disturbance]: they could not differ, so 1 ran
    man = json.loads((d / "full" / "manifest.json").read_text())
    assert man["seeds"] == 1 and man["resolved"]["disturbance_seeds"] == [0]
    assert man["model_file"] == MODEL and man["settle_tolerance"]["position_m"] > 0
    check_manifest_is_printed_job(["sweep", str(d / "d.toml")] + FLAGS, d / "full")
    units = json.loads((d / "full" / "units.json").read_text())["results.csv"]
    assert list(units) == cols and units["J7_mean"] == "m" and units["J8_worst"] == "N s"
    # the same compiled program from row 1 on: chunks [1,2], [3,4] (no padding) give the same
    # rows as [0,1], [2,3], [4,pad] did -> padding and chunk position do not change a row
    m = build(uvms_jax.load_model_file(MODEL), "S2", "proposed", None, 0.1, jnp.float32)
    table = np.array([[500.0], [1000.0], [2000.0], [4000.0], [8000.0]])
    before = batch.TRACES["count"]
    rows = [r for _, rs in batch.evaluate(m, table, ["K_s"], 1, 2, start=1) for r in rs]
    assert batch.TRACES["count"] == before
    full = [dict(zip(cols, map(float, l.split(",")))) for l in lines[2:]]
    for a, b in zip(rows, full):
        for c in cols:
            np.testing.assert_allclose(a[c], b[c], rtol=THETA_RTOL if is_theta(c) else 1e-6, err_msg=c)
    assert all(r["diverged"] == 0 and r["margin_1"] == r["K_s"] for r in rows)


def test_stats_skip_diverged_seeds():
    from sweeps.engine.batch import stats
    J = np.arange(2 * 3 * 8, dtype=float).reshape(2, 3, 8)
    div = np.array([[False, True, False], [True, True, True]])
    s = stats(J, div)
    np.testing.assert_allclose(s["J1_mean"][0], (J[0, 0, 0] + J[0, 2, 0]) / 2)
    np.testing.assert_allclose(s["J1_worst"][0], J[0, 2, 0])
    assert list(s["diverged"]) == [1, 3] and np.isnan(s["loss_mean"][1]) and np.isnan(s["J8_std"][1])


def test_resume_after_truncation(full_run, capsys):
    d, _ = full_run
    ref = _csv_rows(d / "full" / "results.csv")
    out = d / "cut"
    argv = ["sweep", str(d / "d.toml"), "--out", str(out)] + FLAGS
    assert main(argv) == 0
    assert _csv_rows(out / "results.csv") == ref      # same process, same program: exact
    # interruption after the first chunk, with half a line of the second one written
    (out / "results.csv").write_text("\n".join(ref[:3]) + "\n" + ref[3][:20])
    assert main(argv) == 0
    assert _csv_rows(out / "results.csv") == ref
    # a different design in the same directory -> exit 2, nothing overwritten
    (d / "other.toml").write_text(DESIGN.replace("8000", "9000"))
    _one_line_error(capsys, ["sweep", str(d / "other.toml"), "--out", str(out)] + FLAGS, "new --out")
    assert _csv_rows(out / "results.csv") == ref


# --- subprocesses: kill -9 and resume; 2 host devices vs 1 -------------------------------

def _env(tmp, devices, throttle=0.0):
    env = {k: v for k, v in os.environ.items() if k != "UVMS_NO_CACHE"}    # the children share a cache
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    env["JAX_COMPILATION_CACHE_DIR"] = str(tmp / "jax_cache")
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    env["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"
    env["UVMS_SWEEP_THROTTLE_S"] = str(throttle)
    env["PYTHONPATH"] = str(ROOT)
    return env


def _cmd(design, out):
    return [sys.executable, "-m", "sweeps.cli", "sweep", str(design), "--out", str(out)] + FLAGS


@slow("73 s of CI: a sweep killed with SIGKILL, resumed, and sharded over host devices (resuming "
      "through the store is also checked by test_store.py and test_csv_output.py; sharding only here)")
def test_kill_resume_and_sharded(full_run, tmp_path):
    """Subprocesses on the device count the in-process run did NOT use (1 vs 2): the same
    rows (rtol 1e-6) as in process; then kill -9 after the first chunk, rerun, and the
    file equals the uninterrupted subprocess run's exactly (persistent compilation cache)."""
    import jax
    d, _ = full_run
    ref_in = _csv_rows(d / "full" / "results.csv")
    devices = 1 if jax.device_count() >= 2 else 2
    design = tmp_path / "d.toml"
    design.write_text(DESIGN)
    ref, killed = tmp_path / "ref", tmp_path / "killed"
    subprocess.run(_cmd(design, ref), env=_env(tmp_path, devices), check=True, timeout=300)
    a = _csv_rows(ref / "results.csv")
    assert len(a) == len(ref_in) == 6 and a[0] == ref_in[0]
    _close_rows(a, ref_in)
    # kill -9 after the first chunk reached results.csv (chunks slowed to 6 s each, time for a second sweep to be refused)
    p = subprocess.Popen(_cmd(design, killed), env=_env(tmp_path, devices, throttle=6.0))
    try:
        t0 = time.time()
        while time.time() - t0 < 240:
            f = killed / "results.csv"
            if f.exists() and len(f.read_text().splitlines()) >= 3:
                break
            assert p.poll() is None, "finished before it could be killed"
            time.sleep(0.05)
        # a second sweep into the directory in use: exit 2, one line naming the holder, no row written
        second = subprocess.run(_cmd(design, killed), env=_env(tmp_path, devices), capture_output=True,
                                text=True, timeout=120)
        assert second.returncode == 2 and f"pid {p.pid}" in second.stderr, second.stderr
        assert len(second.stderr.strip().splitlines()) == 1
        os.kill(p.pid, signal.SIGKILL)
    finally:
        p.wait(timeout=30)
    assert p.returncode == -signal.SIGKILL
    assert 3 <= len(_csv_rows(killed / "results.csv")) < 6
    subprocess.run(_cmd(design, killed), env=_env(tmp_path, devices), check=True, timeout=300)
    assert _csv_rows(killed / "results.csv") == a


def test_heat_map_of_two_grid_parameters(tmp_path):
    from sweeps.commands.sweep import figure
    d = parse_text("[sweep]\n[sweep.gains.K_s]\nmin = 1\nmax = 100\nn = 3\nscale = 'log'\n"
                   "[sweep.gains.beta]\nvalues = [0, 0.1]\n")
    lines = ["K_s,beta,loss_mean"] + [f"{a},{b},{a * (1 + b)}" for a, b in d.table]
    (tmp_path / "results.csv").write_text("\n".join(lines) + "\n")
    assert figure(tmp_path, d) == "heatmap_loss.png" and (tmp_path / "heatmap_loss.png").stat().st_size > 0


def test_parallel_coordinates_and_best_sets(tmp_path):
    from sweeps.commands.sweep import figures_extra
    d = parse_text("[sweep]\n[sweep.gains.K_s]\nmin = 1\nmax = 100\nn = 3\nscale = 'log'\n"
                   "[sweep.gains.beta]\nvalues = [0, 0.1]\n")
    js = ",".join(f"J{j}_mean" for j in range(1, 7))
    lines = [f"K_s,beta,loss_mean,{js}"] + [f"{a},{b},{a * (1 + b)}," + ",".join(str(a * j) for j in range(1, 7))
                                            for a, b in d.table]
    (tmp_path / "results.csv").write_text("\n".join(lines) + "\n")
    assert figures_extra(tmp_path, d) == ["parallel_coordinates.png", "best_sets.png"]
    assert (tmp_path / "parallel_coordinates.png").stat().st_size > 5000 and (tmp_path / "best_sets.png").stat().st_size > 5000


def test_disturbance_table_makes_seeds_differ(tmp_path, capsys):
    """With [sweep.disturbance] spreads the seeds are different draws (std > 0); without it the
    seeds are the paper's deterministic case (std = 0, see full_run). Same compiled program:
    the spreads are traced values."""
    text = DESIGN.replace("values = [500, 1000, 2000, 4000, 8000]", "values = [1000, 2000]") + \
        "[sweep.disturbance]\ncurrent_scale = 0.3\nnoise_pos = 0.01\n"
    (tmp_path / "d.toml").write_text(text)
    capsys.readouterr()
    assert main(["sweep", str(tmp_path / "d.toml"), "--out", str(tmp_path / "o")] + FLAGS[:-1]) == 0
    err = capsys.readouterr().err            # progress: compiling first, then the run's own rate and ETA
    assert "warning" not in err and err.index("compiling") < err.index("compiled in") < err.index("chunk 1/1")
    lines = _csv_rows(tmp_path / "o" / "results.csv")
    header = lines[0].split(",")
    rows = [dict(zip(header, l.split(","))) for l in lines[1:]]
    assert len(rows) == 2 and all(float(r["J1_std"]) > 0 for r in rows)
    bad = tmp_path / "bad.toml"
    bad.write_text(DESIGN + "[sweep.disturbance]\nnoise_xyz = 0.1\n")
    _one_line_error(capsys, ["sweep", str(bad), "--out", str(tmp_path / "b")] + FLAGS, "noise_xyz: unknown field")
    bad.write_text(DESIGN + "[sweep.disturbance]\nnoise_pos = -0.1\n")
    _one_line_error(capsys, ["sweep", str(bad), "--out", str(tmp_path / "b")] + FLAGS, "noise_pos")


def _close_rows(rows, ref):
    """results.csv lines `rows` equal `ref` to 1e-6 (the theta_* columns to THETA_RTOL: conftest)."""
    theta = np.array([is_theta(c) for c in ref[0].split(",")])
    a = np.array([l.split(",") for l in rows[1:]], float)
    b = np.array([l.split(",") for l in ref[1:]], float)
    np.testing.assert_allclose(a[:, ~theta], b[:, ~theta], rtol=1e-6)
    np.testing.assert_allclose(a[:, theta], b[:, theta], rtol=THETA_RTOL)


@slow("67 s of CI: two subprocesses compile the sweep program from nothing; a multi-host run")
def test_two_processes_with_jax_distributed(full_run, tmp_path):
    """The same sweep on 2 processes (jax.distributed over loopback, 1 device each; gloo
    collectives on CPU) gives the in-process rows; process 0 writes --out, process 1 a
    scratch copy below it."""
    import socket
    d, _ = full_run
    ref_in = _csv_rows(d / "full" / "results.csv")
    design = tmp_path / "d.toml"
    design.write_text(DESIGN)
    with socket.socket() as s:                       # a free loopback port for the coordinator
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "dist"
    procs = [subprocess.Popen(_cmd(design, out) + ["--distributed", "--coordinator", f"127.0.0.1:{port}",
                                                   "--num-processes", "2", "--process-id", str(i)],
                              env=_env(tmp_path, 1)) for i in range(2)]
    for p in procs:
        assert p.wait(timeout=300) == 0
    for path in (out / "results.csv", out / ".process-1" / "results.csv"):
        rows = _csv_rows(path)
        assert len(rows) == len(ref_in) and rows[0] == ref_in[0]
        _close_rows(rows, ref_in)


def test_distributed_flags_all_or_none(capsys, tmp_path):
    (tmp_path / "d.toml").write_text(DESIGN)
    _one_line_error(capsys, ["sweep", str(tmp_path / "d.toml"), "--out", str(tmp_path / "o"), "--distributed",
                             "--coordinator", "127.0.0.1:1"] + FLAGS, "needs all of --coordinator")
