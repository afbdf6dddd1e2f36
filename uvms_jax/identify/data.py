"""Recorded experiments as the identification reads them: named signals, each with its own
irregular timestamps, in SI units and the simulator's frames (world NED, body FRD).

    exp = Experiment("pool-1", {"quat": Signal("quat", t, y), "q": Signal("q", t2, y2)})
    exp.span()              # (t_first, t_last) over every signal [s]

Log readers (`sweeps.logs`: CSV, npz, ROS 2 bags, DataFlash) produce these; the fitting
(`uvms_jax.identify`) consumes them. Every conversion (units, ENU/FLU to NED/FRD, joint
offsets) happens in the reader: here a signal is already in the channel's canonical form.

Channels (CHANNELS: name -> (width, unit, meaning)); a width of None follows the model
(n joints, m thrusters):

    position  (3)  m       vehicle origin in the world frame, NED
    quat      (4)  -       attitude, body FRD -> world NED, scalar first, unit norm
    nu        (6)  m/s, rad/s  body velocity [u v w p q r] (FRD)
    omega     (3)  rad/s   body angular rate (gyro, FRD)
    accel     (3)  m/s^2   specific force in the body frame (accelerometer, FRD; gravity included)
    depth     (1)  m       depth of the vehicle origin (NED z, positive down)
    q         (n)  rad     joint angles, the model's joint convention
    qd        (n)  rad/s   joint rates
    thrust    (m)  N       thruster forces, the model's thruster order
    pwm       (m)  us      thruster PWM commands (through a thrust curve)
    wrench    (6)  N, N m  body wrench applied by the actuators [X Y Z K M N]
    tau_q     (n)  N m     joint torques
"""

from __future__ import annotations

import dataclasses

import numpy as np

CHANNELS = {
    "position": (3, "m", "vehicle origin in the world frame, NED"),
    "quat": (4, "-", "attitude body FRD -> world NED, scalar first"),
    "nu": (6, "m/s, rad/s", "body velocity [u v w p q r], FRD"),
    "omega": (3, "rad/s", "body angular rate (gyro), FRD"),
    "accel": (3, "m/s^2", "specific force in the body frame, gravity included, FRD"),
    "depth": (1, "m", "depth of the vehicle origin, positive down"),
    "q": (None, "rad", "joint angles, the model's convention"),
    "qd": (None, "rad/s", "joint rates"),
    "thrust": (None, "N", "thruster forces, the model's order"),
    "pwm": (None, "us", "thruster PWM commands"),
    "wrench": (6, "N, N m", "body wrench of the actuators [X Y Z K M N]"),
    "tau_q": (None, "N m", "joint torques"),
}


@dataclasses.dataclass(frozen=True)
class Signal:
    """One channel: t (N,) [s] strictly increasing, y (N, k) in the channel's unit and frame;
    `source` says where it came from ("file.csv:x_pose,y_pose,z_pose"); `noise` (k,) its
    standard deviation when known (None: estimated by the fit)."""
    name: str
    t: np.ndarray
    y: np.ndarray
    source: str = ""
    noise: np.ndarray | None = None

    def __post_init__(self):
        t, y = np.asarray(self.t, np.float64), np.asarray(self.y, np.float64)
        if y.ndim == 1:
            y = y[:, None]
        if self.name not in CHANNELS:
            raise ValueError(f"{self.source or self.name}: unknown channel {self.name!r} "
                             f"(channels: {', '.join(CHANNELS)})")
        if t.ndim != 1 or y.shape[0] != t.shape[0]:
            raise ValueError(f"{self.source or self.name}: {t.shape[0]} times but {y.shape[0]} rows")
        width = CHANNELS[self.name][0]
        if width is not None and y.shape[1] != width:
            raise ValueError(f"{self.source or self.name}: channel {self.name} has {width} columns, got {y.shape[1]}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "y", y)

    def at(self, t):
        """Linear interpolation of y at times t (M,) -> (M, k) (held at the ends)."""
        t = np.asarray(t, np.float64)
        return np.stack([np.interp(t, self.t, self.y[:, j]) for j in range(self.y.shape[1])], axis=-1)


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One recorded run: its name, its signals by channel, and where it was read from."""
    name: str
    signals: dict
    source: str = ""

    def __getitem__(self, channel: str) -> Signal:
        return self.signals[channel]

    def __contains__(self, channel: str) -> bool:
        return channel in self.signals

    def span(self) -> tuple:
        """(first, last) time over every signal [s]."""
        return (min(float(s.t[0]) for s in self.signals.values()),
                max(float(s.t[-1]) for s in self.signals.values()))

    def window(self, t0: float, t1: float) -> "Experiment":
        """The samples with t0 <= t <= t1 of every signal (same name)."""
        out = {}
        for k, s in self.signals.items():
            keep = (s.t >= t0) & (s.t <= t1)
            out[k] = dataclasses.replace(s, t=s.t[keep], y=s.y[keep])
        return dataclasses.replace(self, signals=out)
