"""Controller plugins (docs/controllers.md): the gain spec, loading a user's controller by file,
module and entry point, the contract checked before compiling, and a user's gains named by
every input file."""

import json
import math
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

from sweeps.cli import main
from sweeps.errors import UsageError

ROOT = Path(__file__).resolve().parent.parent
MODEL = str(ROOT / "tests" / "models" / "phoenix_2link.toml")
CASCADE = ROOT / "docs" / "examples" / "controllers" / "cascade_pid.py"
CASCADE_REF = f"{CASCADE}:controller"


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


# --- the gain spec ------------------------------------------------------------------

def test_builtins_are_registry_entries_with_specs_of_their_gains():
    """Every built-in comes through the one registry (the paper's four, the joint PID and the
    ArduSub factory) with a spec that names exactly its Gains' fields; the paper's defaults
    are the paper's values."""
    import dataclasses
    from uvms_jax import controllers as C
    assert set(C.REGISTRY) == set(C.NAMES) | {"joints", "ardusub"}
    for name, ctrl in C.REGISTRY.items():
        ctrl.spec.check(6)
        assert ctrl.spec.names == tuple(f.name for f in dataclasses.fields(ctrl.spec.cls))
        made = C.instantiate(ctrl, C.Facts(n_joints=6))           # ardusub: a factory that carries its spec
        assert (made is ctrl) if isinstance(ctrl, C.Controller) else (made.spec is ctrl.spec)
    g = C.REGISTRY["proposed"].spec.defaults(6)
    np.testing.assert_array_equal(g.K_w, [1e4, 1e4, 1e4, 5e3, 5e3, 5e3])
    assert g.beta.shape == () and float(g.beta) == 0.0
    np.testing.assert_array_equal(C.joint_pid.paper_gains(4).Kp_q, [2000, 2000, 2000, 200])


@pytest.mark.parametrize("kw, needle", [
    (dict(default=-1.0), "outside its bounds"),
    (dict(default=math.nan), "must be finite"),
    (dict(default=(1.0, 2.0)), "default has 2 entries"),
    (dict(shape="matrix"), "shape must be one of"),
    (dict(scale="cubic"), "scale must be one of"),
    (dict(lower=5.0, upper=1.0), "bounds must satisfy"),
    (dict(name="K p"), "must be a Python identifier"),
])
def test_bad_gain_entries_are_named(kw, needle):
    from uvms_jax.controllers import Gain, GainSpec
    spec = GainSpec((Gain(**{"name": "K_p", **kw}),))
    with pytest.raises(ValueError, match=needle):
        spec.check(2)


def test_spec_gains_class_is_one_pytree_type_per_name_list():
    from uvms_jax.controllers import Gain, GainSpec
    a = GainSpec((Gain("K_p"), Gain("k", "scalar", 2.0))).defaults(2)
    b = GainSpec((Gain("K_p", default=3.0), Gain("k", "scalar"))).defaults(2)
    assert type(a) is type(b) and a.K_p.shape == (6,) and a.k.shape == ()
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    with pytest.raises(ValueError, match="specified twice"):
        GainSpec((Gain("K_p"), Gain("K_p")))


def test_tuning_takes_bounds_transforms_and_free_gains_from_the_spec():
    """A gain with tuned = False stays fixed unless named; bounds come from the spec, a
    linear-scale gain is tuned with the softplus transform; a tune-config bound wins."""
    from sweeps.config.controllers import spec_of
    from tuning.params import GainOption, GainSpace
    spec = spec_of(CASCADE_REF, 2)
    g0 = spec.defaults(2, jax.numpy.float64)
    space = GainSpace.make(g0, {}, None, GainOption(tie="identity"), spec=spec)
    assert [g.name for g in space.groups] == ["K_pos", "K_vel", "K_i"]
    assert space.groups[0].upper == 20.0 and space.groups[1].upper == 100.0
    space = GainSpace.make(g0, {"K_vel": GainOption(tie="identity", upper=50.0)}, ["K_vel", "i_max"],
                           GainOption(tie="identity"), spec=spec)
    groups = {g.name: g for g in space.groups}
    assert groups["K_vel"].upper == 50.0 and groups["i_max"].transform == "softplus"
    assert groups["i_max"].upper == 10.0
    # the gains map into the spec's bounds for any θ
    big = space.gains(np.full(space.size, 50.0))
    assert float(np.max(big.K_vel)) <= 50.0 and float(big.i_max) <= 10.0


# --- loading --------------------------------------------------------------------------

def _dist(tmp_path, name="cascade", value="cascade_pid:controller"):
    """A fake installed distribution on sys.path whose entry point `name` is `value`."""
    d = tmp_path / "site"
    (d / "uvms_plugin-1.0.dist-info").mkdir(parents=True)
    (d / "uvms_plugin-1.0.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: uvms-plugin\nVersion: 1.0\n")
    (d / "uvms_plugin-1.0.dist-info" / "entry_points.txt").write_text(f"[uvms_jax.controllers]\n{name} = {value}\n")
    return d


def test_one_controller_by_file_module_and_entry_point(tmp_path, monkeypatch):
    """The three references give the same controller (same gains, same spec) and the same
    J1..J8 over a short mission."""
    from sweeps.config.controllers import resolve
    from sweeps.engine.mission import run as run_mission
    from sweeps.config.job import build
    import uvms_jax as u
    monkeypatch.syspath_prepend(str(CASCADE.parent))
    monkeypatch.syspath_prepend(str(_dist(tmp_path)))
    refs = [CASCADE_REF, "cascade_pid:controller", "cascade"]
    entries = [resolve(r) for r in refs]
    assert [e.name for e in entries] == ["cascade_pid"] * 3
    assert entries[2].source.startswith("entry point")
    model = u.load_model_file(MODEL)
    Js = []
    for e in entries:
        m = build(model, "S1", e, None, 0.05, jax.numpy.float32)
        Js.append(np.asarray(run_mission(m, record=False)[0]))
    np.testing.assert_array_equal(Js[0], Js[1])
    np.testing.assert_array_equal(Js[0], Js[2])
    assert np.all(np.isfinite(Js[0]))


def _printed_job(capsys, argv):
    rc, out, err = run(capsys, *argv, "--print-job")
    assert rc == 0, err
    return json.loads(out)


def test_every_command_gets_the_same_job_by_every_route(capsys, tmp_path, monkeypatch):
    """simulate, sweep, montecarlo and tune resolve the three references of the example
    controller into the same job description (`--print-job`: model, missions, controller, gains,
    the command's own inputs; nothing compiled) but for where the controller came from: what
    reaches the engine is the same by every route (test_one_controller_by_file_module_and_entry_point
    runs it and compares the J's)."""
    monkeypatch.syspath_prepend(str(CASCADE.parent))
    monkeypatch.syspath_prepend(str(_dist(tmp_path)))
    refs = [CASCADE_REF, "cascade_pid:controller", "cascade"]
    design = tmp_path / "design.toml"
    common = ["--model", MODEL, "--scenario", "S1", "--duration", "0.05"]

    def commands(ref):
        design.write_text(f'[sweep]\nscenario = "S1"\ncontroller = "{ref}"\n[sweep.gains.K_vel]\nvalues = [1.0, 2.0]\n')
        return {"simulate": ["simulate", *common, "--controller", ref],
                "sweep": ["sweep", str(design), "--model", MODEL, "--duration", "0.05"],
                "montecarlo": ["montecarlo", *common, "--controllers", f"pid,{ref}", "--samples", "2"],
                "tune": ["tune", *common, "--controller", ref, "--free", "K_vel,K_i", "--steps", "2"]}

    def without_source(job):
        entries = job["missions"].values() if isinstance(job["missions"], dict) else job["missions"]
        sources = set()
        for m in entries:
            if m["controller"]["name"] == "cascade_pid":
                sources.add(m["controller"].pop("source"))
        text = json.dumps(job, sort_keys=True)
        for ref in refs:
            text = text.replace(json.dumps(ref)[1:-1], "REF")        # the reference as the user typed it
        return json.loads(text), sources

    jobs = {ref: {c: without_source(_printed_job(capsys, argv)) for c, argv in commands(ref).items()} for ref in refs}
    for c in ("simulate", "sweep", "montecarlo", "tune"):
        first, (src0,) = jobs[refs[0]][c]
        assert first["missions"], c
        for ref in refs[1:]:
            other, (src,) = jobs[ref][c]
            assert other == first, (c, ref)
            assert src != src0
    assert jobs["cascade"]["tune"][1] == {"entry point cascade = cascade_pid:controller"} or \
        next(iter(jobs["cascade"]["tune"][1])).startswith("entry point")


BAD = {
    "syntax": ("def step(:\n", "importing it failed (line 1): SyntaxError"),
    "import": ("import no_such_module_xyz\n", "ModuleNotFoundError"),
    "type": ("controller = 3\n", "is a int, not a uvms_jax.controllers.Controller"),
    "nospec": ("from uvms_jax.controllers import Controller\ncontroller = Controller(lambda *a: 0, lambda *a: 0)\n",
               "has no gain spec"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_files_exit_2_with_one_line(capsys, tmp_path, case):
    text, needle = BAD[case]
    f = tmp_path / f"bad_{case}.py"
    f.write_text(text)
    rc, out, err = run(capsys, "check-controller", f"{f}:controller", "--model", MODEL)
    lines = [l for l in err.splitlines() if l.strip()]
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err


def test_missing_attribute_and_unknown_name(capsys, tmp_path):
    rc, _, err = run(capsys, "check-controller", f"{CASCADE}:nope", "--model", MODEL)
    assert rc == 2 and "has no attribute 'nope' (it has controller)" in err
    rc, _, err = run(capsys, "simulate", "--controller", "cascade_nope", "--model", MODEL, "--out", tmp_path / "o")
    assert rc == 2 and "unknown controller 'cascade_nope'" in err and not (tmp_path / "o").exists()


# --- the contract, before any compilation ----------------------------------------------

CONTRACT = '''
import jax.numpy as jnp
from uvms_jax.controllers import Controller, Gain, GainSpec
SPEC = GainSpec((Gain("K_p", "axis", 1.0), Gain("k", "scalar", {default})))
def init(gains, nominal, meas, ref):
    return {{"i": jnp.zeros(6)}}
def step(gains, state, nominal, meas, ref, dt):
    tau = {tau}
    return tau, {state}
controller = Controller(init, step, spec=SPEC)
'''
CONTRACT_OK = dict(default="1.0", tau="gains.K_p * (ref.p[0] - meas.state.p[0])", state='{"i": state["i"] + dt}')
VIOLATIONS = {
    "tau_shape": (dict(tau="jnp.zeros(5)"), "returned tau of shape (5,) {f}; a vehicle controller returns (6,)"),
    "state_tree": (dict(state='{"i": state["i"], "j": state["i"]}'), "state whose tree differs from init's at state['j']"),
    "state_shape": (dict(state='{"i": jnp.zeros(3)}'), "changes state['i'] from (6,) {f} (init) to (3,) {f}"),
    "state_dtype": (dict(state='{"i": jnp.zeros(6, jnp.int32)}'), "changes state['i'] from (6,) {f} (init) to (6,) int32"),
    "missing_gain": (dict(tau="gains.K_d * jnp.ones(6)"), "raised AttributeError at line 8"),
    "default": (dict(default="float('inf')"), "spec: gain k: default must be finite"),
}


def _compiles(fn):
    """The number of XLA backend compilations while fn() runs."""
    from jax import monitoring
    events = []
    listener = lambda name, *a, **k: events.append(name) if "backend_compile" in name else None
    monitoring.register_event_duration_secs_listener(listener)
    try:
        fn()
    finally:
        monitoring.unregister_event_duration_listener(listener)
    return len(events)


def test_the_compile_counter_counts():
    assert _compiles(lambda: jax.jit(lambda x: x * 3.25 + 0.5)(1.0)) >= 1


@pytest.fixture(scope="module")
def eager_warm(tmp_path_factory):
    """A good controller checked once: the small eager programs of loading the model and its
    nominal model are compiled, so that what a violation compiles afterwards is counted."""
    f = tmp_path_factory.mktemp("warm") / "ok.py"
    f.write_text(CONTRACT.format(**CONTRACT_OK))
    assert main(["check-controller", f"{f}:controller", "--model", MODEL, "--quiet"]) == 0


@pytest.mark.parametrize("case", sorted(VIOLATIONS))
def test_contract_violations_exit_2_before_compiling(capsys, tmp_path, case, eager_warm, monkeypatch):
    change, needle = VIOLATIONS[case]
    needle = needle.replace("{f}", jax.numpy.zeros(()).dtype.name)      # the default float dtype of the tests
    f = tmp_path / f"c_{case}.py"
    f.write_text(CONTRACT.format(**{**CONTRACT_OK, **change}))
    out_dir = tmp_path / "out"
    from sweeps.engine import mission
    monkeypatch.setattr(mission, "runner", lambda *a, **k: pytest.fail("a mission program was built"))
    result = {}
    n = _compiles(lambda: result.update(rc=main(["simulate", "--controller", f"{f}:controller", "--model", MODEL,
                                                 "--duration", "0.1", "--out", str(out_dir)])))
    err = capsys.readouterr().err
    lines = [l for l in err.splitlines() if l.strip()]
    assert result["rc"] == 2 and len(lines) == 1 and needle in lines[0], err
    assert str(f) in lines[0] or "spec" in lines[0]
    assert n == 0, f"{n} programs compiled before the error"
    assert not out_dir.exists()


def test_a_good_controller_passes_the_check(capsys, tmp_path):
    f = tmp_path / "ok.py"
    f.write_text(CONTRACT.format(**CONTRACT_OK))
    rc, out, err = run(capsys, "check-controller", f"{f}:controller", "--model", MODEL)
    assert rc == 0 and "contract holds" in out and "K_p" in out and "state: ['i'] (6,)" in out, err


# --- a user's gains in every input file ---------------------------------------------------

def test_gains_file_and_sweep_design_name_the_users_gains(tmp_path):
    import uvms_jax as u
    from sweeps.config.design import parse
    from sweeps.config.job import build
    model = u.load_model_file(MODEL)
    g = tmp_path / "gains.toml"
    g.write_text("[cascade_pid]\nK_vel = 3.0\ni_max = 0.2\n[joints]\nKp_q = 100\n")
    m = build(model, "S1", CASCADE_REF, g, 0.1, jax.numpy.float32)
    np.testing.assert_array_equal(m.gains.vehicle.K_vel, np.full(6, 3.0, np.float32))
    assert float(m.gains.vehicle.i_max) == np.float32(0.2) and m.controller_name == "cascade_pid"
    g.write_text("[cascade_pid]\nK_vel = 300.0\n")
    with pytest.raises(UsageError, match=r"K_vel: gains must be within \[0, 100\]"):
        build(model, "S1", CASCADE_REF, g, 0.1, jax.numpy.float32)
    g.write_text("[cascade_pid]\nK_vell = 3.0\n")
    with pytest.raises(UsageError, match="unknown gain"):
        build(model, "S1", CASCADE_REF, g, 0.1, jax.numpy.float32)
    d = tmp_path / "design.toml"
    body = f'[sweep]\nscenario = "S1"\ncontroller = "{CASCADE_REF}"\n[sweep.gains."K_pos[2]"]\nvalues = [0.5, 1.0]\n'
    d.write_text(body)
    assert parse(d).columns == ["K_pos[2]"]
    d.write_text(body.replace("K_pos[2]", "K_s"))
    with pytest.raises(UsageError, match=r"unknown parameter 'K_s' \(gains of this controller: K_pos\[i\]"):
        parse(d)


def test_montecarlo_runs_a_users_controller_beside_a_builtin(capsys, tmp_path):
    """--controllers pid,FILE.py:ATTR: the user's controller is a member of the one Monte
    Carlo program, on the same draws, its rows named by its spec's name; a name clash and a
    bad reference exit 2."""
    import csv
    out = tmp_path / "mc"
    gains = tmp_path / "gains.toml"                  # the user's table beside a built-in's, in one file
    gains.write_text("[cascade_pid]\nK_vel = 3.0\n[pid]\nK1 = 100.0\n")
    rc, _, err = run(capsys, "montecarlo", "--controllers", f"pid,{CASCADE_REF}", "--model", MODEL,
                     "--scenario", "S1", "--samples", "2", "--duration", "0.05", "--gains", gains, "--out", out,
                     "--quiet")
    assert rc == 0, err
    job = json.loads((out / "manifest.json").read_text())["job"]
    assert job["missions"]["cascade_pid"]["gains"]["cascade_pid"]["K_vel"] == [3.0] * 6
    assert job["missions"]["pid"]["gains"]["pid"]["K1"] == [100.0] * 6
    rows = list(csv.DictReader(open(out / "samples.csv")))
    assert [r["controller"] for r in rows] == ["pid", "pid", "cascade_pid", "cascade_pid"]
    assert rows[0]["mass_scale"] == rows[2]["mass_scale"] and rows[1]["mass_scale"] == rows[3]["mass_scale"]
    assert rows[0]["J1"] != rows[2]["J1"] and all(r["diverged"] == "false" for r in rows)
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["by_controller"]) == {"pid", "cascade_pid"}
    rc, _, err = run(capsys, "montecarlo", "--controllers", f"{CASCADE_REF},{CASCADE_REF}", "--model", MODEL,
                     "--out", tmp_path / "x")
    assert rc == 2 and "named 'cascade_pid', as another one" in err
    rc, _, err = run(capsys, "montecarlo", "--controllers", "pid,nope.py:c", "--model", MODEL, "--out", tmp_path / "y")
    assert rc == 2 and "--controllers nope.py: no such file" in err and not (tmp_path / "y").exists()


THRUSTERS = '''
import jax.numpy as jnp
from uvms_jax.controllers import Controller, Gain, GainSpec
from uvms_jax.controllers.common import pose_error

SPEC = GainSpec((Gain("k", "scalar", 2.0, lower=0.0, upper=10.0, unit="N/m"),))


def thrust_p(facts):
    T = jnp.asarray(facts.allocation)
    T_pinv = jnp.linalg.pinv(T)                    # f = T⁺ (k e): thrusts of a proportional wrench

    def step(gains, state, nominal, meas, ref, dt):
        e, _ = pose_error(meas.state, ref)
        return T_pinv.astype(e.dtype) @ (gains.k * e), state

    return Controller(lambda *a: (), step, spec=SPEC, kind="thrusters", name="thrust_p")
'''


def test_a_thrusters_controller_runs_as_the_wrench_of_its_thrusts(capsys, tmp_path):
    """kind "thrusters": step returns f (m,), the commands run τ_v = T f (`thrusters.as_wrench`);
    the contract checks f's length against the model's thrusters (nothing compiled); a model
    without thrusters exits 2. (A factory's table name is its attribute's: `thrust_p`.)"""
    import jax.numpy as jnp
    import uvms_jax as u
    from sweeps.config.job import build
    from uvms_jax import scenarios
    from uvms_jax.controllers import Measurement, nominal_from_model
    f = tmp_path / "thrust_p.py"
    f.write_text(THRUSTERS)
    model = u.load_preset("bluerov2_heavy_alpha5")
    m = build(model, "S1", f"{f}:thrust_p", None, 0.05, jnp.float64)
    assert m.vehicle.kind == "vehicle" and m.controller_name == "thrust_p"
    x0 = scenarios.initial_state(m.scenario, m.q0)
    ref = scenarios.reference(m.scenario, jnp.asarray(1.0), m.q0)
    meas = Measurement(state=x0, tau_applied=jnp.zeros(6 + model.n_joints))
    tau, _ = m.vehicle.step(m.gains.vehicle, (), m.nominal, meas, ref, 0.01)
    e, _ = u.controllers.pose_error(x0, ref)
    np.testing.assert_allclose(np.asarray(tau), 2.0 * np.asarray(e), atol=1e-9)       # T T⁺ (k e) = k e
    bad = tmp_path / "thrust_wrong.py"
    bad.write_text(THRUSTERS.replace("T_pinv.astype(e.dtype) @ (gains.k * e)", "(gains.k * e)"))
    rc, _, err = run(capsys, "check-controller", f"{bad}:thrust_p", "--preset", "bluerov2_heavy_alpha5")
    assert rc == 2 and "returned tau of shape (6,)" in err and "(8,)" in err
    rc, _, err = run(capsys, "check-controller", f"{f}:thrust_p", "--model", MODEL)
    assert rc == 2 and "needs a model with thrusters" in err
