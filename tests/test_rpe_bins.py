"""bench/rpe_bins.py: the side x radius table recomputed by hand from two made-up agents."""

import csv
import gzip

import numpy as np
import pytest

from conftest import load_bench


def _module():
    return load_bench("rpe_bins")


# four targets: front near (r 0.1), front far (r 0.5), back near, and one outside both masks (z 0.6)
TARGETS = np.array([[0.1, 0.0, 0.3], [0.5, 0.0, 0.3], [-0.1, 0.0, 0.3], [0.3, 0.0, 0.6]])
RPE = {0: [0.50, 0.05, 1.00, 0.01], 1: [0.30, 0.15, 0.80, 0.01]}


def _write(tmp_path):
    for agent, rpe in RPE.items():
        opener = gzip.open if agent else open  # plain and gzipped CSVs both read
        name = f"targets_ep100_agent{agent:03d}_mjx.csv" + (".gz" if agent else "")
        with opener(tmp_path / name, "wt") as f:
            w = csv.writer(f)
            w.writerow(["target_x", "target_y", "target_z", "action_T_th", "rpe"])
            for t, e in zip(TARGETS, rpe):
                w.writerow([*t, 0.0, e])
    return str(tmp_path)


def test_bins_are_the_hand_computed_means_medians_and_shares(tmp_path):
    bins = _module()
    rows = {(r["side"], r["r_lo"]): r for r in bins.bins(bins.load_agents(_write(tmp_path)), [0.0, 0.2, 0.6])}
    front_all, front_near, front_far = rows["front", None], rows["front", 0.0], rows["front", 0.2]
    # agent means over the front targets (the z 0.6 one is outside the mask): 27.5 and 22.5 %
    assert front_all["mean"] == pytest.approx(25.0) and front_all["sd"] == pytest.approx(np.std([27.5, 22.5], ddof=1))
    assert front_all["n"] == 4 and front_all["within10"] == pytest.approx(0.25)
    assert front_near["share"] == pytest.approx(0.5) and front_near["mean"] == pytest.approx(40.0)
    assert front_near["median"] == pytest.approx(40.0) and front_far["mean"] == pytest.approx(10.0)
    back = rows["back", 0.0]
    assert back["share"] == 1.0 and back["mean"] == pytest.approx(90.0) and back["within10"] == 0.0
    assert rows["back", 0.2]["n"] == 0 and np.isnan(rows["back", 0.2]["mean"])


def test_missing_csvs_and_bad_radii_get_clear_errors(tmp_path, capsys):
    bins = _module()
    with pytest.raises(SystemExit, match="no per-target CSVs"):
        bins.main([str(tmp_path)])
    with pytest.raises(SystemExit):
        bins.main([_write(tmp_path), "--radii", "0.4,0.2"])
    assert "ascending" in capsys.readouterr().err


def test_bins_by_height_split_each_side_by_the_targets_z(tmp_path):
    """--heights bins by z: one front target at z 0.3 and one at z 0.45, one back target at z 0.3,
    the z 0.6 one outside the masks (made up here); each band's jumps are both agents' jumps there."""
    bins = _module()
    targets = np.array([[0.1, 0.0, 0.3], [0.5, 0.0, 0.45], [-0.1, 0.0, 0.3], [0.3, 0.0, 0.6]])
    for agent, rpe in RPE.items():
        with open(tmp_path / f"targets_ep100_agent{agent:03d}_mjx.csv", "w") as f:
            w = csv.writer(f)
            w.writerow(["target_x", "target_y", "target_z", "rpe"])
            for t, e in zip(targets, rpe):
                w.writerow([*t, e])
    rows = {(r["side"], r["z_lo"]): r for r in bins.bins(bins.load_agents(str(tmp_path)), [0.2, 0.4, 0.5], by="height")}
    low, high = rows["front", 0.2], rows["front", 0.4]
    assert low["n"] == 2 and low["mean"] == pytest.approx(40.0) and low["share"] == pytest.approx(0.5)  # 0.50, 0.30
    assert high["n"] == 2 and high["mean"] == pytest.approx(10.0) and high["within10"] == pytest.approx(0.5)  # 0.05, 0.15
    assert rows["back", 0.2]["mean"] == pytest.approx(90.0) and rows["back", 0.4]["n"] == 0
    assert "r_lo" not in low
    with pytest.raises(ValueError, match="radius"):
        bins.bins(bins.load_agents(str(tmp_path)), [0.2, 0.5], by="azimuth")
    with pytest.raises(SystemExit):
        bins.main([str(tmp_path), "--heights", "0.2,x"])
