"""Small-vector algebra in the *leading-component* layout.

Every function here takes arrays whose **leading** axes are the mathematical
components (a 3-vector has shape ``(3, *batch)``, a 3x3 matrix ``(3, 3, *batch)``,
a 6x6 spatial inertia ``(6, 6, *batch)``) and treats any **trailing** axes as a
batch. Products are written out as sums of elementwise products, never as
``@``/``einsum``: under XLA on CPU that turns a batch of tiny matrix products into
a few fused elementwise loops over the batch, which is what makes thousands of
plant steps per millisecond possible. With no trailing axes the same code is the
plain single-sample maths (the public contract), and ``jax.vmap`` works on it too.

Built for reverse mode too: components are taken with `parts` (one `lax.split`) rather
than by indexing, and products are formed component by component (no broadcasting). The
values are the same, but the backward pass transposes a split into one concatenate, where
indexing each component transposes into one zero-padded full-size array per component
(36 kernels for a 6x6 inertia), and a broadcast into a reduction. With the unrolled Heun
stages this took a 50 s S2 mission at 8 seeds on the 2-core CPU from 1.72 s to 0.89 s
forward and from 12.6 s to 5.2 s for its gradient (benchmarks/tune_cost.py).

Conventions: quaternions are scalar first ``[w, x, y, z]`` and map body to
inertial; Euler angles are ``R = Rz(psi) Ry(theta) Rx(phi)``; spatial vectors are
in Fossen order, linear part first: motion ``[v; omega]``, force ``[F; M]``.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax


def parts(x, axis=0):
    """Components of x along `axis` as a tuple, that axis removed: (x[0], x[1], ...) for
    axis 0, (x[:, 0], x[:, 1], ...) for axis 1; one `lax.split` (module notes)."""
    x = jnp.asarray(x)
    return tuple(jnp.squeeze(c, axis) for c in lax.split(x, (1,) * x.shape[axis], axis=axis))


def halves(v):
    """(v[:3], v[3:]) of a spatial vector (6, *b) (or the row blocks of a 6 x k matrix), one split."""
    v = jnp.asarray(v)
    return tuple(lax.split(v, (3, v.shape[0] - 3), axis=0))


# --- vectors and 3x3 matrices ------------------------------------------------

def dot(a, b):
    """a . b for (k, *b) vectors -> (*b)."""
    return sum(x * y for x, y in zip(parts(a), parts(b)))


def cross(a, b):
    """a x b for (3, *b) vectors."""
    (a0, a1, a2), (b0, b1, b2) = parts(a), parts(b)
    return jnp.stack([a1 * b2 - a2 * b1,
                      a2 * b0 - a0 * b2,
                      a0 * b1 - a1 * b0])


def skew(a):
    """S(a), so that S(a) b = a x b; (3, *b) -> (3, 3, *b)."""
    a0, a1, a2 = parts(a)
    z = jnp.zeros_like(a0)
    return jnp.stack([jnp.stack([z, -a2, a1]),
                      jnp.stack([a2, z, -a0]),
                      jnp.stack([-a1, a0, z])])


def matvec(A, x):
    """A x for A (m, k, *b), x (k, *b) -> (m, *b)."""
    xs = parts(x)
    return jnp.stack([sum(a * xj for a, xj in zip(parts(row), xs)) for row in parts(A)])


def matTvec(A, x):
    """A^T x for A (k, m, *b), x (k, *b) -> (m, *b)."""
    xs = parts(x)
    return jnp.stack([sum(a * xj for a, xj in zip(parts(col), xs)) for col in parts(A, 1)])


def matmul(A, B):
    """A B for A (m, k, *b), B (k, n, *b) -> (m, n, *b)."""
    cols = [parts(c) for c in parts(B, 1)]
    return jnp.stack([jnp.stack([sum(a * b for a, b in zip(parts(row), col)) for col in cols])
                      for row in parts(A)])


def transpose(A):
    """A^T for A (m, n, *b)."""
    return jnp.swapaxes(A, 0, 1)


def outer(a, b):
    """a b^T for a (m, *b), b (n, *b) -> (m, n, *b)."""
    bs = parts(b)
    return jnp.stack([jnp.stack([ai * bj for bj in bs]) for ai in parts(a)])


def eye_like(x, n):
    """Identity (n, n, *b) with the dtype and trailing shape of x[0]."""
    one = jnp.ones(x.shape[1:], x.dtype)
    z = jnp.zeros(x.shape[1:], x.dtype)
    return jnp.stack([jnp.stack([one if i == j else z for j in range(n)]) for i in range(n)])


def block(A, B, C, D):
    """[[A, B], [C, D]] from four (3, 3, *b) blocks -> (6, 6, *b)."""
    return jnp.concatenate([jnp.concatenate([A, B], axis=1),
                            jnp.concatenate([C, D], axis=1)], axis=0)


# --- rotations ----------------------------------------------------------------

def axis_angle(axis, angle):
    """Rodrigues: R = c I + s S(a) + (1 − c) a aᵀ for a unit axis a (3, *b), written entry
    by entry (the products a_i a_j depend on the model only and are hoisted by XLA)."""
    s, c = jnp.sin(angle), jnp.cos(angle)
    t = 1.0 - c
    x, y, z = parts(axis)
    return jnp.stack([
        jnp.stack([c + x * x * t, x * y * t - z * s, x * z * t + y * s]),
        jnp.stack([x * y * t + z * s, c + y * y * t, y * z * t - x * s]),
        jnp.stack([x * z * t - y * s, y * z * t + x * s, c + z * z * t]),
    ])


def rot_x(a):
    c, s, o, z = jnp.cos(a), jnp.sin(a), jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([o, z, z]), jnp.stack([z, c, -s]), jnp.stack([z, s, c])])


def rot_y(a):
    c, s, o, z = jnp.cos(a), jnp.sin(a), jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, z, s]), jnp.stack([z, o, z]), jnp.stack([-s, z, c])])


def rot_z(a):
    c, s, o, z = jnp.cos(a), jnp.sin(a), jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


def rpy_to_rot(rpy):
    """URDF / Fossen zyx Euler: R = Rz(yaw) Ry(pitch) Rx(roll); rpy (3, *b)."""
    roll, pitch, yaw = parts(rpy)
    return matmul(rot_z(yaw), matmul(rot_y(pitch), rot_x(roll)))


def quat_to_rot(quat):
    """Body-to-inertial rotation from a unit quaternion [w, x, y, z] (4, *b) -> (3, 3, *b)."""
    w, x, y, z = parts(quat)
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
    ])


def quat_multiply(a, b):
    """Hamilton product a ⊗ b of scalar-first quaternions (4, *b)."""
    aw, ax, ay, az = parts(a)
    bw, bx, by, bz = parts(b)
    return jnp.stack([aw * bw - ax * bx - ay * by - az * bz,
                      aw * bx + bw * ax + ay * bz - az * by,
                      aw * by + bw * ay + az * bx - ax * bz,
                      aw * bz + bw * az + ax * by - ay * bx])


def quat_rate(quat, omega):
    """q̇ = ½ q ⊗ [0, ω] for body angular velocity ω (3, *b)."""
    w, x, y, z = parts(quat)
    p, q, r = parts(omega)
    return 0.5 * jnp.stack([-x * p - y * q - z * r,
                            w * p + y * r - z * q,
                            w * q + z * p - x * r,
                            w * r + x * q - y * p])


def quat_exp(phi):
    """exp of a rotation vector phi (3, *b): [cos|φ|/2, sin(|φ|/2) φ/|φ|], smooth at 0."""
    theta2 = dot(phi, phi)
    small = theta2 < 1e-12
    theta = jnp.sqrt(jnp.where(small, 1.0, theta2))
    half = 0.5 * theta
    # sin(θ/2)/θ, with its Taylor series near 0 (double-where keeps gradients finite)
    k = jnp.where(small, 0.5 - theta2 / 48.0, jnp.sin(half) / theta)
    w = jnp.where(small, 1.0 - theta2 / 8.0, jnp.cos(half))
    return jnp.concatenate([w[None], k[None] * phi])


def quat_normalize(quat):
    return quat / jnp.sqrt(dot(quat, quat))[None]


def euler_to_quat(rpy):
    """[phi, theta, psi] (zyx Euler) -> unit quaternion [w, x, y, z]."""
    hr, hp, hy = (0.5 * a for a in parts(rpy))
    cr, sr, cp, sp, cy, sy = jnp.cos(hr), jnp.sin(hr), jnp.cos(hp), jnp.sin(hp), jnp.cos(hy), jnp.sin(hy)
    return jnp.stack([cr * cp * cy + sr * sp * sy,
                      sr * cp * cy - cr * sp * sy,
                      cr * sp * cy + sr * cp * sy,
                      cr * cp * sy - sr * sp * cy])


def quat_to_euler(quat):
    """Unit quaternion -> [phi, theta, psi] (zyx Euler, theta in [-pi/2, pi/2])."""
    w, x, y, z = parts(quat)
    phi = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
    psi = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return jnp.stack([phi, theta, psi])


# --- spatial (6-D) algebra, Fossen order [linear; angular] ----------------------

def motion_cross(v, m):
    """v ×_m m for motion vectors (6, *b): [ω × m_v + v × m_ω; ω × m_ω]."""
    lin, ang = halves(v)
    m_v, m_w = halves(m)
    return jnp.concatenate([cross(ang, m_v) + cross(lin, m_w), cross(ang, m_w)])


def force_cross(v, f):
    """v ×* f for motion v and force f (6, *b): [ω × F; ω × M + v × F].

    With f = M v this is Fossen's Kirchhoff-form Coriolis C(v) v for any mass matrix M.
    """
    lin, ang = halves(v)
    F, M = halves(f)
    return jnp.concatenate([cross(ang, F), cross(ang, M) + cross(lin, F)])


def rigid_inertia(mass, com, inertia_com):
    """6x6 spatial inertia about the frame origin (Fossen's M_RB) from the mass, the COM (3,)
    and the inertia about the COM (3, 3), all in that frame:

        M_RB = [[m I, -m S(c)], [m S(c), I_c - m S(c)^2]]
    """
    S = skew(com)
    mI = mass * eye_like(com, 3)
    return block(mI, -mass * S, mass * S, inertia_com - mass * matmul(S, S))


def inertia_to_parent(I, R, p):
    """Express a 6x6 spatial inertia given in a child frame in its parent frame.

    The child frame sits at p (3,) with orientation R (3, 3) in parent coordinates.
    Equal to X^T I X with X = [[R^T, -R^T S(p)], [0, R^T]] (parent motion -> child
    motion), computed blockwise: rotate, then shift the reference point by p.
    """
    top, bottom = halves(I)
    A, Bc = lax.split(top, (3, 3), axis=1)
    _, C = lax.split(bottom, (3, 3), axis=1)
    Rt = transpose(R)
    A1 = matmul(R, matmul(A, Rt))
    B1 = matmul(R, matmul(Bc, Rt))
    C1 = matmul(R, matmul(C, Rt))
    S = skew(p)
    AS = matmul(A1, S)
    B2 = B1 - AS                                   # B' - A' S(p)
    SB = matmul(S, B1)
    C2 = C1 + SB + transpose(SB) - matmul(S, AS)   # C' + S B' - B'^T S - S A' S  ((S B')^T = -B'^T S)
    return block(A1, B2, transpose(B2), C2)


def motion_to_child(R, p, m):
    """Parent-coordinates motion vector -> child coordinates: [R^T (v + ω × p); R^T ω]."""
    v, w = halves(m)
    return jnp.concatenate([matTvec(R, v + cross(w, p)), matTvec(R, w)])


def force_to_parent(R, p, f):
    """Child-coordinates force -> parent coordinates: [R F; p × (R F) + R M]."""
    f_lin, f_ang = halves(f)
    F = matvec(R, f_lin)
    return jnp.concatenate([F, cross(p, F) + matvec(R, f_ang)])


def solve_spd(A, b):
    """Solve A x = b for a small symmetric positive-definite A (k, k, *b) by an unrolled
    Cholesky factorisation (elementwise over the batch). b (k, *c) may carry more axes than
    A's batch (*c = (r, *b)): r right-hand sides share one factorisation, e.g. b = I for A⁻¹."""
    k = A.shape[0]
    A = [parts(row) for row in parts(A)]
    b = parts(b)
    L = [[None] * k for _ in range(k)]
    for j in range(k):
        s = A[j][j] - sum(L[j][m] * L[j][m] for m in range(j))
        L[j][j] = jnp.sqrt(s)
        inv = 1.0 / L[j][j]
        for i in range(j + 1, k):
            L[i][j] = (A[i][j] - sum(L[i][m] * L[j][m] for m in range(j))) * inv
    y = [None] * k
    for i in range(k):
        y[i] = (b[i] - sum(L[i][m] * y[m] for m in range(i))) / L[i][i]
    x = [None] * k
    for i in reversed(range(k)):
        x[i] = (y[i] - sum(L[m][i] * x[m] for m in range(i + 1, k))) / L[i][i]
    return jnp.stack(x)
