"""System identification (`uvms_jax.identify`) on synthetic logs of the 2-link test model.

Every fit here has the same structure (the same free parameters, two 10 s experiments cut into
four 2.5 s segments each, the same sensor rates), so all of them run in ONE compiled
program (`FIT`), and every synthetic log in one compiled replay (`RUN`).
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as U
from uvms_jax.identify import excitation, params, prescribed, problem, replay, solve

MODEL = Path(__file__).parent / "models" / "phoenix_2link.toml"

NAMES = ("added_mass.u", "added_mass.w", "added_mass.q", "damping_linear.u", "damping_quadratic.u",
         "damping_quadratic.w", "buoyancy", "cob.z")
# the "true" plant: every free parameter moved off the model's value (the prior)
TRUTH = np.array([700.0, 15000.0, 30000.0, 100.0, 900.0, 2000.0, 300.0, -0.03])
H, SEGMENT, DURATION = 0.04, 2.4, 10.0       # grid step, segment length, experiment length [s]
SENSORS = {"position": {"rate": 10.0, "noise": 0.01},        # mocap-like 1 cm
           "quat": {"rate": 25.0, "noise": 0.002},           # AHRS-like 0.1 deg
           "q": {"rate": 25.0, "noise": 0.0}}                # joint encoders (the arm's prescribed motion)
NOISE_FREE_RTOL = 1e-6        # the bar for noise-free logs in float64
NOISY_RTOL = 0.05             # well-excited parameters from noisy logs ("a few %")

RUN = jax.jit(replay.simulate, static_argnames="arm")
FIT = jax.jit(solve.multistart)


@pytest.fixture(scope="module")
def model():
    return U.load_model_file(str(MODEL))


@pytest.fixture(scope="module")
def truth(model):
    return params.apply(model, NAMES, jnp.asarray(TRUTH))


def _experiments(model, truth, noise_seed, dofs="uvwpqr", arm_amplitude=0.3, sensors=SENSORS):
    out = []
    for i, name in enumerate(("e1", "e2")):
        sch = excitation.schedule(model, duration=DURATION, h=H, dofs=dofs, level=0.9, seed=10 + i,
                                  arm_amplitude=arm_amplitude)
        seed = None if noise_seed is None else noise_seed + i
        out.append(excitation.synthesize(truth, sch, sensors, seed=seed, name=name, run=RUN))
    return out


def _fit(model, exps, smoothing=None):
    pb, layout = problem.build(model, exps, NAMES, h=H, segment=SEGMENT, smoothing=smoothing)
    U0 = solve.starts(pb, 2, seed=0, spread=0.2)
    res = FIT(pb, jnp.asarray(U0))
    x = np.asarray(pb.spec().to_x(res.z[:pb.n_params]))
    return pb, layout, res, x


def test_prescribed_motion_matches_forward_dynamics(model):
    """ν̇ of the arm in prescribed motion is the vehicle part of ζ̇ = M⁻¹(τ − h) under the joint
    torques that inverse dynamics says produce that q̈ (and those rows of RNEA give τ_v back)."""
    rng = np.random.default_rng(0)                 # one random state, every term non-zero (eager)
    s = U.State.make(p=rng.normal(size=3), quat=rng.normal(size=4), nu=0.3 * rng.normal(size=6),
                     q=rng.normal(size=2), qd=0.5 * rng.normal(size=2))
    cur = U.Current(velocity=jnp.asarray(0.3 * rng.normal(size=3)), acceleration=jnp.zeros(3),
                    flow_forces=jnp.ones(()))
    tau_v, qdd = jnp.asarray(1e3 * rng.normal(size=6)), jnp.asarray(rng.normal(size=2))
    nu_dot = prescribed.vehicle_acceleration(model, s, tau_v, qdd, cur)
    zeta_dot = jnp.concatenate([nu_dot, qdd])
    tau = U.inverse_dynamics(model, s, zeta_dot, cur)
    np.testing.assert_allclose(tau[:6], tau_v, rtol=0, atol=1e-9 * 1e3)
    np.testing.assert_allclose(U.forward_dynamics(model, s, tau, cur), zeta_dot, rtol=0, atol=1e-12)


def test_params_round_trip(model):
    """apply(prior) is the model itself; the payload keeps the link's total mass moment."""
    spec = params.spec(model, NAMES + ("payload", "current.x@e1"), ("e1",))
    same = params.apply(model, spec.names, jnp.asarray(spec.prior))
    for a, b in zip(jax.tree_util.tree_leaves(model), jax.tree_util.tree_leaves(same)):
        np.testing.assert_allclose(a, b, rtol=1e-15, atol=1e-12)
    with_p = params.apply(model, ("payload",), jnp.asarray([5.0]))
    m, c = model.arm.mass[-1], model.arm.com[-1]
    np.testing.assert_allclose(with_p.arm.mass[-1] * with_p.arm.com[-1], m * c + 5.0 * model.arm.tool_p, rtol=1e-12)
    with pytest.raises(ValueError, match="unknown parameter"):
        params.spec(model, ("drag.u",))
    with pytest.raises(ValueError, match="no experiment named"):
        params.spec(model, ("current.x@nope",), ("e1",))


def test_hydrodynamics_given_at_a_point_keep_their_couplings():
    """The BlueROV2's added mass and damping are given at the hull CB (1 cm above B's origin):
    setting their diagonal entries to those of a vehicle whose values at that point differ
    (docs/examples/identify_study/bluerov2_true.toml) gives that vehicle's whole matrices,
    couplings included (without them the fit biased the translational inertia by 45 %,
    benchmarks/identify_accuracy.py); a full matrix (the test model's) moves its entry alone."""
    root = Path(__file__).resolve().parents[1]
    prior = U.load_preset("bluerov2_heavy_alpha5")
    true = U.load_model_file(str(root / "docs" / "examples" / "identify_study" / "bluerov2_true.toml"))
    names = [f"{k}.{a}" for k in ("added_mass", "damping_linear", "damping_quadratic") for a in "uvwpqr"]
    rec = params.apply(prior, names, jnp.asarray([params.prior_value(true, n) for n in names]))
    for f in ("added_mass", "damping_linear", "damping_quadratic"):
        np.testing.assert_allclose(getattr(rec.vehicle, f), getattr(true.vehicle, f), atol=1e-5)
        assert np.abs(np.asarray(getattr(prior.vehicle, f)) - np.asarray(getattr(true.vehicle, f))).max() > 1e-3
    full = U.load_model_file(str(MODEL))
    moved = params.apply(full, ["damping_quadratic.w"], jnp.asarray([1.0 + full.vehicle.damping_quadratic[2, 2]]))
    d = np.asarray(moved.vehicle.damping_quadratic) - np.asarray(full.vehicle.damping_quadratic)
    assert np.count_nonzero(d) == 1 and abs(d[2, 2] - 1.0) < 1e-3


def test_noise_free_logs_recover_every_parameter(model, truth):
    exps = _experiments(model, truth, None)
    pb, layout, res, x = _fit(model, exps)
    err = np.abs(x - TRUTH) / np.abs(TRUTH)
    assert bool(res.converged), f"LM did not converge in {int(res.iterations)} iterations"
    assert np.all(err <= NOISE_FREE_RTOL), dict(zip(NAMES, err))


@pytest.fixture(scope="module")
def noisy(model, truth):
    """The fit of two noisy, fully excited experiments: (pb, layout, res, x, uncertainty)."""
    exps = _experiments(model, truth, noise_seed=100)
    pb, layout, res, x = _fit(model, exps)
    return pb, layout, res, x, solve.uncertainty(pb, res)


def test_noisy_logs_recover_excited_parameters_with_calibrated_intervals(noisy):
    pb, layout, res, x, unc = noisy
    err = np.abs(x - TRUTH) / np.abs(TRUTH)
    excited = [NAMES.index(n) for n in ("added_mass.u", "added_mass.w", "added_mass.q", "buoyancy", "cob.z")]
    assert np.all(err[excited] <= NOISY_RTOL), dict(zip(NAMES, err))
    inside = (unc["lo95"] <= TRUTH) & (TRUTH <= unc["hi95"])
    z = np.abs(x - TRUTH) / unc["std"]
    assert np.all(z < 3.3), dict(zip(NAMES, z))            # every truth within the 99.9 % interval
    assert inside.sum() >= len(NAMES) - 1, dict(zip(NAMES, inside))
    assert 0.5 < unc["s2"] < 2.0                            # residuals at the sensors' noise level
    fits = solve.fit_percent(pb, layout, solve.predicted_samples(pb, res))
    assert min(fits[k] for k in ("position.x", "position.y", "position.z", "quat.roll", "quat.pitch",
                                 "quat.yaw")) > 90.0, fits


def test_surge_only_data_flags_the_unexcited_parameters(model, noisy):
    """A neutrally buoyant vehicle pushed in surge only, the arm still: nothing moves in heave
    or pitch, so the heave and pitch parameters must come out flagged, not as confident numbers."""
    arm = model.arm
    arm_net_weight = float(np.sum(arm.mass * model.gravity - model.rho * model.gravity * arm.volume))
    truth_x = TRUTH.copy()
    truth_x[NAMES.index("buoyancy")] = -arm_net_weight          # the whole system neutral
    truth = params.apply(model, NAMES, jnp.asarray(truth_x))
    exps = _experiments(model, truth, noise_seed=200, dofs="u", arm_amplitude=0.0)
    pb, layout, res, x = _fit(model, exps)
    unc = solve.uncertainty(pb, res)
    flagged = {n for n, ok in zip(NAMES, unc["determined"]) if not ok}
    full = noisy[4]
    widening = dict(zip(NAMES, unc["rel_std"] / full["rel_std"]))
    heave_pitch = ("added_mass.w", "added_mass.q", "damping_quadratic.w", "cob.z")
    assert "damping_quadratic.w" in flagged, (flagged, dict(zip(NAMES, unc["rel_std"])))
    assert all(widening[n] > 10 for n in heave_pitch), widening       # the data cannot tell them apart as well
    assert all(widening[n] < 5 for n in ("added_mass.u", "damping_quadratic.u")), widening
    assert ("damping_linear.u", "damping_quadratic.u") in {(a, b) for a, b, _ in unc["correlated"]}
    inside = (unc["lo95"] <= truth_x) & (truth_x <= unc["hi95"])
    assert inside.sum() >= len(NAMES) - 1, dict(zip(NAMES, inside))


def test_identified_model_file_and_reports(noisy, tmp_path):
    """What `uvms identify` writes from a fit (no second program): the model file loads back
    with the identified numbers, the reports carry every parameter with its interval."""
    import argparse
    import json

    from sweeps.commands import identify_report as report
    pb, layout, res, x, unc = noisy
    model = U.load_model_file(str(MODEL))
    args = argparse.Namespace(model=str(MODEL), preset=None)
    info = {"model": str(MODEL), "logs": ["e1.npz", "e2.npz"], "experiments": ["e1", "e2"], "holdout": [],
            "iterations": int(res.iterations), "converged": bool(res.converged), "fit_s": 0.0, "wall_s": 0.0}
    report.write_model(tmp_path / "identified.toml", args, model, list(NAMES), x, unc, pb, info)
    back = U.load_model_file(str(tmp_path / "identified.toml"))
    np.testing.assert_allclose(np.diag(back.vehicle.added_mass)[[0, 2, 4]], x[:3], rtol=1e-12)
    np.testing.assert_allclose([back.vehicle.damping_linear[0, 0], back.vehicle.damping_quadratic[0, 0],
                                back.vehicle.damping_quadratic[2, 2]], x[3:6], rtol=1e-12)
    np.testing.assert_allclose(back.vehicle.weight - back.rho * back.gravity * back.vehicle.volume, x[6], rtol=1e-9)
    np.testing.assert_allclose(back.vehicle.cob[2], x[7], rtol=1e-12)
    assert "# parameter: prior -> identified" in (tmp_path / "identified.toml").read_text()
    fits = {"training": solve.fit_percent(pb, layout, solve.predicted_samples(pb, res))}
    report.write_reports(tmp_path, list(NAMES), pb, unc, fits, {}, info)
    data = json.loads((tmp_path / "report.json").read_text())
    assert set(data["parameters"]) == set(NAMES) and "position.x" in data["fit"]["training"]
    assert all(len(p["ci95"]) == 2 for p in data["parameters"].values())
    assert "| buoyancy |" in (tmp_path / "report.md").read_text()


# --- a real log: the Hinsdale pool trials (free-floating BlueROV2 + Alpha 5, thrusters off) -----

ROOT = Path(__file__).resolve().parents[1]
HINSDALE = ROOT.parent.joinpath("shared", "data", "hinsdale", "data", "hinsdale-data-2023")
HINSDALE_MAP = ROOT / "docs" / "examples" / "logs" / "hinsdale.toml"
HINSDALE_PITCH_FLOOR = 25.0    # pitch fit % of the short fit below (measured 40.5)
HINSDALE_DEG = 0.5             # roll and pitch error bound [deg] (measured 0.12 and 0.19; the prior
                               # alone rolls and pitches away by 25-37 deg in 1.5 s)


def test_hinsdale_short_fit_finds_the_trim():
    """4 s of trial traj024-2 (2.5-6.5 s: the arm starts its move), the arm following its
    logged angles (smoothing spline), cob.x, cob.y (where the vehicle sits at rest) and W − B
    free, Huber loss, 5 LM iterations on a 0.04 s grid. The preset is not trimmed like the pool
    vehicle (its ballast and arm mount differ): from the measured start it rolls and pitches
    away by tens of degrees and sinks. The fit must find the trim and the rise: cost down
    50-fold, roll and pitch within HINSDALE_DEG of the mocap, pitch fit % above
    HINSDALE_PITCH_FLOOR, W − B < 0 (the vehicle rises; the preset's is +2.3 N)."""
    if not HINSDALE.is_dir():
        pytest.skip(f"{'/'.join(('..', 'shared', 'data', 'hinsdale'))} absent: this real-log check needs the "
                    "Hinsdale data set beside the checkout (a user's checkout has none)")
    from sweeps import logs
    model = U.load_preset("bluerov2_heavy_alpha5")
    exps = logs.read(HINSDALE_MAP, data_root=HINSDALE, n_joints=model.n_joints, m_thrusters=8)
    exp = next(e for e in exps if e.name == "traj024-2").window(2.5, 6.5)
    names = ("cob.x", "cob.y", "buoyancy")
    pb, layout = problem.build(model, [exp], names, h=0.04, segment=2.0, smoothing="gcv",
                               channels=("position", "quat", "omega"))
    res = HFIT(pb, jnp.asarray(solve.starts(pb, 1)))
    hist = np.asarray(res.history[:, 0])
    assert np.isfinite(float(res.cost)) and float(res.cost) < 0.02 * hist[0], hist
    pred = solve.predicted_samples(pb, res)
    fits = solve.fit_percent(pb, layout, pred)
    assert fits["quat.pitch"] > HINSDALE_PITCH_FLOOR, fits
    ok = layout.valid["quat"]
    rp = lambda q: np.degrees(solve._euler(q / np.linalg.norm(q, axis=1, keepdims=True))[:, :2])
    err = np.abs(rp(np.asarray(pred["quat"])[ok]) - rp(np.asarray(pb.obs["quat"].y)[ok])).max(axis=0)
    assert np.all(err < HINSDALE_DEG), err
    assert float(pb.spec().to_x(res.z[:3])[2]) < 0.0


HFIT = jax.jit(lambda pb, U0: solve.fit(pb, U0[0], loss="huber", max_iter=5))
