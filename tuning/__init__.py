"""Gradient tuning of controller gains (the middle layer: uses `uvms_jax`, used by `sweeps`).

    params.py     GainSpace: unconstrained θ <-> positive diagonal gains (log / softplus,
                  bounds, ties: axis | block | identity | fixed | explicit labels)
    objective.py  Objective, Tuning: weighted smooth J's over seeds and scenarios (mean or
                  CVaR) + a smooth hinge on the stability margins and r*
    gradient.py   optax optimiser, value-and-grad + update in one jit (reverse mode with
                  jax.checkpoint, or forward mode), the loop with early stop, NaN guard,
                  checkpoint / resume
    baselines.py  random search and CMA-ES (the `cmaes` package) on the same loss and budget
    evaluate.py   exact J's of B gain sets x S seeds (held-out reports)

`uvms tune` (sweeps/commands/tune.py) is the command line over these.
"""
