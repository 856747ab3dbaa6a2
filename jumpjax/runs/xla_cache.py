"""The persistent XLA compilation cache: a second run of the same configuration skips compiling.

The cache lives in a per-user directory (``$JUMPJAX_CACHE_DIR``, else
``$XDG_CACHE_HOME/jumpjax/xla``, else ``~/.cache/jumpjax/xla``); the CLIs print it and accept
``--cache-dir`` (``--cache-dir none`` turns it off).
"""

from __future__ import annotations

import os


def default_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.environ.get("JUMPJAX_CACHE_DIR") or os.path.join(base, "jumpjax", "xla")


def enable(path: str | None = None) -> str | None:
    """Points JAX's persistent compilation cache at ``path`` (default ``default_dir()``).

    Called in a process that has already chosen a cache (a notebook, a test session calling the
    CLIs' ``main``), the default keeps that choice instead of switching this process to the
    per-user directory. An explicit other ``path`` (or ``"none"``) does switch it: JAX reads its
    cache directory once, so its cache is reset too, else it silently stops using either.
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    current = jax.config.jax_compilation_cache_dir
    if path is None and current and jax.config.jax_enable_compilation_cache:
        return current
    path = default_dir() if path is None else path
    off = path.lower() == "none"
    if current and (off or os.path.abspath(path) != os.path.abspath(current)):
        compilation_cache.reset_cache()
    if off:
        jax.config.update("jax_compilation_cache_dir", None)
        return None
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return path


# XLA:CPU logs these at ERROR level on every load of a cached executable on some x86 hosts
# ("Target machine feature +prefer-no-gather is not supported on the host machine ... SIGILL"):
# the "features" are LLVM tuning hints recorded at compile time, and the executable is the
# host's own. A new user reads them as a failure, so the CLIs drop exactly these lines.
NATIVE_NOISE = ("cpu_aot_loader.cc", "Assume version compatibility. PjRt-IFRT does not track XLA executable versions")


# The filter's own process: it copies its stdin (the pipe behind fd 2) to its stdout (the original
# stderr), line by line, but for the lines that contain one of its arguments.
_FORWARDER = ("import os, sys\n"
              "patterns = [p.encode() for p in sys.argv[1:]]\n"
              "for line in sys.stdin.buffer:\n"
              "    if not any(p in line for p in patterns):\n"
              "        os.write(1, line)\n")


def quiet_native_noise(patterns=NATIVE_NOISE) -> None:
    """Filters the C++ log lines matching ``patterns`` out of file descriptor 2.

    Python's ``sys.stderr`` keeps writing to the original stream directly (tracebacks never pass
    through the filter); only native writes to fd 2 (XLA, absl) go through a pipe. Its reader is a
    small process, not a thread: it drains the pipe after this process ends, so that the last words
    of a native exit (XLA's "Unknown flag in XLA_FLAGS", then ``_exit(1)``; a crash) still reach
    the terminal. Call it before JAX starts its backend. No-op off POSIX.
    """
    import subprocess
    import sys

    if os.name != "posix" or getattr(quiet_native_noise, "_on", False) or sys.stderr is not sys.__stderr__:
        return  # off POSIX, already on, or stderr redirected in-process (pytest's capture, a notebook)
    original = os.dup(2)
    sys.stderr.flush()
    sys.stderr = os.fdopen(os.dup(original), "w", buffering=1, errors="backslashreplace")
    read, write = os.pipe()
    quiet_native_noise._forwarder = subprocess.Popen(  # noqa: SLF001 - kept so that it is not collected
        [sys.executable, "-I", "-S", "-c", _FORWARDER, *patterns], stdin=read, stdout=original)
    os.close(read)
    os.close(original)
    os.dup2(write, 2)
    os.close(write)
    quiet_native_noise._on = True
