"""The persistent XLA cache: where it lives, and that calling a CLI in-process keeps the caller's."""

import os
import subprocess
import sys

import jax
import pytest

from jumpjax.runs import xla_cache

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_default_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("JUMPJAX_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert xla_cache.default_dir() == str(tmp_path / "xdg" / "jumpjax" / "xla")
    monkeypatch.setenv("JUMPJAX_CACHE_DIR", str(tmp_path / "mine"))
    assert xla_cache.default_dir() == str(tmp_path / "mine")


def test_a_cli_called_in_process_keeps_the_callers_cache(monkeypatch, tmp_path, capsys):
    """The test session (conftest.py) chose a cache; train.py's and eval.py's ``main``, called here,
    must leave it, not move this process to the per-user directory (JAX then used neither)."""
    import eval as eval_cli
    import train as train_cli

    chosen = jax.config.jax_compilation_cache_dir
    assert chosen  # conftest.py's
    monkeypatch.setenv("JUMPJAX_CACHE_DIR", str(tmp_path / "elsewhere"))
    monkeypatch.setattr(xla_cache, "quiet_native_noise", lambda *a: None)  # keeps sys.stderr capturable
    assert xla_cache.enable() == chosen
    assert train_cli.main(["--set", "td3.lrr=1e-4", "--run-dir", str(tmp_path / "x")]) == 2
    assert eval_cli.main([str(tmp_path / "no-such-run"), "--out", str(tmp_path / "out")]) == 2
    assert f"XLA compilation cache: {chosen}" in capsys.readouterr().out
    assert jax.config.jax_compilation_cache_dir == chosen and not (tmp_path / "elsewhere").exists()


SWITCH = """
import os, sys, jax, jax.numpy as jnp
from jumpjax.runs import xla_cache
a, b = sys.argv[1:3]
x = jnp.ones((8, 8))
def compile_(f):
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.jit(f).lower(x).compile()
    return [len(os.listdir(d)) if os.path.isdir(d) else 0 for d in (a, b)]
print(*compile_(lambda x: jnp.sin(x) @ x) if xla_cache.enable(a) == a else "-")
print(*compile_(lambda x: jnp.cos(x) @ x) if xla_cache.enable(b) == b else "-")
print(*compile_(lambda x: jnp.tan(x) @ x) if xla_cache.enable("none") is None else "-")
"""


def test_an_explicit_other_directory_or_none_switches_the_process(tmp_path):
    """JAX reads its cache directory once: switching it needs a reset, else the second compile is
    written nowhere. Run apart, since it changes this process's cache."""
    out = subprocess.run([sys.executable, "-c", SWITCH, str(tmp_path / "a"), str(tmp_path / "b")],
                         env=dict(os.environ, PYTHONPATH=ROOT), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    in_a, in_b, after_none = (line.split() for line in out.stdout.splitlines())
    assert in_a == ["1", "0"] and in_b == ["1", "1"] and after_none == ["1", "1"], out.stdout


NOISY = """
import os, sys
from jumpjax.runs import xla_cache
xla_cache.quiet_native_noise(("harmless noise",))
os.write(2, b"harmless noise from C++\\n")
os.write(2, b"F parse_flags_from_env.cc] Unknown flag in XLA_FLAGS: --xla_bogus\\n")
print("python's own stderr", file=sys.stderr, flush=True)
os._exit(3)  # what XLA's fatal flag error does: the process ends without running Python's exit
"""


def test_native_noise_is_filtered_and_a_native_exit_still_shows_its_last_line():
    """The filter drops exactly its patterns' lines from fd 2, keeps Python's stderr, and forwards a
    native line written just before ``_exit`` (its reader is a process that outlives this one)."""
    run = subprocess.run([sys.executable, "-c", NOISY], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert run.returncode == 3
    assert "Unknown flag in XLA_FLAGS: --xla_bogus" in run.stderr and "python's own stderr" in run.stderr
    assert "harmless noise" not in run.stderr


def test_train_py_with_an_unknown_xla_flag_says_so(tmp_path):
    env = dict(os.environ, XLA_FLAGS="--xla_no_such_flag_at_all=1", JAX_PLATFORMS="cpu")
    run = subprocess.run([sys.executable, "train.py", "--preset", "tiny", "--cache-dir", "none", "--no-progress",
                          "--run-dir", str(tmp_path / "run")],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert run.returncode != 0
    assert "Unknown flag in XLA_FLAGS: --xla_no_such_flag_at_all=1" in run.stderr
