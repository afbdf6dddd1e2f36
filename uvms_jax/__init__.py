"""uvms_jax: differentiable batch dynamics of underwater vehicle-manipulator systems."""

from .types import (Actuators, Arm, Current, Model, State, Vehicle, broadcast_model, cast, dry,
                    vehicle_mass_matrix)
from .urdf import load_urdf, export_urdf
from .io import ModelError, PRESETS, DEFAULT_PRESET, load_preset, load_model_file, build_model
from .dynamics import bias_forces, forward_dynamics, inverse_dynamics, mass_matrix

__version__ = "0.1.0"
from .integrators import rk4_step, euler_step, step, rollout, state_derivative
from .actuators import saturate, saturate_smooth
