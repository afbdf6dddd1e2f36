"""Tests run in float64 (the validation path); test_float32.py checks the fast path.

The commands that tests call in process (`sweeps.cli.main`) switch the persistent
compilation cache on by default; the suite turns it off for its own process
(UVMS_NO_CACHE=1): one long process that compiles hundreds of programs and loads others
back from disk crashed once inside XLA's deserialization (jaxlib 0.10.2), and a test run
must not depend on the user's cache. Subprocess tests (tests/test_cache.py,
tests/test_sweep.py) give each child its own cache directory."""
import os

import jax

jax.config.update("jax_enable_x64", True)
os.environ["UVMS_NO_CACHE"] = "1"
