"""Controllers as `(init, step)` pairs; see `base`."""

from .base import Controller, Measurement, Nominal, Reference
