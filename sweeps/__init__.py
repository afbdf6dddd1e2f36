"""The `uvms` commands (`sweeps.cli`) and their Python API (`from sweeps import api`).

Nothing is imported here, so that `python -m sweeps.cli` runs cli.py once."""
