"""In-memory data sets: grouping shots by point (linear, equal to a scan per point), grouped
medians equal to numpy's, point codes that survive subsetting, O(1) pose lookup."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from robacc.datasets import Measurements, PoseSet, group_by_point, grouped_median


def _random_meas(rng: np.random.Generator, n_points: int = 40, m: int = 200) -> Measurements:
    names = [f"P{i}" for i in range(n_points)]
    point = tuple(names[i] for i in rng.integers(0, n_points, m))
    return Measurements(point=point, cycle=np.arange(1, m + 1), p_tracker=rng.normal(size=(m, 3)))


@pytest.mark.parametrize("seed", range(5))
def test_group_by_point_equals_a_scan_per_point(seed):
    rng = np.random.default_rng(seed)
    meas = _random_meas(rng)
    names = meas.names()
    asked = [names[i] for i in rng.permutation(len(names))[: len(names) // 2]] + ["absent"]
    for points in (names, asked):
        g = group_by_point(meas, points)
        for i, p in enumerate(points):
            scan = np.flatnonzero(np.asarray(meas.point, dtype=object) == p)
            assert np.array_equal(g.shots(i), scan)
            assert g.counts[i] == scan.size
        outside = ~np.isin(np.asarray(meas.point, dtype=object), np.asarray(points, dtype=object))
        assert np.all(g.index[outside] == -1)


def test_group_by_point_refuses_duplicate_names():
    meas = _random_meas(np.random.default_rng(0))
    with pytest.raises(ValueError, match="unique"):
        group_by_point(meas, ["P1", "P1"])


@pytest.mark.parametrize("seed", range(20))
def test_grouped_median_is_numpys_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    many = seed % 4 == 0  # more than 64 distinct run lengths: the lexsort path
    counts = rng.integers(0, 300 if many else 8, size=200 if many else rng.integers(1, 40))
    v = rng.normal(size=int(counts.sum()))
    if seed % 3 == 0:
        v = np.round(v, 1)  # ties
    if seed % 5 == 0 and v.size:
        v[rng.integers(v.size)] = np.nan
    starts = np.concatenate([[0], np.cumsum(counts)])
    ref = np.array([np.median(v[a:b]) if b > a else np.nan for a, b in itertools.pairwise(starts)])
    assert np.array_equal(grouped_median(v, counts), ref, equal_nan=True)


def test_point_groups_median_per_column():
    rng = np.random.default_rng(3)
    meas = _random_meas(rng, n_points=10, m=57)
    g = group_by_point(meas, meas.names())
    med = g.median(meas.p_tracker)
    for i in range(len(g.points)):
        assert np.array_equal(med[i], np.median(meas.p_tracker[g.shots(i)], axis=0))


def test_take_keeps_every_field_and_regroups_by_first_appearance():
    rng = np.random.default_rng(4)
    base = _random_meas(rng)
    meas = Measurements(
        point=base.point,
        cycle=base.cycle,
        p_tracker=base.p_tracker,
        rows=np.arange(len(base)) + 2,
        temperature_c=rng.normal(20, 1, len(base)),
        source="m.csv",
    )
    meas.point_codes()  # computed: the subset inherits them
    idx = np.sort(rng.choice(len(meas), 80, replace=False))
    sub = meas.take(idx)
    assert sub.point == tuple(meas.point[i] for i in idx)
    assert np.array_equal(sub.rows, meas.rows[idx])
    assert np.array_equal(sub.temperature_c, meas.temperature_c[idx])
    assert sub.source == "m.csv"
    fresh = Measurements(point=sub.point, cycle=sub.cycle, p_tracker=sub.p_tracker)
    names, codes = sub.point_codes()
    assert names == tuple(dict.fromkeys(sub.point))
    assert np.array_equal(codes, fresh.point_codes()[1])


def test_pose_index_is_the_row_and_names_a_missing_pose():
    poses = PoseSet(points=("A", "B", "C"), p_base=np.zeros((3, 3)), rpy=np.zeros((3, 3)))
    assert [poses.index(p) for p in ("C", "A", "B")] == [2, 0, 1]
    with pytest.raises(ValueError, match="'D'"):
        poses.index("D")
