"""The controller contract, checked by abstract evaluation (`jax.eval_shape`: traced, never
compiled) before any program is built:

* `init(gains, nominal, meas, ref)` and `step(gains, state, nominal, meas, ref, dt)` trace
  without error (an exception names the function, its file and the line that raised);
* `step` returns (τ, state) with τ of shape (6,) for kind "vehicle", (6 + n,) for "whole"
  (n,) for "joints", a floating dtype;
* the state `step` returns has the tree, shapes and dtypes of the state `init` returned
  (a scan carry cannot change from one period to the next): the first leaf that differs is
  named by its pytree path.

`check` raises `ContractError` (a ValueError with one line). The gain spec itself is checked
by `GainSpec.check`.
"""

from __future__ import annotations

import traceback

import jax
import jax.numpy as jnp

from .base import Controller


class ContractError(ValueError):
    """A controller that breaks its contract (one line)."""


def _where(fn) -> str:
    """'file.py:name (line L)' of a function."""
    code = getattr(fn, "__code__", None)
    if code is None:
        return getattr(fn, "__name__", repr(fn))
    return f"{code.co_filename}:{code.co_name} (line {code.co_firstlineno})"


def _raised_at(e: BaseException, fn) -> str:
    """The innermost traceback line in fn's file, as 'line L: source'."""
    code = getattr(fn, "__code__", None)
    frames = traceback.extract_tb(e.__traceback__)
    mine = [f for f in frames if code is not None and f.filename == code.co_filename]
    f = (mine or frames or [None])[-1]
    return "" if f is None else f" at line {f.lineno} ({(f.line or '').strip()})"


def _trace(fn, label, *args):
    try:
        return jax.eval_shape(fn, *args)
    except ContractError:
        raise
    except Exception as e:
        raise ContractError(f"{label} {_where(fn)} raised {type(e).__name__}{_raised_at(e, fn)}: "
                            f"{str(e).splitlines()[0] if str(e) else ''}") from None


def _describe(x) -> str:
    return f"{tuple(x.shape)} {x.dtype}" if hasattr(x, "shape") else repr(x)


def check(controller: Controller, gains, nominal, meas, ref, dt, n_joints: int, label: str = "controller",
          n_thrusters: int = 0):
    """ContractError (one line, starting with `label`) if `controller` breaks the contract
    on these example arguments (module notes); returns the abstract (τ, state)."""
    state0 = _trace(controller.init, f"{label}: init", gains, nominal, meas, ref)
    dt = jnp.asarray(dt, meas.state.nu.dtype)
    out = _trace(controller.step, f"{label}: step", gains, state0, nominal, meas, ref, dt)
    if not (isinstance(out, tuple) and len(out) == 2):
        raise ContractError(f"{label}: step {_where(controller.step)} must return (tau, state), "
                            f"got {type(out).__name__}")
    tau, state1 = out
    want = (controller.out_size(n_joints, n_thrusters),)
    if not hasattr(tau, "shape") or tuple(tau.shape) != want or not jnp.issubdtype(tau.dtype, jnp.floating):
        raise ContractError(f"{label}: step {_where(controller.step)} returned tau of shape {_describe(tau)}; "
                            f"a {controller.kind} controller returns {want} floats")
    p0, t0 = jax.tree_util.tree_flatten_with_path(state0)
    p1, t1 = jax.tree_util.tree_flatten_with_path(state1)
    if t0 != t1:
        k0 = {jax.tree_util.keystr(k) for k, _ in p0}
        k1 = {jax.tree_util.keystr(k) for k, _ in p1}
        diff = sorted(k0 ^ k1) or [f"{t0} vs {t1}"]
        raise ContractError(f"{label}: step {_where(controller.step)} returned a state whose tree differs from "
                            f"init's at state{diff[0]} (the state must keep its structure from step to step)")
    for (k, a), (_, b) in zip(p0, p1):
        if getattr(a, "shape", None) != getattr(b, "shape", None) or getattr(a, "dtype", None) != getattr(b, "dtype", None):
            raise ContractError(f"{label}: step {_where(controller.step)} changes state{jax.tree_util.keystr(k)} "
                                f"from {_describe(a)} (init) to {_describe(b)} (step)")
    return out
