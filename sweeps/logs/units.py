"""Units and frames of logged signals: the unit table, the channels' dimensions, and the
ENU/FLU -> NED/FRD conversions (numpy; rows of samples, components on the last axis).

    y_SI = factor(unit) * (raw * scale + offset)        per column
    position (world)     [x y z]_NED = [y x -z]_ENU                 (uvms_jax.frames)
    quat                 q_NED<-FRD = q_T * q_ENU<-FLU * q_F        (T: the world swap, F = diag(1, -1, -1))
    nu, omega, accel, wrench (body)   FRD = FLU * [1 -1 -1 | 1 -1 -1]
    depth                from a z-up height: depth = -z             (frame = "ENU")

Quaternions come out unit norm, scalar first, sign-continuous (each sample on the side of the
previous one, the first with w >= 0): q and -q are the same attitude, and a fit that differences
measured and simulated quaternions needs one of them.
"""

from __future__ import annotations

import math

import numpy as np

G0 = 9.80665                       # standard gravity [m/s^2] (kgf, g)
LBF = 4.4482216152605              # pound-force [N]

# unit -> (dimension, factor to SI)
UNITS = {
    "m": ("length", 1.0), "cm": ("length", 1e-2), "mm": ("length", 1e-3), "km": ("length", 1e3),
    "ft": ("length", 0.3048), "in": ("length", 0.0254),
    "rad": ("angle", 1.0), "deg": ("angle", math.pi / 180), "mrad": ("angle", 1e-3),
    "s": ("time", 1.0), "ms": ("time", 1e-3), "us": ("time", 1e-6), "ns": ("time", 1e-9),
    "m/s": ("speed", 1.0), "cm/s": ("speed", 1e-2), "mm/s": ("speed", 1e-3), "knot": ("speed", 1852 / 3600),
    "rad/s": ("rate", 1.0), "deg/s": ("rate", math.pi / 180), "rpm": ("rate", 2 * math.pi / 60),
    "m/s^2": ("acceleration", 1.0), "g": ("acceleration", G0), "mm/s^2": ("acceleration", 1e-3),
    "N": ("force", 1.0), "kN": ("force", 1e3), "kgf": ("force", G0), "lbf": ("force", LBF),
    "N m": ("torque", 1.0), "N mm": ("torque", 1e-3), "kgf m": ("torque", G0),
    "-": ("none", 1.0),
}
ALIASES = {"meter": "m", "meters": "m", "degree": "deg", "degrees": "deg", "radian": "rad", "radians": "rad",
           "sec": "s", "second": "s", "seconds": "s", "m/s2": "m/s^2", "m/s/s": "m/s^2", "Nm": "N m",
           "N*m": "N m", "N.m": "N m", "kgf*m": "kgf m", "1": "-", "": "-", "µs": "us", "usec": "us",
           "microseconds": "us", "nanoseconds": "ns", "milliseconds": "ms", "dps": "deg/s"}
# the PWM width of a thruster command, in microseconds (its own dimension: not a time to convert)
PWM_UNITS = {"us": 1.0, "ms": 1e3}

# channel -> per-column dimensions allowed (a tuple per column; None: the channel's width follows the model)
_ANG_OR_LEN = ("angle", "length")
DIMS = {
    "position": [("length",)] * 3,
    "quat": [("none",)] * 4,
    "nu": [("speed",)] * 3 + [("rate",)] * 3,
    "omega": [("rate",)] * 3,
    "accel": [("acceleration",)] * 3,
    "depth": [("length",)],
    "q": _ANG_OR_LEN,                        # revolute (angle) or prismatic (length) joints
    "qd": ("rate", "speed"),
    "thrust": ("force",),
    "pwm": ("pwm",),
    "wrench": [("force",)] * 3 + [("torque",)] * 3,
    "tau_q": ("torque", "force"),
}
EULER_DIMS = [("angle",)] * 3
DEFAULT_UNIT = {"length": "m", "angle": "rad", "speed": "m/s", "rate": "rad/s", "acceleration": "m/s^2",
                "force": "N", "torque": "N m", "none": "-", "pwm": "us"}

WORLD_FRAMES = ("NED", "ENU")
BODY_FRAMES = ("FRD", "FLU")
# which frames each channel has: world, body, both or none
FRAMED = {"position": "world", "quat": "both", "nu": "body", "omega": "body", "accel": "body",
          "depth": "world", "wrench": "body"}
QUAT_ORDERS = ("wxyz", "xyzw")
FORMS = ("quaternion", "euler")          # of the quat channel: a quaternion, or zyx Euler angles [roll pitch yaw]


def canonical_unit(unit: str) -> str | None:
    """The unit table's name of `unit` (aliases resolved), None when unknown."""
    u = ALIASES.get(unit, unit)
    return u if u in UNITS else None


def dims_of(channel: str, width: int, form: str = "quaternion") -> list:
    """Per column, the dimensions a unit of `channel` may have."""
    if channel == "quat" and form == "euler":
        return EULER_DIMS
    d = DIMS[channel]
    return list(d) if isinstance(d, list) else [d] * width


def factor(unit: str, dims: tuple) -> float | None:
    """The factor to SI of `unit` for a column of one of `dims`, None when it does not fit."""
    if "pwm" in dims:
        return PWM_UNITS.get(ALIASES.get(unit, unit))
    u = canonical_unit(unit)
    if u is None or UNITS[u][0] not in dims:
        return None
    return UNITS[u][1]


def unit_names(dims: tuple) -> list:
    """The unit names that fit a column of one of `dims` (for messages)."""
    if "pwm" in dims:
        return list(PWM_UNITS)
    return [u for u, (d, _) in UNITS.items() if d in dims]


# --- quaternions (numpy, scalar first, rows) -------------------------------------------

def quat_mul(a, b):
    """Hamilton product a * b of (N, 4) or (4,) scalar-first quaternions (R(a b) = R(a) R(b))."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_to_rot(q):
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4), scalar first."""
    w, x, y, z = np.moveaxis(np.asarray(q, float), -1, 0)
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def euler_to_quat(rpy):
    """Quaternions (N, 4) of zyx Euler angles (N, 3) [roll pitch yaw]: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r = np.asarray(rpy, float)
    cr, sr = np.cos(r[..., 0] / 2), np.sin(r[..., 0] / 2)
    cp, sp = np.cos(r[..., 1] / 2), np.sin(r[..., 1] / 2)
    cy, sy = np.cos(r[..., 2] / 2), np.sin(r[..., 2] / 2)
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=-1)


def quat_to_euler(q):
    """zyx Euler angles (N, 3) [roll pitch yaw] of unit quaternions (N, 4)."""
    w, x, y, z = np.moveaxis(np.asarray(q, float), -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


_S = math.sqrt(0.5)
Q_T = np.array([0.0, _S, _S, 0.0])       # the ENU <-> NED world swap [[0 1 0] [1 0 0] [0 0 -1]]: pi about (1, 1, 0)
Q_F = np.array([0.0, 1.0, 0.0, 0.0])     # FLU <-> FRD body flip diag(1, -1, -1): pi about x


def continuous(q):
    """Unit quaternions (N, 4) with the sign of each row chosen on the side of the previous one
    (the first with w >= 0)."""
    q = np.array(q, float)
    if len(q) == 0:
        return q
    s = np.ones(len(q))
    d = np.einsum("ij,ij->i", q[1:], q[:-1])
    flips = np.concatenate([[q[0, 0] < 0], d < 0])
    s = np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)
    return q * s[:, None]


def convert(channel: str, y, world: str = "NED", body: str = "FRD"):
    """Rows y (N, k) of `channel` in (world, body) frames -> NED/FRD."""
    y = np.array(y, float)
    if channel == "position" and world == "ENU":
        y = y[:, [1, 0, 2]] * np.array([1.0, 1.0, -1.0])
    elif channel == "depth" and world == "ENU":
        y = -y
    elif channel in ("nu", "wrench") and body == "FLU":
        y = y * np.array([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])
    elif channel in ("omega", "accel") and body == "FLU":
        y = y * np.array([1.0, -1.0, -1.0])
    elif channel == "quat":
        if world == "ENU":
            y = quat_mul(Q_T, y)
        if body == "FLU":
            y = quat_mul(y, Q_F)
    return y
