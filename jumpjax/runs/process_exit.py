"""Ending a command-line process without the interpreter's teardown.

When ``train.py`` or ``eval.py`` returns from ``main``, every file it wrote is closed and every
thread it started has ended. What is left at exit is teardown: JAX's exit hook drops its caches
and backends, then the interpreter destroys its modules' objects and, under them, XLA's clients,
compiled programs and device buffers, one by one. On 2 CPU cores that took 0.6-0.9 s after a tiny
run, and 1.3-2.5 s on H100s and H200s after a 100k-episode one (0.5-0.6 s with ``exit_now``,
BENCHMARKS.md): time the user waits for nothing, since the operating system frees all of it at
once when the process ends.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading


def _drop_jax_teardown() -> None:
    """Unregisters JAX's exit hook, which only frees memory (its caches and backends) and shuts down
    a multi-process ``jax.distributed`` run, which is then left in place."""
    api = sys.modules.get("jax._src.api")
    clean_up = getattr(api, "clean_up", None)
    distributed = sys.modules.get("jax._src.distributed")
    state = getattr(distributed, "global_state", None)
    if clean_up is not None and getattr(state, "client", None) is None:
        atexit.unregister(clean_up)


def exit_now(code: int | None = 0) -> None:
    """Ends the process with ``code`` (``sys.exit``'s meaning: None is 0) once the other atexit
    handlers have run and Python's standard streams are flushed, skipping the interpreter's
    finalisation. If a non-daemon thread is still running, whose work a normal exit would wait
    for, it exits normally instead."""
    if any(t.is_alive() and not t.daemon for t in threading.enumerate() if t is not threading.main_thread()):
        sys.exit(code)
    if code is None:
        code = 0
    elif not isinstance(code, int):
        print(code, file=sys.stderr)  # sys.exit's message form
        code = 1
    _drop_jax_teardown()
    atexit._run_exitfuncs()  # noqa: SLF001 - the handlers a normal exit would run
    for stream in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass
    os._exit(code)
