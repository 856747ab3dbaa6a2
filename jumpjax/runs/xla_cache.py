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
    """Points JAX's persistent compilation cache at ``path`` (default ``default_dir()``)."""
    import jax

    path = default_dir() if path is None else path
    if path.lower() == "none":
        return None
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return path
