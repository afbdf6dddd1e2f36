"""XLA compiler options of the compile-bound programs: one mission, `uvms table`, tuning.

    jax.jit(fn, compiler_options=compile_options.fast())

On the CPU, `fast()` turns XLA's MLIR fusion emitters off (`xla_cpu_use_fusion_emitters`),
so that every fused loop is emitted by XLA's older LLVM IR emitters. Per program, float32,
default preset, no cache, one device of the 2-core CPU (`python benchmarks/compile_cost.py
--default-emitters`, then without; the gradient's range over five and three runs):

    program                                   compile [s]          speed after compilation
    tuning gradient, S2 10 s, 8 seeds         47-65 -> 36-39       the same within 4 %
    S2 mission, 50 s                           4.4 -> 2.9          the same (4 % faster)
    S3 mission, 50 s                          10.2 -> 7.0          the same (5 % faster)
    `uvms table`, 37 lanes                    14.4 -> 13.3         1-8 % slower
    sweep engine, 256 x 4 lanes               21.2 -> 15.6         9 % slower
    open-loop plant, batch 1024               14.7 -> 10.6         39 % slower

(the last two with XLA_FLAGS=--xla_cpu_use_fusion_emitters=false, on every program).
So it is used where the user waits for the compiler (a mission, the table, the tuning
step, loss and held-out programs) and not where a long batched run dominates (sweeps,
Monte Carlo, CMA-ES's population program, `uvms bench`). The numbers differ from the
default emitters' in the last bits of float32 (another compiled program, not another
method). An XLA that does not know the option (older or newer jaxlib, another backend)
gets no options: `fast()` compiles a one-line program with it once per process and keeps
what compiled. `UVMS_DEFAULT_EMITTERS=1` in the environment keeps XLA's defaults everywhere
(to compare, or to step around a compiler bug).
"""

from __future__ import annotations

import os

ENV_DEFAULT = "UVMS_DEFAULT_EMITTERS"
FAST_CPU = {"xla_cpu_use_fusion_emitters": False}

_FAST: dict | None = None


def fast() -> dict:
    """The compiler options of a compile-bound program (a copy; {} where they do not apply)."""
    global _FAST
    if _FAST is None:
        off = os.environ.get(ENV_DEFAULT, "").strip().lower() not in ("", "0", "false", "no", "off")
        _FAST = {} if off else _probe(FAST_CPU)
    return dict(_FAST)


def _probe(options: dict) -> dict:
    """`options` if this process's XLA compiles a trivial program with them, else {}."""
    import jax
    if jax.default_backend() != "cpu":
        return {}
    try:
        jax.jit(lambda x: x + 1, compiler_options=options).lower(1.0).compile()
    except Exception:          # an unknown option is an XLA error (JaxRuntimeError, or older: ValueError)
        return {}
    return dict(options)
