"""Hydrostatics and hydrodynamics of the vehicle and of each link, as body wrenches.

All wrenches are in Fossen order [F; M] about the body-frame origin, in body
coordinates, and are the forces the water and gravity *apply* to the body (the
dynamics subtract them). Currents enter through the relative twist
ν_r = ν − [R^T v_c; 0] (irrotational, uniform current) and, when the flow accelerates,
through the added-mass and Froude–Krylov forces of that acceleration (`types.Current`).
"""

from __future__ import annotations

import jax.numpy as jnp

from . import spatial as sp


def safe_norm(x):
    """‖x‖ over the leading axis with a zero (not NaN) gradient at x = 0."""
    s = sp.dot(x, x)
    pos = s > 0
    n = jnp.sqrt(jnp.where(pos, s, 1.0))
    return jnp.where(pos, n, 0.0)


def point_force_wrench(F, r):
    """Wrench [F; r × F] of a force F applied at the point r (3, *b)."""
    return jnp.concatenate([F, sp.cross(r, F)])


def restoring(weight, com, buoyancy, cob, g_dir):
    """Gravity and buoyancy on one body: W down at the COM, B up at the COB.

    g_dir (3, *b) is the unit 'down' vector of the inertial frame in body coordinates,
    k = R^T [0, 0, 1]. Equals −g(η) of Fossen: the wrench applied to the body is

        [ (W − B) k ; r_g × W k − r_b × B k ]
    """
    Fw = weight * g_dir
    Fb = -buoyancy * g_dir
    return point_force_wrench(Fw, com) + point_force_wrench(Fb, cob)


def vehicle_damping(D_L, D_Q, nu_r):
    """Vehicle damping wrench −(D_L ν_r + D_Q (|ν_r| ∘ ν_r))."""
    return -(sp.matvec(D_L, nu_r) + sp.matvec(D_Q, jnp.abs(nu_r) * nu_r))


def link_drag(drag_linear, drag_quadratic, drag_norm, point, v_r):
    """Drag wrench of one link, acting at `point` (3, *b) in the link frame.

    v_d = v_r + ω × d is the relative velocity of the drag point;
    F = −(D_l ∘ v_d + D_q ∘ |v_d| ∘ v_d + c ‖v_d‖ v_d)   (Simurv: c = ½ ρ C_D · 1 m²)
    """
    v, w = sp.halves(v_r)
    v_d = v + sp.cross(w, point)
    F = -(drag_linear * v_d + drag_quadratic * jnp.abs(v_d) * v_d + drag_norm * safe_norm(v_d) * v_d)
    return point_force_wrench(F, point)


def added_mass_force(M_A, nu_r, a_flow_free):
    """Wrench the fluid's added mass needs beyond M_A ν̇ (Kirchhoff form):

        M_A ν̇_r + C_A(ν_r) ν_r − M_A ν̇ = −M_A a_flow + ν_r ×* (M_A ν_r)

    a_flow_free (6, *b) is the body-frame rate of the flow twist [R^T v_c; 0].
    """
    return sp.force_cross(nu_r, sp.matvec(M_A, nu_r)) - sp.matvec(M_A, a_flow_free)


def froude_krylov(rho_volume, cob, a_c):
    """Pressure-gradient (Froude–Krylov) wrench of a uniformly accelerating flow.

    The water's pressure gradient ∇p = −ρ a_c pushes the displaced volume like the fluid it
    replaces: F = ρ V a_c at the centre of buoyancy r_b, with its moment r_b × F. a_c (3, *b)
    is the water's inertial acceleration in body coordinates (R^T v̇_c). With the added-mass
    term −M_A a_flow it makes a neutrally buoyant body move with the water:
    (m + M_A) a = (ρV + M_A) a_c.
    """
    return point_force_wrench(rho_volume * a_c, cob)


def coriolis(M, nu):
    """Kirchhoff-form Coriolis vector C(ν) ν of any 6x6 mass matrix M: ν ×* (M ν).

    C(ν) = [[0, −S(M11 ν1 + M12 ν2)], [−S(M11 ν1 + M12 ν2), −S(M21 ν1 + M22 ν2)]]
    """
    return sp.force_cross(nu, sp.matvec(M, nu))


def coriolis_matrix(M, nu):
    """Fossen's skew-symmetric C(ν) (6, 6, *b) of a 6x6 mass matrix M."""
    m = sp.matvec(M, nu)
    S1, S2 = (sp.skew(h) for h in sp.halves(m))
    Z = jnp.zeros_like(S1)
    return sp.block(Z, -S1, -S1, -S2)
