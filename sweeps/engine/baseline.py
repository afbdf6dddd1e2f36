"""The comparison baseline of `uvms bench`: the same UVMS model stepped one state at a time
in NumPy, with Pinocchio's C++ for the rigid-body terms — what a competent engineer would
write without this project.

Per evaluation, two Pinocchio algorithms: M_RB = crba(q) (WORLD convention, which also
fills the joint Jacobians) and the rigid Coriolis h = rnea(q, ζ, 0) with gravity off (which
leaves every body's bias acceleration a_i in data.a_gf). The LOCAL Jacobians J_i of the
bodies (vehicle, links) are stacked (nb, 6, nv) and every hydrodynamic term is computed for
all bodies at once as batched matrix products (no Python loop over the bodies' arithmetic):

    v_i = J_i ζ,   R_iᵀ = J_i[:3, :3] R_0ᵀ          (the vehicle block of J_i is X_i←0)
    f_i = M_A,i (a_i − w a_flow,i) + v_r,i ×* (M_A,i v_r,i) − f_restoring,i − f_drag,i − w f_FK,i
    M = M_RB + Σ J_iᵀ M_A,i J_i,   h += Σ J_iᵀ f_i   (one (6 nb × nv) matrix product each)

with f_FK,i = [ρ V_i a_c,i ; r_b,i × ρ V_i a_c,i], a_c,i = R_iᵀ a_c (Froude–Krylov) and
w = Current.flow_forces (1: current model "fossen", 0: "relative"); then ζ̇ = solve(M, τ − h).
Time stepping: the same rk4 / rk2 (Heun) / euler (semi-implicit) and sub-steps as
`uvms_jax.integrators`, with the same kinematics.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

STAGES = {"rk4": 4, "rk2": 2, "euler": 1}       # dynamics evaluations per plant sub-step
NAMES = {"rk4": "rk4", "rk2": "rk2 (Heun)", "euler": "euler (semi-implicit)"}
_TABLEAU = {"rk4": ((0.0, 0.5, 0.5, 1.0), (1 / 6, 1 / 3, 1 / 3, 1 / 6)), "rk2": ((0.0, 1.0), (0.5, 0.5))}
# (3, 9): (a @ _SKEW).reshape(3, 3) = [a]×, i.e. [a]×_ij = −ε_ijk a_k
_SKEW = -np.array([[[np.sign((j - i) * (k - j) * (k - i)) for k in range(3)] for j in range(3)]
                   for i in range(3)], float).transpose(2, 0, 1).reshape(3, 9)
HOW_TO_GET = "pip install 'uvms-jax[test]' (or pip install pin)"


def pinocchio_missing() -> str | None:
    """None when Pinocchio imports, else the one-line reason."""
    try:
        import pinocchio  # noqa: F401
    except ImportError as e:
        return f"Pinocchio is not importable ({e}); {HOW_TO_GET}"
    return None


def _skew(a):
    """[a]× of stacked 3-vectors (…, 3) -> (…, 3, 3)."""
    return (a @ _SKEW).reshape(a.shape[:-1] + (3, 3))


def _crf_map():
    """(6, 36): (v @ it).reshape(6, 6) is the force cross matrix v ×* = [[ω×, 0], [v_1×, ω×]]."""
    m = np.zeros((6, 6, 6))
    S = _SKEW.reshape(3, 3, 3)
    m[3:, :3, :3] = m[3:, 3:, 3:] = S                                      # ω× blocks
    m[:3, 3:, :3] = S                                                       # v_1× block
    return m.reshape(6, 36)


_CRF = _crf_map()


def _quat_left_map():
    """(4, 16): (a @ it).reshape(4, 4) = L(a), the matrix of a ⊗ · (scalar first)."""
    signs = [[1, -1, -1, -1], [1, 1, -1, 1], [1, 1, 1, -1], [1, -1, 1, 1]]
    cols = [[0, 1, 2, 3], [1, 0, 3, 2], [2, 3, 0, 1], [3, 2, 1, 0]]      # L(a)_ij = ± a_cols[i][j]
    m = np.zeros((4, 4, 4))
    for i in range(4):
        for j in range(4):
            m[cols[i][j], i, j] = signs[i][j]
    return m.reshape(4, 16)


_QL = _quat_left_map()


def _quat_left(a):
    """L(a): a ⊗ b = L(a) b."""
    return (a @ _QL).reshape(4, 4)


def _quat_exp(phi):
    """[cos|φ|/2, sin(|φ|/2) φ/|φ|] (its Taylor series near 0, as uvms_jax.spatial)."""
    t2 = phi @ phi
    if t2 < 1e-12:
        return np.concatenate([[1.0 - t2 / 8.0], (0.5 - t2 / 48.0) * phi])
    t = np.sqrt(t2)
    return np.concatenate([[np.cos(0.5 * t)], np.sin(0.5 * t) / t * phi])


def _pin_model(model, gravity):
    """Pinocchio model (free-flyer root) of the exported URDF; gravity on or off."""
    import pinocchio as pin
    from uvms_jax.urdf_export import export_urdf
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "model.urdf"
        export_urdf(model, path, hydro=False)
        pm = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    pm.gravity.linear = np.array([0.0, 0.0, float(model.gravity)]) if gravity else np.zeros(3)   # NED: g along +z
    return pm


def _current_at(current):
    """A function t ↦ (v_c, a_c, w) of a held (v_c, a_c[, w]) tuple, a function, or None."""
    if current is None:
        z = np.zeros(3)
        return lambda t: (z, z, 0.0)
    if callable(current):
        return current
    vc, ac, *w = current
    held = (np.asarray(vc, float), np.asarray(ac, float), float(w[0]) if w else 1.0)
    return lambda t: held


class NumpyPinocchioPlant:
    """Forward dynamics and time stepping of a `uvms_jax.Model` (float64, one state at a time).

    A state is x = (p, quat, ζ, q) (quat scalar first, ζ = [ν; q̇]); a current is None, a
    held tuple (v_c, a_c[, w]) in the inertial frame, or a function t ↦ (v_c, a_c, w)."""

    def __init__(self, model):
        import pinocchio as pin
        self.pin = pin
        self.pm = _pin_model(model, gravity=False)
        self.pd = self.pm.createData()
        self.n = n = model.n_joints
        npf = lambda x: np.asarray(x, dtype=float)
        v, a = model.vehicle, model.arm
        g, rho = float(model.gravity), float(model.rho)
        self.ids = [self.pm.getJointId("root_joint")] + [self.pm.getJointId(f"joint_{i + 1}") for i in range(n)]
        self.nb = n + 1
        stack = lambda veh, arm, shape: np.concatenate([npf(veh).reshape((1,) + shape), npf(arm).reshape((n,) + shape)])
        self.M_A = stack(v.added_mass, a.added_mass, (6, 6))                              # (nb, 6, 6)
        W, rhoV = stack(v.weight, npf(a.mass) * g, ()), stack(v.volume, a.volume, ()) * rho
        com, cob, eye = stack(v.com, a.com, (3,)), stack(v.cob, a.cob, (3,)), np.eye(3)
        # restoring wrench G k = [(W − B) k; (W r_g − B r_b) × k], B = ρ g V (k: 'down' in the body)
        B = rhoV * g
        self.G = np.concatenate([(W - B)[:, None, None] * eye, _skew(W[:, None] * com - B[:, None] * cob)], 1)
        # Froude–Krylov wrench F a_c = [ρ V a_c; r_b × ρ V a_c]
        self.F = rhoV[:, None, None] * np.concatenate([np.broadcast_to(eye, (self.nb, 3, 3)), _skew(cob)], 1)
        self.D_L, self.D_Q = npf(v.damping_linear), npf(v.damping_quadratic)
        d = npf(a.drag_point).reshape(n, 3)
        self.T = np.concatenate([np.broadcast_to(eye, (n, 3, 3)), -_skew(d)], 2)    # v_d = T v_r = v + ω × d
        self.Dl, self.Dq = npf(a.drag_linear).reshape(n, 3), npf(a.drag_quadratic).reshape(n, 3)
        self.Dc = npf(a.drag_quadratic_norm).reshape(n, 1)
        self.f_v, self.f_c = npf(a.friction_viscous), npf(a.friction_coulomb)
        self.w_c = float(model.coulomb_width)
        self.zero = np.zeros(self.pm.nv)
        self.upper = np.triu(np.ones((self.pm.nv, self.pm.nv), bool))

    def _wrenches(self, V, A, Rt, v_c, a_c, w):
        """Bias wrench f_i (nb, 6) of every body from twists V, bias accelerations A (nb, 6),
        R_iᵀ (nb, 3, 3) and the inertial current v_c, a_c, flow weight w."""
        vc, ac = Rt @ v_c, Rt @ a_c                                       # R_iᵀ v_c, R_iᵀ a_c (nb, 3)
        Vr = V.copy()
        Vr[:, :3] -= vc                                                   # v_r = v − [R_iᵀ v_c; 0]
        X = (Vr @ _CRF).reshape(-1, 6, 6)                                 # v_r ×* (nb, 6, 6)
        a_flow = np.zeros_like(V)
        a_flow[:, :3] = ac - (X[:, :3, :3] @ vc[:, :, None])[:, :, 0]     # R_iᵀ a_c − ω × R_iᵀ v_c
        f = self.M_A @ (A - w * a_flow)[:, :, None] + X @ (self.M_A @ Vr[:, :, None])
        f -= self.G @ Rt[:, :, 2:] + self.F @ (w * ac)[:, :, None]        # − f_restoring − w f_FK
        f = f[:, :, 0]
        f[0] += self.D_L @ Vr[0] + self.D_Q @ (np.abs(Vr[0]) * Vr[0])      # vehicle D_L ν_r + D_Q |ν_r| ν_r
        if self.n:
            vd = (self.T @ Vr[1:, :, None])[:, :, 0]                      # drag-point velocity v + ω × d
            Fd = -(self.Dl * vd + self.Dq * np.abs(vd) * vd + self.Dc * np.sqrt((vd * vd).sum(1, keepdims=True)) * vd)
            f[1:] -= (Fd[:, None, :] @ self.T)[:, 0]                      # − [F; d × F] = − Tᵀ F
        return f

    def forward_dynamics(self, p, quat, zeta, q, tau, v_c=np.zeros(3), a_c=np.zeros(3), w=1.0):
        """ζ̇ = M⁻¹ (τ − h) (6 + n,) at one state under the inertial current (v_c, a_c), weight w."""
        return self._forward(p, quat, zeta, q, tau, v_c, a_c, w)[0]

    def _forward(self, p, quat, zeta, q, tau, v_c, a_c, w):
        """(ζ̇, R_0) (R_0 the vehicle's body-to-inertial rotation, as Pinocchio computed it)."""
        pin, pm, pd = self.pin, self.pm, self.pd
        qp = np.concatenate([p, quat[1:], quat[:1], q])                  # Pinocchio: [p, x y z w, q]
        M = pin.crba(pm, pd, qp, pin.Convention.WORLD)                    # upper triangle; fills data.J, oMi
        M = np.where(self.upper, M, M.T)
        h = pin.rnea(pm, pd, qp, zeta, self.zero)                          # rigid Coriolis; a_i -> data.a_gf
        J = np.array([pin.getJointJacobian(pm, pd, j, pin.ReferenceFrame.LOCAL) for j in self.ids])
        A = np.array([pd.a_gf[j].vector for j in self.ids])              # bias accelerations (gravity off)
        V = J @ zeta                                                      # v_i = J_i ζ (nb, 6)
        R0 = pd.oMi[self.ids[0]].rotation
        Rt = J[:, :3, :3] @ R0.T                                          # R_iᵀ = R_0iᵀ R_0ᵀ
        f = self._wrenches(V, A, Rt, v_c, a_c, w)
        Jf = J.reshape(6 * self.nb, -1)
        M += Jf.T @ (self.M_A @ J).reshape(6 * self.nb, -1)               # + Σ J_iᵀ M_A,i J_i
        h += Jf.T @ f.reshape(-1)                                         # + Σ J_iᵀ f_i
        h[6:] += self.f_v * zeta[6:] + self.f_c * np.tanh(zeta[6:] / self.w_c)
        return np.linalg.solve(M, tau - h), R0

    def derivative(self, y, tau, current):
        """ẏ of the flat state y = [p, quat, ζ, q] under current (v_c, a_c, w):
        ṗ = R ν_1,  q̇uat = ½ quat ⊗ [0, ν_2],  ζ̇ = forward dynamics,  q̇."""
        nv = self.pm.nv
        quat, zeta = y[3:7], y[7:7 + nv]
        zd, R0 = self._forward(y[:3], quat, zeta, y[7 + nv:], tau, *current)
        return np.concatenate([R0 @ zeta[:3], 0.5 * _quat_left(quat)[:, 1:] @ zeta[3:6], zd, zeta[6:]])

    def _rk(self, y, tau, h, current_at, t, method):
        """k_s = f(t + c_s h, y + c_s h k_{s−1}),  y⁺ = y + h Σ b_s k_s (as uvms_jax's chained RK)."""
        c, b = _TABLEAU[method]
        k, acc = 0.0, 0.0
        for c_s, b_s in zip(c, b):
            k = self.derivative(y + (c_s * h) * k, tau, current_at(t + c_s * h))
            acc = acc + b_s * k
        y = y + h * acc
        y[3:7] /= np.linalg.norm(y[3:7])
        return y

    def _euler(self, y, tau, h, current_at, t):
        """Semi-implicit Euler: ζ⁺ = ζ + h ζ̇, p⁺ = p + h R ν_1⁺, quat⁺ = quat ⊗ exp(h ω⁺),
        q⁺ = q + h q̇⁺."""
        nv = self.pm.nv
        p, quat, zeta, q = y[:3], y[3:7], y[7:7 + nv], y[7 + nv:]
        zd, R0 = self._forward(p, quat, zeta, q, tau, *current_at(t))
        zeta = zeta + h * zd
        quat_n = _quat_left(quat) @ _quat_exp(h * zeta[3:6])
        return np.concatenate([p + h * R0 @ zeta[:3], quat_n / np.linalg.norm(quat_n), zeta, q + h * zeta[6:]])

    def step(self, x, tau, dt, current=None, method="rk2", substeps=1, t=0.0):
        """One control period [t, t + dt] of x = (p, quat, ζ, q): `substeps` plant steps of
        `method` (rk4 | rk2 | euler). Returns the new (p, quat, ζ, q)."""
        if method not in STAGES:
            raise ValueError(f"unknown integrator {method!r} (choose from {', '.join(STAGES)})")
        current_at, h = _current_at(current), dt / substeps
        y = np.concatenate(x)
        for i in range(substeps):
            ti = t + i * h
            if method == "euler":
                y = self._euler(y, tau, h, current_at, ti)
            else:
                y = self._rk(y, tau, h, current_at, ti, method)
        nv = self.pm.nv
        return y[:3], y[3:7], y[7:7 + nv], y[7 + nv:]


def aba_evals_per_s(model, evals, repeats=3):
    """Evaluations per second of Pinocchio's own `aba` on the dry rigid model (vacuum,
    gravity on), one Python call per evaluation at a fixed random state: a lower bound on
    the cost of any Pinocchio-based loop. Median of `repeats` loops of `evals` calls."""
    import pinocchio as pin
    pm = _pin_model(model, gravity=True)
    pd = pm.createData()
    rng = np.random.default_rng(0)
    q = pin.randomConfiguration(pm, -np.ones(pm.nq), np.ones(pm.nq))
    v, tau = rng.normal(0, 0.1, pm.nv), rng.normal(0, 1.0, pm.nv)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(evals):
            pin.aba(pm, pd, q, v, tau)
        times.append(time.perf_counter() - t0)
    return evals / float(np.median(times))
