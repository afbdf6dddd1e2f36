"""`uvms simulate`: one closed-loop mission -> metrics.json, trajectory.npz, figures.

Figures follow the paper's Figs. 4-7: pose tracking per axis, errors, vehicle forces,
the adaptive parameters Θ̂_g with the true Θ_g of the whole system (proposed
controller), and the tip path in S3.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import time

import numpy as np

from uvms_jax import health, metrics

from ..config.models import resolve_model
from ..columns import drift_tolerance, health_cells, settle_tolerance, units_of
from ..errors import UsageError
from ..output import model_info, plant_info, run_info, write_json
from ..plots import simulate_figures as _plots
from ..progress import Progress, cache_hint
from .flags import common, mission_flags, params_flag, plant_args, plant_flags, print_job_flag


def add_parser(sub):
    """The `uvms simulate` subcommand and its flags."""
    s = sub.add_parser("simulate", help="one closed-loop mission: metrics.json, trajectory.npz, figures",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Run one of the paper's scenarios (S1 dynamic positioning, S2 trajectory\n"
                                   "tracking with currents, S3 end-effector tracking with currents) with one\n"
                                   "vehicle controller (+ the joint PID) and write J1..J8 (metrics.json), the\n"
                                   "recorded trajectory and figures like the paper's Figs. 4-7 to --out (default\n"
                                   "runs/simulate-SCENARIO-CONTROLLER). Gains default to the paper's.",
                       epilog="Example (S1, 2 s, the default preset; then with a gains file):\n"
                              "  uvms simulate --scenario S1 --duration 2 --out runs/example-simulate\n"
                              "  uvms simulate --scenario S1 --duration 2 --gains docs/examples/gains.toml "
                              "--out runs/example-gains\n"
                              "A 20 Hz controller, 5 plant steps per period, one period of command delay\n"
                              "and a BlueROV2-class sensor suite (USBL, depth, DVL, AHRS, encoders):\n"
                              "  uvms simulate --scenario S1 --duration 2 --control-dt 0.05 --substeps 5 --delay 1 "
                              "--sensors docs/examples/sensors_bluerov2.toml --out runs/example-sensors\n\n"
                              "Input files (model, gains, disturbance spreads, sensors): docs/formats.md")
    common(s)
    mission_flags(s)
    plant_flags(s)
    params_flag(s)
    print_job_flag(s)
    s.add_argument("--uncertainty", default=None, metavar="FILE",
                   help="disturbance spreads TOML ([uncertainty.NAME] value = x, the disturbance quantities "
                        "of uvms montecarlo, as uvms tune reads them: docs/formats.md#disturbances); without "
                        "it the paper's deterministic disturbances")
    s.add_argument("--seed", type=int, default=None,
                   help="disturbance seed of the --uncertainty draw and of the --sensors noise (default 0; "
                        "needs --uncertainty or --sensors): jax.random.PRNGKey(seed), as uvms sweep draws "
                        "its disturbance seed s")
    return s


def _check(args):
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration must be a positive number, got {args.duration}")
    from ..config.mission_args import from_args
    mf = from_args(args)                     # --mission: parsed and checked before anything compiles
    if args.seed is not None and args.uncertainty is None and args.sensors is None and not (mf and mf.noisy):
        raise UsageError("--seed needs --uncertainty FILE, --sensors FILE or a --mission with a Gauss-Markov "
                         "current: without spreads or noise every seed is the same (deterministic) mission")
    return plant_args(args)


def run(args) -> int:
    plant = _check(args)
    import jax
    import jax.numpy as jnp
    import uvms_jax as u
    from uvms_jax import scenarios
    from ..config.controllers import out_label
    from ..config.gains import as_tables
    from ..config.mission_args import mission_info, scenario_of
    from ..engine.mission import run as run_mission
    from ..config.describe import describe, print_or_go
    from ..config.job import build
    from ..config.uncertainty import disturbance_spec
    from ..store import Store, check_out
    out = check_out(args.out or f"runs/simulate-{args.scenario}-{out_label(args.controller)}")
    dtype = jnp.float64 if args.x64 else jnp.float32
    # the disturbance spreads of --uncertainty (none: zero spreads, the paper's deterministic
    # case), drawn with seed --seed as uvms sweep draws its seed s
    spec = None if args.uncertainty is None else disturbance_spec(args.uncertainty, "uvms simulate")
    with Store.open(out, "simulate") as store:
        model = resolve_model(args)
        mission = build(model, scenario_of(args, dtype), args.controller, args.gains, args.duration, dtype,
                        args.current_model, params=args.params, **plant)
        seed = args.seed if args.seed is not None else 0
        job = describe("simulate", args, model, [mission], seed=seed,
                       disturbance=None if spec is None else dataclasses.asdict(spec))
        print_or_go(job, args)
        dist = scenarios.draw(mission.scenario, jax.random.PRNGKey(seed), spec)
        progress = Progress(None if args.quiet else (lambda s: print(s, flush=True)))
        t0 = time.perf_counter()
        with progress.phase(f"{mission.model.name} {args.scenario} {args.controller}, "
                            f"{mission.scenario.steps} periods: compiling and running the mission", cache_hint()):
            J, carry, traj = run_mission(mission, record=True, dist=dist)
            jax.block_until_ready(J)
        wall = time.perf_counter() - t0
        result = metrics_of(mission, J, carry)
        write_json(out / "metrics.json", result)
        tr = jax.tree_util.tree_map(np.asarray, traj)
        _save_trajectory(out, tr, mission.controller_name, mission.model)
        theta_true = np.asarray(_truth()(u.broadcast_model(mission.model, 1), jnp.asarray(tr.q.T))).T   # (T, 4)
        store.write_manifest({"job": job.as_dict(), **model_info(args, model), "scenario": args.scenario, "controller": args.controller,
                              "controller_source": mission.controller_source,
                              "gains": as_tables({mission.controller_name: mission.gains.vehicle,
                                                  "joints": mission.gains.joints}),
                              "steps": int(mission.scenario.steps), "wall_s": wall, "seed": seed,
                              "current_model": scenarios.current_model_of(mission.scenario), **mission_info(args),
                              "disturbance": None if spec is None else dataclasses.asdict(spec),
                              **plant_info(mission),
                              "settle_tolerance": settle_tolerance(), "drift_tolerance": drift_tolerance(),
                              **run_info(args)})
        with progress.phase("figures"):
            _plots(out, tr, mission, theta_true, args)
    if not args.quiet:
        _say_result(mission, args, result, wall, out)
    return 0


@functools.cache
def _truth():
    """jit(`health.restoring_truth`): the true Θ_g of the figures, once per process."""
    import jax
    return jax.jit(health.restoring_truth)


def metrics_of(mission, J, carry) -> dict:
    """metrics.json: J1..J8, loss, diverged, settled, the tail errors, sat_<actuator>, the proposed
    controller's estimate (theta_error_1..4, theta_drift, theta_drifted) and the units."""
    actuators = health.actuator_names(mission.model)
    diverged = bool(carry.diverged)
    result = {**metrics.as_dict(J), "loss": float(np.sum(np.asarray(J[:6]))), "diverged": diverged,
              **health_cells(carry.health, diverged, int(mission.scenario.steps), actuators,
                             adaptive=mission.controller_name == "proposed")}
    result["units"] = units_of(result)
    return result


def _save_trajectory(out, tr, controller, model):
    """trajectory.npz: the recorded arrays (docs/reference/outputs.md); thrust, thrust_cmd (T, m) for a
    model with thrusters (the first m columns of actuator, actuator_cmd)."""
    from uvms_jax import actuators
    ctrl = {"theta_hat": tr.ctrl.vehicle.theta_hat} if controller == "proposed" else {}
    if actuators.has_thrusters(model):
        m = actuators.n_vehicle_actuators(model)
        ctrl.update(thrust=tr.actuator[:, :m], thrust_cmd=tr.actuator_cmd[:, :m])
    np.savez(out / "trajectory.npz", t=tr.t, p=tr.p, quat=tr.quat, euler=tr.euler, nu=tr.nu, q=tr.q, qd=tr.qd,
             ref_p=tr.ref_p, ref_euler=tr.ref_euler, ref_q=tr.ref_q, tip_p=tr.tip_p, e_pose=tr.e_pose,
             current=tr.current, tau_cmd=tr.tau_cmd, tau_applied=tr.tau_applied, actuator=tr.actuator,
             actuator_cmd=tr.actuator_cmd, meas_p=tr.meas_p, meas_euler=tr.meas_euler, meas_nu=tr.meas_nu,
             meas_q=tr.meas_q, **ctrl)


def _say_result(mission, args, result, wall, out):
    js = "  ".join(f"{k}={v:.4g}" for k, v in result.items() if k.startswith("J"))
    sat = {k[4:]: v for k, v in result.items() if k.startswith("sat_") and v > 0}
    flags = ("  DIVERGED" if result["diverged"] else "") + ("" if result["settled"] else "  NOT SETTLED")
    print(f"{mission.model.name} {args.scenario} {args.controller}: {js}{flags}  ({wall:.1f} s wall incl. compile)")
    if sat:
        print("  saturated: " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in sat.items()) + " of the mission")
    if result.get("theta_drifted"):
        print("  adaptive estimate drifted: Θ̂_g − Θ_g = "
              + ", ".join(f"{result[f'theta_error_{i}']:.4g}" for i in range(1, 5))
              + f" N, N m at the end (drift {result['theta_drift']:.2f} > {health.DRIFT_TOL:g})")
    print(f"wrote {out}/metrics.json, trajectory.npz, manifest.json, figures")


