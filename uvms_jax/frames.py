"""ENU ↔ NED: the conversions of mission data given in East-North-Up (ROS REP 103: world
ENU, body FLU, yaw from east counter-clockwise) into the simulator's North-East-Down world
and forward-right-down body frames. Each map is its own inverse (ENU → NED → ENU is the
identity). Arrays hold the components on the last axis (rows of samples are fine).

    position, velocity, current (world):  [x, y, z]_NED = [y, x, −z]_ENU
    zyx Euler angles (body to world):     [φ, θ, ψ]_NED = [φ, −θ, π/2 − ψ]_ENU
    body velocity [u v w p q r]:          FRD = [u, −v, −w, p, −q, −r]_FLU

(R_NED←FRD = T R_ENU←FLU F with T the world swap above and F = diag(1, −1, −1).)
"""

from __future__ import annotations

import math

import numpy as np

FRAMES = ("NED", "ENU")


def world_vector(v):
    """[x, y, z] in the other world frame (ENU ↔ NED)."""
    v = np.asarray(v, float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def world_axes(v):
    """A per-axis quantity without sign (frequencies, phases, σ) in the other frame's axis order."""
    v = np.asarray(v, float)
    return np.stack([v[..., 1], v[..., 0], v[..., 2]], axis=-1)


def world_bounds(lo, hi):
    """(lo, hi) per axis of a world vector in the other frame (z bounds swap and change sign)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return (np.stack([lo[..., 1], lo[..., 0], -hi[..., 2]], -1), np.stack([hi[..., 1], hi[..., 0], -lo[..., 2]], -1))


def euler(att):
    """zyx Euler angles [φ, θ, ψ] of the body in the other convention (ENU/FLU ↔ NED/FRD)."""
    a = np.asarray(att, float)
    return np.stack([a[..., 0], -a[..., 1], math.pi / 2 - a[..., 2]], axis=-1)


def euler_rates(rate):
    """Rates or amplitudes [φ̇, θ̇, ψ̇] of Euler angles in the other convention."""
    r = np.asarray(rate, float)
    return np.stack([r[..., 0], -r[..., 1], -r[..., 2]], axis=-1)


def heading(psi):
    """Yaw ψ in the other convention (from east counter-clockwise ↔ from north clockwise)."""
    return math.pi / 2 - np.asarray(psi, float)


def body_velocity(nu):
    """[u v w p q r] in the other body frame (FLU ↔ FRD)."""
    return np.asarray(nu, float) * np.array([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])
