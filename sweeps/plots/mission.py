"""The figures of uvms simulate: pose tracking, errors and forces, adaptive parameters and
the tip path (S3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import DEG, _legend_right, _plt, _save


def tracking_fig(t, p, euler, ref_p, ref_euler, title):
    """Pose tracking, 3 x 2 axes: x, y, z [m] (left) and φ, θ, ψ [deg] (right) of the vehicle
    against the reference; t (T,), p, euler, ref_p, ref_euler (T, 3) [m, rad]."""
    plt = _plt()
    fig, ax = plt.subplots(3, 2, figsize=(11, 8), sharex=True, layout="constrained")
    labels = ["x [m]", "y [m]", "z [m]", "φ [deg]", "θ [deg]", "ψ [deg]"]
    for i in range(6):
        a = ax[i % 3, i // 3]
        act = p[:, i] if i < 3 else euler[:, i - 3] * DEG
        ref = ref_p[:, i] if i < 3 else ref_euler[:, i - 3] * DEG
        a.plot(t, ref, "k--", lw=1, label="reference")
        a.plot(t, act, lw=1.2, label="vehicle")
        a.set_ylabel(labels[i])
        a.grid(alpha=0.3)
    for a in ax[-1]:
        a.set_xlabel("t [s]")
    fig.suptitle(f"pose tracking: {title}")
    fig.legend(*ax[0, 0].get_legend_handles_labels(), loc="outside lower center", ncol=2, fontsize=8)
    return fig


def errors_forces_fig(t, e_pose, tau, title, tip=False):
    """Errors and vehicle forces on four axes, one unit each: position error [m] (of the tip
    in S3, tip=True), attitude error [deg], force X, Y, Z [N], torque K, M, N [N·m];
    t (T,), e_pose (T, 6) [m, rad], tau (T, >= 6) applied vehicle wrench [N, N·m]."""
    plt = _plt()
    fig, ax = plt.subplots(4, 1, figsize=(10, 9), sharex=True, layout="constrained")
    rows = [("tip position error [m]" if tip else "position error [m]", e_pose[:, :3], 1.0, ["e_x", "e_y", "e_z"]),
            ("attitude error [deg]", e_pose[:, 3:6], DEG, ["e_φ", "e_θ", "e_ψ"]),
            ("force τ_v [N]", tau[:, :3], 1.0, ["X", "Y", "Z"]),
            ("torque τ_v [N·m]", tau[:, 3:6], 1.0, ["K", "M", "N"])]
    for a, (ylabel, y, scale, names) in zip(ax, rows):
        for i, lab in enumerate(names):
            a.plot(t, y[:, i] * scale, lw=1, label=lab)
        a.set_ylabel(ylabel)
        a.grid(alpha=0.3)
        _legend_right(a)
    ax[-1].set_xlabel("t [s]")
    fig.suptitle(f"errors and applied vehicle forces: {title}")
    return fig


def adaptive_fig(t, theta_hat, theta_true, title):
    """The adaptive restoring parameters Θ̂_g against the whole system's true Θ_g, one axes
    per component (B − W [N], then three moments [N·m]); t (T,), theta_hat, theta_true (T, 4)."""
    plt = _plt()
    fig, ax = plt.subplots(4, 1, figsize=(9, 8), sharex=True, layout="constrained")
    names = ["B − W [N]", "W x_g − B x_b [N·m]", "W y_g − B y_b [N·m]", "W z_g − B z_b [N·m]"]
    for i in range(4):
        ax[i].plot(t, theta_hat[:, i], label="Θ̂_g (adaptive)")
        ax[i].plot(t, theta_true[:, i], "k--", lw=1, label="Θ_g true (whole system)")
        ax[i].set_ylabel(names[i], fontsize=9)
        ax[i].grid(alpha=0.3)
    ax[-1].set_xlabel("t [s]")
    fig.suptitle(f"adaptive parameters: {title}")
    fig.legend(*ax[0].get_legend_handles_labels(), loc="outside lower center", ncol=2, fontsize=8)
    return fig


def tip_path_fig(tip_p, ref, title):
    """End-effector path: a 3-D view (z down) and beside it the top view (x north up, y east
    right, equal scales), tip against its reference, start marked; tip_p, ref (T, 3) [m]."""
    plt = _plt()
    fig = plt.figure(figsize=(12, 5.5), layout="constrained")
    a3 = fig.add_subplot(1, 2, 1, projection="3d")
    a3.plot(tip_p[:, 0], tip_p[:, 1], tip_p[:, 2], lw=1.4, color="C0", label="tip")
    a3.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1, label="tip reference")      # dashed, on top
    a3.scatter(*tip_p[0], color="k", s=15, label="start")
    a3.set_xlabel("x [m]"); a3.set_ylabel("y [m]"); a3.set_zlabel("z [m] (down)")
    a3.invert_zaxis()
    a3.set_title("3-D view")
    a2 = fig.add_subplot(1, 2, 2)
    a2.plot(tip_p[:, 1], tip_p[:, 0], lw=1.4, color="C0")
    a2.plot(ref[:, 1], ref[:, 0], "k--", lw=1)
    a2.plot(tip_p[0, 1], tip_p[0, 0], "ko", ms=4)
    a2.set_xlabel("y [m] (east)"); a2.set_ylabel("x [m] (north)")
    a2.set_aspect("equal", adjustable="datalim")
    a2.grid(alpha=0.3)
    a2.set_title("top view (north up)")
    fig.suptitle(f"tip path: {title}")
    fig.legend(*a3.get_legend_handles_labels(), loc="outside lower center", ncol=3, fontsize=8)
    return fig


def _tip_reference(mission, tr):
    """The S3 tip reference at the recorded times (T, 3) [m]."""
    import jax
    import jax.numpy as jnp
    from uvms_jax import scenarios
    p0 = jnp.asarray(tr.tip_p[0])
    f = jax.vmap(lambda s: scenarios.tip_reference(mission.scenario, s, p0).p)
    return np.asarray(f(jnp.asarray(tr.t)))


def simulate_figures(out, tr, mission, theta_true, args):
    """uvms simulate: tracking.png, errors_forces.png, adaptive_parameters.png (proposed
    controller) and tip_path.png (S3) of the recorded trajectory tr (numpy leaves, time-major);
    theta_true (T, 4) the whole system's Θ_g. Returns the file names written."""
    out = Path(out)
    title = f"{mission.model.name}, {args.scenario}, {args.controller}"
    tip = mission.scenario.kind == "tip"
    _save(tracking_fig(tr.t, tr.p, tr.euler, tr.ref_p, tr.ref_euler, title), out / "tracking.png", 110)
    _save(errors_forces_fig(tr.t, tr.e_pose, tr.tau_applied, title, tip=tip), out / "errors_forces.png", 110)
    names = ["tracking.png", "errors_forces.png"]
    if args.controller == "proposed":
        _save(adaptive_fig(tr.t, tr.ctrl.vehicle.theta_hat, theta_true, title), out / "adaptive_parameters.png", 110)
        names.append("adaptive_parameters.png")
    if tip:
        _save(tip_path_fig(tr.tip_p, _tip_reference(mission, tr), title), out / "tip_path.png", 110)
        names.append("tip_path.png")
    return names
