"""Validation protocols of a calibration: within-series hold-out of pose groups (interpolation)
beside leave-one-series-out (extrapolation, :func:`robacc.estimation.calibration.validate`), and
the repeatability floor from revisited poses.

Two protocols answer two questions (issue 17). Leaving a whole series out -- its own tracker
placement, often its own region of the workspace -- asks how the model extrapolates to a new
set-up; only that series' rigid base is re-fitted. Holding out a random fraction of the *pose
groups* of every series (all revisits of a commanded pose on one side, so a held-out pose was
never seen, not even in another cycle) asks how it interpolates among densely measured poses:
the model is calibrated on the rest of every series, and a held-out row is judged in its series'
base as fitted on the training rows (no re-fit on test rows). Beside both, the 3-D scatter of
revisits of one pose (:func:`robacc.estimation.residual_model.repeatability_floor`): no model
predicts a revisited pose better than that.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robacc.errors import EstimationError
from robacc.estimation.calibration import CalibrationResult, Series, calibrate, error_stats
from robacc.estimation.residual_model import (
    fit_residual_model,
    pose_groups,
    repeatability_floor,
)
from robacc.kinematics.model import RobotModel

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def holdout_masks(
    series: Sequence[Series], fraction: float, rng: np.random.Generator
) -> dict[str, BoolArray]:
    """Which rows of every series are held out: a random ``fraction`` of its pose groups.

    Per series (in the given order) the groups of :func:`robacc.estimation.residual_model.pose_groups`
    (commanded joints within 1 mrad, linked transitively) are permuted by ``rng`` and the first
    ``round(fraction * n_groups)`` held out (at least one, and at least one stays for training).
    The draws follow the series order, so one seed gives one split.

    Parameters
    ----------
    series : sequence of (name, q (n, n_joints) [rad], p_tracker (n, 3) [m])
    fraction : float
        Share of the pose groups held out, ``0 < fraction < 1``.
    rng : numpy.random.Generator

    Returns
    -------
    dict of str to ndarray of bool, shape (n,)
        ``True`` for the held-out rows of each series.

    Raises
    ------
    EstimationError
        A fraction outside (0, 1), or a series with fewer than two pose groups.
    """
    if not (isinstance(fraction, int | float) and 0.0 < fraction < 1.0):
        raise EstimationError(f"Expected a hold-out fraction between 0 and 1, got {fraction!r}")
    out = {}
    for name, q, _ in series:
        g = pose_groups(np.asarray(q, dtype=float))
        n_groups = int(g.max()) + 1 if g.size else 0
        if n_groups < 2:
            raise EstimationError(
                f"Expected at least two pose groups in series {name!r} to hold some out, got "
                f"{n_groups}"
            )
        k = min(max(round(fraction * n_groups), 1), n_groups - 1)
        held = rng.permutation(n_groups)[:k]
        out[str(name)] = np.isin(g, held)
    return out


def repeatability_floors(series: Sequence[Series]) -> dict[str, dict[str, Any]]:
    """The repeatability floor of every series: ``{"floor_mm", "dof"}`` (``floor_mm`` None and
    ``dof`` 0 without revisits), from all its rows (:func:`repeatability_floor`)."""
    out = {}
    for name, q, p in series:
        floor, dof = repeatability_floor(np.asarray(p, dtype=float), pose_groups(q))
        out[str(name)] = {"floor_mm": floor * 1e3 if dof else None, "dof": int(dof)}
    return out


@dataclass(frozen=True, eq=False)
class WithinSeriesHoldout:
    """The within-series hold-out of :func:`within_series_holdout`.

    Attributes
    ----------
    fraction : float
        Share of the pose groups held out per series.
    seed : int or None
        The seed of the random split, when the caller gave one (recorded, not used here).
    test : dict of str to dict
        Held-out error statistics per series (:func:`robacc.estimation.calibration.error_stats`,
        mm), in the series' base as fitted on its training rows.
    pooled : dict
        The same over the held-out rows of all series together.
    groups : dict of str to dict
        Per series ``{"held_out", "total"}`` pose groups and ``{"test_rows", "train_rows"}``.
    floors : dict of str to dict
        The repeatability floor per series (:func:`repeatability_floors`).
    result : CalibrationResult
        The calibration on the training rows (not the one a campaign hands off).
    residual : dict or None
        With a residual model (``residual=`` of :func:`within_series_holdout`): its held-out
        ``test`` statistics per series and ``pooled`` (physics + correction, same bases, mm), the
        ``min_coverage`` gate its cross-validation over training pose groups chose, the share of
        held-out rows it corrects (``applied_fraction``) and the RMS of its 3-D predicted std
        (``predicted_std_rms_mm``) per series; None without.
    """

    fraction: float
    seed: int | None
    test: dict[str, dict[str, float]]
    pooled: dict[str, float]
    groups: dict[str, dict[str, int]]
    floors: dict[str, dict[str, Any]]
    result: CalibrationResult = field(repr=False)
    residual: dict[str, Any] | None = None

    def document(self) -> dict[str, Any]:
        """JSON-ready record of the protocol and its numbers (``calibration.json`` protocols)."""
        return {
            "protocol": "within-series hold-out: per series a random fraction of the pose groups "
            "(all revisits of a commanded pose, joints within 1 mrad) held out, calibrated on "
            "the rest of all series together with the same options, a held-out row judged in "
            "its series' base as fitted on the training rows (no re-fit)",
            "fraction": self.fraction,
            "seed": self.seed,
            "groups": {k: dict(v) for k, v in self.groups.items()},
            "test": {k: dict(v) for k, v in self.test.items()},
            "pooled": dict(self.pooled),
            "repeatability_floor": {k: dict(v) for k, v in self.floors.items()},
            **({"residual_model": self.residual} if self.residual is not None else {}),
        }


def within_series_holdout(
    model: RobotModel,
    series: Sequence[Series],
    *,
    fraction: float,
    rng: np.random.Generator,
    seed: int | None = None,
    residual: Mapping[str, Any] | None = None,
    **options: Any,
) -> WithinSeriesHoldout:
    """Calibrate on the rest of every series after holding out a fraction of its pose groups.

    Parameters
    ----------
    model : RobotModel
        The nominal model (as for :func:`robacc.estimation.calibration.calibrate`).
    series : sequence of (name, q (n, n_joints) [rad], p_tracker (n, 3) [m])
        Every series takes part: each keeps its own base.
    fraction : float
        Share of the pose groups held out per series, ``0 < fraction < 1``
        (:func:`holdout_masks`).
    rng : numpy.random.Generator
        Draws the split.
    seed : int, optional
        Recorded with the result (the seed ``rng`` was made from).
    residual : mapping, optional
        Also fit the residual model (:func:`robacc.estimation.residual_model.fit_residual_model`
        with these keyword options, e.g. ``rng``, ``n_centres``) on the training rows' base-frame
        residuals after the physics, its gate cross-validated over the training pose groups
        (``"<series>:<group>"``, the groups of the whole series), every setting from the
        training rows only; the held-out rows are judged with its correction in the same bases.
    **options
        Passed to :func:`calibrate` (``compliance``, ``base_tilt``, ``parallel_axes``,
        ``probe0``, ...). ``rotations`` must map series names to all rows; they are split too.

    Raises
    ------
    EstimationError
        From :func:`holdout_masks` or :func:`calibrate`.
    """
    masks = holdout_masks(series, fraction, rng)
    train = [(name, _rows(q, ~masks[name]), _rows(p, ~masks[name])) for name, q, p in series]
    opts = dict(options)
    rotations: Mapping[str, Any] | None = opts.pop("rotations", None)
    if rotations is not None:
        opts["rotations"] = {k: np.asarray(rotations[k])[~masks[k]] for k in masks}
    res = calibrate(model, train, **opts)
    errors = {name: _base_residual(res, name, q, p, masks[name]) for name, q, p in series}
    groups = {}
    for name, q, _ in series:
        g = pose_groups(np.asarray(q, dtype=float))
        held = masks[name]
        groups[name] = {
            "held_out": int(np.unique(g[held]).size),
            "total": int(g.max()) + 1,
            "test_rows": int(held.sum()),
            "train_rows": int((~held).sum()),
        }
    return WithinSeriesHoldout(
        fraction=float(fraction),
        seed=seed,
        test={k: error_stats(e) for k, e in errors.items()},
        pooled=error_stats(np.vstack(list(errors.values()))),
        groups=groups,
        floors=repeatability_floors(series),
        result=res,
        residual=None if residual is None else _residual(res, series, masks, errors, residual),
    )


def _base_residual(
    res: CalibrationResult, name: str, q: Any, p: Any, rows: BoolArray
) -> FloatArray:
    """Measured minus physics of ``rows`` in the series' fitted base frame [m], (n, 3)."""
    T = np.asarray(res.T_tracker_base[name])
    return (_rows(p, rows) - T[:3, 3]) @ T[:3, :3] - res.predict_base(_rows(q, rows))


def _residual(
    res: CalibrationResult,
    series: Sequence[Series],
    masks: Mapping[str, BoolArray],
    errors: Mapping[str, FloatArray],
    options: Mapping[str, Any],
) -> dict[str, Any]:
    """The residual model fitted on the training rows, judged on the held-out rows."""
    names = [str(name) for name, _, _ in series]
    q_tr = np.vstack([_rows(q, ~masks[str(n)]) for n, q, _ in series])
    r_tr = np.vstack([_base_residual(res, str(n), q, p, ~masks[str(n)]) for n, q, p in series])
    groups = np.concatenate(
        [
            np.char.add(
                f"{n}:", pose_groups(np.asarray(q, dtype=float))[~masks[str(n)]].astype(str)
            )
            for n, q, _ in series
        ]
    )
    hm = fit_residual_model(q_tr, r_tr, groups=groups, **dict(options))
    test, applied, std, pooled = {}, {}, {}, []
    for n, q, _ in series:
        pred = hm.predict(_rows(q, masks[str(n)]))
        e = errors[str(n)] - pred.correction
        pooled.append(e)
        test[str(n)] = error_stats(e)
        applied[str(n)] = float(pred.applied.mean())
        std[str(n)] = float(np.sqrt(np.mean(pred.std_3d**2)) * 1e3)
    return {
        "method": "Gaussian process of the base-frame residual per axis over sin/cos of the "
        "joints (robacc.estimation.residual_model), fitted on the training rows; coverage gate by "
        "cross-validation over training pose groups",
        "min_coverage": float(hm.min_coverage),
        "test": {k: test[k] for k in names},
        "pooled": error_stats(np.vstack(pooled)),
        "applied_fraction": {k: applied[k] for k in names},
        "predicted_std_rms_mm": {k: std[k] for k in names},
    }


def _rows(a: Any, mask: BoolArray) -> FloatArray:
    return np.asarray(a, dtype=float)[mask]


def format_floor(floor: Mapping[str, Any]) -> str:
    """``0.082 mm (dof 103)`` or ``- (no revisits)``."""
    mm = floor.get("floor_mm")
    if mm is None or not math.isfinite(mm):
        return "- (no revisits)"
    return f"{mm:.3f} mm (dof {floor['dof']})"
