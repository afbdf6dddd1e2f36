"""uvms_jax: differentiable batch dynamics of underwater vehicle-manipulator systems."""

from .types import Actuators, Arm, Current, Model, State, Vehicle, broadcast_model, dry, vehicle_mass_matrix
from .io import ModelError, PRESETS, DEFAULT_PRESET, load_preset, load_model_file, build_model
from .dynamics import bias_forces, forward_dynamics, inverse_dynamics, mass_matrix

__version__ = "0.1.0"
