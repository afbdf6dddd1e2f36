"""Progress lines of the commands' long phases: what runs, how long it took, whether its
program was compiled or came from the persistent compilation cache, and an ETA.

    progress = Progress(say)             # say: the command's print (None: --quiet, no lines)
    with progress.phase("compiling the tuning gradient", cache_hint()):
        ...          # '  compiling the tuning gradient (first run compiles; ...) ...', then on exit
                     # '  compiling the tuning gradient: done in 81.2 s (compiled in 78.0 s; cached for later runs)'
    for x in progress.first(items, "compiling the batch program"):   # the first item inside a phase
        ...
    eta = Eta(units=60)
    eta.tick()                           # after each step: '' until two steps ran, then 'ETA 312 s'

What a phase says about compiling is what JAX reports while it runs (`jax.monitoring`): the
XLA compilations it did, and for each whether the persistent cache (`sweeps/engine/cache.py`)
returned it or had it written. The longest one speaks for the phase: "loaded from the
compilation cache", "compiled in X s; cached for later runs", "compiled in X s; not cached"
(the cache was asked and kept nothing) or "compiled in X s" (the cache is off: `cache_hint`
says so on entry); a phase that compiled nothing (its programs already built in this
process) says nothing about it.
"""

from __future__ import annotations

import contextlib
import time

_BACKEND_COMPILE = "/jax/core/compile/backend_compile_duration"   # one compilation, cache look-up included
_HIT = "/jax/compilation_cache/cache_hits"                         # ... the cache returned it
_WRITE = "/jax/compilation_cache/cache_misses"                     # ... compiled and written to the cache
_ASKED = "/jax/compilation_cache/compile_requests_use_cache"       # ... the cache was asked
_OPEN: list = []                  # the phases open now, innermost last (their Compiles)
_LISTENING: list = []             # the listeners are registered (once per process)
_END = object()


class Compiles:
    """The XLA compilations of one phase: [(seconds, "hit" | "written" | "asked" | "uncached")]
    ("asked": the cache was on but neither returned nor kept the program)."""

    def __init__(self):
        self.done, self._state = [], "uncached"

    def event(self, name):
        self._state = {_HIT: "hit", _WRITE: "written", _ASKED: "asked"}.get(name, self._state)

    def compiled(self, seconds):
        self.done.append((seconds, self._state))
        self._state = "uncached"

    def note(self) -> str:
        """What the phase's compilations were, in words ('' when there were none)."""
        if not self.done:
            return ""
        longest = max(self.done)[1]
        seconds = sum(s for s, state in self.done if state != "hit")
        if longest == "hit":
            return "loaded from the compilation cache"
        if longest == "written":
            return f"compiled in {seconds:.1f} s; cached for later runs"
        if longest == "asked":
            return f"compiled in {seconds:.1f} s; not cached"
        return f"compiled in {seconds:.1f} s"                        # the cache is off (`cache_hint`)


def _on_event(event, **_):
    for c in _OPEN:
        c.event(event)


def _on_duration(event, duration, **_):
    if event == _BACKEND_COMPILE:
        for c in _OPEN:
            c.compiled(duration)


def _listen():
    if not _LISTENING:
        import jax.monitoring
        jax.monitoring.register_event_listener(_on_event)
        jax.monitoring.register_event_duration_secs_listener(_on_duration)
        _LISTENING.append(True)


def cache_hint() -> str:
    """What happens to a program compiled now: kept in the persistent cache or not."""
    import jax
    if jax.config.jax_enable_compilation_cache and jax.config.jax_compilation_cache_dir:
        return "first run compiles; later runs load it from the cache"
    return "the compilation cache is off"


class Progress:
    """Phase lines through `say` (a print-like function; None prints nothing)."""

    def __init__(self, say=None):
        self.say = say or (lambda *a: None)

    @contextlib.contextmanager
    def phase(self, what: str, note: str = ""):
        """'  WHAT (NOTE) ...' on entry; '  WHAT: done in S s (what it compiled)' on a normal exit."""
        _listen()
        self.say(f"  {what}" + (f" ({note})" if note else "") + " ...")
        compiles, t0 = Compiles(), time.perf_counter()
        _OPEN.append(compiles)
        try:
            yield compiles
        finally:
            _OPEN.remove(compiles)
        note = compiles.note()
        self.say(f"  {what}: done in {time.perf_counter() - t0:.1f} s" + (f" ({note})" if note else ""))

    def first(self, items, what: str, note: str = ""):
        """The items of an iterable, the first one (the one that compiles) taken inside a phase."""
        it = iter(items)
        with self.phase(what, note):
            head = next(it, _END)
        if head is not _END:
            yield head
            yield from it


class Eta:
    """The time left in a loop of `units` units of work (steps, rows), from its pace after the
    first `tick` (the first interval compiles); `limit_s` caps it (a time limit on the time
    after the first tick, s; None: none)."""

    def __init__(self, units: float, limit_s: float | None = None):
        self.left, self.limit_s = units, limit_s
        self.t_first, self.after = None, 0

    def tick(self, units: float = 1) -> str:
        """`units` more are done; 'ETA N s' from the second tick on, '' at the first."""
        now = time.perf_counter()
        self.left -= units
        if self.t_first is None:
            self.t_first = now
            return ""
        self.after += units
        spent = now - self.t_first
        eta = self.left * spent / self.after                       # units left x time per unit
        if self.limit_s is not None:
            eta = min(eta, max(self.limit_s - spent, 0.0))
        return f"ETA {eta:.0f} s"
