"""Tests run in float64 (the validation path); test_float32.py checks the fast path."""
import jax

jax.config.update("jax_enable_x64", True)
