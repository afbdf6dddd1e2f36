"""`sweeps.api`: the argument lists it builds for `uvms`, its one-line errors and the
Mission it builds; nothing here compiles a mission (the notebooks' test runs them)."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from sweeps import api

from sweeps import cli


@pytest.mark.parametrize("command, flags, expected", [
    ("table", dict(scenarios=["S1", "S2"], beta_grid=0, quiet=True),
     ["table", "--scenarios", "S1,S2", "--beta-grid", "0", "--quiet"]),
    ("simulate", dict(scenario="S3", controller="pid", duration=2.5, x64=False, gains=None, no_cache=True),
     ["simulate", "--scenario", "S3", "--controller", "pid", "--duration", "2.5", "--no-cache"]),
    ("montecarlo", dict(controllers=("pid", "proposed"), samples=4, seed=-1, out=Path("runs") / "mc"),
     ["montecarlo", "--controllers", "pid,proposed", "--samples", "4", "--seed=-1", "--out", "runs/mc"]),
    ("tune", dict(weights={"J1": 1, "J8": 1e-5}, free=["K_s", "K_theta_inv"], time_limit=30.0),
     ["tune", "--weights", "J1=1,J8=1e-05", "--free", "K_s,K_theta_inv", "--time-limit", "30.0"]),
])
def test_argv(command, flags, expected):
    assert api.argv(command, **flags) == expected
    cli.build_parser().parse_args(expected)            # flags the CLI knows, values it parses


def test_argv_positional():
    assert api.argv("sweep", Path("d.toml"), seeds=3) == ["sweep", "d.toml", "--seeds", "3"]


def _one_line(e):
    msg = str(e.value)
    assert msg and "\n" not in msg and not msg.startswith("error:"), msg
    return msg


def test_bad_input_raises_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(api.CommandError) as e:
        api.table(scenarios="S9")
    assert "S9" in _one_line(e) and e.value.returncode == 2
    assert isinstance(e.value, cli.UsageError)
    assert e.value.argv[:3] == ("table", "--scenarios", "S9")
    assert not (tmp_path / "runs").exists()            # checked before anything is written
    with pytest.raises(api.CommandError) as e:
        api.simulate(no_such_flag=1)
    assert "--no-such-flag" in _one_line(e)
    with pytest.raises(api.CommandError) as e:
        api.tune(steps=0)
    assert "--steps" in _one_line(e)
    with pytest.raises(api.CommandError) as e:
        api.sweep(tmp_path / "design.toml")            # --out is required
    assert "--out" in _one_line(e)
    assert "error:" in capsys.readouterr().err          # the command's own line still shows


def test_default_out_is_the_commands():
    p = cli.build_parser()
    assert api._default_out("simulate", p.parse_args(["simulate", "--scenario", "S3", "--controller", "pid"])) \
        == "runs/simulate-S3-pid"
    assert api._default_out("table", p.parse_args(["table"])) == "runs/table"
    assert api._default_out("tune", p.parse_args(["tune", "--scenario", "S1,S2"])) == "runs/tune-S1-S2-proposed"


def test_mission_builds_without_compiling(tmp_path):
    gains = tmp_path / "g.toml"
    gains.write_text("[proposed]\nK_s = 1234.0\n")
    m = api.mission(scenario="S1", gains=gains, duration=0.5)
    assert m.name == "S1" and m.controller_name == "proposed"
    assert m.q0.dtype == jnp.float32                    # x64=False: float32, as the CLI
    assert int(m.scenario.steps) == 50
    np.testing.assert_array_equal(np.asarray(m.gains.vehicle.K_s), np.full(6, 1234.0, np.float32))
    assert api.mission(scenario="S1", x64=True).q0.dtype == jnp.float64
    with pytest.raises(cli.UsageError, match="S9"):
        api.mission(scenario="S9")
    with pytest.raises(cli.UsageError, match="nope.toml"):
        api.mission(model=tmp_path / "nope.toml")
    with pytest.raises(cli.UsageError, match="duration"):
        api.mission(duration=-1)
    with pytest.raises(cli.UsageError, match="seed needs uncertainty"):
        api.run(m, seed=3)


def test_read_csv_keeps_every_column(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("scenario,J1,n,diverged,new_column\nS2,0.5,3,false,abc\n")
    assert api.read_csv(p) == [{"scenario": "S2", "J1": 0.5, "n": 3, "diverged": False, "new_column": "abc"}]


def test_commands_leave_the_callers_matplotlib_backend():
    import matplotlib
    import matplotlib.pyplot as plt
    before = plt.get_backend()
    with matplotlib.rc_context():
        try:
            plt.switch_backend("svg")
            matplotlib.rcParams["figure.dpi"] = 55
            with api._keep_matplotlib_backend():
                matplotlib.use("Agg")                    # as sweeps.plots does
                matplotlib.rcParams["figure.dpi"] = 123
            assert plt.get_backend() == "svg" and matplotlib.rcParams["figure.dpi"] == 55
        finally:
            plt.switch_backend(before)
