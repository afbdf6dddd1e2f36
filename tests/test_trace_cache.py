"""Saved traces (`sweeps/engine/trace_cache.py`): a loaded program gives the jitted function's
outputs without tracing it again; a static field, a shape, the source or the key makes a new
trace; plugins and a cache that is off save nothing, a damaged file is traced again. Toy programs only
(a pytree with a static field in, a dict out): no mission compiles here."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sweeps.engine import trace_cache, tuning_programs


@jax.tree_util.register_dataclass
@dataclasses.dataclass
class Box:
    x: jax.Array
    y: jax.Array
    order: int = dataclasses.field(metadata={"static": True}, default=2)


TRACES = []


def program(box, scale):
    TRACES.append(box.order)                        # runs at trace time only
    z = box.x ** box.order + jnp.sin(box.y)
    return {"z": z * scale, "sum": jnp.sum(z)}


def args(order=2, n=3):
    return Box(jnp.arange(n, dtype=jnp.float32), jnp.ones(n, jnp.float32), order), jnp.float32(1.5)


@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.setattr(trace_cache, "directory", lambda: tmp_path)
    TRACES.clear()
    return tmp_path


def saved(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("trace-"))


def test_a_loaded_trace_gives_the_jitted_outputs_without_tracing(folder):
    want = jax.jit(program)(*args())
    TRACES.clear()
    first = trace_cache.compiled(program, args(), key=("toy",))
    assert TRACES == [2] and len(saved(folder)) == 1            # traced once, saved
    second = trace_cache.compiled(program, args(), key=("toy",))
    assert TRACES == [2]                                        # loaded: not traced again
    for exe in (first, second):
        got = exe(*args())
        assert sorted(got) == ["sum", "z"]
        for k in got:
            np.testing.assert_array_equal(np.asarray(got[k]), np.asarray(want[k]))


def test_static_fields_shapes_keys_and_the_source_make_new_traces(folder, monkeypatch):
    trace_cache.compiled(program, args(), key=("toy",))
    trace_cache.compiled(program, args(order=3), key=("toy",))   # a static field
    trace_cache.compiled(program, args(n=4), key=("toy",))       # a shape
    trace_cache.compiled(program, args(), key=("other",))        # the program's key
    monkeypatch.setattr(trace_cache, "_SOURCE", "edited")        # the project's source
    trace_cache.compiled(program, args(), key=("toy",))
    assert TRACES == [2, 3, 2, 2, 2] and len(saved(folder)) == 5
    got = trace_cache.compiled(program, args(order=3), key=("toy",))(*args(order=3))
    np.testing.assert_array_equal(np.asarray(got["z"]), np.asarray(jax.jit(program)(*args(order=3))["z"]))


def test_no_key_or_no_cache_saves_nothing(folder, monkeypatch):
    want = np.asarray(jax.jit(program)(*args())["z"])
    got = trace_cache.compiled(program, args(), key=None)(*args())
    assert saved(folder) == []
    np.testing.assert_array_equal(np.asarray(got["z"]), want)
    monkeypatch.setattr(trace_cache, "directory", lambda: None)
    trace_cache.compiled(program, args(), key=("toy",))
    assert saved(folder) == []


def test_a_damaged_trace_is_traced_again_and_replaced(folder):
    trace_cache.compiled(program, args(), key=("toy",))
    (path,) = [folder / n for n in saved(folder)]
    path.write_bytes(b"not a trace")
    got = trace_cache.compiled(program, args(), key=("toy",))(*args())
    assert TRACES == [2, 2]
    np.testing.assert_array_equal(np.asarray(got["sum"]), np.asarray(jax.jit(program)(*args())["sum"]))
    trace_cache.compiled(program, args(), key=("toy",))
    assert TRACES == [2, 2]                                     # the replacement loads


def test_a_jitted_function_with_compiler_options_is_saved_from_its_wrapped_function(folder):
    jitted = jax.jit(program, compiler_options={})
    got = trace_cache.compiled(jitted, args(), key=("toy",), compiler_options={})(*args())
    assert len(saved(folder)) == 1
    np.testing.assert_array_equal(np.asarray(got["z"]), np.asarray(jitted(*args())["z"]))


class _Mission:
    def __init__(self, source):
        self.controller_source = source


def test_programs_of_plugin_controllers_keep_no_trace(monkeypatch):
    monkeypatch.setattr(tuning_programs, "_PROGRAMS", {})
    built_in = tuning_programs._prepared(("k", 1), [_Mission("built-in")], lambda: jax.jit(program), None)
    plugin = tuning_programs._prepared(("k", 2), [_Mission("built-in"), _Mission("my_ctrl.py:Mine")],
                                       lambda: jax.jit(program), None)
    assert built_in.saved == ("k", 1) and plugin.saved is None
