"""Density design: calibration poses that cover a work region densely enough for the residual model.

The residual model (:mod:`robacc.estimation.residual_model`) corrects the physics only near the
poses it was trained on: on the IPA UR10 data its held-out gain follows the distance of a test pose
to the nearest training pose (issue 17). This module turns that into campaign advice: given the
region a user will work in (a TCP box or a list of targets), it picks calibration poses such that
every sample of the region lies within a *coverage distance* of one of them, and says how many
that takes.

- metric: the one the model's kernel uses. Features ``(sin q_j, cos q_j)`` of the joints (default
  q1..q5, :func:`~robacc.estimation.residual_model.features_from_joints`), each pair divided by
  its joint's length scale; the distance is Euclidean in that space,
  ``d(q, q') = sqrt(sum_j (2 sin((q_j - q'_j) / 2) / ell_j)^2)`` (about ``|dq_j| / ell_j`` for
  small differences): the ARD kernel's correlation is ``exp(-d^2 / 2)``. For a fitted model with
  one kernel per base axis the smallest length scale of each joint is used, so a covered sample is
  covered for every axis.
- region: a box is sampled on a grid of TCP positions with one tool orientation; targets are taken
  as they are. Every sample is solved in one IK branch (the region centre's solution, front
  shoulder and elbow up where one exists) by continuation outward from the centre, so neighbouring
  samples get neighbouring joints; samples without a solution in that branch and inside the joint
  limits are reported as unreachable, not covered.
- cover: greedy set cover over the samples (candidate calibration poses are the samples
  themselves, so every pose is reachable, in the limits and in the branch): repeatedly take the
  sample whose ball of the coverage radius holds the most uncovered samples (exact gains updated
  as samples are covered, neighbours from a k-d tree), then drop poses whose samples are all
  covered twice. Cost ``O(n log n + n b)`` for ``n`` samples with ``b`` neighbours each, plus one
  ``argmax`` over ``n`` gains per pose; when the balls are huge (few poses) a farthest-point
  cover, ``O(n k)``, is used instead. Every sample is then within the
  radius of a pose by construction (checked, not assumed).

SI throughout: positions [m], angles [rad]; distances in the scaled feature metric are unitless.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robacc.datasets import PoseSet
from robacc.errors import EstimationError, ReachabilityError
from robacc.estimation.residual_model import ResidualModel, features_from_joints
from robacc.kinematics.model import RobotModel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = [
    "DEFAULT_COVERAGE",
    "DEFAULT_LENGTH_SCALES",
    "CoverageMetric",
    "DensityDesign",
    "box_samples",
    "cover_samples",
    "density_design",
    "design_for_box",
    "design_for_targets",
    "grid_spacing",
    "metric_from_residual_model",
    "solve_in_branch",
]

#: Length scales of q1..q5 [feature units] when no fitted model is given: the ARD fits on the IPA
#: UR10 data of issue 17 (q1 about 0.07, q2 0.04-0.08, q3 and q4 about 0.13, q5 long; 1.0 stands
#: for "long": q5 then counts little).
DEFAULT_LENGTH_SCALES = (0.07, 0.06, 0.13, 0.13, 1.0)
#: Default coverage distance (scaled feature metric): 0.5, a kernel correlation of 0.88. In the
#: within-series hold-out of issue 17 on the IPA UR10 data, held-out rows within 0.5 of a training
#: row (default scales) were corrected from 0.43 to 0.11-0.15 mm, those at 0.5-1 only to
#: 0.21-0.29 mm (benchmarks/experiments/density_coverage.py; docs/design.md).
DEFAULT_COVERAGE = 0.5
#: Most region samples one design takes (memory and time: each costs an IK solve).
MAX_SAMPLES = 400_000
#: Most samples the automatic grid step of a box gives.
AUTO_MAX_SAMPLES = 60_000
#: Most neighbour pairs the set cover builds; beyond, the farthest-point cover is used.
MAX_PAIRS = 20_000_000
#: Most poses put in a nearest-neighbour measuring order.
MAX_TOUR = 20_000
#: Position [m] and orientation [rad] tolerance of an IK solution.
IK_TOL = 1e-9
#: Width of a continuation ring [m] (pose key distance from the region's centre).
_RING = 0.04
#: Largest joint change from a continuation seed [rad]: a larger one is a jump to another branch.
_MAX_STEP = math.radians(60.0)


@dataclass(frozen=True)
class CoverageMetric:
    """The scaled joint-feature metric of the residual model.

    Attributes
    ----------
    joints : tuple of int
        0-based joints of the features.
    length_scales : tuple of float
        One per joint, feature units (about rad for small differences), > 0.
    source : str
        Where the length scales come from (for the printout).
    """

    joints: tuple[int, ...] = (0, 1, 2, 3, 4)
    length_scales: tuple[float, ...] = DEFAULT_LENGTH_SCALES
    source: str = "default (ARD fits on the IPA UR10 data, issue 17)"

    def __post_init__(self) -> None:
        ell = np.asarray(self.length_scales, dtype=float)
        if len(self.joints) == 0 or len(self.joints) != ell.size:
            raise EstimationError(
                f"Expected one length scale per joint, got {ell.size} for joints "
                f"{[j + 1 for j in self.joints]}"
            )
        if not np.all(np.isfinite(ell) & (ell > 0)):
            raise EstimationError(f"Expected finite length scales > 0, got {ell.tolist()}")
        if min(self.joints) < 0 or len(set(self.joints)) != len(self.joints):
            raise EstimationError(f"Expected distinct 0-based joints, got {self.joints}")

    def embed(self, q: ArrayLike) -> FloatArray:
        """Scaled features of joints ``q (n, n_joints)`` [rad], shape ``(n, 2 len(joints))``:
        Euclidean distance between rows is the metric."""
        x = features_from_joints(q, self.joints)
        return np.asarray(x / np.repeat(np.asarray(self.length_scales), 2))


def metric_from_residual_model(model: ResidualModel, *, source: str = "") -> CoverageMetric:
    """The metric of a fitted residual model: per joint the smallest length scale of its kernels.

    A sample within distance ``r`` in this metric is within ``r`` in every kernel's own metric.
    """
    ell = np.min([np.asarray(k.length_scales, dtype=float) for k in model.kernels], axis=0)
    return CoverageMetric(
        joints=tuple(model.joints),
        length_scales=tuple(float(v) for v in ell),
        source=source or f"fitted residual model ({model.n_train} training rows)",
    )


@dataclass(frozen=True, eq=False)
class DensityDesign:
    """Calibration poses that cover a region, and how well.

    Attributes
    ----------
    poses : PoseSet
        The calibration poses (``C0001..``) in a measuring order (nearest neighbour in joint
        space): TCP pose by forward kinematics of ``q``, joints, branch labels.
    index : ndarray of int, shape (k,)
        Row of each pose among the reachable samples.
    samples_q : ndarray, shape (n, n_joints)
        Joints of the reachable samples [rad].
    distance : ndarray, shape (n,)
        Scaled distance of every reachable sample to its nearest calibration pose.
    covers : ndarray of int, shape (k,)
        Samples nearest to each pose.
    radius : float
        The coverage distance asked for.
    metric : CoverageMetric
    n_region : int
        Samples of the region (reachable or not).
    unreachable : ndarray of int
        Region samples without an IK solution in the branch inside the limits.
    branch : str
        IK branch of the samples ("mixed" for targets given with joints in several branches).
    method : str
        ``"greedy set cover"`` or ``"farthest point"``.
    check_distance : ndarray or None
        Distances of off-grid check points (random points of a box) to the nearest pose.
    step : float or None
        Grid step of a box [m].
    """

    poses: PoseSet
    index: IntArray
    samples_q: FloatArray
    distance: FloatArray
    covers: IntArray
    radius: float
    metric: CoverageMetric
    n_region: int
    unreachable: IntArray
    branch: str
    method: str
    check_distance: FloatArray | None = field(default=None)
    step: float | None = None

    @property
    def n_poses(self) -> int:
        return int(self.index.size)

    @property
    def max_distance(self) -> float:
        return float(self.distance.max())

    @property
    def p95_distance(self) -> float:
        return float(np.percentile(self.distance, 95))


# ------------------------------------------------------------------------------------- cover


def _neighbour_graph(z: FloatArray, radius: float) -> tuple[IntArray, IntArray] | None:
    """CSR (indptr, indices) of the radius graph with self-loops, None if above MAX_PAIRS."""
    from scipy.spatial import cKDTree

    n = z.shape[0]
    tree = cKDTree(z)
    # ordered pairs (self included), estimated from every ~n/2000-th ball: an exact dual-tree
    # count costs as much as the pairs themselves
    probe = z[:: max(1, n // 2000)]
    n_pairs = float(tree.query_ball_point(probe, radius, return_length=True).mean()) * n
    if n_pairs > MAX_PAIRS:
        return None
    from scipy.sparse import csr_matrix

    pairs = tree.query_pairs(radius, output_type="ndarray")
    rows = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(n)])
    cols = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(n)])
    # the CSR conversion groups by row in linear time (no sort needed)
    g = csr_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(n, n))
    return g.indptr.astype(np.int64), g.indices.astype(np.int64)


def _rows_of(indptr: IntArray, indices: IntArray, rows: IntArray) -> IntArray:
    """The concatenated neighbour lists of ``rows`` (a vectorised CSR row gather)."""
    starts = indptr[rows]
    lens = indptr[rows + 1] - starts
    offsets = np.repeat(starts - np.cumsum(lens) + lens, lens) + np.arange(int(lens.sum()))
    return indices[offsets]


def _greedy_set_cover(indptr: IntArray, indices: IntArray) -> list[int]:
    """Greedy set cover of all rows by the balls ``indices[indptr[i]:indptr[i+1]]``.

    Each step takes the ball with the most uncovered rows (the lowest index among ties); the gains
    are kept exact by subtracting every newly covered row from the balls that hold it (the graph
    is symmetric: those are its own neighbours), so a step costs one ``argmax`` over the gains.
    """
    n = indptr.size - 1
    gain = np.diff(indptr).astype(np.int64)
    covered = np.zeros(n, dtype=bool)
    chosen: list[int] = []
    left = n
    while left:
        i = int(np.argmax(gain))
        ball = indices[indptr[i] : indptr[i + 1]]
        new = ball[~covered[ball]]
        covered[new] = True
        left -= new.size
        chosen.append(i)
        np.subtract.at(gain, _rows_of(indptr, indices, new), 1)
    return _prune(indptr, indices, chosen)


def _prune(indptr: IntArray, indices: IntArray, chosen: list[int]) -> list[int]:
    """Drop chosen balls (latest first) whose rows are all covered by another chosen ball."""
    n = indptr.size - 1
    mult = np.zeros(n, dtype=np.int64)
    for i in chosen:
        mult[indices[indptr[i] : indptr[i + 1]]] += 1
    keep = []
    for i in reversed(chosen):
        ball = indices[indptr[i] : indptr[i + 1]]
        if np.all(mult[ball] >= 2):
            mult[ball] -= 1
        else:
            keep.append(i)
    return keep[::-1]


def _farthest_point_cover(z: FloatArray, radius: float) -> list[int]:
    """Gonzalez' farthest-point traversal until every row is within ``radius`` (``O(n k)``)."""
    c = int(np.argmin(((z - z.mean(axis=0)) ** 2).sum(axis=1)))
    chosen = [c]
    d = np.sqrt(((z - z[c]) ** 2).sum(axis=1))
    while d.max() > radius:
        c = int(np.argmax(d))
        chosen.append(c)
        np.minimum(d, np.sqrt(((z - z[c]) ** 2).sum(axis=1)), out=d)
    return chosen


def cover_samples(z: ArrayLike, radius: float) -> tuple[IntArray, FloatArray, str]:
    """Rows of ``z`` whose balls of ``radius`` cover every row.

    Parameters
    ----------
    z : array_like, shape (n, d)
        Points in the metric's space (:meth:`CoverageMetric.embed`), n >= 1.
    radius : float
        Coverage distance, > 0.

    Returns
    -------
    index : ndarray of int, shape (k,)
        The chosen rows.
    distance : ndarray, shape (n,)
        Distance of every row to its nearest chosen row (all <= ``radius``).
    method : str
        ``"greedy set cover"``, or ``"farthest point"`` when the radius graph is too large.
    """
    from scipy.spatial import cKDTree

    z = np.asarray(z, dtype=float)
    if z.ndim != 2 or z.shape[0] == 0:
        raise EstimationError(f"Expected a non-empty (n, d) sample array, got shape {z.shape}")
    if not (math.isfinite(radius) and radius > 0):
        raise EstimationError(f"Expected a coverage distance > 0, got {radius!r}")
    graph = _neighbour_graph(z, radius)
    if graph is None:
        chosen, method = _farthest_point_cover(z, radius), "farthest point"
    else:
        chosen, method = _greedy_set_cover(*graph), "greedy set cover"
    index = np.asarray(chosen, dtype=np.int64)
    distance, _ = cKDTree(z[index]).query(z)
    if distance.max() > radius * (1 + 1e-9):
        raise AssertionError("cover left a sample uncovered")  # a bug, never a user error
    return index, np.asarray(distance, dtype=float), method


# ----------------------------------------------------------------------------------------- IK


def _dls(
    model: RobotModel, T: FloatArray, q: FloatArray, iters: int
) -> tuple[FloatArray, FloatArray]:
    """Batched damped least squares on the full pose from ``q``; joints and max pose error."""
    from robacc.kinematics.chain import fk, jacobian_joints
    from robacc.kinematics.ik import pose_error

    q = np.array(q, dtype=float)
    err = np.full(q.shape[0], np.inf)
    eye = np.eye(model.n_joints)
    for _ in range(iters):
        e = pose_error(T, fk(model, q))
        err = np.max(np.abs(e), axis=-1)
        todo = err >= IK_TOL
        if not np.any(todo):
            break
        J = jacobian_joints(model, q[todo], orientation=True)
        JT = np.swapaxes(J, -1, -2)
        et = e[todo]
        lam = 1e-8 + 1e-3 * np.sum(et * et, axis=-1)
        dq = np.linalg.solve(JT @ J + lam[:, None, None] * eye, JT @ et[..., None])[..., 0]
        step = np.linalg.norm(dq, axis=-1, keepdims=True)
        q[todo] += dq * np.minimum(1.0, 0.3 / np.maximum(step, 1e-300))
    return q, err


def _into_limits(model: RobotModel, q: FloatArray) -> FloatArray:
    """Each angle shifted by a multiple of 2 pi into its limits where one fits (else unchanged)."""
    lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
    out = q.copy()
    for shift in (-2 * np.pi, 2 * np.pi, -4 * np.pi, 4 * np.pi):
        bad = (out < lo - 1e-9) | (out > hi + 1e-9)
        cand = q + shift
        fix = bad & (cand >= lo - 1e-9) & (cand <= hi + 1e-9)
        out = np.where(fix, cand, out)
    return out


def _labels(model: RobotModel, q: FloatArray) -> NDArray[np.str_]:
    """Branch labels (6R arms; ``"-"`` for other arms, which are followed by continuity only)."""
    if model.n_joints != 6:
        return np.full(q.shape[0], "-")
    from robacc.kinematics.ik import branch_labels

    return np.asarray(branch_labels(model, q))


def _best_solutions(
    model: RobotModel, T: FloatArray, branch: str | None, rng: np.random.Generator
) -> list[tuple[FloatArray, str] | None]:
    """Per pose of ``T (c, 4, 4)`` its best IK solution inside the limits, or None: in ``branch``
    if given, else front/up first, then the largest relative smallest singular value of the scaled
    Jacobian. 48 random starts per pose (inside the limits clipped to +-pi), all solved together
    (damped least squares, as :func:`robacc.kinematics.ik.ik_numeric` does one start at a time)."""
    from robacc.kinematics.chain import jacobian_joints

    c, n_starts = T.shape[0], 48
    lim = np.clip(model.joint_limits, -np.pi, np.pi)
    q0 = rng.uniform(lim[:, 0], lim[:, 1], size=(c * n_starts, model.n_joints))
    qs, err = _dls(model, np.repeat(T, n_starts, axis=0), q0, 80)
    qs = _into_limits(model, qs)
    good = (err < IK_TOL) & model.within_limits(qs)
    owner = np.repeat(np.arange(c), n_starts)
    out: list[tuple[FloatArray, str] | None] = []
    for k in range(c):
        qk = qs[good & (owner == k)]
        if qk.shape[0] == 0:
            out.append(None)
            continue
        labels = _labels(model, qk)
        J = np.array(jacobian_joints(model, qk, orientation=True))
        J[:, :3, :] /= max(float(np.abs(model.dh[:, 1:3]).sum()), 0.05)  # m -> rad at arm size
        sv = np.linalg.svd(J, compute_uv=False)
        score = sv[:, -1] / sv[:, 0]
        if branch is not None:
            score = np.where(labels == branch, score + 10.0, -np.inf)
        else:
            score = score + 4.0 * np.char.startswith(labels.astype(str), "front/up")
        best = int(np.argmax(score))
        out.append((qk[best], str(labels[best])) if np.isfinite(score[best]) else None)
    return out


def _seed_solution(
    model: RobotModel, T: FloatArray, branch: str | None, rng: np.random.Generator
) -> tuple[int, FloatArray, str] | None:
    """The first pose of ``T (c, 4, 4)`` with a solution (:func:`_best_solutions`), and it."""
    for k, got in enumerate(_best_solutions(model, T, branch, rng)):
        if got is not None:
            return k, got[0], got[1]
    return None


def _seed_candidates(key: FloatArray, n: int = 9) -> list[int]:
    """The pose nearest the centroid, then farthest-point picks: where to seed the branch."""
    i0 = int(np.argmin(((key - key.mean(axis=0)) ** 2).sum(axis=1)))
    out = [i0]
    d = np.sqrt(((key - key[i0]) ** 2).sum(axis=1))
    while len(out) < min(n, key.shape[0]) and d.max() > 0:
        out.append(int(np.argmax(d)))
        np.minimum(d, np.sqrt(((key - key[out[-1]]) ** 2).sum(axis=1)), out=d)
    return out


def _pose_key(T: FloatArray) -> FloatArray:
    """Position [m] and 0.1 m x rotation matrix: a continuous distance between poses."""
    return np.concatenate([T[:, :3, 3], 0.1 * T[:, :3, :3].reshape(-1, 9)], axis=1)


def solve_in_branch(
    model: RobotModel,
    T_base_tcp: ArrayLike,
    *,
    branch: str | None = None,
    multistart: bool = False,
    rng: np.random.Generator | None = None,
) -> tuple[FloatArray, NDArray[np.bool_], str]:
    """Joints of every pose in one IK branch, by continuation from the poses' centre.

    The seed is the pose nearest the centroid (or, if it has no solution, the first of eight
    poses spread over the region that has one), solved from 48 random starts inside the limits
    (damped least squares on the full pose, as :func:`robacc.kinematics.ik.ik_numeric`, batched)
    in ``branch`` if given, else front shoulder and elbow up where one exists, else the best
    conditioned; the others are solved in rings of growing distance from it, each from its nearest
    solved neighbour, and kept when the solution reaches the pose, lies inside the limits, carries
    the seed's branch label (6R arms) and moves no joint more than 60 deg from its neighbour.

    Parameters
    ----------
    T_base_tcp : array_like, shape (n, 4, 4)
        TCP poses [m], base frame.
    branch : str, optional
        A label such as ``"front/up/flip"`` (docs/conventions.md).
    multistart : bool
        Solve the poses that continuation did not reach from random starts too (in the branch):
        for scattered targets; a dense grid does not need it.

    Returns
    -------
    q : ndarray, shape (n, n_joints)
        Joints [rad] (NaN where not solved).
    ok : ndarray of bool, shape (n,)
    branch : str
        The branch followed.

    Raises
    ------
    ReachabilityError
        The seed pose has no solution (in ``branch``) inside the limits.
    """
    from scipy.spatial import cKDTree

    T = np.asarray(T_base_tcp, dtype=float)
    rng = np.random.default_rng(0) if rng is None else rng
    key = _pose_key(T)
    cands = _seed_candidates(key)
    seed = _seed_solution(model, T[cands], branch, rng)
    if seed is None:
        where = f" in branch {branch}" if branch else ""
        c = np.round(T[:, :3, 3].mean(axis=0) * 1e3, 1).tolist()
        raise ReachabilityError(
            f"{model.name}: none of {len(cands)} poses spread over the region "
            f"(centre {c} mm) has an IK solution{where} inside the joint limits: the region is "
            "out of reach (check the box, the units and --rpy-deg)"
        )
    i0, q0, label = cands[seed[0]], seed[1], seed[2]
    n = T.shape[0]
    q = np.full((n, model.n_joints), np.nan)
    ok = np.zeros(n, dtype=bool)
    q[i0], ok[i0] = q0, True
    ring = np.floor(np.linalg.norm(key - key[i0], axis=1) / _RING).astype(np.int64)
    for _pass in range(2):  # a second pass retries from neighbours solved later
        for r in np.unique(ring):
            idx = np.flatnonzero((ring == r) & ~ok)
            if idx.size == 0 or not ok.any():
                continue
            solved = np.flatnonzero(ok)
            _, near = cKDTree(key[solved]).query(key[idx])
            q_seed = q[solved[near]]
            qn, err = _dls(model, T[idx], q_seed, 40)
            good = (err < 1e-8) & np.all(np.abs(qn - q_seed) < _MAX_STEP, axis=1)
            qn = _into_limits(model, qn)
            good &= model.within_limits(qn) & (_labels(model, qn) == label)
            q[idx[good]], ok[idx[good]] = qn[good], True
    if multistart and not ok.all():
        # poses that continuation missed (far from any solved one): each from random starts
        bad = np.flatnonzero(~ok)
        for start in range(0, bad.size, 256):
            chunk = bad[start : start + 256]
            for i, got in zip(chunk, _best_solutions(model, T[chunk], label, rng), strict=True):
                if got is not None:
                    q[i], ok[i] = got[0], True
    return q, ok, label


# ------------------------------------------------------------------------------------ regions


def _grid_counts(lo: FloatArray, hi: FloatArray, step: float) -> list[int]:
    return [
        int(np.ceil((b - a) / step - 1e-9)) + 1 if b > a else 1 for a, b in zip(lo, hi, strict=True)
    ]


def _check_box(lo: ArrayLike, hi: ArrayLike) -> tuple[FloatArray, FloatArray]:
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite([*lo, *hi])):
        raise EstimationError(f"Expected a box of 3 finite lower and upper bounds, got {lo}, {hi}")
    if np.any(hi < lo):
        raise EstimationError(f"Expected box bounds min <= max, got min {lo} and max {hi} [m]")
    return lo, hi


def box_samples(lo: ArrayLike, hi: ArrayLike, step: float) -> FloatArray:
    """Grid of TCP positions in the box ``[lo, hi]`` [m], corners included, at most ``step`` [m]
    apart along each axis (C order: x slowest).

    Returns
    -------
    ndarray, shape (n, 3)
        Positions [m]; an axis of zero extent holds one value.
    """
    lo, hi = _check_box(lo, hi)
    if not (math.isfinite(step) and step > 0):
        raise EstimationError(f"Expected a grid step > 0, got {step!r}")
    counts = _grid_counts(lo, hi, step)
    if math.prod(counts) > MAX_SAMPLES:
        raise EstimationError(
            f"Expected at most {MAX_SAMPLES} region samples, the step {step * 1e3:g} mm gives "
            f"{math.prod(counts)}: use a larger step"
        )
    axes = [np.linspace(a, b, c) for a, b, c in zip(lo, hi, counts, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def default_step(lo: ArrayLike, hi: ArrayLike, n_samples: int = 10_000) -> float:
    """The grid step [m] that gives about ``n_samples`` samples in the box (its non-zero extents)."""
    ext = np.asarray(hi, dtype=float) - np.asarray(lo, dtype=float)
    ext = ext[ext > 0]
    if ext.size == 0:
        return 1.0
    return float((np.prod(ext) / n_samples) ** (1.0 / ext.size))


def grid_spacing(metric: CoverageMetric, q: FloatArray, counts: Sequence[int]) -> FloatArray:
    """Scaled distances between neighbouring grid samples (along x, y and z; unsolved skipped).

    Parameters
    ----------
    q : ndarray, shape (prod(counts), n_joints)
        Joints of the grid of :func:`box_samples` [rad], NaN where not solved.
    counts : sequence of 3 int
        Samples along x, y, z.
    """
    ok = np.all(np.isfinite(q), axis=1)
    z = np.full((q.shape[0], 2 * len(metric.joints)), np.nan)
    z[ok] = metric.embed(q[ok])
    g = z.reshape(*counts, -1)
    out = []
    for ax in range(3):
        if counts[ax] > 1:
            d = np.sqrt((np.diff(g, axis=ax) ** 2).sum(axis=-1)).ravel()
            out.append(d[np.isfinite(d)])
    return np.concatenate(out) if out else np.zeros(0)


def _poses_of(model: RobotModel, q: FloatArray) -> PoseSet:
    from robacc.geometry.frames import rpy_from_matrix
    from robacc.kinematics.chain import fk

    T = fk(model, q)
    labels = _labels(model, q)
    return PoseSet(
        points=tuple(f"C{i + 1:04d}" for i in range(q.shape[0])),
        p_base=T[:, :3, 3],
        rpy=rpy_from_matrix(T[:, :3, :3]),
        q=q,
        branch=None if model.n_joints != 6 else tuple(str(b) for b in labels),
    )


def density_design(
    model: RobotModel,
    samples_q: ArrayLike,
    *,
    radius: float = DEFAULT_COVERAGE,
    metric: CoverageMetric | None = None,
    n_region: int | None = None,
    unreachable: ArrayLike | None = None,
    branch: str = "",
) -> DensityDesign:
    """Calibration poses among the samples ``samples_q (n, n_joints)`` [rad] that cover them all.

    Every sample lies within ``radius`` (scaled feature metric) of a pose; see the module docstring.
    """
    metric = CoverageMetric() if metric is None else metric
    q = np.asarray(samples_q, dtype=float)
    if q.ndim != 2 or q.shape[0] == 0:
        raise EstimationError(f"Expected a non-empty (n, n_joints) joint array, got {q.shape}")
    if q.shape[1] != model.n_joints:
        raise EstimationError(f"Expected {model.n_joints} joints per sample, got {q.shape[1]}")
    if max(metric.joints) >= model.n_joints:
        raise EstimationError(
            f"The metric uses joint {max(metric.joints) + 1}, {model.name} has {model.n_joints}"
        )
    z = metric.embed(q)
    index, distance, method = cover_samples(z, radius)
    index = index[_tour(q[index])]
    from scipy.spatial import cKDTree

    _, nearest = cKDTree(z[index]).query(z)
    covers = np.bincount(nearest, minlength=index.size).astype(np.int64)
    return DensityDesign(
        poses=_poses_of(model, q[index]),
        index=index,
        samples_q=q,
        distance=distance,
        covers=covers,
        radius=float(radius),
        metric=metric,
        n_region=q.shape[0] if n_region is None else int(n_region),
        unreachable=np.asarray([] if unreachable is None else unreachable, dtype=np.int64),
        branch=branch,
        method=method,
    )


def _tour(q: FloatArray) -> IntArray:
    """A measuring order: nearest neighbour in joint space [rad] from the pose of smallest q1
    (``O(k^2)``; above :data:`MAX_TOUR` poses the order is kept)."""
    k = q.shape[0]
    if k > MAX_TOUR or k < 3:
        return np.arange(k)
    order = np.empty(k, dtype=np.int64)
    sq = (q**2).sum(axis=1)  # |q_j - q_i|^2 = |q_j|^2 - 2 q_j.q_i + |q_i|^2: one product a step
    i = int(np.argmin(q[:, 0]))
    for n in range(k):
        order[n] = i
        sq[i] = np.inf
        if n < k - 1:
            i = int(np.argmin(sq - 2.0 * (q @ q[i])))
    return order


def _frames(p: FloatArray, R: FloatArray) -> FloatArray:
    T = np.tile(np.eye(4), (p.shape[0], 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = p
    return T


def design_for_box(
    model: RobotModel,
    lo: ArrayLike,
    hi: ArrayLike,
    *,
    rpy: ArrayLike,
    step: float | None = None,
    radius: float = DEFAULT_COVERAGE,
    metric: CoverageMetric | None = None,
    branch: str | None = None,
    n_check: int = 1000,
    max_auto_samples: int = AUTO_MAX_SAMPLES,
    rng: np.random.Generator | None = None,
) -> DensityDesign:
    """Cover the TCP box ``[lo, hi]`` [m] (base frame) held at orientation ``rpy`` [rad].

    ``step`` [m] is the grid spacing. By default it is chosen from the metric: a pilot grid of
    about 4000 samples is solved, and the step scaled so that the median scaled distance between
    neighbouring samples is half of ``radius`` (the cover then works on a grid fine against the
    balls it places), within 1000 .. ``max_auto_samples`` samples. With
    ``n_check`` > 0, as many uniform random points of the box are solved (from the nearest grid
    sample) and their distances to the poses kept in ``check_distance``: the coverage between the
    grid samples, which the cover itself guarantees only up to the grid's spacing.

    Raises
    ------
    ReachabilityError
        The box's centre pose has no solution inside the limits (in ``branch``).
    EstimationError
        Malformed box, step or radius.
    """
    from robacc.geometry.frames import matrix_from_rpy

    lo, hi = _check_box(lo, hi)
    metric = CoverageMetric() if metric is None else metric
    if not (math.isfinite(radius) and radius > 0):
        raise EstimationError(f"Expected a coverage distance > 0, got {radius!r}")
    rng = np.random.default_rng(0) if rng is None else rng
    R = matrix_from_rpy(np.asarray(rpy, dtype=float))
    if step is None:
        step = _auto_step(model, lo, hi, R, radius, metric, branch, max_auto_samples, rng)
    p = box_samples(lo, hi, step)
    q, ok, label = solve_in_branch(model, _frames(p, R), branch=branch, rng=rng)
    design = density_design(
        model, q[ok], radius=radius, metric=metric, n_region=p.shape[0],
        unreachable=np.flatnonzero(~ok), branch=label,
    )  # fmt: skip
    from dataclasses import replace

    design = replace(design, step=float(step))
    if n_check <= 0:
        return design
    return replace(design, check_distance=_check_between(model, design, p[ok], R, n_check, rng))


def _auto_step(
    model: RobotModel,
    lo: FloatArray,
    hi: FloatArray,
    R: FloatArray,
    radius: float,
    metric: CoverageMetric,
    branch: str | None,
    max_samples: int,
    rng: np.random.Generator,
) -> float:
    """The grid step [m] whose median neighbour spacing (scaled) is ``radius / 2``."""
    step0 = default_step(lo, hi, 4000)
    if np.all(hi == lo):
        return step0  # one point: no grid to space
    p = box_samples(lo, hi, step0)
    q, ok, _ = solve_in_branch(model, _frames(p, R), branch=branch, rng=rng)
    h = grid_spacing(metric, np.where(ok[:, None], q, np.nan), _grid_counts(lo, hi, step0))
    if h.size == 0:
        return step0
    # the spacing is about proportional to the step on a smooth map
    step = step0 * (radius / 2.0) / max(float(np.median(h)), 1e-12)
    lo_step = default_step(lo, hi, max_samples)
    hi_step = default_step(lo, hi, 1000)
    step = min(max(step, lo_step), hi_step)
    while math.prod(_grid_counts(lo, hi, step)) > max_samples:
        step *= 1.05  # the ceil of the counts can overshoot the target a little
    return float(step)


def _check_between(
    model: RobotModel,
    design: DensityDesign,
    p_grid: FloatArray,
    R: FloatArray,
    n_check: int,
    rng: np.random.Generator,
) -> FloatArray:
    """Distances of random points of the reachable grid's box to the nearest pose."""
    from scipy.spatial import cKDTree

    lo, hi = p_grid.min(axis=0), p_grid.max(axis=0)
    pc = rng.uniform(lo, hi, size=(n_check, 3))
    _, near = cKDTree(p_grid).query(pc)
    qs = design.samples_q[near]
    qc, err = _dls(model, _frames(pc, R), qs, 40)
    qc = _into_limits(model, qc)
    good = (err < 1e-8) & model.within_limits(qc) & (_labels(model, qc) == design.branch)
    z = design.metric.embed(qc[good])
    d, _ = cKDTree(design.metric.embed(design.poses.q)).query(z)  # type: ignore[arg-type]
    return np.asarray(d, dtype=float)


def design_for_targets(
    model: RobotModel,
    targets: PoseSet,
    *,
    radius: float = DEFAULT_COVERAGE,
    metric: CoverageMetric | None = None,
    branch: str | None = None,
    rng: np.random.Generator | None = None,
) -> DensityDesign:
    """Cover a list of targets: their joints where given, else IK in one branch.

    Targets with joints keep them (and their branches); the calibration poses are targets. Targets
    without joints are solved by :func:`solve_in_branch` (``branch``, else the file's one branch if
    it names one, else front/up; scattered targets that continuation misses from random starts in
    that branch); every target must then be reachable.

    Raises
    ------
    EstimationError
        No targets.
    ReachabilityError
        A target without joints has no solution in the branch inside the limits (named).
    """
    from robacc.geometry.frames import matrix_from_rpy

    if len(targets) == 0:
        raise EstimationError("Expected at least one target pose, got an empty list")
    if targets.q is not None:
        if branch is not None:
            raise EstimationError(
                "the targets carry joints, which fix their branches: drop the branch, or the "
                "joint columns"
            )
        q = np.asarray(targets.q, dtype=float)
        if q.shape[1] != model.n_joints:
            raise EstimationError(f"Expected {model.n_joints} joints per target, got {q.shape[1]}")
        bad = np.flatnonzero(~model.within_limits(q))
        if bad.size:
            raise ReachabilityError(
                f"target {targets.points[bad[0]]}: joints outside the limits of {model.name}"
            )
        labels = sorted(set(_labels(model, q).tolist()))
        label = labels[0] if len(labels) == 1 else "mixed"
        return density_design(model, q, radius=radius, metric=metric, branch=label)
    if branch is None and targets.branch is not None and len(set(targets.branch)) == 1:
        branch = targets.branch[0]
    T = _frames(targets.p_base, matrix_from_rpy(targets.rpy))
    q, ok, label = solve_in_branch(model, T, branch=branch, multistart=True, rng=rng)
    if not ok.all():
        names = [targets.points[i] for i in np.flatnonzero(~ok)]
        raise ReachabilityError(
            f"{len(names)} of {len(targets)} targets have no IK solution in branch {label} "
            f"inside the limits of {model.name}: {', '.join(names[:5])}"
            + (" ..." if len(names) > 5 else "")
        )
    return density_design(model, q, radius=radius, metric=metric, branch=label)
