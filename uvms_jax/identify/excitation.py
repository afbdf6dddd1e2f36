"""Excitation inputs, and synthetic experiments from a "true" plant (tests and studies).

    sch = excitation.schedule(model, duration=10.0, h=0.02, dofs="uvwpqr", seed=0)
    exp = excitation.synthesize(true_model, sch, SENSORS, seed=1)     # seed None: noise-free

A schedule is an open-loop, piecewise-constant vehicle input on the grid t_k = k h: per DOF
(body X Y Z K M N) a sum of the chosen signals, within `level` times the actuator limits:

    step      A                      from a random time on
    doublet   +A, then −A            one period of length `width` at a random time
    chirp     A sin(2π (f0 t + (f1 − f0) t² / (2 T)))       f0 → f1 over the run

With thrusters the wrench is allocated (f = T⁺ τ) and scaled so that every thrust stays within
level × [f_min, f_max]. The arm (if any) moves every joint as q0 + a sin(2π f t + φ), given as
knots at `arm_rate` (what its servos would log).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .. import spatial as sp
from ..types import Current, Model, State
from . import replay
from .data import Experiment, Signal

SIGNALS = ("step", "doublet", "chirp")


@dataclasses.dataclass(frozen=True)
class Schedule:
    """u (K, k) the held vehicle input of step k (k = m thrusts [N], or the wrench); kind
    "thrust" | "wrench"; h the step [s]; q_t (N,), q (N, n) joint-angle knots [s, rad] (None
    without an arm)."""
    u: np.ndarray
    kind: str
    h: float
    q_t: np.ndarray | None = None
    q: np.ndarray | None = None

    @property
    def t(self):
        return self.h * np.arange(self.u.shape[0])

    @property
    def duration(self):
        return self.h * self.u.shape[0]


def _limits(model: Model):
    tm = np.asarray(model.actuators.tau_max[:6], float)
    return np.where(np.isfinite(tm), tm, 1.0)


def schedule(model: Model, duration=10.0, h=0.02, dofs="uvwpqr", signals=SIGNALS, level=0.3, seed=0,
             f0=0.05, f1=1.0, width=2.0, arm_amplitude=0.3, arm_frequency=0.2, arm_rate=50.0) -> Schedule:
    """An excitation schedule (module notes); dofs: a subset of "uvwpqr" (the others get 0);
    arm_amplitude [rad] 0 keeps the arm still at its q0."""
    for s in signals:
        if s not in SIGNALS:
            raise ValueError(f"unknown excitation signal {s!r} (choose from {', '.join(SIGNALS)})")
    rng = np.random.default_rng(seed)
    K = int(round(duration / h))
    t = h * np.arange(K)
    w = np.zeros((K, 6))
    for i, axis in enumerate("uvwpqr"):
        if axis not in dofs:
            continue
        x = np.zeros(K)
        if "step" in signals:
            x += np.where(t >= rng.uniform(0.1, 0.5) * duration, rng.choice([-1.0, 1.0]), 0.0)
        if "doublet" in signals:
            t_a = rng.uniform(0.0, max(duration - width, 0.0))
            x += np.where((t >= t_a) & (t < t_a + width / 2), 1.0, 0.0) - np.where(
                (t >= t_a + width / 2) & (t < t_a + width), 1.0, 0.0)
        if "chirp" in signals:
            phase = rng.uniform(0, 2 * np.pi)
            x += np.sin(2 * np.pi * (f0 * t + (f1 - f0) * t * t / (2 * duration)) + phase)
        peak = np.max(np.abs(x))
        w[:, i] = x / peak if peak > 0 else x
    w *= level * _limits(model)[None, :]
    T = np.asarray(model.actuators.allocation, float)
    if T.shape[1] > 0:
        f = w @ np.linalg.pinv(T).T                                   # f = T⁺ τ
        lo, hi = np.asarray(model.actuators.f_min), np.asarray(model.actuators.f_max)
        scale = min(1.0, float(np.min(np.where(f > 0, level * hi / np.maximum(f, 1e-300),
                                               level * lo / np.minimum(f, -1e-300)))))
        u, kind = f * scale, "thrust"
    else:
        u, kind = w, "wrench"
    n = model.n_joints
    if n == 0:
        return Schedule(u=u, kind=kind, h=h)
    q_t = np.arange(0.0, duration + 1e-9, 1.0 / arm_rate)
    phase = rng.uniform(0, 2 * np.pi, n)
    freq = arm_frequency * (1.0 + 0.3 * np.arange(n))
    q = np.asarray(model.arm.q0)[None, :] + arm_amplitude * (
        np.sin(2 * np.pi * freq[None, :] * q_t[:, None] + phase) - np.sin(phase))
    return Schedule(u=u, kind=kind, h=h, q_t=q_t, q=q)


def _noisy(rng, y, sigma, seed):
    return y if seed is None else y + rng.normal(size=y.shape) * sigma


def synthesize(model: Model, sch: Schedule, sensors: dict, seed=None, name="synthetic", x0: State | None = None,
               current=(0.0, 0.0, 0.0), jitter=0.0, run=None) -> Experiment:
    """Simulate the true `model` under the schedule (the arm following its knots exactly, RK4
    at the schedule's step) and sample each sensor: sensors maps a channel (position, quat, nu,
    omega, depth, q) to {"rate": Hz, "noise": σ (scalar or per component; quat: rad)}. Samples
    fall at k / rate (+ uniform jitter × period) and are the grid states linearly interpolated,
    plus Gaussian noise (seed None: noise-free, σ still recorded as the signals' noise). The
    input (thrust or wrench) is logged exactly at the grid times; q at the schedule's knots.
    run: the replay (default `replay.simulate`, eager); the caller may pass it jitted,
    jax.jit(replay.simulate, static_argnames="arm"), to compile it once for many runs."""
    rng = np.random.default_rng(seed)
    n, h, K = model.n_joints, sch.h, sch.u.shape[0]
    spline = replay.joint_spline(sch.q_t, sch.q) if n else None
    drive = replay.make_drive(sch.u, None, spline, 0.0, h, n)
    if x0 is None:
        q0 = sch.q[0] if n else np.zeros(0)
        qd0 = spline(np.array([0.0]), 1)[0] if n else np.zeros(0)
        x0 = State.make(q=q0, qd=qd0, n=n)
    dtype = x0.nu.dtype
    cur = Current(velocity=jnp.asarray(current, dtype), acceleration=jnp.zeros(3, dtype),
                  flow_forces=jnp.ones((), dtype))
    tau_v = replay.applied_force(model, jnp.asarray(sch.u, dtype), jnp.ones(sch.u.shape[1], dtype), h)
    traj = (run or replay.simulate)(model, x0, tau_v, drive, h, cur, arm="angles" if n else "torques")
    t_grid = h * np.arange(K + 1)
    P, Q, NU = (np.asarray(a) for a in (traj.p, traj.quat, traj.nu))
    sig = {sch.kind: Signal(sch.kind, h * np.arange(K), sch.u, source=f"{name}:{sch.kind}")}
    for ch, cfg in sensors.items():
        rate = float(cfg["rate"])
        tt = np.arange(0.0, K * h - 1e-9, 1.0 / rate)
        tt = tt + jitter * rng.uniform(0, 1.0 / rate, tt.shape) if jitter else tt
        idx = np.clip(np.floor(tt / h + 1e-9).astype(int), 0, K - 1)
        fr = (tt - t_grid[idx]) / h
        lerp = lambda A: (1 - fr)[:, None] * A[idx] + fr[:, None] * A[idx + 1]
        if ch == "q":
            tt = sch.q_t
            y_true = sch.q
        elif ch == "position":
            y_true = lerp(P)
        elif ch == "depth":
            y_true = lerp(P)[:, 2:]
        elif ch == "nu":
            y_true = lerp(NU)
        elif ch == "omega":
            y_true = lerp(NU)[:, 3:]
        elif ch == "quat":
            y_true = lerp(Q)
            y_true /= np.linalg.norm(y_true, axis=1, keepdims=True)
        else:
            raise ValueError(f"synthesize: cannot sample channel {ch!r}")
        width = 3 if ch == "quat" else y_true.shape[1]
        sigma = np.broadcast_to(np.asarray(cfg.get("noise", 0.0), float), (width,)).copy()
        if ch == "quat":
            y = y_true
            if seed is not None:                                  # q ⊗ exp(n), n ~ N(0, σ²) [rad]
                y = np.asarray(sp.quat_multiply(jnp.asarray(y.T), sp.quat_exp(jnp.asarray(
                    rng.normal(size=(len(tt), 3)).T * sigma[:, None])))).T
        else:
            y = _noisy(rng, y_true, sigma, seed)
        sig[ch] = Signal(ch, tt, y, source=f"{name}:{ch}", noise=np.maximum(sigma, 1e-12))
    return Experiment(name, sig, source="synthetic")
