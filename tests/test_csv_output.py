"""Every CSV the commands write goes through `sweeps.store`: each line of every table has its
header's number of fields, for every tie of `uvms tune`, and an interrupted tune resumes.

Nothing here compiles: tune's loop (`tune._loop`, with its store, checkpoint and resume)
runs with a stand-in for its compiled step (θ ← 0.9 θ), as tests/test_tuning.py checks the
loop's back-off; the gain space is the one `uvms tune` builds from its config."""

import csv
import json
import types
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from sweeps.cli import build_parser
from sweeps.commands import tune
from sweeps.engine import tuning_programs
from sweeps.errors import UsageError
from sweeps.store import LOCK, Store, read_csv, write_csv
from tuning import gradient
from tuning.params import GainOption, GainSpace
from uvms_jax.controllers import proposed

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "tune.toml"
TIES = {"K_s": [0, 1, 0, 1, 2, 2], "K_theta_inv": "axis", "K_w": "block", "K_d": "identity",   # a gain
        "K_lambda": "fixed", "beta": "axis"}                                                     # of each tie


class Killed(Exception):
    """kill -9 of the run, as the stand-in step raises it."""


def _step(kill_after):
    """A stand-in for tune's compiled step (single or multi-start): θ ← 0.9 θ, loss Σ (θ − 1)²;
    raises Killed when called for step `kill_after`."""
    calls = []

    def step(theta, state, data, w, l_ref, m0):
        if len(calls) == kill_after:
            raise Killed
        calls.append(1)
        theta, lanes = np.asarray(theta), theta.shape[:-1]          # numpy: nothing to compile
        aux = {"tracking": np.sum(theta ** 2, -1), "penalty": np.zeros(lanes), "J_mean": np.ones(lanes + (1, 8)),
               "diverged": np.zeros(lanes + (2,), int), "margins": np.ones(lanes + (4,))}
        return 0.9 * theta, state, np.sum((theta - 1.0) ** 2, -1), aux, np.ones(lanes), np.ones(lanes, bool)
    return step


def _tune_loop(monkeypatch, config, out, *flags, kill_after=None):
    """tune's loop into `out` for `uvms tune --config config FLAGS` (history.csv, starts.csv,
    units.json, checkpoint.npz, manifest.json); resumes what is there."""
    args = build_parser().parse_args(["tune", "--config", str(config), "--out", str(out), *flags])
    cfg = tune.resolve(args)
    space = GainSpace.make(proposed.paper_gains(), cfg["gain_options"], cfg["free"], GainOption(tie=cfg["tie"]),
                           spec=proposed.SPEC)
    problem = types.SimpleNamespace(data=types.SimpleNamespace(dists=np.zeros(cfg["seeds"])))   # what the loop reads
    tuning = types.SimpleNamespace(space=space, problems=(problem,), data=lambda: (problem.data,))
    monkeypatch.setattr(tuning_programs, "step", lambda *a, **k: _step(kill_after))
    theta0 = space.starts(cfg["starts"], cfg["start_spread"], cfg["seed"]) if cfg["starts"] > 1 else space.theta0
    opt = gradient.optimizer(*tuning_programs.opt_settings(cfg))
    with Store.open(out, "tune") as store:
        store.resolved = {"config": Path(config).read_text(), "flags": list(flags)}
        tune._loop(store, cfg, None, tuning, opt, tuning.data(), theta0, np.ones(1), np.zeros(4), jnp.float64,
                   lambda *a: None, {"complete": False})
    return space


def _strict(path) -> list:
    """The lines of a CSV file as csv.reader reads them, each with its header's field count."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows and all(len(r) == len(rows[0]) for r in rows), (path, [len(r) for r in rows])
    return rows


def test_tune_tables_have_equal_field_counts_for_every_tie(monkeypatch, tmp_path):
    """history.csv and starts.csv (2 starts, 2 steps) with a gain of every tie: every line has
    the header's fields, one column per parameter, no column name holds a comma, and
    units.json names the same columns."""
    config = tmp_path / "tune.toml"
    config.write_text(f"[tune]\nfree = {json.dumps(list(TIES))}\nsteps = 2\nstarts = 2\n" + "".join(
        f"[tune.gains.{name}]\ntie = {json.dumps(tie)}\n" for name, tie in TIES.items()))
    out = tmp_path / "t"
    space = _tune_loop(monkeypatch, config, out)
    units = json.loads((out / "units.json").read_text())
    for name, lines in (("history.csv", 2), ("starts.csv", 4)):
        header, *rows = _strict(out / name)
        params = header[len(header) - space.size:]
        assert len(rows) == lines and len(set(header)) == len(header) and not any("," in c for c in header)
        assert [c.split("[")[0] for c in params] == [g.name for g in space.groups]
        assert {"K_s[0|2]", "K_theta_inv[3]", "K_w[3|4|5]", "K_d", "beta"} <= set(params), params
        assert list(units[name]) == header
        assert [float(r[c]) > 0 for r in read_csv(out / name) for c in params] == [True] * lines * space.size


@pytest.mark.parametrize("when", ["in step 2", "after the row of step 1"])
def test_tune_killed_after_two_steps_resumes_without_a_lost_or_repeated_step(monkeypatch, tmp_path, when):
    """docs/examples/tune.toml (K_s tied by blocks), 4 steps, killed in step 2 (the state saved
    up to the rows written) or right after the row of step 1 was flushed (before its state was
    saved) and run again: its history.csv equals an uninterrupted run's line for line (time_s
    aside), and no lock is left."""
    _tune_loop(monkeypatch, EXAMPLE, tmp_path / "ref", "--steps", "4")
    killed = tmp_path / "killed"
    if when != "in step 2":
        append = Store.append

        def append_then_kill(self, name, rows):
            append(self, name, rows)
            if name == "history.csv" and len(_strict(self.path / name)) == 1 + 2:
                raise Killed
        monkeypatch.setattr(Store, "append", append_then_kill)
    with pytest.raises(Killed):
        _tune_loop(monkeypatch, EXAMPLE, killed, "--steps", "4", kill_after=2 if when == "in step 2" else None)
    assert len(_strict(killed / "history.csv")) == 1 + 2
    monkeypatch.undo()
    _tune_loop(monkeypatch, EXAMPLE, killed, "--steps", "4")
    ref, got = _strict(tmp_path / "ref" / "history.csv"), _strict(killed / "history.csv")
    t = ref[0].index("time_s")
    assert [r[:t] + r[t + 1:] for r in got] == [r[:t] + r[t + 1:] for r in ref]
    assert [r[0] for r in got[1:]] == ["0", "1", "2", "3"] and "K_s[0|1|2]" in got[0]
    assert not (killed / LOCK).exists() and not (tmp_path / "ref" / LOCK).exists()


def test_the_store_quotes_what_needs_it_and_reads_it_back(tmp_path):
    """A column name or a cell holding a comma or a quote is quoted, and a resumed table keeps
    its rows; a line with another number of fields is refused on resume and on reading."""
    header = ["name", "a,b", 'say "x"', "empty"]
    with Store.open(tmp_path / "s", "sweep", {"x": 1}) as s:
        s.table("t.csv", header)
        s.append("t.csv", [["p,q", 1.5, True, None]])
        s.write_manifest({})
    with Store.open(tmp_path / "s", "sweep", {"x": 1}) as s:
        assert s.table("t.csv", header) == 1
    assert _strict(tmp_path / "s" / "t.csv") == [header, ["p,q", "1.5", "true", ""]]
    assert read_csv(tmp_path / "s" / "t.csv") == [dict(zip(header, ["p,q", "1.5", "true", ""]))]
    write_csv(tmp_path / "w.csv", ["a", "b"], [[1, 2], [3, 4]])
    with open(tmp_path / "w.csv", "a") as f:
        f.write("5,6,7\n")
    with pytest.raises(UsageError, match="line 4 has 3 fields, its header 2"):
        read_csv(tmp_path / "w.csv")
    with open(tmp_path / "s" / "t.csv", "a") as f:
        f.write("x,y\n")
    with Store.open(tmp_path / "s", "sweep", {"x": 1}) as s, pytest.raises(UsageError, match="line 3 has 2 fields"):
        s.table("t.csv", header)
