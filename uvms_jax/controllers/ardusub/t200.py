"""Blue Robotics T200 thrust against ESC pulse width, 16 V (the BlueROV2's battery).

Data: Blue Robotics' T200 bench table as shipped in DUV-UV (edxmorgan/diff_uv,
usage/t200.csv, column "thrust 16V" [lbf] against "pwm 16V" [µs], 1100..1900 µs in 10 µs
steps) — the same file the preset's f_min = −40.03 N, f_max = +49.95 N and deadband come from
(docs/models.md §4.2). Thrust is read off by linear interpolation and converted with
1 lbf = 4.44822 N; the ESC's dead band (1480..1520 µs) reads 0 N. Outside 1100..1900 µs the
end values hold (the ESC saturates).

    f = t200_thrust(pwm)        # [N], pwm [µs], any shape
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

LBF = 4.44822                                     # N per lbf
PWM = np.arange(1100.0, 1901.0, 10.0)             # µs, 81 samples
THRUST_LBF = np.array([                           # "thrust 16V" column, lbf
    -9.00, -8.90, -8.70, -8.44, -8.23, -7.98, -7.59, -7.28, -7.02, -6.74,     # 1100..1190
    -6.41, -6.21, -5.97, -5.57, -5.21, -4.98, -4.80, -4.39, -4.15, -3.90,     # 1200..1290
    -3.62, -3.29, -2.94, -2.74, -2.47, -2.26, -2.00, -1.74, -1.53, -1.36,     # 1300..1390
    -1.15, -0.96, -0.78, -0.61, -0.42, -0.25, -0.12, -0.06, 0.00, 0.00,       # 1400..1490
    0.00, 0.00, 0.00, 0.13, 0.25, 0.41, 0.58, 0.77, 0.92, 1.15,               # 1500..1590
    1.40, 1.58, 1.86, 2.08, 2.43, 2.75, 3.07, 3.37, 3.70, 3.98,               # 1600..1690
    4.32, 4.62, 4.89, 5.32, 5.56, 5.94, 6.23, 6.66, 7.04, 7.39,               # 1700..1790
    7.60, 7.70, 8.33, 8.69, 8.83, 9.25, 9.65, 10.07, 10.59, 10.80,            # 1800..1890
    11.23,                                                                    # 1900
])
THRUST_N = THRUST_LBF * LBF


def t200_thrust(pwm):
    """Thrust [N] of a T200 at 16 V for an ESC pulse `pwm` [µs]: piecewise linear in the table
    (module notes), constant beyond its ends."""
    pwm = jnp.asarray(pwm)
    return jnp.interp(pwm, jnp.asarray(PWM, pwm.dtype), jnp.asarray(THRUST_N, pwm.dtype))
