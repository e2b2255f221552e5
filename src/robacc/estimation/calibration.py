"""Kinematic calibration from joint/position pairs of several series, each with its own tracker.

The model predicts the measured probe position of series ``s`` as

``p_tracker = T_tracker_base[s] @ Rot(t * M(q)) @ FK(q + c * tau(q), rows + delta) @ probe``

with one 6-DoF base registration per series (every series has its own tracker placement), the DH
deviations ``delta`` of joints 1..n shared by all series, the probe position ``probe`` [m] in the
flange frame and, optionally, gravity compliance of joints 2 and 3: the joint deflects by
``c_j * tau_j`` [rad], with ``tau_j`` [N m] the gravity torque about joint j's axis computed from the
nominal kinematics and the model's link masses (a unit mass per link where the model has none);
and a tilt of the whole arm about the base x and y axes, ``t_x M_x``, ``t_y M_y`` [rad], with
``M`` [N m] the arm's gravity moment about the base origin (a compliant mounting).

With measured probe orientations, ``R_tracker = T_tracker_base[s] @ R_base_flange(q) @
R_flange_probe`` adds three residuals per point (a rotation vector scaled to a length) and the
three parameters of ``R_flange_probe``. Residuals are measured minus modelled.

Everything is estimated at once by Levenberg-Marquardt (:func:`robacc.estimation.lm.solve`) on
the stacked residuals of all series, with column scaling. The problem itself -- which slice of the
parameter vector holds which group, the residuals, and the normal equations accumulated over
chunks of rows from only the free Jacobian columns -- is :mod:`robacc.estimation.calibration_problem`:
memory stays bounded and time linear at any number of pairs. Exactly redundant parameters
(relative singular value of the column-scaled Jacobian below ``REDUNDANT_TOL``) are fixed at
nominal by the one rank test, :func:`robacc.estimation.rank.gauge_fix` (ties broken by
:data:`DROP_PREFERENCE`); nearly redundant groups (below ``WEAK_TOL``) are reported. Base twists
are never dropped.

What positions cannot see stays nominal and is named (:attr:`CalibrationResult.unobservable`): the
fixed parameters, and the orientation of the TCP frame. The calibrated tool row is the DH row
nearest the nominal one that puts the TCP at the identified probe point (never the mirrored
``theta + 180 deg, -a`` pair, the same point with the TCP frame turned half a turn).

Validation on a held-out series re-fits only its rigid base (Kabsch, the exact least-squares
minimiser for a rigid point-to-point fit) with the calibrated model.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robacc.errors import EstimationError
from robacc.estimation import calibration_problem as cp
from robacc.estimation.calibration_problem import (
    CalibrationProblem,
    CalibrationState,
    NormalEquations,
    ParameterLayout,
    SeriesData,
)
from robacc.estimation.lm import LMOptions, single_threaded, solve
from robacc.estimation.rank import EXACT_TOL, gauge_fix
from robacc.estimation.rank import WEAK_TOL as RANK_WEAK_TOL
from robacc.geometry.frames import nearest_rotation, rotvec_from_matrix
from robacc.geometry.registration import fit_rigid_transform
from robacc.kinematics.chain import chain_columns
from robacc.kinematics.model import RobotModel
from robacc.kinematics.predictor import (
    JointTerms,
    Predictor,
    _positions,
    gravity_moments,
    joint_terms,
    parallel_rows,
    term_basis,
)

FloatArray = NDArray[np.float64]
Series = tuple[str, ArrayLike, ArrayLike]
"""``(name, q (n, n_joints) [rad], p_tracker (n, 3) [m])``."""

REDUNDANT_TOL = EXACT_TOL
"""Relative singular value below which a direction is treated as exactly redundant (the one rank
test's :data:`robacc.estimation.rank.EXACT_TOL`; calibration used 1e-8 before)."""
WEAK_TOL = RANK_WEAK_TOL
"""Relative singular value below which a direction is reported as nearly redundant
(:data:`robacc.estimation.rank.WEAK_TOL`; calibration used 1e-4 before, which hid the UR10
wrist's (dtheta5, da5), (dalpha5, dd5) directions near 5e-4 from position data)."""
ORIENTATION_SCALE = 0.3
"""[m/rad] weight of orientation residuals against position residuals: the ratio of the T-Mac's
position to orientation repeatability in the IPA data (median std about 10 um and 0.002 deg)."""

LM_OPTIONS = LMOptions(
    lam0=1e-3,
    lam_min=1e-9,
    max_retries=20,
    damping="marquardt",
    diag_floor=0.0,
    scaling="jacobi",
    xtol=0.0,
    cost_floor=1e-24,
)
"""The calibration's Levenberg-Marquardt constants (``max_iter`` and ``rtol`` come from
:func:`calibrate`'s ``max_iter`` and ``tol``)."""

DROP_PREFERENCE = (
    "dtheta1",
    "dd1",
    "dd2",
    "dd3",
    "dtheta6",
    "dd6",
    "da6",
    "dalpha6",
)
"""Which parameter to drop first among near-equal null-vector components (data README order)."""


# ------------------------------------------------------------------------------------- helpers


def _check_rotations(
    rotations: Mapping[str, ArrayLike] | None, data: Sequence[tuple[str, FloatArray, FloatArray]]
) -> list[FloatArray] | None:
    """The measured orientations ``(n, 3, 3)`` of every series, in series order, or None."""
    if rotations is None:
        return None
    out = []
    for name, q, _ in data:
        if name not in rotations:
            raise EstimationError(
                f"Expected measured rotations for every training series, got none for {name!r}"
            )
        R = np.asarray(rotations[name], dtype=float)
        if R.shape != (q.shape[0], 3, 3) or not np.all(np.isfinite(R)):
            raise EstimationError(
                f"Expected finite rotations of shape ({q.shape[0]}, 3, 3) for series {name!r}, "
                f"got {R.shape}"
            )
        err = float(np.max(np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3))))
        if err > 1e-6 or np.any(np.linalg.det(R) <= 0):
            raise EstimationError(
                f"Expected rotation matrices for series {name!r}, got R^T R - I up to {err:.1e}"
            )
        out.append(R)
    return out


def _wrap_near(angle: float, reference: float) -> float:
    """``angle`` plus a multiple of 2 pi, within pi of ``reference``."""
    return reference + math.remainder(angle - reference, 2.0 * math.pi)


ON_AXIS_M = 1e-12
"""A probe this close to the flange's z axis [m] (DH; MDH: its x axis) has no lateral offset:
rounding, not a direction for the tool row's angle."""


def tool_row_from_offset(
    offset: ArrayLike, *, reference: ArrayLike | None = None, convention: str = "dh"
) -> FloatArray:
    """The tool row ``(theta, d, a, alpha)`` that puts the TCP at the flange-frame point ``offset``.

    A point fixes three of the row's four numbers; the fourth and a sign pairing only turn the TCP
    frame, which position data cannot see. The row keeps the conventions of ``reference`` (the
    nominal tool row; default all zero):

    - standard DH, ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``, origin ``(a cos theta, a sin theta, d)``:
      ``alpha`` is the reference's; of the two solutions ``(theta, a)`` and ``(theta + pi, -a)``
      the one whose ``theta`` is nearer the reference's (never the mirrored one);
    - modified DH, ``Rx(alpha) Tx(a) Rz(theta) Tz(d)``, origin ``(a, -d sin alpha, d cos alpha)``:
      ``a = x``, ``theta`` is the reference's; of ``(alpha, d)`` and ``(alpha + pi, -d)`` the one
      nearer the reference's ``alpha``.

    With no lateral offset (``hypot(x, y)``, DH, or ``hypot(y, z)``, MDH, at most
    :data:`ON_AXIS_M`: a picometre, rounding) the angle is the reference's.

    Parameters
    ----------
    offset : array_like, shape (3,)
        TCP position in the flange frame [m].
    reference : array_like, shape (4,), optional
        The nominal tool row ``(theta [rad], d [m], a [m], alpha [rad])``.
    convention : {"dh", "mdh"}
    """
    x, y, z = (float(v) for v in np.asarray(offset, dtype=float).reshape(3))
    ref = np.zeros(4) if reference is None else np.asarray(reference, dtype=float).reshape(4)
    if convention == "dh":
        r = math.hypot(x, y)
        if r <= ON_AXIS_M:
            return np.array([ref[0], z, 0.0, ref[3]])
        th = _wrap_near(math.atan2(y, x), ref[0])
        th_m = _wrap_near(math.atan2(-y, -x), ref[0])
        if abs(th_m - ref[0]) < abs(th - ref[0]):
            th, r = th_m, -r
        return np.array([th, z, r, ref[3]])
    if convention != "mdh":
        raise EstimationError(f"Expected convention 'dh' or 'mdh', got {convention!r}")
    r = math.hypot(y, z)
    if r <= ON_AXIS_M:
        return np.array([ref[0], 0.0, x, ref[3]])
    al = _wrap_near(math.atan2(-y, z), ref[3])
    al_m = _wrap_near(math.atan2(y, -z), ref[3])
    if abs(al_m - ref[3]) < abs(al - ref[3]):
        al, r = al_m, -r
    return np.array([ref[0], r, x, al])


def error_stats(err: ArrayLike) -> dict[str, float]:
    """``{"n", "mean_mm", "rms_mm", "p95_mm", "max_mm"}`` of 3-D errors ``(n, 3)`` [m]."""
    d = np.linalg.norm(np.asarray(err, dtype=float), axis=1) * 1e3
    return {
        "n": int(d.size),
        "mean_mm": float(d.mean()),
        "rms_mm": float(np.sqrt(np.mean(d**2))),
        "p95_mm": float(np.percentile(d, 95)),
        "max_mm": float(d.max()),
    }


# -------------------------------------------------------------------------------------- result


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """A calibrated model and what the identification found.

    Attributes
    ----------
    model : RobotModel
        The calibrated model; its tool row is the identified probe offset.
    nominal : RobotModel
        The input model with the start probe as its tool row (the torques use it).
    probe : ndarray, shape (3,)
        Probe position in the flange frame [m].
    compliance : ndarray, shape (len(terms),) or None
        Coefficients of the joint terms (compliances [rad/(N m)], harmonics [rad]), or None when
        no term is modelled.
    delta : ndarray, shape (n_joints, 4)
        Identified DH deviations of the joints (theta [rad], d [m], a [m], alpha [rad]).
    T_tracker_base : dict of str to ndarray (4, 4)
        Base registration of each training series.
    parameters : dict of str to float
        Identified values in SI (``dtheta2`` [rad], ``da2`` [m], ``probe_x`` [m], ``c2`` [rad/(N m)]).
    std_errors : dict of str to float
        Their standard errors from the residual variance (same units).
    dropped : list of str
        Parameters fixed at their nominal value as exactly redundant, in the order dropped.
    nearly_redundant : list of list of str
        Groups of free parameters that span a nearly redundant direction.
    condition_number : float
        Of the column-scaled Jacobian of the free parameters.
    train : dict of str to dict
        Error statistics per training series after the fit (see :func:`error_stats`).
    residuals : dict of str to ndarray (n, 3)
        Tracker-frame residuals per training series [m].
    success : bool
    message : str
    iterations : int
    terms : JointTerms
        The joint-deflection terms whose coefficients ``compliance`` holds.
    R_flange_probe : ndarray, shape (3, 3) or None
        Orientation of the probe in the flange frame, when orientations were fitted; its rotation
        vector is ``parameters["probe_rx"/"probe_ry"/"probe_rz"]`` [rad].
    orientation_rms_deg : dict of str to float
        RMS angle [deg] of the orientation residual per training series (empty without
        orientations).
    base_tilt : ndarray, shape (2,) or None
        Tilt compliances ``(tilt_x, tilt_y)`` [rad/(N m)] of the robot's mounting about the base x
        and y axes (see :func:`gravity_moments`), or None when not modelled.
    beta : dict of int to float or None
        Hayati's parallel-axis parameters ``beta_i`` [rad] by 1-based row, with
        ``parallel_axes=True`` (:func:`robacc.kinematics.predictor.chain_with_beta`).
    unobservable : list of dict
        What the data cannot see and how it was set: every dropped parameter (kept nominal) and
        the tool row's angles (the TCP frame's orientation): ``{"parameter", "set_to",
        "reason"}``, with ``value_deg``/``nominal_deg`` for angles. JSON-ready.
    """

    model: RobotModel
    nominal: RobotModel
    probe: FloatArray
    compliance: FloatArray | None
    delta: FloatArray
    T_tracker_base: dict[str, FloatArray]
    parameters: dict[str, float]
    std_errors: dict[str, float]
    dropped: list[str]
    nearly_redundant: list[list[str]]
    condition_number: float
    train: dict[str, dict[str, float]]
    residuals: dict[str, FloatArray] = field(repr=False)
    success: bool = True
    message: str = ""
    iterations: int = 0
    terms: JointTerms = field(default_factory=JointTerms)
    R_flange_probe: FloatArray | None = None
    orientation_rms_deg: dict[str, float] = field(default_factory=dict)
    base_tilt: FloatArray | None = None
    unobservable: list[dict[str, Any]] = field(default_factory=list)
    beta: dict[int, float] | None = None

    def predict_base(self, q: ArrayLike) -> FloatArray:
        """Probe positions [m] in the base frame for joints ``q (n, n_joints)``."""
        q = np.asarray(q, dtype=float)
        return _positions(
            self.model, self.nominal, q, self.compliance, self.terms, self.base_tilt, self.beta
        )

    @property
    def predictor(self) -> Predictor:
        """The calibrated predictor alone (what ``calibration.json`` and ``model.toml`` hold),
        with the parallel-axis ``beta`` when fitted."""
        return Predictor(
            model=self.model,
            nominal=self.nominal,
            terms=self.terms,
            coefficients=self.compliance,
            base_tilt=self.base_tilt,
            beta=self.beta,
        )


# ------------------------------------------------------------------------------------- estimation


def _check_series(model: RobotModel, series: Series) -> tuple[str, FloatArray, FloatArray]:
    name, q, p = series
    q = np.asarray(q, dtype=float)
    p = np.asarray(p, dtype=float)
    nj = model.n_joints
    if q.ndim != 2 or q.shape[1] != nj or p.shape != (q.shape[0], 3):
        raise EstimationError(
            f"Expected q (n, {nj}) and p_tracker (n, 3) for series {name!r}, got {q.shape} and "
            f"{p.shape}"
        )
    if q.shape[0] < 4:
        raise EstimationError(f"Expected at least 4 points in series {name!r}, got {q.shape[0]}")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(p))):
        raise EstimationError(f"Expected finite values in series {name!r}, got NaN or inf")
    return str(name), q, p


def _kabsch(p_base: FloatArray, p_tracker: FloatArray) -> FloatArray:
    return fit_rigid_transform(p_from=p_base, p_to=p_tracker).T


@dataclass(frozen=True, eq=False)
class _Rank:
    """The outcome of one rank test: free and dropped columns, weak groups, condition number."""

    free: list[int]
    dropped: list[int]
    weak: list[list[str]]
    condition_number: float


ZERO_COLUMN_TOL = 1e-10
"""Relative column norm (against the largest) at or below which a parameter has no effect and is
fixed first: a column of rounding, e.g. ``dtheta6`` with the probe exactly on the flange axis,
would otherwise be scaled up to a unit column of noise that the rank test cannot see as
redundant, and the parameter would run away (1e8 rad; the model file then refuses it)."""


def _drop_redundant(F: FloatArray, names: list[str], protected: set[int]) -> _Rank:
    """Rank test on column-scaled ``F`` (the Jacobian or any matrix with its ``J^T J``, e.g. the
    R factor of :func:`robacc.estimation.calibration_problem.normal_equations`)."""
    norms = np.linalg.norm(F, axis=0)
    gauge = gauge_fix(
        F,
        names=names,
        protected=sorted(protected),
        preference=DROP_PREFERENCE,
        exact_tol=REDUNDANT_TOL,
        tie=0.5,
        zero_tol=ZERO_COLUMN_TOL * float(norms.max()) if norms.size else 0.0,
    )
    return _Rank(
        free=list(gauge.free),
        dropped=list(gauge.dropped),
        weak=gauge.weak_groups(names, weak_tol=WEAK_TOL, share=0.3),
        condition_number=gauge.condition_number,
    )


def _build_problem(
    model: RobotModel,
    data: Sequence[tuple[str, FloatArray, FloatArray]],
    *,
    terms: JointTerms,
    nominal: RobotModel,
    R_meas: list[FloatArray] | None,
    base_tilt: bool,
    orientation_scale: float,
    chunk_rows: int,
    beta_rows: tuple[int, ...] = (),
) -> CalibrationProblem:
    """The problem of :func:`calibrate`: its layout, data and pose-dependent bases."""
    layout = ParameterLayout(
        series=tuple(d[0] for d in data),
        n_joints=model.n_joints,
        term_names=tuple(terms.names),
        n_tilt=2 if base_tilt else 0,
        n_rot=3 if R_meas is not None else 0,
        beta_rows=beta_rows,
    )
    series = tuple(
        SeriesData(
            name=name,
            q=q,
            p_tracker=np.ascontiguousarray(p.T),
            R_tracker=None if R_meas is None else R_meas[s],
            basis=term_basis(terms, nominal, q),
            moments=gravity_moments(nominal, q) if base_tilt else None,
        )
        for s, (name, q, p) in enumerate(data)
    )
    return CalibrationProblem(
        layout=layout,
        rows0=nominal.rows,
        convention=model.convention,
        term_joints=tuple(terms.joints),
        series=series,
        orientation_scale=orientation_scale,
        chunk_rows=chunk_rows,
    )


def _start_state(problem: CalibrationProblem, probe0: FloatArray) -> CalibrationState:
    """Nominal geometry, the start probe, a Kabsch base per series and, with orientations, the
    rotation that best maps the nominal flange orientations onto the measured probe ones (the
    chordal mean of ``R_pred^T R_meas`` over all points)."""
    lay = problem.layout
    nj = lay.n_joints
    zero = CalibrationState(
        delta=np.zeros((nj, 4)),
        probe=probe0.copy(),
        coef=np.zeros(len(lay.term_names)),
        tilt=np.zeros(lay.n_tilt),
        bases=tuple(np.eye(4) for _ in lay.series),
        R_flange_probe=np.eye(3),
        beta=np.zeros(len(lay.beta_rows)),
    )
    bases = tuple(
        _kabsch(cp.predict_base(problem, zero, s), d.p_tracker.T)
        for s, d in enumerate(problem.series)
    )
    Rfp = np.eye(3)
    if lay.n_rot:
        acc = np.zeros((3, 3))
        for s, d in enumerate(problem.series):
            assert d.R_tracker is not None
            frames, _ = chain_columns(problem.rows0[:nj], d.q, problem.convention, keep=False)
            R_tf = bases[s][:3, :3] @ np.stack(frames[-1][:3], axis=1).transpose(2, 0, 1)
            acc += np.einsum("nji,njk->ik", R_tf, d.R_tracker)
        Rfp = nearest_rotation(acc)
    return CalibrationState(zero.delta, zero.probe, zero.coef, zero.tilt, bases, Rfp, zero.beta)


@dataclass(frozen=True, eq=False)
class _Fit:
    state: CalibrationState
    normal: NormalEquations
    success: bool
    message: str
    iterations: int


def _fit(
    problem: CalibrationProblem,
    state: CalibrationState,
    free: list[int],
    options: LMOptions,
    start: NormalEquations | None = None,
) -> _Fit:
    """Levenberg-Marquardt over the ``free`` parameters from ``state`` (the others stay).

    Every evaluation is a pass over the data. A trial step after an accepted one is usually
    accepted too, so it is evaluated with its normal equations in the same pass (one pass per
    accepted step); after a rejection only its cost is (the damped retries are cheap then).
    ``start``: normal equations at ``state`` over a superset of ``free``, when known.
    """
    lay = problem.layout
    last: list[NormalEquations] = []  # normal() runs at every accepted state: the last is the end
    hopeful = [True]  # was the last trial accepted (or is this the first)?

    def evaluate(st: CalibrationState) -> tuple[float, NormalEquations | None]:
        if st is state and start is not None:
            return start.cost, start.restricted(free)
        if hopeful[0]:
            eq = cp.normal_equations(problem, st, free)
            hopeful[0] = False
            return eq.cost, eq
        return cp.cost(problem, st), None

    def normal(st: CalibrationState, eq: NormalEquations | None) -> tuple[FloatArray, FloatArray]:
        hopeful[0] = True
        if eq is None:
            eq = cp.normal_equations(problem, st, free)
        last[:] = [eq]
        # lm's convention: J = d r / d x = -d pred / d x, so g = J^T r = -(pred Jacobian)^T r
        return eq.A, -eq.g

    def retract(st: CalibrationState, step_free: FloatArray) -> CalibrationState:
        step = np.zeros(lay.size)
        step[free] = step_free
        return st.stepped(lay, step)

    res = solve(evaluate, normal, retract, state, options)
    return _Fit(res.state, last[0], res.success, res.message, res.iterations)


def _fit_with_rank_tests(
    problem: CalibrationProblem, state: CalibrationState, probe0: FloatArray, options: LMOptions
) -> tuple[_Fit, _Rank]:
    """Rank test, fit, and again until the free set no longer changes (three passes at most).

    The rank test runs at the start point and again at the solution: at the start the probe may
    sit exactly on the flange axis, which makes a few nearly redundant parameters exactly so. It
    uses the nominal DH table (structural redundancy: joints 2, 3, 4 exactly parallel).
    """
    lay = problem.layout
    names = lay.names
    protected = set(range(6 * lay.n_series))
    everything = list(range(lay.size))
    free: list[int] = []
    fit: _Fit | None = None
    iterations = 0
    for _pass in range(3):
        F = cp.normal_equations(problem, state.at_nominal_geometry(), everything, factor=True)
        assert F.factor is not None
        rank = _drop_redundant(F.factor, names, protected)
        if rank.free == free:
            break
        free = rank.free
        fixed = np.ones(lay.size, dtype=bool)
        fixed[free] = False
        start_state = state.with_fixed(lay, fixed, probe0)
        # on the first pass the start is the nominal geometry the rank test saw: reuse its pass
        fit = _fit(problem, start_state, free, options, F if _pass == 0 else None)
        iterations += fit.iterations
        state = fit.state
    assert fit is not None
    return _Fit(fit.state, fit.normal, fit.success, fit.message, iterations), rank


def _std_errors(fit: _Fit, n_residuals: int, size: int) -> FloatArray:
    """Standard errors of every parameter from the residual variance, NaN where not free.

    From the column-scaled normal matrix at the solution (cond ~ 1e4 after the rank test, so
    squaring costs ~1e-8 relative accuracy in the standard errors, harmless).
    """
    eq = fit.normal
    sc = np.sqrt(np.diag(eq.A))
    sc[sc == 0] = 1.0
    eig, V = np.linalg.eigh(eq.A / np.outer(sc, sc))
    sigma2 = eq.cost / max(n_residuals - len(eq.columns), 1)
    std = np.full(size, np.nan)
    std[eq.columns] = np.sqrt(np.diag((V / eig) @ V.T * sigma2)) / sc
    return std


def _unobservable(
    model: RobotModel,
    tool: FloatArray,
    dropped: Sequence[str],
    n_rot: int,
) -> list[dict[str, Any]]:
    """What the data cannot see, how it was set, and why (JSON-ready, units in the keys)."""
    out: list[dict[str, Any]] = [
        {
            "parameter": name,
            "set_to": "nominal (deviation 0)",
            "reason": "exactly redundant with the other parameters and the base registrations "
            "(rank test)",
        }
        for name in dropped
    ]
    nom = model.tool
    turn, fixed = ("theta7", "alpha7") if model.convention == "dh" else ("alpha7", "theta7")
    i_turn, i_fixed = (0, 3) if model.convention == "dh" else (3, 0)
    seen = (
        "is fitted (probe_rx..rz in parameters), but" if n_rot else "is not seen by positions, and"
    )
    out.append(
        {
            "parameter": f"tool {fixed}",
            "value_deg": math.degrees(float(tool[i_fixed])),
            "nominal_deg": math.degrees(float(nom[i_fixed])),
            "set_to": "nominal",
            "reason": f"the TCP frame's orientation {seen} the model file's tool row carries "
            "the probe position only",
        }
    )
    out.append(
        {
            "parameter": f"tool {turn}",
            "value_deg": math.degrees(float(tool[i_turn])),
            "nominal_deg": math.degrees(float(nom[i_turn])),
            "set_to": "the direction of the probe's offset across the tool row, the solution "
            "nearest nominal (not the mirrored one, turned 180 deg)",
            "reason": "a DH tool row turns the TCP frame with its offset; the rotation of the TCP "
            "frame about the flange-TCP line is not seen by positions",
        }
    )
    return out


def calibrate(
    model: RobotModel,
    train: Sequence[Series],
    *,
    compliance: bool = False,
    harmonics: Sequence[int] = (),
    probe0: ArrayLike = (0.0, 0.0, 0.0),
    rotations: Mapping[str, ArrayLike] | None = None,
    orientation_scale: float = ORIENTATION_SCALE,
    base_tilt: bool = False,
    max_iter: int = 50,
    tol: float = 1e-5,
    chunk_rows: int = cp.CHUNK_ROWS,
    parallel_axes: bool = False,
) -> CalibrationResult:
    """Identify probe, identifiable DH deviations, per-series bases and optional joint compliance.

    Parameters
    ----------
    model : RobotModel
        Nominal model; its tool row is replaced by the probe.
    train : sequence of (name, q (n, n_joints) [rad], p_tracker (n, 3) [m])
        One entry per series; each gets its own ``T_tracker_base``.
    compliance : bool
        Also estimate gravity compliance of joints 2 and 3 (see :func:`gravity_torques`).
    harmonics : sequence of int
        1-based joints whose first-harmonic angle error ``a sin q + b cos q`` is also estimated
        (see :class:`JointTerms`).
    probe0 : array_like, shape (3,)
        Start value of the probe position in the flange frame [m].
    rotations : mapping of str to ndarray (n, 3, 3), optional
        Measured probe orientation ``R_tracker_probe`` of every training series, by series name.
        When given, the orientation residuals ``orientation_scale * log(R_meas R_pred^T)`` [m]
        (a rotation vector in the tracker frame, scaled to a length) join the position residuals,
        and the flange-to-probe rotation ``R_flange_probe`` (3 parameters ``probe_rx/ry/rz``
        [rad], shared by all series) is estimated too. Orientation constrains the wrist, where
        position data alone leaves (theta5, a5) and (alpha5, d5) nearly redundant.
    orientation_scale : float
        [m] per [rad] of orientation residual; the default is the ratio of the T-Mac's position
        to orientation repeatability in the IPA data (about 10 um / 35 urad, see
        :data:`ORIENTATION_SCALE`).
    base_tilt : bool
        Also estimate the tilt of the whole arm about the base origin under its gravity moment,
        ``phi = (tilt_x M_x(q), tilt_y M_y(q), 0)`` [rad] with :func:`gravity_moments` from the
        nominal kinematics: a compliant mounting (pedestal, table) or joint-1 bearing. A constant
        tilt is part of the base registration; this one changes with the pose.
    max_iter : int
        Levenberg-Marquardt iterations at most.
    tol : float
        Stop when the relative cost decrease falls below it.
    parallel_axes : bool
        Also estimate Hayati's parallel-axis parameter ``beta_i`` (a tilt about the link's y
        axis, ``Ry(beta_i)`` after row i) of every row whose consecutive joint axes are nominally
        parallel (:func:`robacc.kinematics.predictor.parallel_rows`; UR10: rows 2, 3). Its ``d_i``
        is then a gauge the rank test drops, as without. ``model.toml`` and ``calibration.json``
        carry beta (:func:`robacc.io.calibration_file.write_calibration`); a model without
        parallel rows fits none (``result.beta`` is None).
    chunk_rows : int
        Points per chunk of the normal equations (memory ~ ``chunk_rows`` x parameters; the
        result does not depend on it beyond rounding).

    Raises
    ------
    EstimationError
        No series, malformed arrays, or a series whose base cannot be registered.
    """
    if not train:
        raise EstimationError("Expected at least one training series, got none")
    data = [_check_series(model, s) for s in train]
    names_s = [d[0] for d in data]
    if len(set(names_s)) != len(names_s):
        raise EstimationError(f"Expected distinct series names, got {names_s}")
    if not (isinstance(chunk_rows, int) and chunk_rows >= 1):
        raise EstimationError(f"Expected chunk_rows >= 1, got {chunk_rows!r}")
    probe0_arr = np.asarray(probe0, dtype=float).reshape(3).copy()
    nominal = model.with_rows(np.vstack([model.dh, _tool_row(model, probe0_arr)]))
    terms = joint_terms(compliance=compliance, harmonics=tuple(harmonics))
    R_meas = _check_rotations(rotations, data)
    L = float(orientation_scale)
    if R_meas is not None and not (math.isfinite(L) and L > 0):
        raise EstimationError(f"Expected a positive finite orientation_scale [m/rad], got {L!r}")
    with single_threaded():
        problem = _build_problem(
            model,
            data,
            terms=terms,
            nominal=nominal,
            R_meas=R_meas,
            base_tilt=base_tilt,
            orientation_scale=L,
            chunk_rows=chunk_rows,
            beta_rows=parallel_rows(model) if parallel_axes else (),
        )
        options = LM_OPTIONS.with_(max_iter=max_iter, rtol=tol)
        fit, rank = _fit_with_rank_tests(
            problem, _start_state(problem, probe0_arr), probe0_arr, options
        )
        return _result(model, nominal, terms, problem, fit, rank)


def _tool_row(model: RobotModel, probe: FloatArray) -> FloatArray:
    """The tool row of ``model``'s conventions at the flange-frame point ``probe`` [m]."""
    return tool_row_from_offset(probe, reference=model.tool, convention=model.convention)


def _result(
    model: RobotModel,
    nominal: RobotModel,
    terms: JointTerms,
    problem: CalibrationProblem,
    fit: _Fit,
    rank: _Rank,
) -> CalibrationResult:
    """The :class:`CalibrationResult` of a converged (or stopped) fit."""
    lay = problem.layout
    st = fit.state
    std = _std_errors(fit, problem.n_residuals, lay.size)
    std[rank.dropped] = 0.0
    rot = rotvec_from_matrix(st.R_flange_probe) if lay.n_rot else np.zeros(0)
    values = np.concatenate(
        [np.zeros(6 * lay.n_series), st.delta.reshape(-1), st.probe, st.coef, st.tilt, rot, st.beta]
    )
    names = lay.names
    keep = [i for i in range(lay.shared.start, lay.size) if i not in rank.dropped]
    tool = _tool_row(model, st.probe)
    calibrated = model.with_rows(np.vstack([model.dh + st.delta, tool]))
    res = cp.residuals(problem, st)
    residuals = {
        d.name: np.ascontiguousarray(r[:3].T) for d, r in zip(problem.series, res, strict=True)
    }
    L = problem.orientation_scale
    orientation_rms_deg = {
        d.name: math.degrees(math.sqrt(float(np.mean(np.sum(r[3:] ** 2, axis=0))))) / L
        for d, r in zip(problem.series, res, strict=True)
        if lay.n_rot
    }
    dropped = [names[i] for i in rank.dropped]
    return CalibrationResult(
        model=calibrated,
        nominal=nominal,
        probe=st.probe,
        compliance=st.coef.copy() if len(terms) else None,
        base_tilt=st.tilt.copy() if lay.n_tilt else None,
        terms=terms,
        delta=st.delta,
        T_tracker_base=dict(zip(lay.series, st.bases, strict=True)),
        parameters={names[i]: float(values[i]) for i in keep},
        std_errors={names[i]: float(std[i]) for i in keep},
        dropped=dropped,
        nearly_redundant=[g for g in rank.weak if not all(n.startswith("base_") for n in g)],
        condition_number=rank.condition_number,
        train={k: error_stats(v) for k, v in residuals.items()},
        residuals=residuals,
        success=fit.success,
        message=fit.message,
        iterations=fit.iterations,
        R_flange_probe=st.R_flange_probe.copy() if lay.n_rot else None,
        orientation_rms_deg=orientation_rms_deg,
        unobservable=_unobservable(model, tool, dropped, lay.n_rot),
        beta=dict(zip(lay.beta_rows, st.beta.tolist(), strict=True)) if lay.beta_rows else None,
    )


def nominal_result(model: RobotModel, probe: ArrayLike) -> CalibrationResult:
    """The uncalibrated model with ``probe`` as its tool (for registration-only validation)."""
    m = model.with_rows(np.vstack([model.dh, _tool_row(model, np.asarray(probe, dtype=float))]))
    return CalibrationResult(
        model=m,
        nominal=m,
        probe=np.asarray(probe, dtype=float).reshape(3),
        compliance=None,
        delta=np.zeros((model.n_joints, 4)),
        T_tracker_base={},
        parameters={},
        std_errors={},
        dropped=[],
        nearly_redundant=[],
        condition_number=float("nan"),
        train={},
        residuals={},
        message="nominal model, not calibrated",
    )


def validate(result: CalibrationResult, test: Series) -> dict[str, Any]:
    """Error statistics of the calibrated model on a held-out series after re-fitting its base only.

    The base is the rigid least-squares fit (Kabsch) of the predicted base-frame positions to the
    measurements, which is exact for this problem (no iteration needed).

    Returns
    -------
    dict
        ``{"n", "mean_mm", "rms_mm", "p95_mm", "max_mm"}`` and ``T_tracker_base`` (4x4 list, m).
    """
    _, q, p = _check_series(result.model, test)
    p_base = result.predict_base(q)
    T = _kabsch(p_base, p)
    err = p - (p_base @ T[:3, :3].T + T[:3, 3])
    out: dict[str, Any] = error_stats(err)
    out["T_tracker_base"] = T.tolist()
    return out
