"""A mission built from a model file starts at, and centres its joint references on, the
joint angles that file names (`Arm.q0`), whatever the model is called."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np

import uvms_jax as u
from sweeps.config import job as mission

MODEL = Path(__file__).parent / "models" / "phoenix_2link.toml"


def test_model_file_q0_is_the_missions(tmp_path):
    # the same file under a preset's name, with other initial joint angles: the old lookup by
    # name would have taken the preset's q0
    text = MODEL.read_text().replace('name = "phoenix_2link"', 'name = "phoenix_smart3s"')
    text = text.replace("q0 = 0\n", "q0 = 0.3\n", 1).replace("q0 = -0.7853981633974483", "q0 = -0.5")
    path = tmp_path / "mine.toml"
    path.write_text(text)
    model = u.load_model_file(path)
    assert model.name == "phoenix_smart3s"
    np.testing.assert_array_equal(np.asarray(model.arm.q0), [0.3, -0.5])
    m = mission.build(model, "S1", "pid", dtype=jnp.float32)
    np.testing.assert_array_equal(np.asarray(m.q0), np.float32([0.3, -0.5]))
    x0 = u.scenarios.initial_state(m.scenario, m.q0)
    np.testing.assert_array_equal(np.asarray(x0.q), np.float32([0.3, -0.5]))
    # a preset carries its own file's q0
    np.testing.assert_array_equal(np.asarray(u.load_preset("phoenix_smart3s").arm.q0),
                                  u.io.q0_of(u.io.preset_spec("phoenix_smart3s")))


def test_fast_compile_options_are_probed(monkeypatch):
    """The compile-bound programs' options: kept when this XLA compiles with them, dropped
    (no options) when it does not, and off with UVMS_DEFAULT_EMITTERS=1."""
    from sweeps.engine import compile_options as co
    assert co._probe({"xla_uvms_no_such_option": True}) == {}
    assert co._probe(co.FAST_CPU) == co.FAST_CPU          # this jaxlib (0.10) knows it: if not, the speed-up is gone
    monkeypatch.setattr(co, "_FAST", None)
    monkeypatch.setenv(co.ENV_DEFAULT, "1")
    assert co.fast() == {}
    monkeypatch.setattr(co, "_FAST", None)
    monkeypatch.delenv(co.ENV_DEFAULT)
    assert co.fast() == co.FAST_CPU
