"""bench/gpu_timing.sh's deadline: a part that finds no time left is reported and not started
(``timeout 0`` would have run it without a limit, past the device call's end)."""

import os
import subprocess
import tarfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_parts_past_the_deadline_are_marked_and_not_run(tmp_path):
    env = dict(os.environ, OUT=str(tmp_path), DEADLINE_S="0", SEEDS8_EPISODES="48", PRESET="tiny")
    out = subprocess.run(["bash", os.path.join(ROOT, "bench", "gpu_timing.sh"), "cold_warm,throughput_flags,chunk_profile,seeds8"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    table = (tmp_path / "timing.md").read_text()
    for part in ("cold", "warm", "python_start", "throughput_flags0", "chunk_profile", "seeds8_warmup", "seeds8", "single_warmup", "single_seed0", "single_seed7"):
        assert f"| {part} | not run (deadline) | |" in table, part
    assert "rc " not in table and "in one program" not in table  # nothing ran, so no ratio either
    with tarfile.open(tmp_path / "timing.tar.gz") as tar:
        logs = [n for n in tar.getnames() if n.endswith(".log")]
    assert logs == []  # no process was started, not even one cut short
