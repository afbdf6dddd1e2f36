"""`uvms simulate`: one run of the plant, open loop or held by a station-keeping PD.

The PD is a placeholder until the paper's controllers land: per axis
K_p = M_ii ω², K_d = 2 M_ii ω (ω = 0.5 rad/s, critically damped) on the body-frame
pose error and the joint error, plus exact compensation of the restoring forces,
passed through the actuator limits.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .cli import UsageError, resolve_model
from .output import out_dir, write_json, write_manifest

OMEGA = 0.5


def _check(args):
    for name in ("duration", "dt"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise UsageError(f"--{name} must be a positive number, got {v}")
    if args.substeps < 1:
        raise UsageError(f"--substeps must be >= 1, got {args.substeps}")
    if args.dt > args.duration:
        raise UsageError("--dt must not exceed --duration")
    if not all(math.isfinite(x) for x in args.offset + args.current):
        raise UsageError("--offset and --current must be finite numbers")


def run(args) -> int:
    _check(args)
    import jax
    import jax.numpy as jnp
    import uvms_jax as u
    from uvms_jax import integrators, spatial as sp
    from uvms_jax.io import preset_spec, q0_of

    dtype = jnp.float64 if args.x64 else jnp.float32
    model = u.cast(resolve_model(args), dtype)
    n = model.n_joints
    q0 = q0_of(preset_spec(model.name)) if model.name in u.PRESETS else np.zeros(n)
    steps = int(round(args.duration / args.dt))
    ref = u.State.make(q=q0, n=n, dtype=dtype)
    s0 = u.State.make(p=np.asarray(args.offset), q=q0, n=n, dtype=dtype)
    current = u.Current(velocity=jnp.asarray(args.current, dtype), acceleration=jnp.zeros(3, dtype))
    Mdiag = jnp.diagonal(u.mass_matrix(model, ref))
    Kp, Kd = Mdiag * OMEGA ** 2, 2.0 * Mdiag * OMEGA
    hold = args.controller == "hold"

    def control(state):
        if not hold:
            return jnp.zeros(6 + n, dtype)
        R = sp.quat_to_rot(state.quat)
        e_p = sp.matTvec(R, ref.p - state.p)                           # body-frame position error
        dq = sp.quat_multiply(state.quat * jnp.array([1, -1, -1, -1], dtype), ref.quat)
        e_o = 2.0 * jnp.sign(dq[0]) * dq[1:]                             # attitude error (small angles)
        e = jnp.concatenate([e_p, e_o, ref.q - state.q])
        g = u.bias_forces(model, u.State(state.p, state.quat, jnp.zeros(6, dtype), state.q, jnp.zeros(n, dtype)))
        return Kp * e - Kd * state.zeta + g

    def body(state, _):
        tau = u.saturate(model, control(state))
        nxt = integrators.step(model, state, tau, args.dt, current, args.integrator, args.substeps)
        return nxt, (state, tau)

    sim = jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps))
    t0 = time.perf_counter()
    final, (traj, taus) = sim(s0)
    jax.block_until_ready(final)
    wall = time.perf_counter() - t0

    t = np.arange(steps) * args.dt
    p = np.asarray(traj.p)
    euler = np.asarray(jax.vmap(sp.quat_to_euler)(traj.quat))
    taus = np.asarray(taus)
    finite = bool(np.all(np.isfinite(p)))
    err = np.linalg.norm(p - np.asarray(ref.p), axis=1)
    out = out_dir(args, "runs/simulate")
    np.savez(out / "trajectory.npz", t=t, p=p, euler=euler, nu=np.asarray(traj.nu), q=np.asarray(traj.q),
             qd=np.asarray(traj.qd), tau=taus, dt=args.dt)
    summary = {"model": model.name, "controller": args.controller, "duration": args.duration,
               "steps": steps, "diverged": not finite,
               "final_position_error": float(err[-1]), "max_position_error": float(err.max()),
               "iae_position": float(np.sum(err) * args.dt),
               "energy_J8": float(np.sum(np.linalg.norm(taus[:, :6], axis=1)) * args.dt),
               "saturated_fraction": float(np.mean(np.any(np.isclose(np.abs(taus), np.asarray(model.actuators.tau_max), rtol=1e-4), axis=1))),
               "wall_s": wall}
    write_json(out / "summary.json", summary)
    write_manifest(out, args, {"steps": steps})
    _plot(out, t, p, euler, np.asarray(traj.q), taus, n, model.name)
    if not args.quiet:
        print(f"{model.name}: {steps} steps of {args.dt} s ({args.controller}) in {wall:.2f} s wall "
              f"(compile included); final position error {err[-1]:.4f} m, max {err.max():.4f} m"
              f"{'  DIVERGED' if not finite else ''}")
        print(f"wrote {out}/trajectory.npz, summary.json, manifest.json, simulate.png")
    return 0


def _plot(out, t, p, euler, q, taus, n, name):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for i, lab in enumerate("xyz"):
        ax[0, 0].plot(t, p[:, i], label=lab)
    ax[0, 0].set_ylabel("position [m] (NED)")
    for i, lab in enumerate(["φ", "θ", "ψ"]):
        ax[0, 1].plot(t, np.degrees(euler[:, i]), label=lab)
    ax[0, 1].set_ylabel("attitude [deg]")
    for j in range(n):
        ax[1, 0].plot(t, np.degrees(q[:, j]), label=f"q{j + 1}")
    ax[1, 0].set_ylabel("joint angle [deg]")
    for i, lab in enumerate(["X", "Y", "Z", "K", "M", "N"]):
        ax[1, 1].plot(t, taus[:, i], label=lab)
    ax[1, 1].set_ylabel("vehicle force [N, N m]")
    for a in ax.flat:
        a.legend(fontsize=7, ncol=3)
        a.grid(alpha=0.3)
    for a in ax[1]:
        a.set_xlabel("t [s]")
    fig.suptitle(f"uvms simulate: {name}")
    fig.tight_layout()
    fig.savefig(out / "simulate.png", dpi=110)
    plt.close(fig)
