"""`uvms simulate`: one closed-loop mission -> metrics.json, trajectory.npz, figures.

Figures follow the paper's Figs. 4-7: pose tracking per axis, errors, vehicle forces,
the adaptive parameters Θ̂_g with the true Θ_g of the whole system (proposed
controller), and the tip path in S3.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from .cli import UsageError, resolve_model
from .output import out_dir, write_json, write_manifest


def _check(args):
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration must be a positive number, got {args.duration}")
    if args.seed is not None and args.uncertainty is None:
        raise UsageError("--seed needs --uncertainty FILE: without spreads every seed is the same "
                         "(deterministic) mission")


def run(args) -> int:
    _check(args)
    import jax
    import jax.numpy as jnp
    from uvms_jax import metrics, scenarios
    from uvms_jax.controllers import common
    from .mission import build, run as run_mission

    from .montecarlo import disturbance_spec
    dtype = jnp.float64 if args.x64 else jnp.float32
    # the disturbance spreads of --uncertainty (none: zero spreads, the paper's deterministic
    # case), drawn with seed --seed as uvms sweep draws its seed s
    spec = None if args.uncertainty is None else disturbance_spec(args.uncertainty, "uvms simulate")
    mission = build(resolve_model(args), args.scenario, args.controller, args.gains, args.duration, dtype,
                    args.current_model)
    seed = args.seed if args.seed is not None else 0
    dist = scenarios.draw(mission.scenario, jax.random.PRNGKey(seed), spec)
    t0 = time.perf_counter()
    J, carry, traj = run_mission(mission, record=True, dist=dist)
    jax.block_until_ready(J)
    wall = time.perf_counter() - t0
    out = out_dir(args, f"runs/simulate-{args.scenario}-{args.controller}")
    diverged = bool(carry.diverged)
    result = {**metrics.as_dict(J), "loss": float(np.sum(np.asarray(J[:6]))), "diverged": diverged}
    write_json(out / "metrics.json", result)
    tr = jax.tree_util.tree_map(np.asarray, traj)
    ctrl = {}
    if args.controller == "proposed":
        ctrl = {"theta_hat": tr.ctrl.vehicle.theta_hat}
    np.savez(out / "trajectory.npz", t=tr.t, p=tr.p, quat=tr.quat, euler=tr.euler, nu=tr.nu, q=tr.q, qd=tr.qd,
             ref_p=tr.ref_p, ref_euler=tr.ref_euler, ref_q=tr.ref_q, tip_p=tr.tip_p, e_pose=tr.e_pose,
             current=tr.current, tau_cmd=tr.tau_cmd, tau_applied=tr.tau_applied, **ctrl)
    theta_true = np.asarray(jax.jit(jax.vmap(common.system_restoring_params, in_axes=(None, 0)))(
        mission.model, jnp.asarray(tr.q)))                 # one compiled program, not eager ops
    write_manifest(out, args, {"steps": int(mission.scenario.steps), "wall_s": wall,
                               "model": mission.model.name, "seed": seed,
                               "current_model": scenarios.current_model_of(mission.scenario),
                               "disturbance": None if spec is None else dataclasses.asdict(spec)})
    _plots(out, tr, mission, theta_true, args)
    if not args.quiet:
        js = "  ".join(f"{k}={v:.4g}" for k, v in result.items() if k.startswith("J"))
        print(f"{mission.model.name} {args.scenario} {args.controller}: {js}"
              f"{'  DIVERGED' if diverged else ''}  ({wall:.1f} s wall incl. compile)")
        print(f"wrote {out}/metrics.json, trajectory.npz, manifest.json, figures")
    return 0


def _plots(out, tr, mission, theta_true, args):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = tr.t
    title = f"{mission.model.name}, {args.scenario}, {args.controller}"
    fig, ax = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    labels = ["x [m]", "y [m]", "z [m]", "φ [deg]", "θ [deg]", "ψ [deg]"]
    for i in range(6):
        a = ax[i % 3, i // 3]
        scale = 1.0 if i < 3 else 180 / np.pi
        act = tr.p[:, i] if i < 3 else tr.euler[:, i - 3]
        ref = tr.ref_p[:, i] if i < 3 else tr.ref_euler[:, i - 3]
        a.plot(t, ref * scale, "k--", lw=1, label="reference")
        a.plot(t, act * scale, lw=1.2, label="vehicle")
        a.set_ylabel(labels[i])
        a.grid(alpha=0.3)
    ax[0, 0].legend(fontsize=8)
    for a in ax[-1]:
        a.set_xlabel("t [s]")
    fig.suptitle(f"pose tracking: {title}")
    fig.tight_layout()
    fig.savefig(out / "tracking.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for i, lab in enumerate(["e_x", "e_y", "e_z", "e_φ", "e_θ", "e_ψ"]):
        ax[0].plot(t, tr.e_pose[:, i], lw=1, label=lab)
    ax[0].set_ylabel("error [m, rad]")
    ax[0].legend(fontsize=8, ncol=6)
    for i, lab in enumerate(["X", "Y", "Z", "K", "M", "N"]):
        ax[1].plot(t, tr.tau_applied[:, i], lw=1, label=lab)
    ax[1].set_ylabel("applied τ_v [N, N m]")
    ax[1].set_xlabel("t [s]")
    ax[1].legend(fontsize=8, ncol=6)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(f"errors and forces: {title}")
    fig.tight_layout()
    fig.savefig(out / "errors_forces.png", dpi=110)
    plt.close(fig)

    if args.controller == "proposed":
        th = tr.ctrl.vehicle.theta_hat
        fig, ax = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
        names = ["B − W [N]", "W x_g − B x_b [N m]", "W y_g − B y_b [N m]", "W z_g − B z_b [N m]"]
        for i in range(4):
            ax[i].plot(t, th[:, i], label="Θ̂_g (adaptive)")
            ax[i].plot(t, theta_true[:, i], "k--", lw=1, label="Θ_g true (whole system)")
            ax[i].set_ylabel(names[i], fontsize=8)
            ax[i].grid(alpha=0.3)
        ax[0].legend(fontsize=8)
        ax[-1].set_xlabel("t [s]")
        fig.suptitle(f"adaptive parameters: {title}")
        fig.tight_layout()
        fig.savefig(out / "adaptive_parameters.png", dpi=110)
        plt.close(fig)

    if mission.scenario.kind == "tip":
        from uvms_jax import scenarios
        import jax
        import jax.numpy as jnp
        p0 = jnp.asarray(tr.tip_p[0])
        ref = np.asarray(jax.vmap(lambda s: scenarios.tip_reference(mission.scenario, s, p0).p)(jnp.asarray(t)))
        fig = plt.figure(figsize=(7, 6))
        a = fig.add_subplot(projection="3d")
        a.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1, label="tip reference")
        a.plot(tr.tip_p[:, 0], tr.tip_p[:, 1], tr.tip_p[:, 2], lw=1.2, label="tip")
        a.set_xlabel("x [m]"); a.set_ylabel("y [m]"); a.set_zlabel("z [m] (down)")
        a.invert_zaxis()
        a.legend(fontsize=8)
        fig.suptitle(f"tip path: {title}")
        fig.tight_layout()
        fig.savefig(out / "tip_path.png", dpi=110)
        plt.close(fig)
