"""In-memory forms of the project's data: commanded test poses and tracker measurements.

These are what the readers in :mod:`robacc.io` produce and what planning, simulation and assessment
consume. SI units (metres, radians) throughout; file formats with mm and degrees live in
:mod:`robacc.io`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robacc._arrays import frozen_array as _frozen
from robacc.errors import DataFileError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class PoseSet:
    """Commanded test poses in the robot base frame (one row per pose).

    Attributes
    ----------
    points : tuple of str, length n
        Pose names (``P1`` .. ``P9``), unique.
    p_base : ndarray, shape (n, 3)
        Commanded TCP positions [m], base frame.
    rpy : ndarray, shape (n, 3)
        Commanded TCP orientations, RPY ``Rz(yaw) Ry(pitch) Rx(roll)`` [rad].
    q : ndarray, shape (n, n_joints) or None
        Joint values [rad] that command each pose (the controller's IK solution).
    branch : tuple of str or None
        IK branch label of each pose (see docs/conventions.md).
    """

    points: tuple[str, ...]
    p_base: FloatArray
    rpy: FloatArray
    q: FloatArray | None = None
    branch: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        n = len(self.points)
        object.__setattr__(self, "points", tuple(str(p) for p in self.points))
        object.__setattr__(self, "p_base", _frozen(self.p_base))
        object.__setattr__(self, "rpy", _frozen(self.rpy))
        object.__setattr__(self, "q", _frozen(self.q))
        if self.p_base.shape != (n, 3) or self.rpy.shape != (n, 3):
            raise ValueError(
                f"Expected p_base and rpy of shape ({n}, 3), got {self.p_base.shape}, {self.rpy.shape}"
            )
        if self.q is not None and (self.q.ndim != 2 or self.q.shape[0] != n):
            raise ValueError(f"Expected q of shape ({n}, n_joints), got {self.q.shape}")
        if len(set(self.points)) != n:
            raise ValueError("Expected unique point names")
        if self.branch is not None:
            object.__setattr__(self, "branch", tuple(self.branch))

    def __len__(self) -> int:
        return len(self.points)

    def index(self, point: str) -> int:
        """Row of the pose named ``point`` (a dict built once: O(1) per call).

        Raises
        ------
        ValueError
            No pose of that name (as ``tuple.index``).
        """
        lookup: dict[str, int] | None = self.__dict__.get("_lookup")
        if lookup is None:
            lookup = {p: i for i, p in enumerate(self.points)}
            object.__setattr__(self, "_lookup", lookup)  # a cache, not a field
        try:
            return lookup[point]
        except (KeyError, TypeError):
            raise ValueError(f"{point!r} is not in the poses") from None


@dataclass(frozen=True, eq=False)
class Measurements:
    """Tracker measurements in the instrument frame (one row per shot).

    Attributes
    ----------
    point : tuple of str, length m
        Name of the commanded pose each shot belongs to.
    cycle : ndarray of int, shape (m,)
        Cycle number (1-based) of each shot.
    p_tracker : ndarray, shape (m, 3)
        Measured positions [m], instrument frame.
    R_tracker : ndarray, shape (m, 3, 3) or None
        Measured orientations of a 6-DoF probe, instrument frame.
    q : ndarray, shape (m, n_joints) or None
        Joint readings logged with each shot [rad].
    temperature_c : ndarray, shape (m,) or None
    source : str
        Where the data came from (file name), for messages.
    rows : ndarray of int, shape (m,) or None
        Line number of each shot in its source file, for messages.
    """

    point: tuple[str, ...]
    cycle: IntArray
    p_tracker: FloatArray
    R_tracker: FloatArray | None = None
    q: FloatArray | None = None
    temperature_c: FloatArray | None = None
    source: str = "<memory>"
    rows: IntArray | None = field(default=None)

    def __post_init__(self) -> None:
        m = len(self.point)
        point = self.point
        # a reader's names are str already: one pass over their types, not a new str each
        if not (type(point) is tuple and set(map(type, point)) <= {str}):
            object.__setattr__(self, "point", tuple(map(str, point)))
        object.__setattr__(self, "cycle", _frozen(self.cycle, np.int64))
        object.__setattr__(self, "p_tracker", _frozen(self.p_tracker))
        object.__setattr__(self, "R_tracker", _frozen(self.R_tracker))
        object.__setattr__(self, "q", _frozen(self.q))
        object.__setattr__(self, "temperature_c", _frozen(self.temperature_c))
        object.__setattr__(self, "rows", _frozen(self.rows, np.int64))
        if self.cycle.shape != (m,) or self.p_tracker.shape != (m, 3):
            raise ValueError(
                f"Expected cycle (m,) and p_tracker (m, 3) with m={m}, "
                f"got {self.cycle.shape}, {self.p_tracker.shape}"
            )
        if self.R_tracker is not None and self.R_tracker.shape != (m, 3, 3):
            raise ValueError(f"Expected R_tracker of shape ({m}, 3, 3), got {self.R_tracker.shape}")

    def __len__(self) -> int:
        return len(self.point)

    def names(self) -> list[str]:
        """Point names in order of first appearance."""
        return list(self.point_codes()[0])

    def point_codes(self) -> tuple[tuple[str, ...], IntArray]:
        """The distinct point names (order of first appearance) and, for each shot, the position
        of its point among them, shape (m,). One pass over the shots, then cached: every grouping
        (:func:`group_by_point`) afterwards costs a lookup per distinct name, not per shot."""
        cached: tuple[tuple[str, ...], IntArray] | None = self.__dict__.get("_codes")
        if cached is None:
            lookup: dict[str, int] = {}
            codes = np.fromiter(
                (lookup.setdefault(p, len(lookup)) for p in self.point),
                dtype=np.int64,
                count=len(self.point),
            )
            cached = (tuple(lookup), _frozen(codes, np.int64))
            object.__setattr__(self, "_codes", cached)  # a cache, not a field
        return cached

    def take(self, idx: IntArray) -> Measurements:
        """The shots ``idx`` (shot indices, shape (k,)), every per-shot field alike, in that order.

        The point codes (:meth:`point_codes`), when computed, carry over (vectorised, in the order
        of first appearance among the shots taken).
        """
        idx = np.asarray(idx, dtype=np.int64)

        def pick(a: NDArray[Any] | None) -> NDArray[Any] | None:
            return None if a is None else a[idx]

        point = self.point
        out = Measurements(
            point=tuple([point[i] for i in idx.tolist()]),
            cycle=self.cycle[idx],
            p_tracker=self.p_tracker[idx],
            R_tracker=pick(self.R_tracker),
            q=pick(self.q),
            temperature_c=pick(self.temperature_c),
            source=self.source,
            rows=pick(self.rows),
        )
        cached = self.__dict__.get("_codes")
        if cached is not None and idx.size:
            distinct, codes = cached
            sub = codes[idx]
            present, first = np.unique(sub, return_index=True)
            order = present[np.argsort(first, kind="stable")]
            remap = np.full(len(distinct), -1, dtype=np.int64)
            remap[order] = np.arange(len(order))
            new = (tuple(distinct[c] for c in order.tolist()), _frozen(remap[sub], np.int64))
            object.__setattr__(out, "_codes", new)
        return out

    def select(self, point: str) -> NDArray[np.bool_]:
        """Boolean mask of the shots of one point (one pass over the shots: for many points use
        :func:`group_by_point`)."""
        return np.asarray(self.point, dtype=object) == point

    def mean_positions(self, points: list[str] | tuple[str, ...]) -> FloatArray:
        """Cycle-averaged position [m] of each named point, shape ``(len(points), 3)`` (ISO 9283 barycentre)."""
        return group_by_point(self, points).mean(self.p_tracker)

    def n_cycles(self, points: list[str] | tuple[str, ...]) -> IntArray:
        """Number of shots per named point."""
        return group_by_point(self, points).counts


@dataclass(frozen=True, eq=False)
class PointGroups:
    """The shots of a :class:`Measurements` grouped by point, computed once (:func:`group_by_point`).

    Attributes
    ----------
    points : tuple of str, length n
        The point names grouped, in the order asked for.
    index : ndarray of int, shape (m,)
        For each shot, the position of its point in ``points``; -1 for a shot of another point.
    counts : ndarray of int, shape (n,)
        Number of shots of each point.
    order : ndarray of int, shape (k,)
        Shot indices of the grouped points, grouped by point (in ``points`` order) and in file
        order within a point; ``k = counts.sum()``.
    starts : ndarray of int, shape (n + 1,)
        The shots of point ``i`` are ``order[starts[i]:starts[i + 1]]``.
    """

    points: tuple[str, ...]
    index: IntArray
    counts: IntArray
    order: IntArray
    starts: IntArray

    def shots(self, i: int) -> IntArray:
        """Shot indices of point ``i`` (file order)."""
        return self.order[self.starts[i] : self.starts[i + 1]]

    def mean(self, values: FloatArray) -> FloatArray:
        """Per-point mean of per-shot ``values`` (shape ``(m, ...)``), shape ``(n, ...)``.

        A point without shots gives NaN. ``np.add.at``-free: one ``np.add.reduceat`` over the
        grouped order, linear in the number of shots.
        """
        v = np.asarray(values, dtype=float)
        n = len(self.points)
        out = np.full((n, *v.shape[1:]), np.nan)
        has = self.counts > 0
        if self.order.size:
            sums = np.add.reduceat(v[self.order], self.starts[:-1][has], axis=0)
            out[has] = sums / self.counts[has].reshape(-1, *([1] * (v.ndim - 1)))
        return out

    def median(self, values: FloatArray) -> FloatArray:
        """Per-point median of per-shot ``values`` (shape ``(m,)`` or ``(m, k)``, per column),
        shape ``(n,)`` or ``(n, k)``; NaN for a point without shots or with a NaN among them.

        Equal to ``np.median(values[self.shots(i)], axis=0)`` for every point, bit for bit (the
        middle element, or the mean of the two middle ones), in one sort of all the shots.
        """
        v = np.asarray(values, dtype=float)
        shots = v[self.order]
        if v.ndim == 1:
            return grouped_median(shots, self.counts)
        cols = shots.reshape(len(shots), -1)
        out = np.stack([grouped_median(cols[:, k], self.counts) for k in range(cols.shape[1])], 1)
        return out.reshape(len(self.points), *v.shape[1:])

    def spread(self, values: FloatArray) -> FloatArray:
        """Per-shot ``values`` (shape ``(m, ...)``) minus their point's mean; NaN for other shots."""
        v = np.asarray(values, dtype=float)
        out = np.full(v.shape, np.nan)
        ok = self.index >= 0
        out[ok] = v[ok] - self.mean(v)[self.index[ok]]
        return out


def group_by_point(meas: Measurements, points: list[str] | tuple[str, ...]) -> PointGroups:
    """Group the shots of ``meas`` by the named points, in one pass (linear in the shots).

    Every consumer that needs the shots of many points (barycentres, RP, AD/RD, orientations) uses
    this instead of one scan of all shots per point.

    Parameters
    ----------
    meas : Measurements
        The shots (m of them).
    points : sequence of str, length n
        Unique point names; shots of other points are left out (``index == -1``).

    Returns
    -------
    PointGroups
    """
    names = tuple(map(str, points))
    distinct, codes = meas.point_codes()
    if names == distinct:  # the shots' own names in their order (unique): the codes are the index
        return groups_from_index(names, codes)
    lookup = {p: i for i, p in enumerate(names)}
    if len(lookup) != len(names):
        raise ValueError("Expected unique point names")
    remap = np.fromiter((lookup.get(p, -1) for p in distinct), dtype=np.int64, count=len(distinct))
    index = remap[codes] if len(codes) else np.zeros(0, dtype=np.int64)
    return groups_from_index(names, index)


def groups_from_index(points: tuple[str, ...], index: IntArray) -> PointGroups:
    """The :class:`PointGroups` of shots whose point is ``points[index[i]]`` (-1: left out).

    Parameters
    ----------
    points : tuple of str, length n
        Unique point names.
    index : ndarray of int, shape (m,)
        Position in ``points`` of each shot's point, or -1 for a shot to leave out.
    """
    index = np.asarray(index, dtype=np.int64)
    counts = np.bincount(index[index >= 0], minlength=len(points)).astype(np.int64)
    kept = np.flatnonzero(index >= 0)
    order = kept[np.argsort(index[kept], kind="stable")]
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return PointGroups(
        points=tuple(points),
        index=_frozen(index, np.int64),
        counts=_frozen(counts, np.int64),
        order=_frozen(order, np.int64),
        starts=_frozen(starts, np.int64),
    )


def grouped_median(values: FloatArray, counts: IntArray) -> FloatArray:
    """Median of each run of ``values``: the first ``counts[0]`` values, the next ``counts[1]``, ...

    Parameters
    ----------
    values : ndarray, shape (k,)
        Values grouped in consecutive runs, ``k = counts.sum()``.
    counts : ndarray of int, shape (n,)
        Length of each run (0 allowed).

    Returns
    -------
    ndarray, shape (n,)
        ``np.median`` of each run, bit for bit (the middle value of the sorted run, or the mean
        ``(a + b) / 2`` of the two middle ones, as numpy computes it); NaN for an empty run or a
        run holding a NaN. No Python loop per run: the runs of one length are sorted as the rows
        of one matrix (a campaign has a few distinct numbers of cycles), or, with many distinct
        lengths, all values in one ``lexsort``.
    """
    v = np.asarray(values, dtype=float)
    c = np.asarray(counts, dtype=np.int64)
    out = np.full(len(c), np.nan)
    if not v.size:
        return out
    starts = np.concatenate([[0], np.cumsum(c)[:-1]])
    lengths = np.unique(c[c > 0])
    if len(lengths) > 64:
        return _grouped_median_lexsort(v, c, starts, out)
    for k in lengths.tolist():
        g = np.flatnonzero(c == k)
        rows = np.sort(v[starts[g][:, None] + np.arange(k)], axis=1)  # NaN last, as in a sort
        med = rows[:, (k - 1) // 2] if k % 2 else (rows[:, k // 2 - 1] + rows[:, k // 2]) / 2
        out[g] = np.where(np.isnan(rows[:, -1]), np.nan, med)
    return out


def _grouped_median_lexsort(
    v: FloatArray, c: IntArray, starts: IntArray, out: FloatArray
) -> FloatArray:
    """:func:`grouped_median` with one ``lexsort`` of all values (many distinct run lengths)."""
    group = np.repeat(np.arange(len(c)), c)
    srt = v[np.lexsort((v, group))]  # sorted within each run (NaN last)
    has = c > 0
    lo = srt[(starts + (c - 1) // 2)[has]]
    hi = srt[(starts + c // 2)[has]]
    med = np.where(c[has] % 2 == 1, lo, (lo + hi) / 2)
    nan = np.isnan(srt[(starts + c - 1)[has]])  # a NaN sorts last in its run
    out[has] = np.where(nan, np.nan, med)
    return out


PLANE_PREFIX = "BP_"
"""Point-name prefix of mounting-plane shots in a Measurements CSV."""


def plane_point_names(n: int) -> tuple[str, ...]:
    """``BP_01 .. BP_NN`` (three digits from 100 on)."""
    width = 2 if n < 100 else 3
    return tuple(f"{PLANE_PREFIX}{i:0{width}d}" for i in range(1, n + 1))


def link_measurements(
    poses: PoseSet, meas: Measurements, *, poses_source: str | None = None
) -> IntArray:
    """Index of the commanded pose of each shot, by ``point`` name.

    Parameters
    ----------
    poses : PoseSet
        The commanded poses (n of them).
    meas : Measurements
        The shots (m of them).
    poses_source : str, optional
        Name of the poses file, for the message.

    Returns
    -------
    ndarray of int, shape (m,)
        ``idx[i]`` is the row of ``poses`` that shot ``i`` measures.

    Raises
    ------
    DataFileError
        A shot whose point has no commanded pose; names the measurements file, its row and column
        ``'point'``.
    """
    index = {p: i for i, p in enumerate(poses.points)}
    out = np.empty(len(meas), dtype=np.int64)
    for k, p in enumerate(meas.point):
        i = index.get(p)
        if i is None:
            where = f" in {poses_source}" if poses_source else ""
            known = ", ".join(poses.points[:12]) + (", ..." if len(poses) > 12 else "")
            raise DataFileError(
                f"point {p!r} has no commanded pose{where} (poses: {known})",
                path=meas.source,
                row=int(meas.rows[k]) if meas.rows is not None else None,
                column="point",
            )
        out[k] = i
    return out
