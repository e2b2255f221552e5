"""Outlier screening of tracker shots: a typo must not move an AP or an RP by more than the noise.

Within a pose's cycles (ISO 9283 repeats the same command), a shot is an outlier when its distance
from the pose's median position exceeds ``max(SHOT_K * sigma, SHOT_FLOOR_M)``, where ``sigma`` is a
robust (median absolute deviation) per-axis scale of the shots about their medians, pooled over the
campaign and never below the pose's own. The median and the MAD are unmoved by a minority of bad
shots (up to half of a pose's cycles), unlike the mean and the standard deviation that AP and RP use.
Against the fit, :func:`screen_poses_against_fit` flags a pose of one or two shots whose position the
rigid fit of the other poses contradicts (a single-cycle pose cannot be screened within its cycles).

Outliers are excluded by default and always listed with their reason (``report.json`` section
``screening``, and a note in ``report.md``/``report.html``). Thresholds are documented in
``docs/plausibility.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robacc.datasets import Measurements, PointGroups, group_by_point, grouped_median

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

MAD_TO_SIGMA = 1.4826
"""The MAD of a normal distribution times this is its standard deviation."""
SHOT_K = 10.0
"""A shot more than this many robust sigmas (per axis) from its pose's median is an outlier; for
Gaussian noise a 3-D distance of 10 sigma has probability below 1e-20, so no honest shot is lost."""
SHOT_FLOOR_M = 0.05e-3
"""[m] ...and at least this far: a laser tracker's stated uncertainty, so that noise-free or
quantised data (MAD = 0) do not make every shot an outlier."""
MIN_SHOTS = 3
"""A pose needs this many shots for a median that a single bad shot cannot move."""
FIT_K = 5.0
"""Against the fit: a pose of one or two shots whose residual exceeds this many times the median
residual of the poses..."""
FIT_FLOOR_M = 5e-3
"""[m] ...and at least this much, is an outlier (half the accuracy class of
:data:`robacc.assessment.plausibility.ACCURACY_CLASS_M`)."""
FIT_MAX_FRACTION = 0.1
"""Against the fit, at most this fraction of the poses (and at least one) may be screened out:
more is not a typo but a systematic error, left to the plausibility gates."""


@dataclass(frozen=True)
class Outlier:
    """One excluded shot (or pose) and why.

    Attributes
    ----------
    point : str
    cycle : int
        Cycle number of the shot (0 for a pose screened against the fit).
    row : int or None
        Line of the shot in the measurements file, when known.
    distance_mm : float
        Distance from the pose's median (or from the fit) [mm].
    threshold_mm : float
        The screening threshold it exceeded [mm].
    reason : str
        One sentence for the report.
    """

    point: str
    cycle: int
    row: int | None
    distance_mm: float
    threshold_mm: float
    reason: str

    def to_report_dict(self) -> dict[str, Any]:
        return {
            "point": self.point,
            "cycle": self.cycle,
            "row": self.row,
            "distance_mm": self.distance_mm,
            "threshold_mm": self.threshold_mm,
            "reason": self.reason,
        }


@dataclass(frozen=True, eq=False)
class ScreeningResult:
    """What the screening found in a campaign.

    Attributes
    ----------
    outliers : tuple of Outlier
    outlier_mask : ndarray of bool, shape (m,)
        True for the shots of ``outliers`` (index into the screened Measurements).
    sigma_mm : float
        The pooled robust per-axis scale of the shots about their pose medians [mm].
    unscreened : tuple of str
        Poses with fewer than :data:`MIN_SHOTS` shots (not screened within their cycles).
    undecided : tuple of str
        Poses of two shots that disagree beyond the threshold: which one is wrong cannot be told.
    excluded : bool
        Whether the outliers are left out (the default) or kept (``--keep-outliers``).
    """

    outliers: tuple[Outlier, ...]
    outlier_mask: BoolArray
    sigma_mm: float
    unscreened: tuple[str, ...] = ()
    undecided: tuple[str, ...] = ()
    excluded: bool = True

    def apply(self, meas: Measurements) -> Measurements:
        """``meas`` without the outliers (unchanged when there are none or they are kept)."""
        if not self.excluded or not self.outlier_mask.any():
            return meas
        return subset(meas, ~self.outlier_mask)

    def merged(self, other: ScreeningResult) -> ScreeningResult:
        """Both results' outliers; ``other`` screened the same shots (its mask indexes them too)."""
        return ScreeningResult(
            outliers=self.outliers + other.outliers,
            outlier_mask=self.outlier_mask | other.outlier_mask,
            sigma_mm=self.sigma_mm,
            unscreened=self.unscreened,
            undecided=self.undecided + other.undecided,
            excluded=self.excluded,
        )

    def note(self) -> str | None:
        """One line for the report's notes, or None when nothing was found."""
        if not self.outliers and not self.undecided:
            return None
        parts = []
        if self.outliers:
            verb = "excluded" if self.excluded else "kept (--keep-outliers)"
            first = "; ".join(o.reason for o in self.outliers[:3])
            more = f"; and {len(self.outliers) - 3} more" if len(self.outliers) > 3 else ""
            parts.append(f"screening: {len(self.outliers)} outlier shot(s) {verb}: {first}{more}")
        if self.undecided:
            parts.append(
                "two cycles disagree and neither can be preferred (kept): "
                + ", ".join(self.undecided)
            )
        return "; ".join(parts)

    def to_report_dict(self) -> dict[str, Any]:
        return {
            "excluded": self.excluded,
            "n_outliers": len(self.outliers),
            "outliers": [o.to_report_dict() for o in self.outliers],
            "sigma_mm": self.sigma_mm,
            "threshold": {
                "shot_k_sigma": SHOT_K,
                "shot_floor_mm": SHOT_FLOOR_M * 1e3,
                "min_shots": MIN_SHOTS,
                "fit_k_median": FIT_K,
                "fit_floor_mm": FIT_FLOOR_M * 1e3,
            },
            "unscreened": list(self.unscreened),
            "undecided": list(self.undecided),
        }


def subset(meas: Measurements, keep: BoolArray) -> Measurements:
    """The shots of ``meas`` where ``keep`` (shape (m,)) is True, every per-shot field alike."""
    return meas.take(np.flatnonzero(keep))


def group_shots(
    point: Sequence[str], names: Sequence[str]
) -> tuple[NDArray[np.int64], list[NDArray[np.int64]]]:
    """Index of each shot's point in ``names`` (-1: another point) and the shots of each name.

    Parameters
    ----------
    point : sequence of str, length m
        The point name of every shot (``Measurements.point``).
    names : sequence of str, length n
        Unique names to group by.
    """
    lookup = {p: i for i, p in enumerate(names)}
    index = np.fromiter((lookup.get(p, -1) for p in point), dtype=np.int64, count=len(point))
    order = np.argsort(index, kind="stable")
    starts = np.searchsorted(index[order], np.arange(len(names) + 1))
    return index, [order[starts[g] : starts[g + 1]] for g in range(len(names))]


def group_means(p: FloatArray, shots: Sequence[NDArray[np.int64]]) -> FloatArray:
    """Mean position of each group of shots (NaN for an empty group), shape (n, 3)."""
    return np.array([p[s].mean(axis=0) if s.size else np.full(3, np.nan) for s in shots])


def _groups_of(shots: Sequence[NDArray[np.int64]], m: int) -> PointGroups:
    """The :class:`~robacc.datasets.PointGroups` of explicit groups of shot indices (disjoint)."""
    counts = np.array([len(s) for s in shots], dtype=np.int64)
    order = np.concatenate([np.asarray(s, dtype=np.int64) for s in shots] or [np.zeros(0, int)])
    index = np.full(m, -1, dtype=np.int64)
    index[order] = np.repeat(np.arange(len(shots)), counts)
    return PointGroups(
        points=tuple(str(i) for i in range(len(shots))),
        index=index,
        counts=counts,
        order=order,
        starts=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
    )


def robust_deviations(
    p: FloatArray, shots: Sequence[NDArray[np.int64]] | PointGroups
) -> FloatArray:
    """Per-shot deviation [m] from the coordinate-wise median of its group, shape (m, 3).

    Parameters
    ----------
    p : ndarray, shape (m, 3)
        Shot positions [m].
    shots : PointGroups, or sequence of int arrays
        The groups (:func:`robacc.datasets.group_by_point`, or the shots of each group as
        :func:`group_shots` returns them); shots of no group get NaN.
    """
    groups = shots if isinstance(shots, PointGroups) else _groups_of(shots, len(p))
    p = np.asarray(p, dtype=float)
    dev = np.full(p.shape, np.nan)
    ok = groups.index >= 0
    dev[ok] = p[ok] - groups.median(p)[groups.index[ok]]
    return dev


def screen_cycles(meas: Measurements, *, exclude: bool = True) -> ScreeningResult:
    """Screen the shots of every point against the median of the point's cycles.

    Parameters
    ----------
    meas : Measurements
        Tracker shots, several cycles per point (instrument frame; the screening is invariant to
        the frame).
    exclude : bool
        Record whether the outliers are to be left out (:meth:`ScreeningResult.apply`).

    Returns
    -------
    ScreeningResult
        Every shot farther than ``max(SHOT_K * sigma, SHOT_FLOOR_M)`` from its pose's median, where
        ``sigma`` is the larger of the campaign's pooled and the pose's own robust scale.
    """
    names = meas.names()
    groups = group_by_point(meas, names)
    gi, counts = groups.index, groups.counts
    dev = robust_deviations(meas.p_tracker, groups)
    ok = (gi >= 0) & (counts[np.maximum(gi, 0)] >= MIN_SHOTS)
    absdev = np.abs(dev)
    pooled = MAD_TO_SIGMA * float(np.median(absdev[ok])) if ok.any() else 0.0
    dist = np.linalg.norm(dev, axis=1)
    # the pose's own robust scale: the median of its 3 * k absolute deviations
    own = MAD_TO_SIGMA * grouped_median(absdev[groups.order].ravel(), 3 * counts)
    thr = np.maximum(SHOT_K * np.maximum(pooled, own), SHOT_FLOOR_M)
    screened = counts >= MIN_SHOTS
    mask = np.zeros(len(meas), dtype=bool)
    hit = ok & (dist > thr[np.maximum(gi, 0)])
    mask[hit] = True
    outliers = [
        _shot_outlier(meas, names, groups, int(i), float(dist[i]), thr) for i in np.flatnonzero(hit)
    ]
    # grouped order, as the loop over points found them
    outliers.sort(key=lambda o: (groups.index[o[0]], o[0]))
    pair = np.flatnonzero(counts == 2)
    thr2 = max(SHOT_K * pooled, SHOT_FLOOR_M)
    undecided = []
    if pair.size:
        a, b = groups.order[groups.starts[pair]], groups.order[groups.starts[pair] + 1]
        gap = np.linalg.norm(meas.p_tracker[a] - meas.p_tracker[b], axis=1)
        undecided = [names[g] for g in pair[gap > 2 * thr2]]
    return ScreeningResult(
        outliers=tuple(o[1] for o in outliers),
        outlier_mask=mask,
        sigma_mm=pooled * 1e3,
        unscreened=tuple(n for g, n in enumerate(names) if not screened[g]),
        undecided=tuple(undecided),
        excluded=exclude,
    )


def _shot_outlier(
    meas: Measurements,
    names: Sequence[str],
    groups: PointGroups,
    i: int,
    dist: float,
    thr: FloatArray,
) -> tuple[int, Outlier]:
    """Shot ``i`` (its index, for the order) as an :class:`Outlier` of its pose's cycles."""
    g = int(groups.index[i])
    row = None if meas.rows is None else int(meas.rows[i])
    at = f" (row {row})" if row is not None else ""
    t, cyc = float(thr[g]), int(meas.cycle[i])
    return i, Outlier(
        point=names[g],
        cycle=cyc,
        row=row,
        distance_mm=float(dist * 1e3),
        threshold_mm=float(t * 1e3),
        reason=(
            f"{names[g]} cycle {cyc}{at} is {dist * 1e3:.3g} mm from the median of its "
            f"{int(groups.counts[g])} cycles (threshold {t * 1e3:.3g} mm)"
        ),
    )


def screen_poses_against_fit(
    *,
    p_commanded: FloatArray,
    p_measured: FloatArray,
    n_shots: Sequence[int],
) -> list[tuple[int, float, float]]:
    """Poses of one or two shots that the rigid fit of the other poses contradicts.

    Worst first: fit, drop the worst-fitting pose if it is beyond the threshold, refit without it,
    and so on; a typo cannot pull the fit towards itself and hide (as it would in one fit).

    Parameters
    ----------
    p_commanded : ndarray, shape (n, 3)
        Commanded positions [m] (base frame).
    p_measured : ndarray, shape (n, 3)
        Cycle-averaged measured positions [m] (instrument frame).
    n_shots : sequence of int, length n
        Shots of each pose; only poses with fewer than :data:`MIN_SHOTS` are screened here (the
        others were screened within their cycles, and a pose whose every cycle is off is a
        plausibility question, not a typo).

    Returns
    -------
    list of (index, residual [m], threshold [m])
        The residual of each flagged pose against the fit of the poses kept; at most
        ``max(1, FIT_MAX_FRACTION * n)`` poses, and none when more qualify (a systematic error).
    """
    from robacc.geometry.registration import fit_rigid_transform, point_set_rank

    c = np.asarray(p_commanded, dtype=float)
    m = np.asarray(p_measured, dtype=float)
    n = len(c)
    if n < 5:
        return []
    cap = max(1, int(FIT_MAX_FRACTION * n))
    keep = np.ones(n, dtype=bool)
    small = np.asarray(n_shots) < MIN_SHOTS

    def residuals(use: BoolArray) -> FloatArray:
        T = fit_rigid_transform(p_from=c[use], p_to=m[use]).T
        return np.asarray(np.linalg.norm(m - (c @ T[:3, :3].T + T[:3, 3]), axis=1), dtype=float)

    removed: list[int] = []
    while True:
        cand = np.flatnonzero(keep & small)
        if cand.size == 0 or point_set_rank(c[keep]) < 2:
            break
        worst = int(cand[np.argmax(residuals(keep)[cand])])
        rest = keep.copy()
        rest[worst] = False
        if point_set_rank(c[rest]) < 2:
            break
        r = residuals(rest)  # the worst pose against the fit of the others (leave-one-out)
        thr = max(FIT_K * float(np.median(r[rest])), FIT_FLOOR_M)
        if r[worst] <= thr:
            break
        if len(removed) == cap:
            return []
        keep = rest
        removed.append(worst)
    if not removed:
        return []
    r = residuals(keep)
    thr = max(FIT_K * float(np.median(r[keep])), FIT_FLOOR_M)
    return [(i, float(r[i]), thr) for i in removed]
