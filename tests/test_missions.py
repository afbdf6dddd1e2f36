"""Mission files (docs/missions.md): S1–S3 as files equal the registry, the interpolants
(through the waypoints, C² where claimed, speed timing, heading along the path), ENU ↔ NED,
the Gauss–Markov current, bad input (exit 2, one line, before compiling) and one waypoint
mission through `uvms simulate`. float64 (conftest); the path and current checks are pure
functions evaluated eagerly (vmapped over time), two compiled rollouts in all."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sweeps.cli import main
from sweeps.config.mission import SCHEMA, load, parse_text
from sweeps.errors import UsageError
from uvms_jax import frames, missions, paths, scenarios
from uvms_jax import spatial as sp

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "docs" / "examples" / "missions"
MODEL = str(ROOT / "tests" / "models" / "phoenix_2link.toml")
FILES = {"S1": "s1_dynamic_positioning.toml", "S2": "s2_trajectory_tracking.toml", "S3": "s3_end_effector.toml"}

# Finite differences of the analytic derivatives, central, step H on O(1..10) values in
# float64: truncation H² |y⁽⁴⁾| ~ 1e-8 plus round-off eps |y| / H ~ 1e-11.
H = 1e-4
FD_TOL = 1e-6
# Waypoint passage: the spline's solve and Horner's rule in float64, a few dozen flops.
PASS_TOL = 1e-12
# Continuity at a knot: values 1e-9 s either side differ by |next derivative| x 2e-9 (≤ ~1e-8
# here) plus round-off; a step (a C¹-only acceleration) is O(0.1..1).
JUMP_DT, JUMP_TOL = 1e-9, 1e-7
# Gauss–Markov sample variance over a long run: the acceptance criterion (10 %).
GM_VAR_TOL = 0.10


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def leaves_equal(a, b):
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    return ta == tb and all(np.asarray(x).dtype == np.asarray(y).dtype and np.array_equal(x, y)
                            for x, y in zip(la, lb))


# --- S1–S3 as files -------------------------------------------------------------------------

@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
@pytest.mark.parametrize("name", list(FILES))
def test_s1_s3_files_are_the_registry_scenarios(name, dtype):
    """Every leaf bit for bit, the same static structure (so the same compiled program)."""
    assert leaves_equal(load(MISSIONS / FILES[name]).scenario(dtype), scenarios.make(name, dtype=dtype))


def test_s1_s3_files_through_build_give_the_registry_J():
    """build() with the CLI's overrides gives the registry's Scenario for all three files; S2's
    file runs to J1..J8 identical to --scenario S2's (float64; one compiled program, the
    second run reuses the first's)."""
    import uvms_jax as u
    from sweeps.engine.mission import run as run_mission
    from sweeps.config.job import build
    model = u.load_model_file(MODEL)
    for name, f in FILES.items():
        kw = dict(duration=0.3, dtype=jnp.float64, current_model="relative", control_dt=0.02, substeps=2)
        a = build(model, load(MISSIONS / f).scenario(jnp.float64), "proposed", **kw).scenario
        assert leaves_equal(a, build(model, name, "proposed", **kw).scenario), name
    ms = [build(model, s, "proposed", duration=0.3, dtype=jnp.float64)
          for s in ("S2", load(MISSIONS / FILES["S2"]).scenario(jnp.float64))]
    J = [np.asarray(run_mission(m, record=False)[0]) for m in ms]
    assert np.all(np.isfinite(J[0])) and np.array_equal(J[0], J[1]) and ms[1].name == "S2"


# --- interpolation ------------------------------------------------------------------------

T = np.array([0.0, 2.0, 5.0, 6.5, 10.0, 12.0])
Y = np.array([[0.0, 0.0, 1.0], [1.0, 2.0, 1.5], [3.0, -1.0, 1.0], [3.0, -1.0, 1.0], [0.0, 0.5, 2.0],
              [-1.0, 0.0, 2.0]])
FIXED = np.array([1.0, 0.0, 1.0, 1.0, 0.0, 1.0])          # a hold on [5, 6.5] (both ends rest)


_EVAL = jax.jit(jax.vmap(paths.evaluate, in_axes=(None, 0)))    # one small program per knot count
_MAKE = {kind: jax.jit(lambda t, y, f, kind=kind: paths.make(kind, t, y, f)) for kind in paths.KINDS}


def along(P, ts):
    return _EVAL(P, jnp.asarray(ts, jnp.float64))


def fd_errors(P, ts):
    """max |central difference of y^(r) − y^(r+1)| for r = 0, 1, 2 over ts."""
    y, yp, ym = along(P, ts), along(P, ts + H), along(P, ts - H)
    return [float(np.max(np.abs((np.asarray(yp[r]) - np.asarray(ym[r])) / (2 * H) - np.asarray(y[r + 1]))))
            for r in range(3)]


@pytest.mark.parametrize("kind", paths.KINDS)
def test_paths_pass_through_the_waypoints_at_their_times(kind):
    P = _MAKE[kind](T, Y, FIXED)
    y = np.asarray(along(P, T)[0])
    np.testing.assert_allclose(y, Y, rtol=0, atol=0 if kind == "linear" else PASS_TOL)
    hold = np.asarray(along(P, np.linspace(5.0, 6.5, 7))[0])                   # the hold stays put
    np.testing.assert_allclose(hold, np.broadcast_to(Y[2], hold.shape), rtol=0, atol=PASS_TOL)
    y_out, v_out = along(P, np.array([-1.0, 20.0]))[:2]                        # held outside, at rest
    np.testing.assert_allclose(np.asarray(y_out), Y[[0, -1]], rtol=0, atol=PASS_TOL)
    assert np.all(np.asarray(v_out) == 0.0)


@pytest.mark.parametrize("kind", ["cubic", "min_jerk"])
def test_splines_are_c2(kind):
    """Between knots ẏ, ÿ, y⃛ equal central differences of y, ẏ, ÿ; at the knots y, ẏ, ÿ are
    continuous: every knot for min_jerk (holds too), the knots it passes through for cubic
    (at a resting knot the cubic's acceleration steps: the claim's limit, checked too)."""
    P = _MAKE[kind](T, Y, FIXED)
    assert max(fd_errors(P, np.linspace(0.013, 11.987, 157))) < FD_TOL          # no knot within H
    knots = T[1:-1] if kind == "min_jerk" else T[FIXED == 0]
    left, right = along(P, knots - JUMP_DT), along(P, knots + JUMP_DT)
    jumps = [float(np.max(np.abs(np.asarray(left[r]) - np.asarray(right[r])))) for r in range(3)]
    assert max(jumps) < JUMP_TOL, jumps
    if kind == "cubic":
        acc = along(P, np.array([5.0 - JUMP_DT, 5.0 + JUMP_DT]))[2]
        assert abs(float(acc[0][0])) > 0.1 and np.all(np.asarray(acc[1]) == 0.0)


SPEED = """
[vehicle]
interpolation = "linear"
speed = 0.5
heading = 0.3
[[vehicle.waypoints]]
p = [0.0, 0.0, 1.0]
[[vehicle.waypoints]]
p = [3.0, 4.0, 1.0]
hold = 2.0
[[vehicle.waypoints]]
p = [3.0, 4.0, 3.0]
speed = 0.25
[[vehicle.waypoints]]
p = [0.0, 0.0, 1.0]
t = 40.0
[[vehicle.waypoints]]
p = [0.0, 0.0, 0.0]
"""


@pytest.mark.parametrize("kind", paths.KINDS)
def test_speed_timed_waypoints_arrive_at_the_stated_speeds(kind):
    """Arrival = previous arrival + hold + distance / speed; every kind is at the waypoint then;
    along a linear segment the speed is the stated one."""
    mf = parse_text(SPEED.replace('"linear"', f'"{kind}"'))
    k = mf.pose[1]
    np.testing.assert_allclose(k.arrival, [0.0, 10.0, 20.0, 40.0, 42.0], rtol=0, atol=1e-12)   # 5 m / 0.5 ...
    assert mf.duration == 42.0 and np.all(k.y[:, 5] == 0.3)
    P = _MAKE[kind](k.t, k.y[:, :3], k.fixed)                    # the knots' positions: (6, 3) as above
    y = np.asarray(along(P, k.arrival)[0])
    np.testing.assert_allclose(y, np.asarray([w["p"] for w in mf.content["vehicle"]["waypoints"]]), atol=PASS_TOL)
    if kind == "linear":
        for lo, hi, speed in ((0.0, 10.0, 0.5), (12.0, 20.0, 0.25), (40.0, 42.0, 0.5)):
            v = np.asarray(along(P, np.linspace(lo + 0.01, hi - 0.01, 6))[1])
            np.testing.assert_allclose(np.linalg.norm(v, axis=1), speed, rtol=1e-12)


_POSE = jax.jit(jax.vmap(missions.pose, in_axes=(None, 0, None)))


def test_heading_along_the_path_is_the_direction_of_travel():
    """ψ = atan2(ẏ, ẋ) where the vehicle moves, ψ̇ and ψ̈ equal differences of ψ and ψ̇, the
    body velocity has no sway, and during a hold the vehicle turns on the spot."""
    y6 = np.zeros((6, 6))
    y6[:, :3] = Y
    route = jax.jit(missions.vehicle_route, static_argnums=(0, 4))("cubic", T, y6, FIXED, True)
    moving = np.concatenate([np.linspace(0.05, 4.95, 40), np.linspace(6.55, 11.95, 40)])
    ts = np.concatenate([moving, moving + H, moving - H, np.linspace(5.0, 6.5, 5)])
    (_, v, _), (att, att_d, att_dd) = (tuple(np.asarray(x) for x in part) for part in _POSE(route, ts, None))
    n = len(moving)
    psi, psi_d = att[:, 2], att_d[:, 2]
    wrap = lambda a: np.mod(a + np.pi, 2 * np.pi) - np.pi
    np.testing.assert_allclose(wrap(psi[n:2 * n] - psi[2 * n:3 * n]) / (2 * H), psi_d[:n], atol=FD_TOL)
    np.testing.assert_allclose((psi_d[n:2 * n] - psi_d[2 * n:3 * n]) / (2 * H), att_dd[:n, 2], atol=1e-5)
    np.testing.assert_allclose(wrap(psi[:n] - np.arctan2(v[:n, 1], v[:n, 0])), 0.0, atol=1e-7)
    sway = -np.sin(psi[:n]) * v[:n, 0] + np.cos(psi[:n]) * v[:n, 1]             # (R_dᵀ ṗ)_y
    assert np.max(np.abs(sway)) < 1e-7
    hold = psi[3 * n:]
    assert abs(wrap(hold[-1] - hold[0])) > 0.1 and np.max(np.abs(att_d[[3 * n, -1], 2])) < 1e-6


def test_enu_round_trips_and_converts_on_load():
    rng = np.random.default_rng(0)
    v, a, nu = rng.normal(size=(5, 3)), rng.uniform(-1, 1, size=(5, 3)), rng.normal(size=(5, 6))
    assert np.array_equal(frames.world_vector(frames.world_vector(v)), v)
    assert np.array_equal(frames.body_velocity(frames.body_velocity(nu)), nu)
    np.testing.assert_allclose(frames.euler(frames.euler(a)), a, rtol=0, atol=4e-16)
    T_ = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])                       # world ENU -> NED
    F = np.diag([1.0, -1, -1])                                                  # body FLU -> FRD
    R = lambda e: np.asarray(sp.quat_to_rot(sp.euler_to_quat(jnp.asarray(e))))
    for e in a:
        np.testing.assert_allclose(R(frames.euler(e)), T_ @ R(e) @ F, atol=1e-15)
    a_, b_ = parse_text(NED_MISSION), parse_text(ENU_MISSION)
    assert (a_.frame, b_.frame) == ("NED", "ENU") and set(a_.fields) == set(b_.fields)
    for key in a_.fields:
        np.testing.assert_allclose(a_.fields[key], b_.fields[key], rtol=0, atol=1e-15, err_msg=key)
    for key in a_.gm:
        np.testing.assert_allclose(a_.gm[key], b_.gm[key], rtol=0, atol=1e-15, err_msg=key)
    np.testing.assert_allclose(a_.pose[1].y, b_.pose[1].y, rtol=0, atol=1e-15)
    assert a_.pose[0] == b_.pose[0] and np.array_equal(a_.pose[1].t, b_.pose[1].t)


NED_MISSION = """
[vehicle]
interpolation = "cubic"
[[vehicle.waypoints]]
p = [0.0, 0.0, 2.0]
heading = 0.2
[[vehicle.waypoints]]
p = [4.0, 1.0, 3.0]
t = 10.0
heading = 1.0
[current]
constant = [0.1, 0.2, -0.05]
[current.sinusoid]
amp = [0.3, 0.1, 0.5]
freq = [0.1, 0.2, 0.3]
phase = [1.0, 2.0, 3.0]
[current.gauss_markov]
sigma = [0.01, 0.02, 0.03]
min = [-1.0, -2.0, -0.5]
max = [1.0, 2.0, 0.25]
[initial]
euler = [0.1, 0.2, 0.3]
nu = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
"""
HALF = math.pi / 2
ENU_MISSION = f"""
[mission]
frame = "ENU"
[vehicle]
interpolation = "cubic"
[[vehicle.waypoints]]
p = [0.0, 0.0, -2.0]
heading = {HALF - 0.2!r}
[[vehicle.waypoints]]
p = [1.0, 4.0, -3.0]
t = 10.0
heading = {HALF - 1.0!r}
[current]
constant = [0.2, 0.1, 0.05]
[current.sinusoid]
amp = [0.1, 0.3, -0.5]
freq = [0.2, 0.1, 0.3]
phase = [2.0, 1.0, 3.0]
[current.gauss_markov]
sigma = [0.02, 0.01, 0.03]
min = [-2.0, -1.0, -0.25]
max = [2.0, 1.0, 0.5]
[initial]
euler = [0.1, -0.2, {HALF - 0.3!r}]
nu = [0.1, -0.2, -0.3, 0.4, -0.5, -0.6]
"""


def test_missions_of_one_structure_are_one_program_and_differentiable():
    """Two missions with different waypoint values trace one program (the values are leaves),
    and a reference is differentiable in the waypoints (min_jerk, against central differences)."""
    traces = []

    @jax.jit
    def ref_p(scn, t):
        traces.append(1)
        return scenarios.reference(scn, t, jnp.zeros(2)).p
    a = parse_text(SPEED).scenario(jnp.float64)
    b = parse_text(SPEED.replace("[3.0, 4.0, 1.0]", "[2.0, 5.0, 1.5]")).scenario(jnp.float64)
    pa, pb = ref_p(a, 7.0), ref_p(b, 7.0)
    assert len(traces) == 1 and not np.allclose(pa, pb)
    y = jnp.asarray(Y)
    f = lambda y: paths.evaluate(paths.make("min_jerk", T, y, FIXED), 3.3)[0][0]
    g = np.asarray(jax.jit(jax.grad(f))(y))
    e = np.zeros_like(Y)
    e[1, 0] = 1e-6
    fd = (float(jax.jit(f)(y + e)) - float(jax.jit(f)(y - e))) / 2e-6
    assert abs(g[1, 0] - fd) < 1e-8 and g[1, 0] != 0.0


# --- the Gauss–Markov current -------------------------------------------------------------

GM = """
[current.gauss_markov]
mean = [0.2, -0.1, 0.0]
sigma = [0.05, 0.02, 0.1]
tau = 0.5
"""
SIGMA = np.array([0.05, 0.02, 0.1])
N_GM = 40_000             # periods of dt = 0.1 s: 8000 time constants, variance standard error ~2 %


@jax.jit
def gm_run(scn, key):
    """The current's velocity (N_GM, 3) as the rollout steps it (draw, then its key streams)."""
    dist, dt = scenarios.draw(scn, key), 0.1
    _, key_gm = jax.random.split(dist.key)

    def step(x, k):
        v = scenarios.current(scn, k * dt, dist, x).velocity
        return scenarios.gm_step(dist, x, jax.random.fold_in(key_gm, k), dt, scn), v
    return jax.lax.scan(step, dist.gm_x0, jnp.arange(N_GM))[1]


def test_gauss_markov_current():
    """Zero noise is the constant current exactly; the sample variance over N_GM periods is the
    stationary σ² within 10 %; the same seed gives the same current, another seed another;
    bounds keep mean + process inside [min, max]; a spec's own process replaces the file's."""
    quiet = parse_text(GM.replace("sigma = [0.05, 0.02, 0.1]", "sigma = 0.0")).scenario(jnp.float64)
    const = parse_text("[current]\nconstant = [0.2, -0.1, 0.0]\n").scenario(jnp.float64)
    v0 = np.asarray(gm_run(quiet, jax.random.PRNGKey(1)))
    assert np.array_equal(v0, np.broadcast_to(np.asarray(scenarios.current(const, 0.0).velocity), v0.shape))
    scn = parse_text(GM).scenario(jnp.float64)
    v = np.asarray(gm_run(scn, jax.random.PRNGKey(7)))
    ratio = np.var(v, axis=0) / SIGMA ** 2
    assert np.all(np.abs(ratio - 1.0) < GM_VAR_TOL), ratio
    np.testing.assert_allclose(np.mean(v, axis=0), [0.2, -0.1, 0.0], atol=4 * 0.1 * math.sqrt(2 / 8000))
    assert np.array_equal(np.asarray(gm_run(scn, jax.random.PRNGKey(7))), v)
    assert not np.array_equal(np.asarray(gm_run(scn, jax.random.PRNGKey(8))), v)
    bounded = parse_text(GM + "min = [0.15, -0.12, -0.05]\nmax = 0.25\n").scenario(jnp.float64)
    vb = np.asarray(gm_run(bounded, jax.random.PRNGKey(7)))
    assert np.all(vb >= [0.15, -0.12, -0.05]) and np.all(vb <= 0.25) and np.ptp(vb[:, 2]) > 0
    d = scenarios.draw(scn, jax.random.PRNGKey(0), scenarios.DisturbanceSpec(gm_sigma=0.3, gm_tau=2.0))
    assert float(d.gm_tau) == 2.0 and np.all(np.asarray(d.gm_sigma) == 0.3)


# --- bad input: exit 2, one line, before compiling -----------------------------------------

BAD = [
    ("[vehicle]\nwaypionts = []\n", "did you mean 'waypoints'?"),
    ("[mission]\nframe = \"NWU\"\n", "frame 'NWU': choose NED (default) or ENU"),
    ("[[vehicle.waypoints]]\np = [0, 0, 0]\n[[vehicle.waypoints]]\np = [1, 0, 0]\nt = 5\n"
     "[[vehicle.waypoints]]\np = [2, 0, 0]\nt = 4\n", "vehicle.waypoints[2].t = 4 s goes backwards"),
    ("[[vehicle.waypoints]]\np = [0, 0, 0]\n[[vehicle.waypoints]]\np = [1, 0, 0]\nspeed = 0\n",
     "vehicle.waypoints[1].speed: must be > 0"),
    ("[vehicle]\nspeed = -1.0\n[[vehicle.waypoints]]\np = [0, 0, 0]\n[[vehicle.waypoints]]\np = [1, 0, 0]\n",
     "must be > 0, got -1"),
    ("[vehicle]\ncsv = \"nan.csv\"\n", "nan.csv line 3: x is nan"),
    ("[vehicle]\ncsv = \"back.csv\"\n", "back.csv line 4: t = 1 does not increase"),
    ("[current.gauss_markov]\ntau = 0\n", "gauss_markov.tau: must be > 0"),
    ("[tip.sinusoid]\noffset = [0, 0, 0]\n[[vehicle.waypoints]]\np = [0, 0, 0]\n", "follows the inverse kinematics"),
]


@pytest.mark.parametrize("text, needle", BAD)
def test_bad_mission_files_exit_2_with_one_line(capsys, tmp_path, monkeypatch, text, needle):
    (tmp_path / "nan.csv").write_text("t,x,y,z\n0,0,0,0\n1,nan,0,0\n")
    (tmp_path / "back.csv").write_text("t,x,y,z\n0,0,0,0\n1,1,0,0\n1,2,0,0\n")
    (tmp_path / "m.toml").write_text(text if "[mission]" in text else "[mission]\nname = \"bad\"\n" + text)
    from sweeps.config import job as engine
    monkeypatch.setattr(engine, "build", lambda *a, **k: pytest.fail("compiled"))   # fails before build
    rc, _, err = run(capsys, "simulate", "--mission", str(tmp_path / "m.toml"), "--model", MODEL,
                     "--out", str(tmp_path / "out"))
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err


def test_mission_and_scenario_conflicts(capsys, tmp_path):
    rc, _, err = run(capsys, "simulate", "--scenario", "S1", "--mission", str(MISSIONS / FILES["S1"]))
    assert rc == 2 and "give --scenario or --mission, not both" in err
    from sweeps.config.design import parse_text as design
    with pytest.raises(UsageError, match="mission must be a mission file's path, given instead of scenario"):
        design('[sweep]\nscenario = "S1"\nmission = "m.toml"\n[sweep.gains.K_s]\nvalues = [1]\n')
    d = design(f'[sweep]\nmission = "{MISSIONS / "lawnmower.toml"}"\n[sweep.gains.K_s]\nvalues = [1]\n')
    from sweeps.config.mission_args import for_design, tune_missions
    assert for_design(d, None).name == "lawnmower" and d.scenario == "lawnmower"
    cfg = {"scenarios": ["S2"], "mission": f"{MISSIONS / FILES['S1']},{MISSIONS / 'lawnmower.toml'}"}
    tune_missions(cfg, scenario_given=False)
    assert cfg["scenarios"] == ["S1", "lawnmower"] and set(cfg["mission_content"]) == {"S1", "lawnmower"}
    with pytest.raises(UsageError, match="named alike"):
        tune_missions({"scenarios": ["S1"], "mission": str(MISSIONS / FILES["S1"])}, scenario_given=True)


# --- the shipped missions and the doc --------------------------------------------------------

def test_shipped_missions_and_the_doc_example_parse(tmp_path):
    names = {p.name for p in MISSIONS.glob("*.toml")}
    assert {"lawnmower.toml", "station_keeping.toml"} | set(FILES.values()) <= names
    for p in MISSIONS.glob("*.toml"):
        assert "docs/missions.md" in p.read_text() and load(p).name
    doc = (ROOT / "docs" / "missions.md").read_text()
    (block,) = re.findall(r"^```toml\n(# A complete mission file.*?)^```", doc, flags=re.M | re.S)
    mf = parse_text(block, str(tmp_path / "complete.toml"), str(tmp_path))
    assert mf.kind == "vehicle" and mf.gm is not None and mf.pose is not None and mf.joints is not None
    scn = mf.scenario(jnp.float64)                                              # builds: one small program
    assert scn.route.pose.t.shape == (mf.pose[1].t.size,) and scn.gm is not None
    for key in (k for section in SCHEMA.values() for k in section):
        assert f"`{key}`" in doc, key                                           # every key documented


def test_a_waypoint_mission_with_a_gauss_markov_current_runs(capsys, tmp_path):
    """station_keeping through uvms simulate (2 links, 0.4 s): --seed draws its current, the
    manifest records the file, its content and the arrival times."""
    argv = ["simulate", "--model", MODEL, "--mission", str(MISSIONS / "station_keeping.toml"), "--duration", "0.4",
            "--quiet"]
    rc, _, err = run(capsys, *argv, "--seed", "3", "--out", str(tmp_path / "a"))
    assert rc == 0, err
    man = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert man["mission"]["name"] == "station_keeping" and man["seed"] == 3
    assert man["mission"]["arrivals"]["joints"] == [0.0, 15.0, 25.0, 35.0, 45.0, 55.0]
    tr = np.load(tmp_path / "a" / "trajectory.npz")
    assert tr["current"].shape == (40, 3) and np.ptp(tr["current"][:, 1]) > 0     # the process moves
    np.testing.assert_allclose(tr["ref_euler"][:, 2], 0.6, atol=1e-6)
