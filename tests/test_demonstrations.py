"""Oracle demonstration files: what a malformed one gets, and how the run configuration checks
their use (the training with them: tests/test_trainer.py; their solving: tests/test_oracle.py)."""

import json

import numpy as np
import pytest

from jumpjax.grl import demonstrations
from jumpjax.runs.run_config import make_config


def _write(path, **arrays):
    base = dict(targets=np.tile([0.1, 0.0, 0.3], (4, 1)), actions=np.zeros((4, 5)), rpe=np.zeros(4),
                meta=np.asarray(json.dumps({})))
    np.savez(path, **{k: v for k, v in dict(base, **arrays).items() if v is not None})
    return str(path)


def test_a_good_file_loads(tmp_path):
    demos, meta = demonstrations.load(_write(tmp_path / "ok.npz"))
    assert demos.size == 4 and demos.actions.shape == (4, 5) and meta == {}


@pytest.mark.parametrize("arrays, message", [
    (dict(actions=None), "lacks actions"),
    (dict(actions=np.zeros((4, 4))), r"actions \(N, 5\)"),
    (dict(rpe=np.zeros(3)), r"rpe \(N,\)"),
    (dict(actions=np.full((4, 5), np.nan)), r"finite and in \[-1, 1\]"),
    (dict(actions=np.full((4, 5), 1.5)), r"finite and in \[-1, 1\]"),
    (dict(targets=np.full((4, 3), np.nan)), "targets must be finite"),
    (dict(targets=np.zeros((4, 3))), "above the ground"),
])
def test_malformed_files_get_clear_errors(tmp_path, arrays, message):
    with pytest.raises(ValueError, match=message):
        demonstrations.load(_write(tmp_path / "bad.npz", **arrays))


def test_missing_and_unreadable_files_get_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        demonstrations.load(str(tmp_path / "none.npz"))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a demonstration file"):
        demonstrations.load(str(tmp_path / "junk.npz"))


def test_cloning_needs_demonstrations_and_a_sane_weight():
    with pytest.raises(ValueError, match="set train.demonstrations"):
        make_config("tiny", ["td3.bc_weight=1"])
    with pytest.raises(ValueError, match="bc_weight must be a finite number >= 0"):
        make_config("tiny", ["td3.bc_weight=-1", "train.demonstrations=x.npz"])
    with pytest.raises(ValueError, match="bc_weight must be a finite number >= 0"):
        make_config("tiny", ["td3.bc_weight=nan", "train.demonstrations=x.npz"])
    assert make_config("tiny", ["td3.bc_weight=0"]).td3_hparams.bc_weight == 0.0


def _consistency_script():
    """bench/demo_consistency.py as a module."""
    from conftest import load_bench

    return load_bench("demo_consistency")


def test_consistency_separates_a_function_of_the_target_from_noise():
    """bench/demo_consistency.py on hand-made files: actions that are a linear map of the target
    have R² 1 and near-equal neighbours; actions drawn at random have R² near 0 and neighbours as
    far apart as random pairs."""
    module = _consistency_script()
    rng = np.random.default_rng(0)
    targets = np.c_[rng.uniform(-0.5, 0.5, (400, 2)), rng.uniform(0.25, 0.5, 400)]
    linear = np.tanh(targets @ rng.normal(size=(3, 5)))
    smooth = module.consistency(targets, (targets - targets.mean(0)) @ rng.normal(size=(3, 5)) * 0.5, np.zeros(400))
    assert min(smooth["linear_r2"]) > 0.999 and smooth["nearest_pair_sq_diff"] < 0.1 * smooth["random_pair_sq_diff"]
    noise = module.consistency(targets, rng.uniform(-1, 1, (400, 5)), np.zeros(400))
    assert max(noise["linear_r2"]) < 0.05
    assert noise["nearest_pair_sq_diff"] == pytest.approx(noise["random_pair_sq_diff"], rel=0.2)
    assert module.consistency(targets, linear, np.r_[np.zeros(10), np.ones(390)])["within_10"] == 10


def test_consistency_script_reads_a_file_with_unlanded_targets(tmp_path, capsys, monkeypatch):
    """The script pairs every row's rpe with its own target, also where the search never landed."""
    module = _consistency_script()
    rng = np.random.default_rng(1)
    targets = np.c_[rng.uniform(-0.5, 0.5, (6, 2)), rng.uniform(0.25, 0.5, 6)]
    path = _write(tmp_path / "part.npz", targets=targets, actions=np.zeros((6, 5)),
                  rpe=np.array([0.0, np.inf, 0.05, 0.0, 0.5, 0.01]))
    monkeypatch.setattr("sys.argv", ["demo_consistency.py", path])
    module.main()
    out = json.loads(capsys.readouterr().out)
    assert out["demonstrations"] == 6 and out["within_10"] == 4


def test_targets_the_search_never_landed_are_left_out(tmp_path):
    demos, _ = demonstrations.load(_write(tmp_path / "part.npz", rpe=np.array([0.1, np.inf, 0.2, np.nan])))
    assert demos.size == 2
    with pytest.raises(ValueError, match="no target was landed"):
        demonstrations.load(_write(tmp_path / "none.npz", rpe=np.full(4, np.inf)))
