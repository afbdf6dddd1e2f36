"""uvms_jax: differentiable batch dynamics of underwater vehicle-manipulator systems.

The pure library layer: model, dynamics, integrators, controllers, scenarios, metrics
and rollout. It never calls `jax.jit`, never reads config files (except model files
through `io`/`urdf`) and never turns on float64.
"""

from .types import (Actuators, Arm, Current, Model, State, Vehicle, broadcast_model, cast, dry,
                    vehicle_mass_matrix)
from .io import DEFAULT_PRESET, PRESETS, ModelError, build_model, load_model_file, load_preset
from .urdf import load_urdf
from .urdf_export import export_urdf
from .dynamics import bias_forces, forward_dynamics, inverse_dynamics, mass_matrix
from .actuators import saturate, saturate_smooth
from .integrators import euler_step, rk2_step, rk4_step, state_derivative, step
from . import controllers, frames, ik, kinematics, metrics, missions, paths, scenarios
from .rollout import Planner, Trajectory, simulate

__version__ = "0.1.0"
