"""A cascaded PID for the vehicle, written as a user's controller file (docs/controllers.md).

    outer loop (pose -> velocity):   ν_c = ν_d + K_pos ∘ e,        e = [Qᵀ (p_d − p); ε̃]
    inner loop (velocity -> force):  ν_e = ν_c − ν
                                     I   = clip(I + ν_e dt, −i_max, i_max)
                                     τ_v = m̂ ∘ (K_vel ∘ ν_e + K_i ∘ I),   m̂ = diag(M̂)

e is the body-frame pose error every built-in uses (position error rotated into the body
frame, and the quaternion attitude error ε̃ ≈ half the rotation vector); scaling the inner
loop by the nominal inertia m̂ makes its gains bandwidths [1/s], the same numbers for a
100 kg ROV and a 5 t work-class vehicle. The integrator holds the weight-buoyancy offset; its
limit i_max keeps it from winding up while the thrusters saturate.

Run it:

    uvms simulate --controller docs/examples/controllers/cascade_pid.py:controller --scenario S1
    uvms tune --controller docs/examples/controllers/cascade_pid.py:controller --free K_pos,K_vel,K_i
"""

import jax.numpy as jnp

from uvms_jax.controllers import Controller, Gain, GainSpec
from uvms_jax.controllers.common import pose_error

SPEC = GainSpec((
    Gain("K_pos", "axis", (0.5, 0.5, 0.5, 1.0, 1.0, 1.0), lower=0.0, upper=20.0, unit="1/s",
         doc="outer loop: commanded velocity per unit pose error"),
    Gain("K_vel", "axis", 2.0, lower=0.0, upper=100.0, unit="1/s",
         doc="inner loop: acceleration per unit velocity error (times the nominal inertia)"),
    Gain("K_i", "axis", 0.5, lower=0.0, upper=100.0, unit="1/s^2",
         doc="inner loop: integral gain (times the nominal inertia)"),
    Gain("i_max", "scalar", 0.5, lower=0.0, upper=10.0, unit="m/s, rad/s", scale="linear", tuned=False,
         doc="integrator limit: |I| <= i_max per axis"),
))


def init(gains, nominal, meas, ref):
    """The controller's state: the inner loop's integral I (6,)."""
    return {"integral": jnp.zeros_like(meas.state.nu)}


def step(gains, state, nominal, meas, ref, dt):
    """τ_v (6,) [N, N m] and the new state (module notes)."""
    x = meas.state
    e, _ = pose_error(x, ref)                                       # e = [Qᵀ(p_d − p); ε̃]
    nu_c = ref.nu + gains.K_pos * e                                 # ν_c = ν_d + K_pos e
    nu_e = nu_c - x.nu                                              # ν_e = ν_c − ν
    integral = jnp.clip(state["integral"] + nu_e * dt, -gains.i_max, gains.i_max)
    m_hat = jnp.diagonal(nominal.M_hat)                             # m̂ = diag(M̂)
    tau = m_hat * (gains.K_vel * nu_e + gains.K_i * integral)       # τ_v = m̂ (K_vel ν_e + K_i I)
    return tau, {"integral": integral}


controller = Controller(init, step, spec=SPEC, kind="vehicle", name="cascade_pid",
                        doc="cascaded pose -> velocity PID with an integrator limit")
