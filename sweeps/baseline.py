"""The comparison baseline of `uvms bench`: the same UVMS model stepped one state at a time
in NumPy, with Pinocchio for the rigid-body terms — what an engineer would write without
this project.

Per evaluation: M_RB = crba(q), rigid Coriolis = rnea(q, v, 0) with gravity off, and
for every body i (vehicle, links), with its LOCAL Jacobian J_i, twist v_i = J_i ζ and
bias acceleration a_i (forwardKinematics with zero ζ̇):

    M += J_iᵀ M_A,i J_i
    h += J_iᵀ [ M_A,i (a_i − a_flow,i) + v_r ×* (M_A,i v_r) − f_restoring,i − f_drag,i ]

then ζ̇ = solve(M, τ − h) and classical RK4 with the same kinematics as uvms_jax.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np


def _skew(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def _force_cross(v, f):
    return np.concatenate([np.cross(v[3:], f[:3]), np.cross(v[3:], f[3:]) + np.cross(v[:3], f[:3])])


def _quat_rot(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class NumpyPinocchioPlant:
    """Forward dynamics and RK4 of a `uvms_jax.Model` (float64, one state at a time)."""

    def __init__(self, model):
        import pinocchio as pin
        from uvms_jax import urdf
        self.pin = pin
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "model.urdf"
            urdf.export_urdf(model, path, hydro=False)
            self.pm = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
        self.pm.gravity.linear = np.zeros(3)
        self.pd = self.pm.createData()
        self.n = model.n_joints
        npf = lambda x: np.asarray(x, dtype=float)
        v, a = model.vehicle, model.arm
        g, rho = float(model.gravity), float(model.rho)
        self.joint_ids = [self.pm.getJointId("root_joint")] + [self.pm.getJointId(f"joint_{i + 1}")
                                                                 for i in range(self.n)]
        self.M_A = [npf(v.added_mass)] + [npf(a.added_mass[i]) for i in range(self.n)]
        self.W = [float(v.weight)] + [float(a.mass[i]) * g for i in range(self.n)]
        self.B = [rho * g * float(v.volume)] + [rho * g * float(a.volume[i]) for i in range(self.n)]
        self.com = [npf(v.com)] + [npf(a.com[i]) for i in range(self.n)]
        self.cob = [npf(v.cob)] + [npf(a.cob[i]) for i in range(self.n)]
        self.D_L, self.D_Q = npf(v.damping_linear), npf(v.damping_quadratic)
        self.drag = [(npf(a.drag_linear[i]), npf(a.drag_quadratic[i]), float(a.drag_quadratic_norm[i]),
                      npf(a.drag_point[i])) for i in range(self.n)]
        self.f_v, self.f_c = npf(a.friction_viscous), npf(a.friction_coulomb)
        self.w_c = float(model.coulomb_width)

    def forward_dynamics(self, p, quat, zeta, q, tau, v_c=np.zeros(3), a_c=np.zeros(3)):
        pin, pm, pd = self.pin, self.pm, self.pd
        qp = np.concatenate([p, quat[1:], quat[:1], q])           # Pinocchio: [p, x y z w, q]
        M = pin.crba(pm, pd, qp).copy()
        M = np.triu(M) + np.triu(M, 1).T
        h = pin.rnea(pm, pd, qp, zeta, np.zeros_like(zeta)).copy()
        pin.computeJointJacobians(pm, pd, qp)
        pin.forwardKinematics(pm, pd, qp, zeta, np.zeros_like(zeta))
        for b, jid in enumerate(self.joint_ids):
            J = pin.getJointJacobian(pm, pd, jid, pin.ReferenceFrame.LOCAL)
            R = pd.oMi[jid].rotation                              # body -> inertial
            vi = J @ zeta
            a_bias = pd.a[jid].vector
            k = R.T @ np.array([0.0, 0.0, 1.0])
            vc, ac = R.T @ v_c, R.T @ a_c
            v_r = vi - np.concatenate([vc, np.zeros(3)])
            a_flow = np.concatenate([-np.cross(vi[3:], vc) + ac, np.zeros(3)])
            M_A = self.M_A[b]
            f = M_A @ (a_bias - a_flow) + _force_cross(v_r, M_A @ v_r)
            Fw, Fb = self.W[b] * k, -self.B[b] * k
            f -= np.concatenate([Fw + Fb, np.cross(self.com[b], Fw) + np.cross(self.cob[b], Fb)])
            if b == 0:
                f += self.D_L @ v_r + self.D_Q @ (np.abs(v_r) * v_r)
            else:
                Dl, Dq, c, d = self.drag[b - 1]
                vd = v_r[:3] + np.cross(v_r[3:], d)
                F = -(Dl * vd + Dq * np.abs(vd) * vd + c * np.linalg.norm(vd) * vd)
                f -= np.concatenate([F, np.cross(d, F)])
            M += J.T @ M_A @ J
            h += J.T @ f
        h[6:] += self.f_v * zeta[6:] + self.f_c * np.tanh(zeta[6:] / self.w_c)
        return np.linalg.solve(M, tau - h)

    def _deriv(self, x, tau, v_c):
        p, quat, zeta, q = x
        zd = self.forward_dynamics(p, quat, zeta, q, tau, v_c)
        w = zeta[3:6]
        qw, qv = quat[0], quat[1:]
        quat_dot = 0.5 * np.concatenate([[-qv @ w], qw * w + np.cross(qv, w)])
        return (_quat_rot(quat) @ zeta[:3], quat_dot, zd, zeta[6:])

    def rk4_step(self, x, tau, h, v_c=np.zeros(3)):
        """One RK4 step of x = (p, quat, ζ, q) under τ and a constant current v_c."""
        k1 = self._deriv(x, tau, v_c)
        k2 = self._deriv(tuple(a + 0.5 * h * b for a, b in zip(x, k1)), tau, v_c)
        k3 = self._deriv(tuple(a + 0.5 * h * b for a, b in zip(x, k2)), tau, v_c)
        k4 = self._deriv(tuple(a + h * b for a, b in zip(x, k3)), tau, v_c)
        out = [a + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
        out[1] = out[1] / np.linalg.norm(out[1])
        return tuple(out)
