"""Density design (robacc.estimation.density): coverage guaranteed, fewer poses for a larger
distance, reachable poses in the limits and in one branch, clear errors."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from robacc.datasets import PoseSet
from robacc.errors import EstimationError, ReachabilityError
from robacc.estimation import density
from robacc.estimation.density import (
    CoverageMetric,
    box_samples,
    cover_samples,
    design_for_box,
    design_for_targets,
    metric_from_residual_model,
)
from robacc.estimation.residual_model import ResidualModel
from robacc.geometry.frames import matrix_from_rpy
from robacc.io.model_file import load_model
from robacc.kinematics.chain import fk
from robacc.kinematics.ik import branch_labels

UR10 = load_model("ur10")
TOOL_DOWN = np.deg2rad([180.0, 0.0, 0.0])
CENTRE = np.array([0.60, 0.0, 0.25])  # in front of the UR10, inside its ISO cube


def _brute_nearest(z: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Distance of every row to its nearest centre, without a k-d tree."""
    d2 = ((z[:, None, :] - centres[None, :, :]) ** 2).sum(axis=-1)
    return np.sqrt(d2.min(axis=1))


@pytest.mark.parametrize("fallback", [False, True])
def test_every_point_is_covered(fallback, monkeypatch):
    rng = np.random.default_rng(1)
    z = rng.uniform(0.0, 10.0, size=(3000, 3))
    if fallback:  # the farthest-point cover, used when the radius graph is too big
        monkeypatch.setattr(density, "MAX_PAIRS", 0)
    index, distance, method = cover_samples(z, 1.0)
    assert method == ("farthest point" if fallback else "greedy set cover")
    d = _brute_nearest(z, z[index])
    assert d.max() <= 1.0 + 1e-12
    np.testing.assert_allclose(distance, d, atol=1e-12)
    assert len(set(index.tolist())) == index.size


def test_set_cover_needs_no_more_poses_than_a_farthest_point_cover(monkeypatch):
    rng = np.random.default_rng(2)
    z = rng.uniform(0.0, 10.0, size=(3000, 3))
    n_greedy = cover_samples(z, 1.0)[0].size
    monkeypatch.setattr(density, "MAX_PAIRS", 0)
    assert n_greedy <= cover_samples(z, 1.0)[0].size


def test_fewer_poses_for_a_larger_distance():
    rng = np.random.default_rng(3)
    z = rng.uniform(0.0, 10.0, size=(2500, 3))
    counts = [cover_samples(z, r)[0].size for r in (0.6, 1.2, 2.4, 4.8)]
    assert all(a > b for a, b in itertools.pairwise(counts)), counts
    # a ball of radius 2r holds about 8 times the points of one of radius r (3-D)
    assert counts[0] > 3 * counts[1]


def test_one_pose_when_the_distance_spans_everything():
    z = np.random.default_rng(4).uniform(0.0, 1.0, size=(200, 2))
    index, distance, _ = cover_samples(z, 10.0)
    assert index.size == 1 and distance.max() <= 10.0


@pytest.mark.parametrize("radius", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_radius_is_refused(radius):
    with pytest.raises(EstimationError, match="coverage distance"):
        cover_samples(np.zeros((3, 2)), radius)


def test_empty_samples_are_refused():
    with pytest.raises(EstimationError, match="non-empty"):
        cover_samples(np.zeros((0, 2)), 1.0)


def test_metric_is_the_kernels_chord_distance():
    metric = CoverageMetric(joints=(0, 1, 2), length_scales=(0.1, 0.2, 0.5))
    rng = np.random.default_rng(5)
    qa = rng.uniform(-np.pi, np.pi, size=(50, 6))
    qb = rng.uniform(-np.pi, np.pi, size=(50, 6))
    d = np.linalg.norm(metric.embed(qa) - metric.embed(qb), axis=1)
    chord = 2.0 * np.abs(np.sin((qa[:, :3] - qb[:, :3]) / 2.0)) / np.array([0.1, 0.2, 0.5])
    np.testing.assert_allclose(d, np.linalg.norm(chord, axis=1), rtol=1e-12)
    # a full turn of a joint is no distance at all
    np.testing.assert_allclose(metric.embed(qa), metric.embed(qa + 2 * np.pi), atol=1e-12)


@pytest.mark.parametrize(
    ("joints", "ell", "needle"),
    [
        ((0, 1), (0.1,), "one length scale per joint"),
        ((0,), (0.0,), "> 0"),
        ((0, 0), (1, 1), "distinct"),
    ],
)
def test_bad_metric_is_refused(joints, ell, needle):
    with pytest.raises(EstimationError, match=needle):
        CoverageMetric(joints=joints, length_scales=ell)


def test_metric_of_a_fitted_model_takes_each_joints_shortest_scale():
    arrays = {
        "joints": np.array([0.0, 1.0]),
        "centres": np.zeros((1, 4)),
        "min_coverage": np.array([0.0]),
        "n_train": np.array([10.0]),
    }
    for i, ell in enumerate(([0.3, 0.05], [0.1, 0.2], [0.4, 0.4])):
        arrays[f"k{i}_axes"] = np.array([float(i)])
        arrays[f"k{i}_hyper"] = np.array([*ell, 1e-4, 1e-5, 0.0])
        arrays[f"k{i}_w"] = np.zeros((1, 1))
        arrays[f"k{i}_Q_upper"] = np.zeros(1)
    metric = metric_from_residual_model(ResidualModel.from_arrays(arrays))
    assert metric.joints == (0, 1)
    np.testing.assert_allclose(metric.length_scales, [0.1, 0.05])


def test_box_samples_hold_the_corners_and_the_step():
    p = box_samples([0.0, 0.0, 0.0], [0.1, 0.05, 0.0], 0.02)
    assert p.shape == (6 * 4 * 1, 3)
    np.testing.assert_allclose(p.min(axis=0), [0, 0, 0])
    np.testing.assert_allclose(p.max(axis=0), [0.1, 0.05, 0.0])
    steps = np.diff(np.unique(p[:, 0]))
    assert steps.max() <= 0.02 + 1e-12


def test_box_with_min_above_max_is_refused():
    with pytest.raises(EstimationError, match="min <= max"):
        box_samples([0.1, 0, 0], [0.0, 1, 1], 0.01)


@pytest.fixture(scope="module")
def box_designs():
    lo, hi = CENTRE - 0.06, CENTRE + 0.06
    return {
        r: design_for_box(UR10, lo, hi, rpy=TOOL_DOWN, step=0.012, radius=r, n_check=200)
        for r in (0.5, 1.0)
    }


def test_box_design_covers_every_sample(box_designs):
    for r, d in box_designs.items():
        z = d.metric.embed(d.samples_q)
        dist = _brute_nearest(z, d.metric.embed(d.poses.q))
        assert dist.max() <= r * (1 + 1e-9)
        assert d.max_distance <= r * (1 + 1e-9)
        assert d.samples_q.shape[0] == d.n_region == 11**3  # all reachable
        assert d.covers.sum() == d.samples_q.shape[0]


def test_box_design_fewer_poses_for_a_larger_distance(box_designs):
    assert box_designs[1.0].n_poses < box_designs[0.5].n_poses


def test_box_design_poses_are_reachable_in_limits_and_in_one_branch(box_designs):
    lo, hi = CENTRE - 0.06, CENTRE + 0.06
    for d in box_designs.values():
        q = d.poses.q
        assert bool(np.all(UR10.within_limits(q)))
        T = fk(UR10, q)
        # the TCP is where the pose says, on the grid inside the box, with the tool orientation
        np.testing.assert_allclose(T[:, :3, 3], d.poses.p_base, atol=1e-12)
        assert np.all(T[:, :3, 3] >= lo - 1e-9) and np.all(T[:, :3, 3] <= hi + 1e-9)
        np.testing.assert_allclose(
            T[:, :3, :3], np.broadcast_to(matrix_from_rpy(TOOL_DOWN), T[:, :3, :3].shape), atol=1e-8
        )
        labels = set(branch_labels(UR10, q))
        assert labels == {d.branch} and d.branch.startswith("front/up")
        assert d.poses.branch is not None and set(d.poses.branch) == labels


def test_box_design_checks_the_space_between_the_samples(box_designs):
    for r, d in box_designs.items():
        c = d.check_distance
        assert c is not None and c.size > 150
        # the grid is fine against the radius: nearly all random points are covered too
        assert np.mean(c <= r) > 0.8


def test_a_larger_given_branch_is_followed():
    lo, hi = CENTRE - 0.03, CENTRE + 0.03
    d = design_for_box(
        UR10, lo, hi, rpy=TOOL_DOWN, step=0.015, radius=1.0, branch="front/up/flip", n_check=0
    )
    assert set(branch_labels(UR10, d.poses.q)) == {"front/up/flip"}


def test_box_out_of_reach_is_a_clear_error():
    with pytest.raises(ReachabilityError, match="out of reach"):
        design_for_box(UR10, [3.0, 3.0, 3.0], [3.2, 3.2, 3.2], rpy=TOOL_DOWN, step=0.05, n_check=0)


def test_partly_reachable_box_reports_the_unreachable_samples():
    # the UR10 reaches about 1.3 m: a box from 1.0 to 1.6 m in x is cut by the workspace boundary
    d = design_for_box(
        UR10, [1.0, -0.05, 0.1], [1.6, 0.05, 0.2], rpy=TOOL_DOWN, step=0.1, radius=1.0, n_check=0
    )
    assert 0 < d.unreachable.size < d.n_region
    assert d.samples_q.shape[0] + d.unreachable.size == d.n_region
    reached = fk(UR10, d.samples_q)[:, :3, 3]
    assert reached[:, 0].max() < 1.45


def _targets(rng, n, with_joints):
    q = np.column_stack(
        [
            rng.uniform(-0.4, 0.4, n),
            rng.uniform(-1.9, -1.6, n),
            rng.uniform(-1.9, -1.5, n),
            rng.uniform(-1.2, -0.8, n),
            np.full(n, np.pi / 2),
            rng.uniform(-1, 1, n),
        ]
    )
    T = fk(UR10, q)
    from robacc.geometry.frames import rpy_from_matrix

    return q, PoseSet(
        points=tuple(f"T{i}" for i in range(n)),
        p_base=T[:, :3, 3],
        rpy=rpy_from_matrix(T[:, :3, :3]),
        q=q if with_joints else None,
    )


def test_targets_with_joints_are_covered_by_targets():
    q, targets = _targets(np.random.default_rng(6), 400, True)
    d = design_for_targets(UR10, targets, radius=1.0)
    z = d.metric.embed(q)
    assert _brute_nearest(z, d.metric.embed(d.poses.q)).max() <= 1.0 + 1e-9
    np.testing.assert_array_equal(d.poses.q, q[d.index])
    assert 1 < d.n_poses < 400


def test_cartesian_targets_are_solved_in_one_branch():
    q, targets = _targets(np.random.default_rng(7), 150, False)
    d = design_for_targets(UR10, targets, radius=1.0)
    assert d.samples_q.shape == q.shape
    T = fk(UR10, d.samples_q)
    np.testing.assert_allclose(T[:, :3, 3], targets.p_base, atol=1e-8)
    assert len(set(branch_labels(UR10, d.samples_q))) == 1


def test_empty_target_list_is_a_clear_error():
    empty = PoseSet(points=(), p_base=np.zeros((0, 3)), rpy=np.zeros((0, 3)))
    with pytest.raises(EstimationError, match="at least one target"):
        design_for_targets(UR10, empty)


def test_unreachable_targets_are_named():
    _, targets = _targets(np.random.default_rng(8), 20, False)
    p = np.array(targets.p_base)
    p[3] = [3.0, 0.0, 0.5]  # beyond the reach
    bad = PoseSet(points=targets.points, p_base=p, rpy=targets.rpy)
    with pytest.raises(ReachabilityError, match="T3"):
        design_for_targets(UR10, bad)


def test_poses_come_in_a_short_measuring_order(box_designs):
    d = box_designs[0.5]
    q = d.poses.q
    travel = np.linalg.norm(np.diff(q, axis=0), axis=1).sum()
    shuffled = q[np.random.default_rng(9).permutation(q.shape[0])]
    assert travel < 0.5 * np.linalg.norm(np.diff(shuffled, axis=0), axis=1).sum()


def test_a_branch_with_joint_targets_is_refused():
    _, targets = _targets(np.random.default_rng(10), 5, True)
    with pytest.raises(EstimationError, match="fix their branches"):
        design_for_targets(UR10, targets, branch="front/up/flip")


def test_a_box_of_one_point_is_one_pose():
    d = design_for_box(UR10, CENTRE, CENTRE, rpy=TOOL_DOWN, n_check=0)
    assert d.n_region == 1 and d.n_poses == 1 and d.max_distance == 0.0
    np.testing.assert_allclose(d.poses.p_base[0], CENTRE, atol=1e-9)


def test_scattered_cartesian_targets_are_all_solved_in_their_branch():
    # targets far apart (continuation alone misses some), all with a front/up/noflip solution
    rng = np.random.default_rng(11)
    n = 60
    q = np.column_stack(
        [
            rng.uniform(-1.2, 1.2, n),
            rng.uniform(-2.2, -1.0, n),
            rng.uniform(-2.2, -0.8, n),
            rng.uniform(-2.0, -0.5, n),
            rng.uniform(1.0, 2.0, n),
            rng.uniform(-1.0, 1.0, n),
        ]
    )
    q = q[np.array([b == "front/up/noflip" for b in branch_labels(UR10, q)])]
    from robacc.geometry.frames import rpy_from_matrix

    T = fk(UR10, q)
    targets = PoseSet(
        points=tuple(f"T{i}" for i in range(len(q))),
        p_base=T[:, :3, 3],
        rpy=rpy_from_matrix(T[:, :3, :3]),
    )
    d = design_for_targets(UR10, targets, radius=1.0, branch="front/up/noflip")
    np.testing.assert_allclose(fk(UR10, d.samples_q)[:, :3, 3], targets.p_base, atol=1e-8)
    assert set(branch_labels(UR10, d.samples_q)) == {"front/up/noflip"}
