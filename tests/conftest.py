"""Tests run in float64 (the validation path); test_float32.py checks the fast path.

Every program compiled in the session goes through the persistent compilation cache
(`sweeps.cache`), at $UVMS_TEST_CACHE (default ~/.cache/uvms-jax-tests, never the user's
own cache): identical programs built by different tests compile once, and a later run of
the suite loads them. The suite is sized to pass its time budget with an empty cache."""
import os
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      os.environ.get("UVMS_TEST_CACHE", str(Path.home() / ".cache" / "uvms-jax-tests")))
from sweeps import cache  # noqa: E402

cache.configure()

TEST_MODEL = str(Path(__file__).parent / "models" / "phoenix_2link.toml")
