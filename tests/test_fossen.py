"""The vehicle alone against an independent NumPy implementation of Fossen's model.

Reference (Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control, 2011,
ch. 3, 6, 7 and 10), written here from the textbook equations, not from the package:

    M_RB ν̇ + C_RB(ν) ν + M_A ν̇_r + C_A(ν_r) ν_r + D(ν_r) ν_r + g(η) = τ + τ_FK

    M_RB = [[m I, −m S(r_g)], [m S(r_g), I_o]]                          (3.44)
    C_RB(ν) = [[0, −m S(ν1) − m S(S(ν2) r_g)],
               [−m S(ν1) − m S(S(ν2) r_g), m S(S(ν1) r_g) − S(I_o ν2)]]  (3.60)
    C_A(ν_r) = [[0, −S(A11 ν_r1 + A12 ν_r2)],
                [−S(A11 ν_r1 + A12 ν_r2), −S(A21 ν_r1 + A22 ν_r2)]]     (6.43)
    D(ν_r) = D_L + D_Q diag(|ν_r|)
    g(η) from W, B, r_g, r_b and the Euler angles (φ, θ, ψ)              (4.6)
    ν_r = ν − ν_c,  ν_c = [Rᵀ v_c; 0],  ν̇_c = [Rᵀ v̇_c − S(ν2) Rᵀ v_c; 0]  (irrotational current)
    τ_FK = [ρ∇ Rᵀ v̇_c; r_b × ρ∇ Rᵀ v̇_c]   the pressure gradient of the accelerating water
                                          (Froude–Krylov), ∇ = B / (ρ g) the displaced volume

Under the current model "relative" the flow's acceleration is dropped: M_A ν̇ instead of
M_A ν̇_r, and no τ_FK.

The model data are read from the preset's TOML table (not from the built model), so
`io`'s parallel-axis and buoyancy conversions are checked too. Term by term at random
states and currents, relative tolerance REL.
"""

from __future__ import annotations

import copy
import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as U

# float64 algebra on a handful of 6x6 products; entries span 1e0..1e5, so round-off is
# ~1e-15 relative to the largest term: 1e-10 leaves five decades of margin.
REL = 1e-10
N_STATES = 6


# --- reference model (NumPy) -----------------------------------------------------

def S(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def mat6(x):
    x = np.asarray(x, dtype=float)
    return np.diag(x) if x.ndim == 1 else x


class FossenVehicle:
    """Fossen's 6-DOF vehicle model from a [vehicle] table (origin-referenced data only)."""

    def __init__(self, spec):
        mdl, v = spec.get("model", {}), spec["vehicle"]
        self.rho, self.g = float(mdl.get("rho", 1000.0)), float(mdl.get("gravity", 9.81))
        self.m = float(v["mass"])
        self.r_g = np.asarray(v.get("com", [0, 0, 0]), float)
        if "inertia_origin" in v:
            I_o = np.asarray(v["inertia_origin"], float)
            self.I_o = np.diag(I_o) if I_o.ndim == 1 else I_o
        else:   # parallel axes, Fossen (3.37): I_o = I_g − m S(r_g)^2
            I_g = np.asarray(v["inertia_com"], float)
            I_g = np.diag(I_g) if I_g.ndim == 1 else I_g
            self.I_o = I_g - self.m * S(self.r_g) @ S(self.r_g)
        self.W = float(v.get("weight", self.m * self.g))
        self.B = float(v["buoyancy"]) if "buoyancy" in v else self.rho * self.g * float(v.get("volume", 0.0))
        self.r_b = np.asarray(v.get("cob", [0, 0, 0]), float)
        self.M_A = mat6(v.get("added_mass", np.zeros(6)))
        self.D_L = mat6(v.get("damping_linear", np.zeros(6)))
        self.D_Q = mat6(v.get("damping_quadratic", np.zeros(6)))

    def M_RB(self):
        m, rg = self.m, self.r_g
        return np.block([[m * np.eye(3), -m * S(rg)], [m * S(rg), self.I_o]])

    def M(self):
        return self.M_RB() + self.M_A

    def C_RB(self, nu):
        m, rg, n1, n2 = self.m, self.r_g, nu[:3], nu[3:]
        C12 = -m * S(n1) - m * S(S(n2) @ rg)
        C22 = m * S(S(n1) @ rg) - S(self.I_o @ n2)
        return np.block([[np.zeros((3, 3)), C12], [C12, C22]])

    def C_A(self, nu_r):
        A = self.M_A
        a1 = A[:3, :3] @ nu_r[:3] + A[:3, 3:] @ nu_r[3:]
        a2 = A[3:, :3] @ nu_r[:3] + A[3:, 3:] @ nu_r[3:]
        return np.block([[np.zeros((3, 3)), -S(a1)], [-S(a1), -S(a2)]])

    def D(self, nu_r):
        return self.D_L + self.D_Q @ np.diag(np.abs(nu_r))

    def g_eta(self, phi, theta):
        W, B = self.W, self.B
        xg, yg, zg = self.r_g
        xb, yb, zb = self.r_b
        sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
        return np.array([
            (W - B) * st,
            -(W - B) * ct * sf,
            -(W - B) * ct * cf,
            -(yg * W - yb * B) * ct * cf + (zg * W - zb * B) * ct * sf,
            (zg * W - zb * B) * st + (xg * W - xb * B) * ct * cf,
            -(xg * W - xb * B) * ct * sf - (yg * W - yb * B) * st,
        ])

    def nu_c(self, R, nu, v_c, a_c):
        """Current twist in B and its time derivative in B (irrotational current)."""
        vb = R.T @ v_c
        return np.concatenate([vb, np.zeros(3)]), np.concatenate([R.T @ a_c - S(nu[3:]) @ vb, np.zeros(3)])

    def froude_krylov(self, R, a_c):
        F = self.B / self.g * (R.T @ a_c)                       # ρ∇ Rᵀ v̇_c
        return np.concatenate([F, np.cross(self.r_b, F)])

    def bias(self, eta, nu, v_c=np.zeros(3), a_c=np.zeros(3), damping=True, restoring=True, flow=True):
        """h = C_RB(ν)ν + C_A(ν_r)ν_r + D(ν_r)ν_r + g(η) − M_A ν̇_c − τ_FK, so that M ν̇ + h = τ
        (flow=False: current model "relative", without −M_A ν̇_c − τ_FK)."""
        R = rot_zyx(*eta[3:])
        nc, nc_dot = self.nu_c(R, nu, v_c, a_c)
        nu_r = nu - nc
        h = self.C_RB(nu) @ nu + self.C_A(nu_r) @ nu_r
        if flow:
            h = h - self.M_A @ nc_dot - self.froude_krylov(R, a_c)
        if damping:
            h = h + self.D(nu_r) @ nu_r
        if restoring:
            h = h + self.g_eta(eta[3], eta[4])
        return h


def rot_zyx(phi, theta, psi):
    """R = Rz(ψ) Ry(θ) Rx(φ), body to NED (Fossen 2.18)."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    return np.array([[cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st],
                     [sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf],
                     [-st, ct * sf, ct * cf]])


def quat_of_euler(phi, theta, psi):
    """Unit quaternion [η, ε1, ε2, ε3] of R = Rz Ry Rx (Fossen 2.69 product of axis rotations)."""
    qx = np.array([np.cos(phi / 2), np.sin(phi / 2), 0, 0])
    qy = np.array([np.cos(theta / 2), 0, np.sin(theta / 2), 0])
    qz = np.array([np.cos(psi / 2), 0, 0, np.sin(psi / 2)])

    def mul(a, b):
        return np.concatenate([[a[0] * b[0] - a[1:] @ b[1:]], a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])])
    return mul(qz, mul(qy, qx))


# --- the two models under test ----------------------------------------------------

def vehicle_spec(variant):
    spec = copy.deepcopy(U.io.preset_spec("phoenix_smart3s"))
    spec.pop("arm")
    if variant == "perturbed":
        # every term of g(η) and D alive: W != B, off-centre COM and COB, full linear damping
        rng = np.random.default_rng(11)
        v = spec["vehicle"]
        v["weight"], v["buoyancy"] = 53000.0, 53650.0
        v["com"] = [0.021, -0.013, 0.061]
        v["cob"] = [0.012, 0.007, -0.025]
        A = rng.normal(size=(6, 6)) * 20.0
        v["damping_linear"] = (A @ A.T + np.diag([300.0, 400.0, 500.0, 100.0, 200.0, 150.0])).tolist()
    return spec


@pytest.fixture(scope="module", params=["preset", "perturbed"])
def case(request):
    spec = vehicle_spec(request.param)
    model = U.build_model(spec)
    assert model.n_joints == 0
    return model, FossenVehicle(spec)


def no_damping(model):
    v = model.vehicle
    v = dataclasses.replace(v, damping_linear=jnp.zeros_like(v.damping_linear),
                            damping_quadratic=jnp.zeros_like(v.damping_quadratic))
    return dataclasses.replace(model, vehicle=v)


def samples(seed):
    """Random (η, ν, v_c, v̇_c); |θ| < 80° keeps the Euler angles well defined."""
    rng = np.random.default_rng(seed)
    for _ in range(N_STATES):
        eta = np.concatenate([rng.normal(size=3) * 5.0,
                              [rng.uniform(-np.pi, np.pi), rng.uniform(-1.4, 1.4), rng.uniform(-np.pi, np.pi)]])
        nu = np.concatenate([rng.normal(size=3) * 1.0, rng.normal(size=3) * 0.4])
        yield eta, nu, rng.normal(size=3) * 0.7, rng.normal(size=3) * 0.2


def state_of(eta, nu):
    return U.State(p=jnp.asarray(eta[:3]), quat=jnp.asarray(quat_of_euler(*eta[3:])), nu=jnp.asarray(nu),
                   q=jnp.zeros(0), qd=jnp.zeros(0))


def current_of(v_c, a_c, current_model="fossen"):
    return U.Current(velocity=jnp.asarray(v_c), acceleration=jnp.asarray(a_c),
                     flow_forces=jnp.asarray(U.types.flow_forces_of(current_model)))


def close(actual, expected, scale=None):
    actual, expected = np.asarray(actual), np.asarray(expected)
    scale = np.max(np.abs(expected)) if scale is None else scale
    err = np.max(np.abs(actual - expected)) / scale
    assert err < REL, f"relative error {err:.2e}\n actual   {actual}\n expected {expected}"


# --- term by term ------------------------------------------------------------------------

def test_quaternion_convention():
    """Our State's quaternion reproduces Fossen's R = Rz Ry Rx (so the comparisons below share η)."""
    for eta, *_ in samples(0):
        R = np.asarray(U.spatial.quat_to_rot(jnp.asarray(quat_of_euler(*eta[3:]))))
        np.testing.assert_allclose(R, rot_zyx(*eta[3:]), atol=1e-14)


def test_mass_matrix(case):
    model, ref = case
    for eta, nu, *_ in samples(1):
        close(U.mass_matrix(model, state_of(eta, nu)), ref.M())
    close(U.vehicle_mass_matrix(model), ref.M())


def test_restoring(case):
    """h at ν = 0 in still water is g(η)."""
    model, ref = case
    for eta, nu, *_ in samples(2):
        h = U.bias_forces(model, state_of(eta, np.zeros(6)))
        close(h, ref.g_eta(eta[3], eta[4]))


def test_coriolis(case):
    """h(ν) − h(0) without damping, still water = C_RB(ν)ν + C_A(ν)ν."""
    model, ref = case
    m0 = no_damping(model)
    for eta, nu, *_ in samples(3):
        c = np.asarray(U.bias_forces(m0, state_of(eta, nu))) - np.asarray(U.bias_forces(m0, state_of(eta, 0 * nu)))
        expected = ref.C_RB(nu) @ nu + ref.C_A(nu) @ nu
        scale = np.max(np.abs(ref.C_RB(nu) @ nu)) + np.max(np.abs(ref.C_A(nu) @ nu))
        close(c, expected, scale=scale)
        # and both Fossen matrices are skew-symmetric (Kirchhoff form)
        for C in (ref.C_RB(nu), ref.C_A(nu)):
            np.testing.assert_allclose(C, -C.T, atol=1e-9 * np.max(np.abs(C)))


def test_damping(case):
    """h − h_without_damping = D(ν_r)ν_r, in still water and in a current."""
    model, ref = case
    m0 = no_damping(model)
    for eta, nu, v_c, a_c in samples(4):
        s = state_of(eta, nu)
        R = rot_zyx(*eta[3:])
        for cur, nu_r in ((None, nu), (current_of(v_c, a_c), nu - np.concatenate([R.T @ v_c, np.zeros(3)]))):
            d = np.asarray(U.bias_forces(model, s, cur)) - np.asarray(U.bias_forces(m0, s, cur))
            close(d, ref.D(nu_r) @ nu_r)


@pytest.mark.parametrize("current_model", ["fossen", "relative"])
def test_current_effects(case, current_model):
    """What a current adds (no damping): C_A(ν_r)ν_r − C_A(ν)ν − M_A ν̇_c − τ_FK, with
    ν̇_c = d/dt [Rᵀ v_c; 0] (the body rotates under a time-varying current); under
    "relative" C_A(ν_r)ν_r − C_A(ν)ν only."""
    model, ref = case
    m0 = no_damping(model)
    flow = current_model == "fossen"
    for eta, nu, v_c, a_c in samples(5):
        s = state_of(eta, nu)
        delta = (np.asarray(U.bias_forces(m0, s, current_of(v_c, a_c, current_model)))
                 - np.asarray(U.bias_forces(m0, s)))
        expected = (ref.bias(eta, nu, v_c, a_c, damping=False, restoring=False, flow=flow)
                    - ref.bias(eta, nu, damping=False, restoring=False))
        scale = np.max(np.abs(expected)) + np.max(np.abs(ref.C_A(nu) @ nu))
        close(delta, expected, scale=scale)


def test_total_bias_and_forward_dynamics(case):
    """Whole model with a current: h against Fossen's, and ν̇ = M⁻¹(τ − h)."""
    model, ref = case
    rng = np.random.default_rng(6)
    for eta, nu, v_c, a_c in samples(6):
        s, cur = state_of(eta, nu), current_of(v_c, a_c)
        h_ref = ref.bias(eta, nu, v_c, a_c)
        close(U.bias_forces(model, s, cur), h_ref)
        tau = rng.normal(size=6) * 2000.0
        nud_ref = np.linalg.solve(ref.M(), tau - h_ref)
        close(U.forward_dynamics(model, s, jnp.asarray(tau), cur), nud_ref)
        close(U.inverse_dynamics(model, s, jnp.asarray(nud_ref), cur), tau,
              scale=np.max(np.abs(tau)) + np.max(np.abs(h_ref)))
