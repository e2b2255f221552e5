"""Calibration data of one's own (robacc.io.calibration_data): reading and the train/test split."""

import numpy as np
import pytest

from robacc.datasets import Measurements
from robacc.errors import DataFileError, RobaccError
from robacc.io import write_measurements
from robacc.io.calibration_data import read_calibration_data, split_calibration_data


def _write(path, n_poses=12, cycles=2, n_joints=6, seed=0, rotations=False, encoder=0.0):
    rng = np.random.default_rng(seed)
    q = np.repeat(rng.uniform(-1, 1, (n_poses, n_joints)), cycles, axis=0)
    q = q + rng.normal(0.0, encoder, q.shape)  # logged readings differ from cycle to cycle
    m = Measurements(
        point=tuple(f"D{i:02d}" for i in range(n_poses) for _ in range(cycles)),
        cycle=np.tile(np.arange(1, cycles + 1), n_poses),
        p_tracker=rng.uniform(-1, 1, (n_poses * cycles, 3)),
        R_tracker=np.tile(np.eye(3), (n_poses * cycles, 1, 1)) if rotations else None,
        q=q,
    )
    write_measurements(path, m)
    return m


def test_read_and_name_by_stem(tmp_path):
    a = _write(tmp_path / "setup_a.csv", rotations=True)
    _write(tmp_path / "setup_b.csv", seed=1)
    s = read_calibration_data([tmp_path / "setup_a.csv", tmp_path / "setup_b.csv"], n_joints=6)
    assert list(s) == ["setup_a", "setup_b"]
    np.testing.assert_allclose(s["setup_a"].q, a.q, atol=1e-12)
    np.testing.assert_allclose(s["setup_a"].p_tracker, a.p_tracker, atol=1e-12)
    assert s["setup_a"].R_tracker is not None and s["setup_b"].R_tracker is None
    assert len(s["setup_b"]) == 24


def test_split_by_name_and_by_held_out_poses(tmp_path):
    for k, name in enumerate("abc"):
        _write(tmp_path / f"{name}.csv", seed=k)
    s = read_calibration_data([tmp_path / f"{n}.csv" for n in "abc"], n_joints=6)
    train, test = split_calibration_data(s, test="c")
    assert [t.name for t in train] == ["a", "b"] and [t.name for t in test] == ["c"]
    train, test = split_calibration_data(s, train="a", test="b,c")
    assert [t.name for t in train] == ["a"] and [t.name for t in test] == ["b", "c"]
    one = {"a": s["a"]}
    (tr,), (te,) = split_calibration_data(one)
    assert tr.name == "a:train" and te.name == "a:test"
    assert len(tr) == 20 and len(te) == 4  # poses 5 and 10 of 12, both cycles each
    assert set(te.point) == {"D04", "D09"} and not set(tr.point) & set(te.point)


def test_a_pose_stays_on_one_side_whatever_its_joint_readings(tmp_path):
    """Real logged joints differ between cycles (1e-4 rad in the IPA data): the split goes by
    point name, not by joint readings (review: by readings every shot became a pose)."""
    _write(tmp_path / "noisy.csv", n_poses=15, cycles=3, encoder=1e-4)
    s = read_calibration_data([tmp_path / "noisy.csv"], n_joints=6)
    (tr,), (te,) = split_calibration_data(s)
    assert len(te) == 9 and len(tr) == 36  # poses 5, 10, 15 with their 3 cycles each
    assert not set(tr.point) & set(te.point)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"test": "zz"}, "unknown calibration set-up 'zz'"),
        ({"train": "a", "test": "a"}, "in both"),
        ({}, "expected --test"),
        ({"test": "a,b"}, "at least one training set-up"),
        ({"train": "a,a", "test": "b"}, "distinct set-ups in --train"),
    ],
)
def test_bad_split(tmp_path, kwargs, match):
    for k, name in enumerate("ab"):
        _write(tmp_path / f"{name}.csv", seed=k)
    s = read_calibration_data([tmp_path / "a.csv", tmp_path / "b.csv"], n_joints=6)
    with pytest.raises(RobaccError, match=match):
        split_calibration_data(s, **kwargs)


def test_bad_files(tmp_path):
    f = tmp_path / "x.csv"
    f.write_text("point,cycle,x_mm,y_mm,z_mm\nP1,1,1,2,3\nP2,1,1,2,3\nP3,1,1,2,3\n")
    with pytest.raises(DataFileError, match=r"x\.csv, row 1.*joint columns q1_deg\.\.q6_deg"):
        read_calibration_data([f], n_joints=6)
    _write(tmp_path / "y.csv", n_joints=5)
    with pytest.raises(DataFileError, match="expected 6 joint columns"):
        read_calibration_data([tmp_path / "y.csv"], n_joints=6)
    (tmp_path / "sub").mkdir()
    _write(tmp_path / "z.csv")
    _write(tmp_path / "sub" / "z.csv")
    with pytest.raises(DataFileError, match="two calibration data files are named 'z'"):
        read_calibration_data([tmp_path / "z.csv", tmp_path / "sub" / "z.csv"], n_joints=6)
    limits = np.tile([-0.5, 0.5], (6, 1))
    with pytest.raises(DataFileError, match=r"row \d+, column 'q\d_deg'.*outside its limits"):
        read_calibration_data([tmp_path / "z.csv"], n_joints=6, limits=limits)
    _write(tmp_path / "few.csv", n_poses=1, cycles=3)
    with pytest.raises(DataFileError, match="at least 4"):
        read_calibration_data([tmp_path / "few.csv"], n_joints=6)
    _write(tmp_path / "small.csv", n_poses=6, cycles=1)
    s = read_calibration_data([tmp_path / "small.csv"], n_joints=6)
    with pytest.raises(RobaccError, match=r"small\.csv: expected at least 10 poses"):
        split_calibration_data(s)
    _write(tmp_path / "thin.csv", n_poses=12, cycles=1)
    s = read_calibration_data([tmp_path / "thin.csv"], n_joints=6)
    with pytest.raises(RobaccError, match=r"test part .* 2 pairs, fewer than 4"):
        split_calibration_data(s)
