"""The leading-component algebra of `uvms_jax.spatial`: values against plain numpy, and the
structure of its reverse-mode programs (components taken by one split, not by indexing)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uvms_jax import spatial as sp

B = 5                                                   # a trailing batch


def _rng():
    return np.random.default_rng(7)


def _batch(a):
    """(k, ..., B) array -> list of the B single samples."""
    return [a[..., i] for i in range(a.shape[-1])]


def test_parts_and_halves_equal_indexing():
    x = _rng().normal(size=(6, 4, B)).astype(np.float32)
    for axis in (0, 1):
        got = sp.parts(jnp.asarray(x), axis)
        assert len(got) == x.shape[axis]
        for i, g in enumerate(got):
            np.testing.assert_array_equal(g, np.take(x, i, axis=axis))
    lin, ang = sp.halves(jnp.asarray(x))
    np.testing.assert_array_equal(lin, x[:3])
    np.testing.assert_array_equal(ang, x[3:])


def test_products_match_numpy():
    r = _rng()
    A, Bm = r.normal(size=(3, 4, B)), r.normal(size=(4, 2, B))
    a, b, x = r.normal(size=(3, B)), r.normal(size=(3, B)), r.normal(size=(4, B))
    for i in range(B):
        np.testing.assert_allclose(sp.matvec(A, x)[:, i], A[..., i] @ x[:, i], rtol=1e-12)
        np.testing.assert_allclose(sp.matTvec(A, a)[:, i], A[..., i].T @ a[:, i], rtol=1e-12)
        np.testing.assert_allclose(sp.matmul(A, Bm)[..., i], A[..., i] @ Bm[..., i], rtol=1e-12)
        np.testing.assert_allclose(sp.cross(a, b)[:, i], np.cross(a[:, i], b[:, i]), rtol=1e-12)
        np.testing.assert_allclose(sp.dot(a, b)[i], a[:, i] @ b[:, i], rtol=1e-12)
        np.testing.assert_allclose(sp.skew(a)[..., i] @ b[:, i], np.cross(a[:, i], b[:, i]), rtol=1e-12)


def _quat_np(a, b):
    aw, av, bw, bv = a[0], a[1:], b[0], b[1:]
    return np.concatenate([[aw * bw - av @ bv], aw * bv + bw * av + np.cross(av, bv)])


def test_quaternion_products_match_the_hamilton_product():
    r = _rng()
    qa, qb, w = r.normal(size=(4, B)), r.normal(size=(4, B)), r.normal(size=(3, B))
    for i in range(B):
        np.testing.assert_allclose(sp.quat_multiply(qa, qb)[:, i], _quat_np(qa[:, i], qb[:, i]), rtol=1e-12)
        np.testing.assert_allclose(sp.quat_rate(qa, w)[:, i],
                                   0.5 * _quat_np(qa[:, i], np.concatenate([[0.0], w[:, i]])), rtol=1e-12)
        u = qa[:, i] / np.linalg.norm(qa[:, i])
        R = np.asarray(sp.quat_to_rot(u))
        v = r.normal(size=3)
        rotated = _quat_np(_quat_np(u, np.concatenate([[0.0], v])), u * np.array([1, -1, -1, -1]))[1:]
        np.testing.assert_allclose(R @ v, rotated, rtol=1e-10, atol=1e-12)


def test_solve_spd_and_inertia_transform():
    r = _rng()
    G = r.normal(size=(6, 6, B))
    A = np.einsum("ijb,kjb->ikb", G, G) + 6 * np.eye(6)[..., None]
    rhs = r.normal(size=(6, B))
    x = np.asarray(sp.solve_spd(A, rhs))
    for i in range(B):
        np.testing.assert_allclose(A[..., i] @ x[:, i], rhs[:, i], rtol=1e-10, atol=1e-10)
    R = np.asarray(sp.rpy_to_rot(r.normal(size=3)))
    p = r.normal(size=3)
    I = A[..., 0]
    S = np.asarray(sp.skew(p))
    X = np.block([[R.T, -R.T @ S], [np.zeros((3, 3)), R.T]])          # parent motion -> child motion
    np.testing.assert_allclose(sp.inertia_to_parent(I, R, p), X.T @ I @ X, rtol=1e-10, atol=1e-10)


def _primitives(jaxpr, out):
    for e in jaxpr.eqns:
        out.append(e.primitive.name)
        for v in e.params.values():
            for w in (v if isinstance(v, (tuple, list)) else (v,)):
                inner = getattr(w, "jaxpr", None)
                if inner is not None:
                    _primitives(inner if hasattr(inner, "eqns") else inner.jaxpr, out)
    return out


@pytest.mark.parametrize("name, fn, shapes", [
    ("matvec", sp.matvec, [(6, 6, B), (6, B)]),
    ("matTvec", sp.matTvec, [(3, 3, B), (3, B)]),
    ("matmul", sp.matmul, [(3, 3, B), (3, 3, B)]),
    ("cross", sp.cross, [(3, B), (3, B)]),
    ("quat_to_rot", sp.quat_to_rot, [(4, B)]),
    ("quat_multiply", sp.quat_multiply, [(4, B), (4, B)]),
    ("force_cross", sp.force_cross, [(6, B), (6, B)]),
    ("motion_to_child", sp.motion_to_child, [(3, 3, B), (3, B), (6, B)]),
    ("inertia_to_parent", sp.inertia_to_parent, [(6, 6, B), (3, 3, B), (3, B)]),
    ("solve_spd", lambda A, b: sp.solve_spd(A + 10 * jnp.eye(6)[..., None], b), [(6, 6, B), (6, B)]),
])
def test_backward_takes_components_by_split(name, fn, shapes):
    """The VJP of each product has no `pad`: components come from `parts` (a split, whose
    transpose is one concatenate), not from indexing (one zero-padded full array each)."""
    args = [jnp.ones(s, jnp.float32) * 0.3 for s in shapes]
    _, vjp = jax.vjp(fn, *args)
    out = jax.eval_shape(fn, *args)
    prims = _primitives(jax.make_jaxpr(vjp)(jnp.ones(out.shape, out.dtype)).jaxpr, [])
    assert "pad" not in prims, f"{name}: {prims.count('pad')} pads in its backward pass"
