"""Simultaneous estimation of the base registration and kinematic parameters, with gauge analysis.

The measured TCP positions are modelled as ``p_tracker = T_tracker_base @ FK(q; rows + delta)``: one
rigid (SE(3)) base registration and deviations ``delta`` of chosen DH parameters (zero-joint offsets
for the ``joint`` method; every identifiable parameter for ``full``). Before solving, the
column-scaled Jacobian at the start point is decomposed by SVD; directions the data cannot see
(singular value below ``gauge_tol`` of the largest) are removed by fixing one parameter per
direction (the gauge), and each fixed parameter is reported with the reason. The remaining problem is
solved by Levenberg-Marquardt with analytic Jacobians, started from a closed-form Kabsch/Horn
registration of the nominal positions.

The ``affine`` variant replaces the rigid base by the paper's 12-element affine map (for comparison).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robacc.errors import EstimationError
from robacc.estimation.lm import LMOptions, LMResult, single_threaded, solve
from robacc.estimation.rank import EXACT_TOL, WEAK_TOL, gauge_fix, preference
from robacc.geometry.frames import cross_into, invert_transform, skew
from robacc.geometry.registration import fit_rigid_transform
from robacc.kinematics.chain import chain_columns, fk, param_columns
from robacc.kinematics.model import PARAM_KINDS, RobotModel

if TYPE_CHECKING:
    from robacc.estimation.base_reference import BaseReference

FloatArray = NDArray[np.float64]

BASE_NAMES = ("base_tx", "base_ty", "base_tz", "base_rx", "base_ry", "base_rz")
AFFINE_NAMES = (
    *tuple(f"base_A{i}{j}" for i in range(1, 4) for j in range(1, 4)),
    "base_t1",
    "base_t2",
    "base_t3",
)


_ZERO_NORM = 1e-15
"""Jacobian columns with a norm at most this have no effect and are fixed first."""


def dh_parameter_names(model: RobotModel) -> list[str]:
    """Deviation names of every DH parameter, row-major: ``dtheta1, dd1, da1, dalpha1, ...``.

    The last row (``n_joints + 1``) is the tool row.
    """
    return [f"d{k}{i + 1}" for i in range(model.n_joints + 1) for k in PARAM_KINDS]


def offset_names(model: RobotModel) -> list[str]:
    """Names of the zero-joint offsets ``dtheta1..dthetaN``."""
    return [f"dtheta{i + 1}" for i in range(model.n_joints)]


def is_angle(name: str) -> bool:
    """Whether a parameter is an angle [rad] (else a length [m], or unitless for affine entries)."""
    return name.startswith(("dtheta", "dalpha", "base_r"))


_cross_into = cross_into
"""Deprecated alias of :func:`robacc.geometry.frames.cross_into` (for callers not yet switched)."""


def _rotation_from_rotvec(w: FloatArray) -> FloatArray:
    """Rodrigues' formula for one rotation vector ``(3,)`` [rad] (scalar math: no batch overhead)."""
    x, y, z = float(w[0]), float(w[1]), float(w[2])
    th2 = x * x + y * y + z * z
    if th2 < 1e-16:  # series, exact to rounding below 1e-8 rad (as frames.matrix_from_rotvec)
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + a * K + b * (K @ K)


def param_columns_from_frames(
    frames: Sequence[tuple[FloatArray, FloatArray, FloatArray, FloatArray]],
    convention: str,
    index: Sequence[int],
    base_axes: tuple[FloatArray, FloatArray] | None = None,
) -> FloatArray:
    """Deprecated: the position columns of :func:`robacc.kinematics.chain.param_columns`."""
    return param_columns(frames, convention, index, base_axes)[0]


def position_and_param_columns(
    model: RobotModel, q: FloatArray, rows: FloatArray, index: Sequence[int]
) -> tuple[FloatArray, FloatArray]:
    """TCP positions and selected DH-parameter Jacobian columns in one pass over the chain.

    Parameters
    ----------
    q : ndarray, shape (N, n_joints)
        Joint values [rad].
    rows : ndarray, shape (n_joints + 1, 4)
        DH table (SI).
    index : sequence of int
        Flat indices into ``rows.ravel()``; empty for positions only.

    Returns
    -------
    p : ndarray, shape (3, N)
        TCP positions [m], base frame, one column per pose.
    J : ndarray, shape (len(index), 3, N)
        See :func:`robacc.kinematics.chain.param_columns`.
    """
    frames, _ = chain_columns(rows, q, model.convention, keep=bool(len(index)))
    p = frames[-1][3]
    if not len(index):
        return p, np.empty((0, 3, q.shape[0]))
    return p, param_columns(frames, model.convention, index)[0]


@dataclass(frozen=True, eq=False)
class Identifiability:
    """What the data can and cannot determine.

    Attributes
    ----------
    names : tuple of str
        The candidate parameters (base first).
    singular_values : ndarray
        Of the column-scaled Jacobian of all candidates, descending, relative to the largest.
    condition_number : float
        Of the column-scaled Jacobian of the parameters that are estimated (after the gauge).
    unidentifiable : tuple of str
        Parameters fixed at their start value because the data cannot see them.
    reasons : dict of str to str
        Why each one was fixed.
    weak : tuple of str
        Estimated parameters that dominate directions with a relative singular value below
        ``weak_tol`` (determined, but poorly).
    """

    names: tuple[str, ...]
    singular_values: FloatArray
    condition_number: float
    unidentifiable: tuple[str, ...]
    reasons: dict[str, str] = field(default_factory=dict)
    weak: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, object]:
        return {
            "condition_number": self.condition_number,
            "unidentifiable": list(self.unidentifiable),
            "reasons": dict(self.reasons),
            "weakly_identifiable": list(self.weak),
            "relative_singular_values": [float(s) for s in self.singular_values],
            "parameters": list(self.names),
        }


@dataclass(frozen=True, eq=False)
class Estimate:
    """Result of a simultaneous estimation.

    Attributes
    ----------
    method : str
    T_base_tracker : ndarray, shape (4, 4)
        Estimated pose of the instrument in the base frame (maps tracker to base coordinates);
        rigid, or affine for the affine variant.
    delta : ndarray, shape (n_joints + 1, 4)
        Estimated DH deviations (zeros where not estimated), SI units.
    parameters : dict of str to float
        Every estimated parameter (SI).
    std_errors : dict of str to float
        Standard errors from the residual variance and the Gauss-Newton covariance.
    success : bool
    message : str
    iterations : int
    rms : float
        RMS of the 3-D residual distances [m].
    residuals : ndarray, shape (n, 3)
        Of the poses [m], measured minus modelled (robacc's one sign convention): in the tracker
        frame for the rigid base, in the base frame for the affine one (the paper's (2.5) is
        written in the base frame).
    identifiability : Identifiability
    positioning_error : ndarray, shape (n,)
        ``|X_n - T_base_tracker X_M|`` [m]: commanded against measured-in-estimated-base.
    p_base : ndarray, shape (n, 3)
        Measured positions expressed in the estimated base frame [m].
    reference_residuals : ndarray, shape (k, 3) or None
        Measured minus known base-reference positions, base frame [m], 0 for unknown components.
    """

    method: str
    T_base_tracker: FloatArray
    delta: FloatArray
    parameters: dict[str, float]
    std_errors: dict[str, float]
    success: bool
    message: str
    iterations: int
    rms: float
    residuals: FloatArray
    identifiability: Identifiability
    positioning_error: FloatArray
    p_base: FloatArray
    reference_residuals: FloatArray | None = None

    @property
    def offsets(self) -> FloatArray:
        """Zero-joint offsets ``dtheta1..dthetaN`` [rad] (the tool row excluded)."""
        return np.asarray(self.delta[:-1, 0], dtype=float)

    @property
    def condition_number(self) -> float:
        return self.identifiability.condition_number


# ----------------------------------------------------------------------------------------------


class _Problem:
    """Residuals and Jacobians of the simultaneous model in one place."""

    def __init__(
        self,
        model: RobotModel,
        q: FloatArray,
        p_tracker: FloatArray,
        dh_free: list[str],
        base: str,
        weights: FloatArray | None,
        extra_columns: FloatArray | None = None,
        extra_names: Sequence[str] = (),
        reference: BaseReference | None = None,
    ) -> None:
        self.model = model
        self.q = q
        self.p = p_tracker
        self.base = base
        all_dh = dh_parameter_names(model)
        self.dh_index = [all_dh.index(n) for n in dh_free]
        self.dh_free = list(dh_free)
        self.base_names = list(BASE_NAMES if base == "rigid" else AFFINE_NAMES)
        self.extra = extra_columns  # (n, 3, k) additive position terms in the base frame
        self.extra_names = list(extra_names)
        self.names = self.base_names + self.dh_free + self.extra_names
        self.w = np.ones(len(q)) if weights is None else weights
        self._sw = np.sqrt(self.w)[:, None]
        # unit weights: multiplying by them is the identity, bit for bit; skip the pass
        self._weighted = weights is not None
        # points of known base coordinates, measured: they see only the base, so they fix what
        # the poses leave to the gauge (dd1, dtheta1)
        self.ref = reference
        self._last: tuple[tuple[bytes, bytes], FloatArray, FloatArray] | None = None

    # x = [base (6 twist or 12 affine), dh deltas, extra]
    def unpack(self, x: FloatArray, T0: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        nb = len(self.base_names)
        rows = self.model.rows.copy().ravel()
        rows[self.dh_index] += x[nb : nb + len(self.dh_index)]
        extra = x[nb + len(self.dh_index) :]
        if self.base == "rigid":
            T = np.eye(4)
            T[:3, :3] = _rotation_from_rotvec(x[3:6])
            T[:3, 3] = x[0:3]
            T_tb = T @ T0  # left perturbation, in the tracker frame
        else:
            # affine map base <- tracker; we keep T_base_tracker directly
            T_tb = np.eye(4)
            T_tb[:3, :3] = x[0:9].reshape(3, 3)
            T_tb[:3, 3] = x[9:12]
        return T_tb, rows.reshape(self.model.n_joints + 1, 4), extra

    def residual_and_jacobian(
        self, x: FloatArray, T0: FloatArray, *, jac: bool = True
    ) -> tuple[FloatArray, FloatArray | None]:
        """Weighted residuals ``(3 n,)`` (measured - modelled) and their Jacobian ``(3 n, n_par)``.

        The last result with a Jacobian is kept, so that the gauge analysis and the first solver
        iteration at the start point share one evaluation. The arrays returned are read-only (the
        kept ones are shared, not copied: at 10^5 poses a copy is as dear as an evaluation).
        """
        key = (x.tobytes(), T0.tobytes())
        if self._last is not None and self._last[0] == key:
            r_c, J_c = self._last[1], self._last[2]
            return r_c, (J_c if jac else None)
        T, rows, extra = self.unpack(x, T0)
        sw = self._sw
        nd = len(self.dh_index)
        p_cols, Jdh = position_and_param_columns(
            self.model, self.q, rows, self.dh_index if jac else ()
        )
        p_base = p_cols.T
        extra_cols = self.extra if self.extra is not None and len(extra) > 0 else None
        if extra_cols is not None:
            p_base = p_base + extra_cols @ extra
        n = len(self.q)
        if self.base == "rigid":
            R = T[:3, :3]
            pred = p_base @ R.T + T[:3, 3]  # tracker frame
            r = self.p - pred  # measured - modelled
            r = (r * sw if self._weighted else r).ravel()
            if not jac:
                if self.ref is not None:
                    r = np.concatenate([r, self.ref.residuals(R, T[:3, 3])])
                return r, None
            J = np.empty((n, 3, len(self.names)))
            J[:, :, 0:3] = -np.eye(3)
            J[:, :, 3:6] = skew(pred)
            if nd:
                # R @ Jdh for every pose: (nd, 3, n) -> (n, 3, nd)
                J[:, :, 6 : 6 + nd] = -np.tensordot(R, Jdh, axes=(1, 1)).transpose(2, 0, 1)
            if extra_cols is not None:
                J[:, :, 6 + nd :] = -np.einsum("ij,njk->nik", R, extra_cols)
            if self.ref is not None:
                r = np.concatenate([r, self.ref.residuals(R, T[:3, 3])])
                Jr = np.zeros((len(r) - 3 * n, len(self.names)))
                Jr[:, 0:6] = self.ref.jacobian(R, T[:3, 3])
                Jw = J * sw[:, :, None] if self._weighted else J
                J2 = np.concatenate([Jw.reshape(-1, len(self.names)), Jr])
                return self._keep(key, r, J2)
        else:
            # residual in the base frame: (A p + t) - FK, the paper's (2.5) as measured - modelled
            mapped = self.p @ T[:3, :3].T + T[:3, 3]
            r = mapped - p_base
            r = (r * sw if self._weighted else r).ravel()
            if not jac:
                return r, None
            J = np.zeros((n, 3, len(self.names)))
            for i in range(3):
                J[:, i, 3 * i : 3 * i + 3] = self.p
                J[:, i, 9 + i] = 1.0
            if nd:
                J[:, :, 12 : 12 + nd] = -Jdh.transpose(2, 1, 0)
            if extra_cols is not None:
                J[:, :, 12 + nd :] = -extra_cols
        if self._weighted:
            J = J * sw[:, :, None]
        return self._keep(key, r, J.reshape(-1, len(self.names)))

    def _keep(
        self, key: tuple[bytes, bytes], r: FloatArray, J: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Keep ``(r, J)`` as the last evaluation (read-only, shared with the caller)."""
        r.setflags(write=False)
        J.setflags(write=False)
        self._last = (key, r, J)
        return r, J


def _describe(name: str, vec: FloatArray, names: list[str], same_orientation: bool) -> str:
    """A reason, in parameter terms, why ``name`` is fixed, from the null vector ``vec``."""
    comps = {n: float(v) for n, v in zip(names, vec, strict=True)}
    base_t = float(np.linalg.norm([comps.get(n, 0.0) for n in BASE_NAMES[:3]]))
    base_r = float(np.linalg.norm([comps.get(n, 0.0) for n in BASE_NAMES[3:]]))
    others = [
        n
        for n, v in sorted(comps.items(), key=lambda kv: -abs(kv[1]))
        if n != name and abs(v) > 0.1 and not n.startswith("base_")
    ]
    affine = float(np.linalg.norm([v for n, v in comps.items() if n in AFFINE_NAMES]))
    if affine > 0.1:
        why = "same effect as a change of the affine alignment"
        if same_orientation and name.endswith(("6", "7")):
            why += " (all poses share one tool orientation)"
    elif name == "dtheta1" and base_r > 0.1:
        why = "same effect as a rotation of the base about z0 (joint 1's axis is the base z axis)"
    elif name == "dd1" and base_t > 0.1:
        why = "same effect as a translation of the base along z0 (joint 1's axis)"
    elif base_t > 0.1 and base_r < 0.1 and not others:
        why = "same effect as a base translation"
        if same_orientation and name.endswith(("6", "7")):
            why += " because all poses share one tool orientation"
    elif base_t > 0.1 or base_r > 0.1:
        kind = (
            "rotation and translation"
            if base_t > 0.1 and base_r > 0.1
            else ("translation" if base_t > 0.1 else "rotation")
        )
        why = f"same effect as a base {kind}"
        if others:
            why += " combined with " + ", ".join(others[:3])
    elif others:
        why = "same effect as " + ", ".join(others[:3])
    else:
        why = "no effect on the measured positions"
    return why


def analyse_identifiability(
    problem: _Problem,
    x0: FloatArray,
    T0: FloatArray,
    *,
    gauge_tol: float = EXACT_TOL,
    weak_tol: float = WEAK_TOL,
    protected: Sequence[str] = (),
    same_orientation: bool = False,
) -> tuple[list[str], Identifiability]:
    """Gauge fixing (:func:`robacc.estimation.rank.gauge_fix`) on the Jacobian at the start point.

    Base parameters are fixed only when no DH parameter takes part in the null direction (the
    affine base on coplanar points); among near-equal DH components the conventional one
    (:func:`robacc.estimation.rank.preference`). Returns (free names, report).
    """
    _, J = problem.residual_and_jacobian(x0, T0)
    if J is None:  # pragma: no cover - residual_and_jacobian always returns J here
        raise EstimationError("internal: no Jacobian at the start point")
    names = list(problem.names)
    gauge = gauge_fix(
        J,
        names=names,
        protected=[names.index(n) for n in protected],
        avoid=[k for k, n in enumerate(names) if n.startswith("base_")],
        preference=preference([n for n in names if not n.startswith("base_")]),
        exact_tol=gauge_tol,
        zero_tol=_ZERO_NORM,
    )
    reasons: dict[str, str] = {}
    for drop in gauge.drops:
        name = names[drop.index]
        if drop.null_vector is None:
            reasons[name] = "no effect on the measured positions"
            continue
        active = [names[k] for k in drop.active]
        reasons[name] = (
            _describe(name, drop.null_vector, active, same_orientation)
            + f" (relative singular value {drop.rel_singular_value:.1e})"
        )
    free = [names[k] for k in gauge.free]
    report = Identifiability(
        names=tuple(names),
        singular_values=gauge.singular_values,
        condition_number=gauge.condition_number,
        unidentifiable=tuple(names[k] for k in gauge.dropped),
        reasons=reasons,
        weak=tuple(names[k] for k in gauge.weak_dominant(weak_tol)),
    )
    return free, report


def estimate(
    model: RobotModel,
    *,
    q: ArrayLike,
    p_tracker: ArrayLike,
    parameters: Sequence[str] | None = None,
    base: str = "rigid",
    T_base_tracker0: ArrayLike | None = None,
    weights: ArrayLike | None = None,
    max_iter: int = 50,
    gauge_tol: float = EXACT_TOL,
    method: str = "joint",
    extra_columns: ArrayLike | None = None,
    extra_names: Sequence[str] = (),
    base_reference: BaseReference | None = None,
) -> Estimate:
    """Simultaneous least squares over the base registration and DH parameter deviations.

    Parameters
    ----------
    model : RobotModel
        The nominal model.
    q : array_like, shape (n, n_joints)
        Joint values of the poses [rad].
    p_tracker : array_like, shape (n, 3)
        Measured (cycle-averaged) TCP positions [m], instrument frame.
    parameters : sequence of str, optional
        DH deviations to estimate (names from :func:`dh_parameter_names`); default every joint offset
        ``dtheta1..dthetaN`` (the ``joint`` method; ``dtheta2..dthetaN`` with the affine base, as in the
        paper). Unidentifiable ones are fixed at zero and reported.
    base : {"rigid", "affine"}
        SE(3) registration, or the paper's 12-element affine map (for comparison).
    T_base_tracker0 : array_like, shape (4, 4), optional
        Start of the registration; default the Kabsch fit of the nominal positions.
    weights : array_like, shape (n,), optional
    extra_columns : array_like, shape (n, 3, k), optional
        Additional linear position terms in the base frame (e.g. joint compliance), with names.
    base_reference : BaseReference, optional
        An independent base measurement (:mod:`robacc.estimation.base_reference`): mounting-plane points
        and/or fiducials, measured by the same instrument. Their residuals join the poses' and
        involve only the base, so the base is no longer set by the robot's own, erroneous,
        kinematics alone: dd1 (plane points) and dtheta1 (fiducials) are no longer gauges.
        Rigid base only.

    Returns
    -------
    Estimate
        ``success=False`` with a message when the solver did not converge; never NaN.
    """
    q = np.asarray(q, dtype=float)
    p = np.asarray(p_tracker, dtype=float)
    dh_free = _check_inputs(model, q, p, parameters, base, base_reference)
    w = None if weights is None else np.asarray(weights, dtype=float)
    extra = None if extra_columns is None else np.asarray(extra_columns, dtype=float)
    with single_threaded():
        problem = _Problem(model, q, p, dh_free, base, w, extra, extra_names, base_reference)
        T_nominal = fk(model, q)  # one chain pass: nominal positions and the orientation test
        X_n = T_nominal[:, :3, 3].copy()
        x0, T0 = _start(problem, X_n, p, T_base_tracker0)
        R_nominal = T_nominal[:, :3, :3]
        same_orientation = bool(np.max(np.abs(R_nominal - R_nominal[0])) < 1e-9)
        free, ident = analyse_identifiability(
            problem, x0, T0, gauge_tol=gauge_tol, same_orientation=same_orientation
        )
        idx = [problem.names.index(n) for n in free]
        m_eq = 3 * len(q)
        if len(idx) >= m_eq:
            # With no more coordinates than free parameters the fit is exact whatever the data
            # (RMS 0): nothing would be left to check it, and the gauge rule would be fixing
            # directions the data leave open, not the model's gauges.
            raise EstimationError(
                f"Expected more coordinates ({m_eq}) than free parameters ({len(idx)}): "
                "measure more poses"
            )
        fit = _solve(problem, x0, T0, idx, max_iter)
        return _result(problem, fit, x0, T0, free, idx, ident, X_n, method)


def _check_inputs(
    model: RobotModel,
    q: FloatArray,
    p: FloatArray,
    parameters: Sequence[str] | None,
    base: str,
    base_reference: BaseReference | None,
) -> list[str]:
    """Validate :func:`estimate`'s input; return the DH deviations to estimate."""
    if q.ndim != 2 or q.shape[1] != model.n_joints or p.shape != (q.shape[0], 3):
        raise EstimationError(
            f"Expected q (n, {model.n_joints}) and p_tracker (n, 3), got {q.shape} and {p.shape}"
        )
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(p))):
        raise EstimationError("Expected finite joints and measurements, got NaN or inf")
    if base not in ("rigid", "affine"):
        raise EstimationError(f"Expected base 'rigid' or 'affine', got {base!r}")
    if parameters is None:
        # The affine map contains every rotation about z0, so the paper fixes dtheta1 with it.
        parameters = offset_names(model)[1:] if base == "affine" else offset_names(model)
    dh_free = list(parameters)
    unknown = [n for n in dh_free if n not in dh_parameter_names(model)]
    if unknown:
        raise EstimationError(f"Expected DH parameter names like 'dtheta2', got {unknown[0]!r}")
    if len(q) < 3:
        raise EstimationError(f"Expected at least 3 poses for a registration, got {len(q)}")
    if base_reference is not None and base != "rigid":
        raise EstimationError(
            "Expected a rigid base with a base reference, got the affine alignment"
        )
    return dh_free


def _start(
    problem: _Problem, X_n: FloatArray, p: FloatArray, T_base_tracker0: ArrayLike | None
) -> tuple[FloatArray, FloatArray]:
    """Start vector ``x0`` and reference transform ``T0``: Kabsch of the nominal positions."""
    try:
        start = fit_rigid_transform(p_from=X_n, p_to=p).T  # T_tracker_base
    except EstimationError as exc:
        raise EstimationError(f"cannot register the base: {exc}") from None
    x0 = np.zeros(len(problem.names))
    if problem.base == "rigid":
        T0 = (
            start
            if T_base_tracker0 is None
            else invert_transform(np.asarray(T_base_tracker0, float))
        )
        return x0, T0
    Tbt = invert_transform(start) if T_base_tracker0 is None else np.asarray(T_base_tracker0, float)
    x0[0:9] = Tbt[:3, :3].ravel()
    x0[9:12] = Tbt[:3, 3]
    return x0, np.eye(4)


_LM = LMOptions(
    lam0=1e-6,
    lam_min=1e-12,
    max_retries=30,
    damping="marquardt",
    diag_floor=1e-12,
    xtol=1e-12,
    rtol=1e-14,
    cost_floor=1e-30,
)
"""The solver's constants (column scale fixed at the start point, Marquardt damping)."""

_Cache = tuple[FloatArray, FloatArray]


def _solve(
    problem: _Problem, x0: FloatArray, T0: FloatArray, idx: list[int], max_iter: int
) -> LMResult[FloatArray, _Cache]:
    """Levenberg-Marquardt over the free parameters ``idx``, columns scaled at the start."""

    def evaluate(x: FloatArray) -> tuple[float, _Cache]:
        # with the Jacobian: trial steps are nearly always accepted, and an accepted step then
        # needs no second pass over the chain
        r, J = problem.residual_and_jacobian(x, T0)
        if J is None:  # pragma: no cover - jac=True always returns one
            raise EstimationError("internal: no Jacobian")
        return float(r @ r), (r, J)

    _, J0 = evaluate(x0)[1]
    scale = np.linalg.norm(J0[:, idx], axis=0)
    scale[scale == 0] = 1.0

    def normal(x: FloatArray, cache: _Cache) -> tuple[FloatArray, FloatArray]:
        r, J = cache
        Js = J[:, idx] / scale
        return Js.T @ Js, Js.T @ r

    def retract(x: FloatArray, step: FloatArray) -> FloatArray:
        xt = x.copy()
        xt[idx] += step / scale
        return xt

    return solve(evaluate, normal, retract, x0, _LM.with_(max_iter=max_iter))


def _result(
    problem: _Problem,
    fit: LMResult[FloatArray, _Cache],
    x0: FloatArray,
    T0: FloatArray,
    free: list[str],
    idx: list[int],
    ident: Identifiability,
    X_n: FloatArray,
    method: str,
) -> Estimate:
    """The :class:`Estimate` of a solver run: transforms, statistics, residuals."""
    x = fit.state
    r, J = fit.cache
    T_tb, rows, _ = problem.unpack(x, T0)
    # rigid: the base twist was folded into T_tracker_base; affine: T_base_tracker directly
    T_base_tracker = invert_transform(T_tb) if problem.base == "rigid" else T_tb
    delta = rows - problem.model.rows
    Jf = J[:, idx]
    dof = max(len(r) - len(idx), 1)
    sigma2 = fit.cost / dof
    try:
        cov = np.linalg.pinv(Jf.T @ Jf) * sigma2
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        se = np.full(len(idx), np.inf)
    params = {n: float(x[problem.names.index(n)]) for n in free}
    std = {n: float(v) for n, v in zip(free, se, strict=True)}
    success, message = fit.success, fit.message
    if not np.all(np.isfinite(x)):
        success = False
        message = "estimate became non-finite"
    n = len(problem.q)
    resid = r[: 3 * n].reshape(-1, 3) / np.sqrt(problem.w)[:, None]  # measured - modelled
    p = problem.p
    p_base = p @ T_base_tracker[:3, :3].T + T_base_tracker[:3, 3]
    ref = problem.ref
    return Estimate(
        method=method,
        T_base_tracker=T_base_tracker,
        delta=delta,
        parameters=params,
        std_errors=std,
        success=success,
        message=message,
        iterations=fit.iterations,
        rms=float(np.sqrt(np.mean(np.sum(resid**2, axis=1)))),
        residuals=resid,
        identifiability=ident,
        positioning_error=np.linalg.norm(X_n - p_base, axis=1),
        p_base=p_base,
        reference_residuals=None if ref is None else ref.residuals_3d(T_base_tracker),
    )
