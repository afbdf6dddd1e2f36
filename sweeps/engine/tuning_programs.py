"""The compiled programs of `uvms tune`, built once per tuning structure in the process.

    step_fn = step(missions, tuning, opt, opt_settings(cfg), mode, checkpoint)   # gradient.make_step
    step_fn.start(*example_args)        # compile it in a background thread (XLA compiles outside the GIL)
    step_fn.ready(*example_args)        # True once that compile is done
    multi   = step(..., multi=True)                                          # make_multistep
    loss_fn = loss(missions, tuning)                                        # gradient.make_loss
    batch   = batch_loss(missions, tuning)                                  # baselines.make_batch_loss
    fn      = holdout(mission, problem)                                     # jit(evaluate(problem, ·))

A program closes over the Python structure of the tuning problem (the controllers and
planners, the gain space with its starting values, the objective's settings, the optimiser's
settings); every number of the model, the scenario, the seeds and the sensors is an argument,
and jit retraces by itself when their shapes or static fields change. So two runs in one
process that differ only in those numbers (a notebook tuning twice, the Pareto points, the
tests) share one compiled program, as `sweeps/engine/mission.py` does for missions. The key
names the controllers by their `Mission.controller_name` (controllers and planners hold no
numbers: `mission.runner` relies on the same). The step, loss and held-out programs are
compile-bound (`compile_options.fast`); CMA-ES's population program runs long batches and
keeps XLA's defaults. Benchmarks that count compilation run each
method in a fresh process (benchmarks/tune_clock.py).

Every program is `Prepared`: compiled ahead of time per argument shape (`jit(...).lower(
...).compile()`), which `start` can do in a background thread while the main thread compiles
and evaluates something else (the starting loss); a call waits for that compile, then runs
the compiled executable. The results are those of the jitted function (the same program).
With the persistent cache on, a program of built-in controllers also keeps its trace on disk
(`trace_cache.py`), so that a second run loads the lowered program instead of tracing it."""

from __future__ import annotations

import dataclasses

import numpy as np

from .compile_options import fast
from .mission import sensor_structure

_PROGRAMS: dict = {}


def _avals(args) -> tuple:
    """The shapes, dtypes and weak types of a call's arguments, and their tree: a compiled
    executable's key."""
    import jax
    leaves, tree = jax.tree_util.tree_flatten(args)
    return tree, tuple((tuple(np.shape(x)), str(getattr(x, "dtype", np.asarray(x).dtype)),
                        bool(getattr(x, "weak_type", False))) for x in leaves)


class Prepared:
    """A jitted function compiled ahead of time per argument shape (module notes)."""

    def __init__(self, jitted, saved=None, compiler_options: dict | None = None):
        """`saved`: the key of its trace on disk (`trace_cache`; None: traced every run);
        `compiler_options`: those `jitted` was made with."""
        self.jitted, self.saved, self.options = jitted, saved, compiler_options
        self._compiled: dict = {}
        self._pending: dict = {}

    def _compile(self, args):
        if self.saved is None:
            return self.jitted.lower(*args).compile()
        from .trace_cache import compiled
        return compiled(self.jitted, args, self.saved, self.options)

    def start(self, *args):
        """Compile for these arguments (arrays or jax.ShapeDtypeStruct) in a background thread;
        returns at once. A later call with arguments of these shapes waits for it."""
        import concurrent.futures
        import threading
        key = _avals(args)
        if key in self._compiled or key in self._pending:
            return
        fut = concurrent.futures.Future()

        def work():
            try:
                fut.set_result(self._compile(args))
            except BaseException as e:          # handed to the call that waits for it
                fut.set_exception(e)
        # a daemon thread: a command that stops on an error before its first step exits at once
        threading.Thread(target=work, name="uvms-compile", daemon=True).start()
        self._pending[key] = fut

    def ready(self, *args) -> bool:
        """Whether the executable for arguments of these shapes is compiled (by `start` or a
        call); False while a background compile runs or before any."""
        key = _avals(args)
        return key in self._compiled or (key in self._pending and self._pending[key].done())

    def compiled(self, *args):
        """The executable for these arguments (compiled now, or the background compile's)."""
        key = _avals(args)
        if key not in self._compiled:
            fut = self._pending.pop(key, None)
            self._compiled[key] = fut.result() if fut is not None else self._compile(args)
        return self._compiled[key]

    def __call__(self, *args):
        return self.compiled(*args)(*args)


def structure(missions, tuning) -> tuple:
    """What of (missions, Tuning) a compiled tuning program closes over, as a hashable key."""
    import jax
    space = tuning.space
    leaves, tree = jax.tree_util.tree_flatten(space.initial)
    initial = tuple((np.asarray(x).dtype.str, np.shape(x), np.asarray(x).tobytes()) for x in leaves)
    plants = tuple((m.controller_name, m.planner is not None, sensor_structure(m.sensors, m.scenario.dt))
                   for m in missions)
    settings = dataclasses.replace(tuning.objective, weights=(1.0,) * 8)    # the weights are an argument
    return plants, tree, initial, repr(space.groups), space.names, settings, tuning.certified


def _get(key, build):
    if key not in _PROGRAMS:
        _PROGRAMS[key] = build()
    return _PROGRAMS[key]


def _prepared(key, missions, make, options):
    """The `Prepared` program `make()` (a jitted function, made with `options`) under `key`,
    its trace kept on disk where every controller is built-in (`trace_cache` notes)."""
    saved = key if all(m.controller_source == "built-in" for m in missions) else None
    return _get(key, lambda: Prepared(make(), saved, options))


def opt_settings(cfg) -> tuple:
    """The arguments of `gradient.optimizer` in a tune run's settings (part of its step's key)."""
    return tuple(cfg[k] for k in ("lr", "steps", "optimizer", "schedule", "clip"))


def step(missions, tuning, opt, settings: tuple, mode: str, checkpoint: int, multi: bool = False):
    """`gradient.make_step(tuning, opt, mode, checkpoint)`, or with `multi` its multi-start
    form `gradient.make_multistep`; `settings` the arguments `opt` was made from
    (`opt_settings`), part of the key."""
    from tuning import gradient
    make = gradient.make_multistep if multi else gradient.make_step
    key = ("multistep" if multi else "step", structure(missions, tuning), tuple(settings), mode, int(checkpoint))
    return _prepared(key, missions, lambda: make(tuning, opt, mode, checkpoint, compiler_options=fast()), fast())


def loss(missions, tuning):
    """`gradient.make_loss(tuning)`: the smooth loss alone."""
    from tuning import gradient
    return _prepared(("loss", structure(missions, tuning)), missions,
                     lambda: gradient.make_loss(tuning, compiler_options=fast()), fast())


def batch_loss(missions, tuning):
    """`baselines.make_batch_loss(tuning)`: the loss of a population (vmap over θ)."""
    from tuning import baselines
    return _prepared(("batch_loss", structure(missions, tuning)), missions, lambda: baselines.make_batch_loss(tuning),
                     None)


def holdout(mission, prob):
    """jit((gain sets, data) -> (J, diverged)) of `tuning.evaluate.evaluate` for one problem."""
    import jax
    from tuning.evaluate import evaluate
    key = ("holdout", mission.controller_name, mission.planner is not None,
           sensor_structure(mission.sensors, mission.scenario.dt))
    return _prepared(key, [mission], lambda: jax.jit(lambda v, d: evaluate(prob, v, d), compiler_options=fast()),
                     fast())
