"""The quickstart notebook runs from top to bottom on the tiny budget (nbclient, a fresh kernel).

The parameter cell (tagged ``parameters``) is replaced in memory: the tiny preset, the run directory
under tmp_path, the test run's persistent XLA cache, and a MuJoCo C evaluation of a few targets (no MJX compile
beyond training's; the MJX evaluation path has its own tests in test_evaluation.py).
"""

from pathlib import Path

import jax
import pytest

nbformat = pytest.importorskip("nbformat", reason="nbformat is not installed (pip install -e '.[dev]')")
nbclient = pytest.importorskip("nbclient", reason="nbclient is not installed (pip install -e '.[dev]')")
pytest.importorskip("ipykernel", reason="ipykernel is not installed (pip install -e '.[dev]')")

pytestmark = pytest.mark.cpu_seconds(130)  # scheduling only (conftest.py)

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
CELL_TIMEOUT_S = 600


def _with_parameters(nb, **values):
    """The notebook with its ``parameters`` cell replaced by assignments of ``values``."""
    cells = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    assert len(cells) == 1, "the notebook needs exactly one cell tagged 'parameters'"
    names = {line.split("=")[0].strip() for line in cells[0].source.splitlines() if "=" in line}
    assert set(values) <= names, f"unknown parameters {set(values) - names}; the cell defines {names}"
    cells[0].source += "\n# injected by tests/test_notebooks.py\n" + "\n".join(f"{k} = {v!r}" for k, v in values.items())
    return nb


def test_quickstart_runs_on_the_tiny_budget(tmp_path):
    nb = nbformat.read(NOTEBOOKS / "quickstart.ipynb", as_version=4)
    run_dir = tmp_path / "run"
    # the test run's XLA cache: the tiny training program is the one test_trainer.py compiles too
    cache = jax.config.jax_compilation_cache_dir or "none"
    nb = _with_parameters(nb, PRESET="tiny", OVERRIDES=[], RUN_DIR=str(run_dir), CACHE_DIR=cache,
                          ENGINE="mujoco", EVAL_TARGETS="random:8:0")
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOKS)}})
    client.execute()  # raises CellExecutionError on the first failing cell

    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 4  # learning curve, feasibility map, the plan's references, the jump in its plane
    assert (run_dir / "agent_000" / "metrics.csv").is_file()
    assert (run_dir / "figures" / "learning_curve.png").is_file() and (run_dir / "figures" / "feasibility.png").is_file()
