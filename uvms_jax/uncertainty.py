"""Perturbing a model: one Monte Carlo draw of mass, added mass, damping, COM/COB, payload
and actuator lag.

    model_k = perturb(model, {"mass_scale": 1.03, "com_shift": [0.0, 0.0, 0.004], "payload": 5.0})

Scales multiply every mass and rigid inertia (vehicle and links; weight with it), the added
mass, and the vehicle's damping and the links' drag; shifts move the vehicle's COM/COB in its
body frame [m]; a payload [kg] is a point mass at the tool point folded into the last link
(parallel-axis theorem); time_constant_scale multiplies every actuator time constant (the
vehicle's thrusters or wrench components and the joint motors). Pure JAX: vmap it over the draws.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp


def perturb(model, v):
    """The model with one draw `v` ({name: scalar}; com_shift, cob_shift: scalar or (3,),
    a vehicle-frame offset) applied; pure JAX (vmappable)."""
    veh, arm = model.vehicle, model.arm
    ms = v.get("mass_scale", 1.0)
    am = v.get("added_mass_scale", 1.0)
    ds = v.get("damping_scale", 1.0)
    veh = dataclasses.replace(
        veh, mass=veh.mass * ms, inertia=veh.inertia * ms, weight=veh.weight * ms,
        added_mass=veh.added_mass * am, damping_linear=veh.damping_linear * ds,
        damping_quadratic=veh.damping_quadratic * ds,
        com=veh.com + jnp.broadcast_to(jnp.asarray(v.get("com_shift", 0.0), veh.com.dtype), (3,)),
        cob=veh.cob + jnp.broadcast_to(jnp.asarray(v.get("cob_shift", 0.0), veh.cob.dtype), (3,)))
    mass = arm.mass * ms
    inertia = arm.inertia * ms
    com = arm.com
    if model.n_joints and "payload" in v:
        # a point payload at the tool point, folded into the last link (parallel axes)
        mp = v["payload"]
        m_last, c_last = mass[-1], com[-1]
        r = arm.tool_p
        m_new = m_last + mp
        c_new = (m_last * c_last + mp * r) / m_new
        def pa(m, d):     # point-mass inertia about a point at offset d: m (|d|² I − d dᵀ)
            return m * (jnp.dot(d, d) * jnp.eye(3, dtype=d.dtype) - jnp.outer(d, d))
        I_new = inertia[-1] + pa(m_last, c_last - c_new) + pa(mp, r - c_new)
        mass, com, inertia = mass.at[-1].set(m_new), com.at[-1].set(c_new), inertia.at[-1].set(I_new)
    arm = dataclasses.replace(arm, mass=mass, inertia=inertia, com=com, added_mass=arm.added_mass * am,
                              drag_linear=arm.drag_linear * ds, drag_quadratic=arm.drag_quadratic * ds,
                              drag_quadratic_norm=arm.drag_quadratic_norm * ds)
    act = model.actuators
    if "time_constant_scale" in v:
        ts = v["time_constant_scale"]
        act = dataclasses.replace(act, time_constant=act.time_constant * ts,
                                  motor_time_constant=act.motor_time_constant * ts)
    return dataclasses.replace(model, vehicle=veh, arm=arm, actuators=act)


def perturb_plant(model, sensors, v):
    """(model, sensors) of one draw v: `perturb(model, v)`, and with sensors every noise and
    bias σ × v["sensor_noise_scale"] when v has it (`sensors.scaled`); v None: both as given."""
    if v is None:
        return model, sensors
    if sensors is not None and "sensor_noise_scale" in v:
        from .sensors import scaled
        sensors = scaled(sensors, v["sensor_noise_scale"])
    return perturb(model, v), sensors
