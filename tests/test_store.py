"""The one results store (`sweeps.store`): the lock on --out, resume without repeating a row,
another run's directory refused; and every command's --out checked before any work.

Nothing here compiles: the lock and the --out checks come before the model is built."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sweeps.cli import main
from sweeps.errors import UsageError
from sweeps.store import LOCK, Store, cell, check_out, write_csv

ROOT = Path(__file__).resolve().parents[1]
MODEL = str(ROOT / "tests" / "models" / "phoenix_2link.toml")
DESIGN = "[sweep]\nscenario = 'S1'\n[sweep.gains.K_s]\nvalues = [1000, 2000]\n"


def _one_line(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err
    lines = [l for l in err.splitlines() if l.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_a_locked_directory_is_refused_naming_the_holder(tmp_path):
    with Store.open(tmp_path / "out", "sweep"):
        with pytest.raises(UsageError, match=r"is in use by .*pid \d+ on .*since"):
            Store.open(tmp_path / "out", "sweep")
    Store.open(tmp_path / "out", "sweep").close()        # released on close (and by the OS on death)


@pytest.mark.parametrize("command", [
    ["sweep", "DESIGN"], ["montecarlo", "--samples", "2"], ["tune", "--steps", "1"],
    ["simulate"], ["table", "--scenarios", "S1"],
])
def test_every_command_refuses_an_out_in_use_before_compiling(capsys, tmp_path, command):
    design = tmp_path / "d.toml"
    design.write_text(DESIGN)
    argv = [str(design) if a == "DESIGN" else a for a in command]
    with Store.open(tmp_path / "busy", "other"):
        line = _one_line(capsys, argv + ["--model", MODEL, "--duration", "0.1", "--out", str(tmp_path / "busy")])
    assert "is in use by" in line and "use another --out" in line


@pytest.mark.parametrize("command", [
    ["sweep", "DESIGN"], ["montecarlo"], ["tune"], ["simulate"], ["table"], ["export-urdf"],
])
def test_out_naming_a_file_exits_2_before_any_work(capsys, tmp_path, command):
    design = tmp_path / "d.toml"
    design.write_text(DESIGN)
    afile = tmp_path / "afile"
    afile.write_text("x")
    argv = [str(design) if a == "DESIGN" else a for a in command] + ["--model", MODEL]
    for out in (afile, afile / "below"):
        line = _one_line(capsys, argv + ["--out", str(out)])
        assert "is a file" in line or "is not a directory" in line, line
    assert afile.read_text() == "x"


def test_resume_keeps_complete_rows_and_never_repeats_one(tmp_path):
    header = ["a", "b"]
    with Store.open(tmp_path, "sweep", {"x": 1}) as s:
        assert s.table("t.csv", header) == 0
        s.append("t.csv", [[1, 0.5], [2, True]])
        s.write_manifest({"complete": False})
    with open(tmp_path / "t.csv", "a") as f:
        f.write("3,0.2")                                  # a half-written line (killed mid-write)
    with Store.open(tmp_path, "sweep", {"x": 1}) as s:
        assert s.same_run() and s.table("t.csv", header) == 2
        assert (tmp_path / "t.csv").read_text() == "a,b\n1,0.5\n2,true\n"
        assert s.table("t.csv", header, keep=1) == 1     # e.g. tune: the checkpoint's step count
        assert (tmp_path / "t.csv").read_text() == "a,b\n1,0.5\n"
    with Store.open(tmp_path, "sweep", {"x": 2}) as s:
        with pytest.raises(UsageError, match="other settings"):
            s.table("t.csv", header)
    with Store.open(tmp_path, "sweep", {"x": 1}) as s:
        with pytest.raises(UsageError, match="columns differ"):
            s.table("t.csv", ["a", "c"])
    assert json.loads((tmp_path / "manifest.json").read_text())["resolved"] == {"x": 1}


def test_cells_and_out_checks():
    import numpy as np
    assert [cell(x) for x in (True, np.bool_(False), 3, np.int64(4), 0.1, np.float32(0.5), float("nan"),
                              float("-inf"), "pid")] == \
        ["true", "false", "3", "4", "0.1", "0.5", "nan", "-inf", "pid"]
    assert check_out("a/new/dir") == Path("a/new/dir")


def test_python_dash_m_usage_error_has_no_traceback(tmp_path):
    """`python -m sweeps.cli` loads cli.py twice (as __main__ and as sweeps.cli): the error
    type is one class in sweeps.errors, so a usage error still exits 2 with one line."""
    p = subprocess.run([sys.executable, "-m", "sweeps.cli", "sweep", str(tmp_path / "none.toml"), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_a_run_that_fails_on_its_input_leaves_no_directory(capsys, tmp_path):
    """A model file rejected after --out was locked: exit 2, and the directory the run made
    (holding only its lock) is gone."""
    bad = tmp_path / "bad.toml"
    bad.write_text(Path(MODEL).read_text().replace("[vehicle]\n", "[vehicle]\nactuator_time_constant = -1.0\n", 1))
    out = tmp_path / "runs" / "sim"
    line = _one_line(capsys, ["simulate", "--model", str(bad), "--duration", "0.1", "--out", str(out)])
    assert "actuator_time_constant" in line
    assert not out.exists() and (tmp_path / "runs").exists()


def test_a_command_that_ends_leaves_no_lock_file(capsys, tmp_path):
    """The lock file goes when the store closes, after a finished run and after a failed one
    (here a model file rejected in a directory that was there before: the directory stays)."""
    with Store.open(tmp_path / "done", "sweep") as s:
        s.table("t.csv", ["a"])
    assert (tmp_path / "done" / "t.csv").exists() and not (tmp_path / "done" / LOCK).exists()
    bad = tmp_path / "bad.toml"
    bad.write_text(Path(MODEL).read_text().replace("[vehicle]\n", "[vehicle]\nactuator_time_constant = -1.0\n", 1))
    out = tmp_path / "sim"
    out.mkdir()
    _one_line(capsys, ["simulate", "--model", str(bad), "--duration", "0.1", "--out", str(out)])
    assert out.is_dir() and not (out / LOCK).exists()


def test_a_lock_on_a_removed_lock_file_is_taken_again_on_the_new_one(monkeypatch, tmp_path):
    """B opened .lock while A held it; A ends (removing the file while still holding it), and
    B's flock then succeeds on the removed file. B must lock the file the path names now,
    else a third run C would create another and both would hold the directory."""
    from sweeps import store
    out = tmp_path / "out"
    a = Store.open(out, "sweep")
    stale = iter([os.open(out / LOCK, os.O_RDWR)])      # B's open, before A ends
    a.close()
    real_open = os.open
    monkeypatch.setattr(store.os, "open", lambda *args: next(stale, None) or real_open(*args))
    b = Store.open(out, "sweep")
    monkeypatch.undo()
    with pytest.raises(UsageError, match="is in use by"):
        Store.open(out, "sweep")                        # C
    b.close()
    assert not (out / LOCK).exists()


def test_a_resumed_sweep_says_what_it_ran_and_what_the_file_holds(capsys, tmp_path):
    """The summary line of a sweep resumed after 1 of its 2 sets: the sets this run added, and
    how many of the design's the results file now holds; a fresh run: all the sets."""
    from argparse import Namespace
    from sweeps.commands import sweep
    from sweeps.config.design import parse_text
    results = tmp_path / "results.csv"
    write_csv(results, ["K_s", "loss_mean"], [[1000, 0.5], [2000, 0.25]])
    for done, want in ((1, "resumed: 1 new sets x 3 seeds in 3.1 s (run time); results.csv now holds 2 of 2 sets"),
                       (0, "2 sets x 3 seeds in 3.1 s (run time)")):
        sweep._print_best(Namespace(quiet=False), results, parse_text(DESIGN), 2, 3, 3.14, done)
        out = capsys.readouterr().out
        assert "best loss_mean 0.25 at K_s = 2000" in out and want in out, out
