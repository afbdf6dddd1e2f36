"""From recorded experiments to a `shooting.Problem` (numpy data preparation, outside any
traced program).

    pb, layout = problem.build(model, experiments, names, h=0.02, segment=2.0, arm="angles")

Each experiment's time span (where its measured channels and joint angles overlap) is put on
the grid t_k = t_start + k h, cut into segments of L = round(segment / h) steps (the tail
shorter than a segment is dropped), and every sample of a compared channel goes to the
segment whose grid it falls in. The vehicle input is the logged `thrust` (models with
thrusters) or `wrench`, held; an experiment without it is unactuated (thrusters off).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..types import State
from . import params, replay
from .data import Experiment
from .shooting import Obs, Problem

COMPARED = ("position", "quat", "nu", "omega", "depth")      # + q, qd with arm "torques"
CONT_SIGMA = 1e-4     # σ_c of the continuity residuals [m, rad, m/s, rad/s]: ~10x tighter than
                      # good navigation noise, so the segments join within the data's resolution
PRE_ROLL = 2.0        # [s] of commands logged before the compared channels start that run the
                      # actuators' lag into its state at the first segment (else: settled at c_0)
TRUTH = ".true"       # key label of a simulator's true state (trajectory.npz with sensors)
PAD = 8               # sample counts per segment padded to a multiple of this (fewer shapes)


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where the problem's numbers came from: per channel the sample times (S, M) [s] and a mask
    (S, M) of real (not padding) samples; the segments' experiment names and start times."""
    times: dict
    valid: dict
    seg_experiment: tuple
    seg_t0: np.ndarray
    L: int
    h: float


def _quat_rows(q):
    q = np.asarray(q, float)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _quat_conj_mul_vec(a, b):
    """vec(a* ⊗ b) rows (N, 3) of unit quaternion rows a, b (N, 4)."""
    aw, av = a[:, :1], -a[:, 1:]
    bw, bv = b[:, :1], b[:, 1:]
    return aw * bv + bw * av + np.cross(av, bv)


def estimate_noise(signal) -> np.ndarray:
    """σ per residual component: Signal.noise if given (quat: 2 × its vector part, or 3 values
    in rad), else from the robust spread of second differences, σ ≈ 1.4826 MAD(Δ²y)/√6."""
    if signal.noise is not None:
        s = np.atleast_1d(np.asarray(signal.noise, float))
        if signal.name == "quat":
            s = 2.0 * s[1:] if s.size == 4 else np.broadcast_to(s, (3,))
        return np.broadcast_to(s, (3 if signal.name == "quat" else signal.y.shape[1],)).copy()
    y = signal.y
    if signal.name == "quat":
        q = _quat_rows(y)
        y = 2.0 * _quat_conj_mul_vec(np.repeat(q[:1], len(q), 0), q)        # small-angle attitude
    d2 = np.diff(y, 2, axis=0)
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    floor = 1e-9 + 1e-6 * np.std(y, axis=0)
    return np.maximum(1.4826 * mad / np.sqrt(6.0), floor)


def held_changes(t, y):
    """(t, y) without the rows that repeat the previous row exactly (a sensor's held value: the
    Hinsdale arm logs every 22 ms but moves its reading every ~44 ms), the first and last rows
    always kept: a spline through a held staircase would put spikes into q̈."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    keep = np.ones(len(t), bool)
    keep[1:] = np.any(y[1:] != y[:-1], axis=1)
    keep[-1] = True
    return t[keep], y[keep]


def _rate(t, y):
    """dy/dt at the samples (central differences)."""
    return np.gradient(y, t, axis=0)


def _start_state(exp: Experiment, t, spline, arm, n):
    """x̄ at time t from the measurements (velocities by differentiation where not logged)."""
    p = exp["position"].at([t])[0] if "position" in exp else np.zeros(3)
    if "position" not in exp and "depth" in exp:
        p[2] = exp["depth"].at([t])[0, 0]
    quat = _quat_rows(exp["quat"].at([t]))[0] if "quat" in exp else np.array([1.0, 0, 0, 0])
    if "nu" in exp:
        nu = exp["nu"].at([t])[0]
    else:
        R = _rot(quat)
        v = R.T @ (np.array([np.interp(t, exp["position"].t, _rate(exp["position"].t, exp["position"].y)[:, j])
                             for j in range(3)]) if "position" in exp else np.zeros(3))
        if "omega" in exp:
            w = exp["omega"].at([t])[0]
        elif "quat" in exp:
            s = exp["quat"]
            q = _quat_rows(s.y)
            qd = _rate(s.t, q)
            w_all = 2.0 * _quat_conj_mul_vec(q, qd)                      # ω = 2 vec(q* ⊗ q̇)
            w = np.array([np.interp(t, s.t, w_all[:, j]) for j in range(3)])
        else:
            w = np.zeros(3)
        nu = np.concatenate([v, w])
    if spline is not None:
        q, qd = spline(np.array([t]), 0)[0], spline(np.array([t]), 1)[0]
    elif arm == "torques" and n:
        q = exp["q"].at([t])[0]
        qd = exp["qd"].at([t])[0] if "qd" in exp else np.array(
            [np.interp(t, exp["q"].t, _rate(exp["q"].t, exp["q"].y)[:, j]) for j in range(n)])
    else:
        q = qd = np.zeros(n)
    return p, quat, nu, q, qd


def _rot(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _cut(e: Experiment, ei, model, want, inp, k, n, h, L, segment, arm, smoothing, exact=False):
    """One experiment on its grid: (held input u (K, k), segment rows, per-segment samples)."""
    if "pwm" in e and inp not in e and f"{inp}.applied" not in e:
        raise ValueError(f"{e.source or e.name}: thruster PWM must be converted to thrust [N] by the reader "
                         f"(a thrust curve in the map file)")
    if exact:                                                         # the caller's own list: keys as named
        used = [key for key in e.signals if key in want]
    else:                                  # "quat.imu": a second sensor; "position.true": a
        used = [key for key in e.signals   # simulator's truth beside its measurements, not compared
                if key.split(".")[0] in want and not key.endswith(TRUTH)]
    if not used:
        raise ValueError(f"{e.source or e.name}: none of the channels {', '.join(want)} to compare with")
    if arm == "angles" and n and "q" not in e:
        raise ValueError(f"{e.source or e.name}: arm 'angles' needs the joint angles (channel q)")
    span = [e[c].t for c in used] + ([e["q"].t] if (arm == "angles" and n) else [])
    t_start, t_end = max(t[0] for t in span), min(t[-1] for t in span)
    K = int(np.floor((t_end - t_start) / h + 1e-9))
    if K < L:
        raise ValueError(f"{e.source or e.name}: {t_end - t_start:.3g} s of data, shorter than one segment ({segment} s)")
    t_grid = t_start + h * np.arange(K)
    # the commands drive the replay (the fitted gains and the model's lag act on them); what the
    # actuators applied (".applied", after their lag) only where no command is logged
    src = inp if inp in e else f"{inp}.applied"
    pre = 0                       # pre-roll: the lag's state at t_start from the commands logged before
    if src in e:
        pre = int(np.floor(max(0.0, min(PRE_ROLL, t_start - e[src].t[0])) / h + 1e-9))
        u = replay.hold(e[src].t, e[src].y, t_start + h * np.arange(-pre, K), h)
    else:
        u = np.zeros((K, k))
    tq = (replay.hold(e["tau_q"].t, e["tau_q"].y, t_grid, h) if (arm == "torques" and n and "tau_q" in e)
          else None)
    spline = replay.joint_spline(*held_changes(e["q"].t, e["q"].y), smoothing) if (arm == "angles" and n) else None
    sig = {c: (e[c], estimate_noise(e[c])) for c in used}
    n_seg = K // L
    segs, obs_rows = [], []
    for s in range(n_seg):
        k0 = s * L
        t0 = t_start + k0 * h
        drv = replay.make_drive(u[pre + k0:pre + k0 + L], None if tq is None else tq[k0:k0 + L], spline, t0, h, n)
        segs.append(dict(exp=ei, k0=pre + k0, t0=t0, drive=drv, next=float(s + 1 < n_seg),
                         x0=_start_state(e, t0, spline, arm, n)))
        o = {}
        for c, (sg, sigma) in sig.items():
            keep = (sg.t >= t0 - 1e-9) & (sg.t < t0 + L * h - 1e-9)
            tt = sg.t[keep]
            pos = (tt - t0) / h
            step = np.clip(np.floor(pos + 1e-9).astype(int), 0, L - 1)
            o[c] = (tt, step, pos - step, sg.y[keep], sigma)
        obs_rows.append(o)
    return u, segs, obs_rows


def _pack(obs_rows, S):
    """(channel -> Obs, channel -> times (S, M), channel -> valid (S, M)) of the per-segment
    samples, padded to a multiple of PAD."""
    chans = sorted({c for o in obs_rows for c in o})
    obs, times, valid = {}, {}, {}
    for c in chans:
        width = next(o[c][3].shape[1] for o in obs_rows if c in o)
        kr = 3 if c.split(".")[0] == "quat" else width
        M = max(len(o[c][0]) if c in o else 0 for o in obs_rows)
        M = max(PAD, -(-M // PAD) * PAD)
        step, frac, y = np.zeros((S, M), int), np.zeros((S, M)), np.zeros((S, M, width))
        wt, tm, ok = np.zeros((S, M, kr)), np.zeros((S, M)), np.zeros((S, M), bool)
        if c.split(".")[0] == "quat":
            y[..., 0] = 1.0
        for s, o in enumerate(obs_rows):
            if c not in o:
                continue
            tt, st, fr, yy, sigma = o[c]
            m = len(tt)
            step[s, :m], frac[s, :m], y[s, :m], tm[s, :m], ok[s, :m] = st, fr, yy, tt, True
            wt[s, :m] = 1.0 / sigma
        obs[c] = Obs(step=jnp.asarray(step), frac=jnp.asarray(frac), y=jnp.asarray(y), weight=jnp.asarray(wt))
        times[c], valid[c] = tm, ok
    return obs, times, valid


def build(model, experiments, names, h=0.02, segment=2.0, arm="angles", smoothing=None,
          cont_sigma=CONT_SIGMA, channels=None, log_scale=False):
    """(Problem, Layout) of `experiments` (a sequence of `Experiment`) for the parameters
    `names` on the prior `model`; h the grid step [s], segment the segment length [s];
    smoothing of the joint-angle spline (`replay.joint_spline`); channels: the compared
    signals, by their keys as the experiments name them ("quat" is the key quat only,
    "quat.imu" the labelled one; default: every signal whose channel is in COMPARED, + q, qd
    with arm "torques"); log_scale: see `params`."""
    if arm not in replay.ARM_MODES:
        raise ValueError(f"unknown arm mode {arm!r} (choose from {', '.join(replay.ARM_MODES)})")
    exps = list(experiments)
    if not exps:
        raise ValueError("no experiments to fit")
    exp_names = tuple(e.name for e in exps)
    if len(set(exp_names)) != len(exp_names):
        raise ValueError(f"experiment names must differ: {exp_names}")
    spec = params.spec(model, names, exp_names, log_scale)
    n = model.n_joints
    thr = model.actuators.allocation.shape[-1] > 0
    inp = "thrust" if thr else "wrench"
    k = model.actuators.allocation.shape[-1] if thr else 6
    want = tuple(channels) if channels else COMPARED + (("q", "qd") if arm == "torques" else ())
    for c in want:
        if c.split(".")[0] not in COMPARED + ("q", "qd") or (c.split(".")[0] in ("q", "qd") and arm != "torques"):
            raise ValueError(f"channel {c!r} cannot be compared with the simulation (compared: "
                             f"{', '.join(COMPARED)}; q, qd with arm 'torques')")
    L = int(round(segment / h))
    if L < 1:
        raise ValueError(f"segment {segment} s is shorter than the grid step {h} s")

    u_exp, seg_rows, obs_rows = [], [], []
    for ei, e in enumerate(exps):
        u, segs, obs = _cut(e, ei, model, want, inp, k, n, h, L, segment, arm, smoothing, exact=bool(channels))
        u_exp.append(u)
        seg_rows += segs
        obs_rows += obs
    Kmax = max(len(u) for u in u_exp)
    u_pad = np.stack([np.concatenate([u, np.repeat(u[-1:], Kmax - len(u), 0)]) for u in u_exp])
    S = len(seg_rows)
    obs, times, valid = _pack(obs_rows, S)

    stack = lambda key, i: np.stack([r["x0"][i] for r in seg_rows])
    x0 = State(p=jnp.asarray(stack("x0", 0)), quat=jnp.asarray(stack("x0", 1)), nu=jnp.asarray(stack("x0", 2)),
               q=jnp.asarray(stack("x0", 3)).reshape(S, n), qd=jnp.asarray(stack("x0", 4)).reshape(S, n))
    drive = replay.Drive(*(jnp.stack([getattr(r["drive"], f) for r in seg_rows])
                           for f in ("u", "tau_q", "q", "qd", "qdd")))
    dc = 12 + (2 * n if arm == "torques" else 0)
    pb = Problem(model=model, u_exp=jnp.asarray(u_pad), seg_exp=jnp.asarray([r["exp"] for r in seg_rows]),
                 seg_k0=jnp.asarray([r["k0"] for r in seg_rows]), drive=drive, x0=x0,
                 next_ok=jnp.asarray([r["next"] for r in seg_rows]), obs=obs,
                 cont_weight=jnp.full(dc, 1.0 / cont_sigma), prior=jnp.asarray(spec.prior), log=jnp.asarray(spec.log),
                 offset=jnp.asarray(spec.offset), lower=jnp.asarray(spec.lower), upper=jnp.asarray(spec.upper),
                 free=jnp.ones(len(spec.names)), h=jnp.asarray(float(h)), names=spec.names,
                 experiments=exp_names, arm=arm, log_scale=bool(np.any(spec.log)))
    layout = Layout(times=times, valid=valid, seg_experiment=tuple(exp_names[r["exp"]] for r in seg_rows),
                    seg_t0=np.array([r["t0"] for r in seg_rows]), L=L, h=float(h))
    return pb, layout
