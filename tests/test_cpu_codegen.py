"""jumpjax's XLA:CPU flag: the older fusion emitters, set at import unless the user chose."""

import os
import subprocess
import sys

from jumpjax.runs import cpu_codegen, determinism

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_named_finds_the_flag_at_any_value_and_nothing_else():
    assert cpu_codegen.named("--xla_cpu_use_fusion_emitters=true")
    assert cpu_codegen.named("--xla_force_host_platform_device_count=2 xla_cpu_use_fusion_emitters=false")
    assert not cpu_codegen.named("--xla_cpu_use_fusion_emitters_v2=true --xla_gpu_deterministic_ops=true")
    assert not cpu_codegen.named("")


def test_apply_adds_the_flag_once_keeps_the_users_choice_and_waits_for_no_started_backend(monkeypatch):
    monkeypatch.setattr(determinism, "backend_started", lambda: False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    assert cpu_codegen.apply()
    assert os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=2 --xla_cpu_use_fusion_emitters=false"
    assert not cpu_codegen.apply()  # already there: not twice
    assert os.environ["XLA_FLAGS"].count("fusion_emitters") == 1
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=true")  # the user's choice stays
    assert not cpu_codegen.apply() and os.environ["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=true"
    monkeypatch.delenv("XLA_FLAGS")
    monkeypatch.setattr(determinism, "backend_started", lambda: True)  # too late to matter: untouched
    assert not cpu_codegen.apply() and "XLA_FLAGS" not in os.environ


def test_no_flag_for_a_jaxlib_whose_xla_dropped_it(monkeypatch):
    """jaxlib 0.11.2's XLA aborts on the unknown flag (the GPU image): from 0.10 on it is not set."""
    assert cpu_codegen.known_to("0.9.2") and cpu_codegen.known_to("0.4.35")
    assert not any(cpu_codegen.known_to(v) for v in ("0.10.0", "0.11.2", "1.0.0", None, "", "dev"))
    monkeypatch.setattr(determinism, "backend_started", lambda: False)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    monkeypatch.setattr(cpu_codegen, "_jaxlib_version", lambda: "0.11.2")
    assert not cpu_codegen.apply() and "XLA_FLAGS" not in os.environ
    monkeypatch.setattr(cpu_codegen, "_jaxlib_version", lambda: "0.9.2")
    assert cpu_codegen.apply() and os.environ["XLA_FLAGS"] == cpu_codegen.FLAG


def _flags_after_import(xla_flags):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    code = "import os, jumpjax; print(os.environ.get('XLA_FLAGS', '<unset>'))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=dict(env, PYTHONPATH=ROOT),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip().splitlines()[-1]


def test_importing_jumpjax_sets_the_older_emitters():
    """In a fresh process, before any computation (the user's own choice is kept: the apply test)."""
    assert _flags_after_import(None) == "--xla_cpu_use_fusion_emitters=false"


def test_this_test_session_runs_with_the_flag():
    """conftest.py imports jumpjax before the first computation, so the suite's programs (and the
    CLIs' subprocesses, which inherit XLA_FLAGS) compile as users' do."""
    assert cpu_codegen.named(os.environ.get("XLA_FLAGS", ""))
