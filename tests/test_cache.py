"""The persistent compilation cache of the commands: same results with and without it, and
no fault of the cache ever fails a run (truncated entry, read-only directory, two processes
writing at once). Each run is a separate `uvms simulate` process on the two-link model."""

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from sweeps.engine import cache

MODEL = str(Path(__file__).parent / "models" / "phoenix_2link.toml")
ARGV = ["simulate", "--model", MODEL, "--scenario", "S1", "--duration", "0.2", "--quiet"]


def _env(cache_dir=None):
    env = {k: v for k, v in os.environ.items() if k not in (cache.ENV_JAX, cache.ENV_OFF, "XDG_CACHE_HOME")}
    if cache_dir is None:
        env[cache.ENV_OFF] = "1"
    else:
        env[cache.ENV_JAX] = str(cache_dir)
    return env


def _uvms(out, cache_dir=None, prefix=(), wait=True):
    cmd = list(prefix) + [sys.executable, "-m", "sweeps.cli"] + ARGV + ["--out", str(out)]
    p = subprocess.Popen(cmd, env=_env(cache_dir), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         cwd=Path(__file__).parent.parent)
    return p if not wait else _done(p)


def _done(p):
    out, err = p.communicate(timeout=600)
    assert p.returncode == 0, err
    assert "Traceback" not in err, err
    return err


def _same(a: Path, b: Path):
    assert (a / "metrics.json").read_text() == (b / "metrics.json").read_text()
    ta, tb = np.load(a / "trajectory.npz"), np.load(b / "trajectory.npz")
    assert sorted(ta) == sorted(tb)
    for k in ta:
        assert np.array_equal(ta[k], tb[k]), k               # bit for bit


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    """Two processes started at once on one empty cache directory (both compile and write the
    same entries): (the first one's outputs, the filled directory)."""
    root = tmp_path_factory.mktemp("cache")
    procs = [_uvms(root / f"cold{i}", root / "dir", wait=False) for i in range(2)]
    for p in procs:
        _done(p)
    _same(root / "cold0", root / "cold1")
    return root / "cold0", root / "dir"


def test_two_processes_share_an_empty_cache(warm):
    _, d = warm
    assert cache.entries(d) and all(p.stat().st_size > 0 for p in cache.entries(d))


def test_cache_settings(monkeypatch, tmp_path):
    for k in (cache.ENV_JAX, cache.ENV_OFF, "XDG_CACHE_HOME"):
        monkeypatch.delenv(k, raising=False)
    assert cache.directory() == Path.home() / ".cache" / "uvms-jax"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache.directory() == tmp_path / "uvms-jax"
    monkeypatch.setenv(cache.ENV_JAX, str(tmp_path / "jax"))
    assert cache.directory() == tmp_path / "jax"                # JAX's own variable wins
    assert cache.directory(no_cache=True) is None               # --no-cache
    monkeypatch.setenv(cache.ENV_OFF, "1")
    assert cache.directory() is None


def test_cache_hit_is_bit_identical_and_info_clear(warm, tmp_path):
    """A run that loads every program gives the compiled run's outputs bit for bit."""
    ref, d = warm
    n = len(cache.entries(d))
    _uvms(tmp_path / "warm", d)
    _same(ref, tmp_path / "warm")
    assert len(cache.entries(d)) == n                          # everything was found: nothing new
    env = _env(d)
    info = subprocess.run([sys.executable, "-m", "sweeps.cli", "cache", "info"], env=env, capture_output=True,
                          text=True, check=True).stdout
    assert str(d) in info and f"{n} entries" in info
    copy = tmp_path / "copy"
    shutil.copytree(d, copy)
    assert cache.clear(copy) == n and cache.entries(copy) == []


def test_truncated_entry_falls_back_to_compiling(warm, tmp_path):
    ref, d = warm
    broken = tmp_path / "broken"
    shutil.copytree(d, broken)
    biggest = max(cache.entries(broken), key=lambda p: p.stat().st_size)     # the mission program
    data = biggest.read_bytes()
    biggest.write_bytes(data[: len(data) // 2])
    _uvms(tmp_path / "out", broken)
    _same(ref, tmp_path / "out")


def test_read_only_cache_directory_still_runs(warm, tmp_path):
    """A cache directory that cannot be written (run as an unprivileged user when we are root)."""
    ref, d = warm
    base = Path(tempfile.mkdtemp(prefix="uvms-ro-"))       # outside pytest's private tmp
    os.chmod(base, 0o755)
    ro, out = base / "ro", base / "out"
    shutil.copytree(d, ro)
    biggest = max(cache.entries(ro), key=lambda p: p.stat().st_size)
    biggest.unlink()                                          # one program must compile and be written
    out.mkdir()
    prefix = ()
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("running as root without setpriv: cannot make a directory unwritable")
        prefix = ("setpriv", "--reuid=65534", "--regid=65534", "--clear-groups")
        os.chmod(out, 0o777)
    os.chmod(ro, 0o555)
    try:
        _uvms(out, ro, prefix)
        assert len(cache.entries(ro)) == len(cache.entries(d)) - 1    # nothing was written
        _same(ref, out)
    finally:
        os.chmod(ro, 0o755)
        shutil.rmtree(base, ignore_errors=True)


