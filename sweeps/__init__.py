"""The `uvms` commands (`sweeps.cli`) and their Python API (`sweeps.api`)."""

from . import api  # noqa: F401  (the public API of the notebooks and the README)
