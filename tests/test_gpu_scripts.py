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


def test_device_tree_hides_results_but_the_gpu_inputs_and_restores_them_exactly(tmp_path):
    """bench/device_tree.sh (the device's 64 MiB copy limit): hide moves results/ aside and keeps
    only the inputs the GPU scripts read; restore brings back every file as it was; hiding twice,
    restoring twice and a new file under the hidden results/ get clear errors."""
    root, aside = tmp_path / "repo", tmp_path / "aside"
    files = {"results/run/metrics.csv": "a,b\n1,2\n", "results/cpu_quick_study/heldout_wide.csv": "x,y,z\n0,0,0.3\n",
             "results/cpu_quick_study/table.md": "| t |\n"}
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    env = dict(os.environ, DEVICE_TREE_ROOT=str(root), ASIDE=str(aside))
    run = lambda action: subprocess.run(["bash", os.path.join(ROOT, "bench", "device_tree.sh"), action], env=env,
                                        capture_output=True, text=True, timeout=60)
    assert run("hide").returncode == 0
    left = sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())
    assert left == ["results/cpu_quick_study/heldout_wide.csv"]
    assert (aside / "run" / "metrics.csv").read_text() == files["results/run/metrics.csv"]
    assert "already hidden" in run("hide").stderr
    (root / "results" / "new.json").write_text("{}")
    out = run("restore")
    assert out.returncode == 1 and "new files" in out.stderr
    (root / "results" / "new.json").unlink()
    assert run("restore").returncode == 0 and not aside.exists()
    assert {n: (root / n).read_text() for n in files} == files
    assert "nothing hidden" in run("restore").stderr
