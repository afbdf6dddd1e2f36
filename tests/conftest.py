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


GOLDEN = os.path.join(os.path.dirname(__file__), "golden")


def check_golden(name, path, drop_columns=()):
    """The file at `path` equals tests/golden/NAME byte for byte (CSV columns named in
    `drop_columns`, e.g. wall times, left out of the comparison): outputs that a refactoring
    must not change (fixed seeds, float64, this machine's XLA). UVMS_WRITE_GOLDEN=1 rewrites
    the golden copy instead: do that only for a change that is meant to move the numbers, and
    say why in the commit."""
    import shutil
    golden = os.path.join(GOLDEN, name)
    if os.environ.get("UVMS_WRITE_GOLDEN") == "1":
        os.makedirs(GOLDEN, exist_ok=True)
        shutil.copyfile(path, golden)
        return

    def text(f):
        with open(f, "rb") as fh:
            data = fh.read()
        if not drop_columns:
            return data
        lines = [l.split(",") for l in data.decode().splitlines()]
        keep = [i for i, c in enumerate(lines[0]) if c not in drop_columns]
        return "\n".join(",".join(l[i] for i in keep) for l in lines).encode()
    assert text(path) == text(golden), f"{path} differs from tests/golden/{name}"
