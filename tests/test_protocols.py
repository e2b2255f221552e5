"""robacc.estimation.protocols: the within-series hold-out of pose groups and the floors."""

from __future__ import annotations

import numpy as np
import pytest

from robacc.errors import EstimationError
from robacc.estimation.protocols import (
    format_floor,
    holdout_masks,
    repeatability_floors,
    within_series_holdout,
)
from robacc.estimation.residual_model import pose_groups
from robacc.kinematics.chain import tcp_position


def _revisited(rng: np.random.Generator, n_poses: int, cycles: int) -> np.ndarray:
    """Joints of ``n_poses`` poses, each visited ``cycles`` times (0.1 urad apart), shuffled."""
    q = rng.uniform(-np.pi, np.pi, size=(n_poses, 6))
    q[:, 1] = rng.uniform(-2.5, -0.5, n_poses)
    q = np.repeat(q, cycles, axis=0) + rng.normal(scale=1e-7, size=(n_poses * cycles, 6))
    return q[rng.permutation(q.shape[0])]


def test_whole_pose_groups_are_held_out(rng):
    q = _revisited(rng, 50, 3)
    series = [("S", q, np.zeros((q.shape[0], 3)))]
    mask = holdout_masks(series, 0.2, np.random.default_rng(1))["S"]
    g = pose_groups(q)
    held = np.unique(g[mask])
    assert held.size == 10  # 20 % of 50 groups
    # every group is on one side: all its revisits held out, or none
    assert not np.isin(g[~mask], held).any()
    again = holdout_masks(series, 0.2, np.random.default_rng(1))["S"]
    assert np.array_equal(mask, again)
    other = holdout_masks(series, 0.2, np.random.default_rng(2))["S"]
    assert not np.array_equal(mask, other)


def test_bad_fractions_and_too_few_groups(rng):
    q = _revisited(rng, 5, 2)
    series = [("S", q, np.zeros((10, 3)))]
    for bad in (0.0, 1.0, -0.1, float("nan")):
        with pytest.raises(EstimationError, match="between 0 and 1"):
            holdout_masks(series, bad, rng)
    one = [("T", np.zeros((4, 6)), np.zeros((4, 3)))]
    with pytest.raises(EstimationError, match="at least two pose groups in series 'T'"):
        holdout_masks(one, 0.2, rng)
    # a tiny fraction still holds one group out, a large one keeps one for training
    assert np.unique(pose_groups(q)[holdout_masks(series, 0.01, rng)["S"]]).size == 1
    assert np.unique(pose_groups(q)[~holdout_masks(series, 0.99, rng)["S"]]).size == 1


def test_floors_from_revisits(rng):
    q = _revisited(rng, 40, 3)
    g = pose_groups(q)
    # positions follow the groups (the same pose measured again) plus 20 um of scatter per axis
    centre = rng.normal(size=(g.max() + 1, 3))
    p = centre[g] + rng.normal(scale=20e-6, size=(q.shape[0], 3))
    once = _revisited(rng, 10, 1)  # ten poses, none revisited
    floors = repeatability_floors([("S", q, p), ("N", once, np.zeros((10, 3)))])
    assert floors["S"]["dof"] == 80
    # 3-D scatter of sigma 20 um per axis: sqrt(3) * 20 um
    assert floors["S"]["floor_mm"] == pytest.approx(np.sqrt(3) * 0.020, rel=0.15)
    assert floors["N"] == {"floor_mm": None, "dof": 0}
    assert format_floor({"floor_mm": None, "dof": 0}) == "- (no revisits)"
    assert format_floor({"floor_mm": 0.0821, "dof": 103}) == "0.082 mm (dof 103)"


def test_within_series_holdout_closed_loop(ur10):
    """Noise-free data of a model with DH deviations: calibrated on 80 % of the pose groups of two
    series, the held-out 20 % are predicted to the rounding; with 10 um noise, to about the noise."""
    rng = np.random.default_rng(8)
    rows = ur10.rows.copy()
    rows[1, 2] += 0.3e-3
    rows[2, 3] += 0.2e-3
    rows[-1] = [0.0, 0.09, 0.004, 0.0]
    series = []
    for name, shift in (("S1", (2.0, 0.5, -0.4)), ("S2", (1.0, -1.0, 0.2))):
        q = _revisited(rng, 60, 2)
        series.append((name, q, tcp_position(ur10, q, rows=rows) + np.asarray(shift)))
    hold = within_series_holdout(
        ur10, series, fraction=0.2, rng=np.random.default_rng(0), seed=0, probe0=(0, 0, 0.09)
    )
    assert set(hold.test) == {"S1", "S2"} and hold.pooled["n"] == sum(
        v["n"] for v in hold.test.values()
    )
    assert all(g["held_out"] == 12 and g["total"] == 60 for g in hold.groups.values())
    assert hold.pooled["rms_mm"] < 1e-6
    doc = hold.document()
    assert doc["fraction"] == 0.2 and doc["seed"] == 0 and "pose groups" in doc["protocol"]
    noisy = [(k, q, p + rng.normal(scale=10e-6, size=p.shape)) for k, q, p in series]
    hold = within_series_holdout(
        ur10, noisy, fraction=0.2, rng=np.random.default_rng(0), probe0=(0, 0, 0.09)
    )
    # 3-D noise of 10 um per axis is 17 um; the fit adds a little to the held-out rows
    assert 0.010 < hold.pooled["rms_mm"] < 0.030
    assert hold.floors["S1"]["floor_mm"] == pytest.approx(np.sqrt(3) * 0.010, rel=0.3)


def test_within_series_holdout_splits_the_orientations_too(ur10):
    """Measured orientations are split with their rows (calibrate checks their shapes)."""
    from robacc.kinematics.chain import fk

    rng = np.random.default_rng(9)
    rows = ur10.rows.copy()
    rows[1, 2] += 0.3e-3
    rows[-1] = [0.0, 0.09, 0.004, 0.0]
    truth = ur10.with_rows(rows)
    series, rotations = [], {}
    for name, shift in (("S1", (2.0, 0.5, -0.4)), ("S2", (1.0, -1.0, 0.2))):
        q = _revisited(rng, 40, 2)
        T = fk(truth, q)
        series.append((name, q, T[:, :3, 3] + np.asarray(shift)))
        rotations[name] = T[:, :3, :3]
    hold = within_series_holdout(
        ur10,
        series,
        fraction=0.25,
        rng=np.random.default_rng(0),
        probe0=(0, 0, 0.09),
        rotations=rotations,
    )
    assert hold.result.R_flange_probe is not None
    assert hold.pooled["rms_mm"] < 1e-6 and hold.pooled["n"] == 2 * 2 * 10


def _dense_with_ripple(ur10, rng: np.random.Generator, n_poses: int) -> list:
    """Two series of revisited poses in one small joint region, DH deviations plus a 0.3 mm
    ripple over q1, q2 (sin 8 q1 cos 6 q2 along x): no DH, compliance or tilt term expresses it."""
    rows = ur10.rows.copy()
    rows[1, 2] += 0.3e-3
    rows[-1] = [0.0, 0.09, 0.004, 0.0]
    centre = np.array([0.3, -1.2, 1.1, -1.4, -1.5, 0.2])
    series = []
    for name, shift in (("S1", (2.0, 0.5, -0.4)), ("S2", (1.0, -1.0, 0.2))):
        q = centre + rng.uniform(-0.35, 0.35, size=(n_poses, 6))
        q = np.repeat(q, 2, axis=0) + rng.normal(scale=1e-7, size=(2 * n_poses, 6))
        p = tcp_position(ur10, q, rows=rows)
        p[:, 0] += 0.3e-3 * np.sin(8 * q[:, 0]) * np.cos(6 * q[:, 1])
        p += rng.normal(scale=5e-6, size=p.shape)
        series.append((name, q, p + np.asarray(shift)))
    return series


def test_within_series_holdout_with_the_residual_model(ur10):
    """A pose-dependent error the physics cannot express: on the held-out pose groups the
    residual model, fitted on the training rows only, removes most of what the physics leaves;
    without ``residual=`` there is no such record, and the physics numbers are the same."""
    series = _dense_with_ripple(ur10, np.random.default_rng(21), 150)
    kw = {"fraction": 0.2, "seed": 0, "probe0": (0, 0, 0.09)}
    opts = {"n_centres": 300, "n_likelihood": 300, "rng": np.random.default_rng(1)}
    hold = within_series_holdout(ur10, series, rng=np.random.default_rng(0), residual=opts, **kw)
    hyb = hold.residual
    assert hyb is not None and set(hyb["test"]) == {"S1", "S2"}
    assert hold.pooled["rms_mm"] > 0.1  # the ripple stays in the physics
    assert hyb["pooled"]["rms_mm"] < 0.4 * hold.pooled["rms_mm"]
    for k in ("S1", "S2"):
        assert hyb["test"][k]["rms_mm"] < 0.5 * hold.test[k]["rms_mm"]
        assert hyb["test"][k]["n"] == hold.test[k]["n"]
        assert 0.0 < hyb["applied_fraction"][k] <= 1.0 and hyb["predicted_std_rms_mm"][k] > 0
    assert hold.document()["residual_model"]["pooled"] == hyb["pooled"]
    plain = within_series_holdout(ur10, series, rng=np.random.default_rng(0), **kw)
    assert plain.residual is None and "residual_model" not in plain.document()
    assert plain.pooled["rms_mm"] == pytest.approx(hold.pooled["rms_mm"], rel=1e-12)
