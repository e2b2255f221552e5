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
three parameters of ``R_flange_probe``.

Everything is estimated at once by Levenberg-Marquardt on the stacked residuals of all series, with
column scaling. The stacked Jacobian (3 n_total x ~45) is never formed: each series contributes its
block's Gram matrix to the normal equations (the per-series base columns touch only their own
block), and the rank tests use the R factor of a blocked QR of the blocks, which has the same
singular values as the stacked Jacobian. Exactly redundant parameters (relative singular value of
the column-scaled Jacobian below ``REDUNDANT_TOL``) are dropped one at a time, the one with the
largest component in the null vector first (ties broken by :data:`DROP_PREFERENCE`); nearly
redundant groups (below ``WEAK_TOL``) are reported. Base twists are never dropped.

Validation on a held-out series re-fits only its rigid base (Kabsch, the exact least-squares
minimiser for a rigid point-to-point fit) with the calibrated model.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robacc.errors import EstimationError, RobaccError
from robacc.frames import matrix_from_rotvec, nearest_rotation, rotvec_from_matrix
from robacc.identification import _cross_into, param_columns_from_frames
from robacc.kinematics import chain_columns
from robacc.model import PARAM_KINDS, RobotModel
from robacc.registration import fit_rigid_transform

FloatArray = NDArray[np.float64]
Series = tuple[str, ArrayLike, ArrayLike]
"""``(name, q (n, n_joints) [rad], p_tracker (n, 3) [m])``."""

REDUNDANT_TOL = 1e-8
"""Relative singular value below which a direction is treated as exactly redundant."""
WEAK_TOL = 1e-4
"""Relative singular value below which a direction is reported as nearly redundant."""
GRAVITY = 9.81
"""[m/s^2], along -z of the robot base."""
COMPLIANT_JOINTS = (2, 3)
"""1-based joints whose gravity deflection is modelled when ``compliance=True``."""
ORIENTATION_SCALE = 0.3
"""[m/rad] weight of orientation residuals against position residuals: the ratio of the T-Mac's
position to orientation repeatability in the IPA data (median std about 10 um and 0.002 deg)."""


@dataclass(frozen=True)
class JointTerms:
    """Additive joint-deflection terms ``dq_j = coefficient * basis(q)`` beyond the DH model.

    ``kinds[i]`` is ``"gravity"`` (basis: the gravity torque about joint ``joints[i]`` [N m],
    coefficient a compliance [rad/(N m)]) or ``"sin"`` / ``"cos"`` (basis: sin or cos of that joint's
    angle, coefficient [rad]: the first harmonic of a joint-angle-dependent error, as from a gear or
    encoder eccentricity).
    """

    joints: tuple[int, ...] = ()
    kinds: tuple[str, ...] = ()

    @property
    def names(self) -> list[str]:
        return [
            f"c{j}" if k == "gravity" else f"h{j}{k[0]}"
            for j, k in zip(self.joints, self.kinds, strict=True)
        ]

    def __len__(self) -> int:
        return len(self.joints)


def joint_terms(*, compliance: bool, harmonics: Sequence[int] = ()) -> JointTerms:
    """The terms of a calibration: gravity compliance of joints 2, 3 and/or joint harmonics."""
    joints: list[int] = []
    kinds: list[str] = []
    if compliance:
        joints += list(COMPLIANT_JOINTS)
        kinds += ["gravity"] * len(COMPLIANT_JOINTS)
    for j in harmonics:
        if not (isinstance(j, int) and 1 <= j <= 6):
            raise EstimationError(f"Expected harmonic joints between 1 and 6, got {j!r}")
        joints += [j, j]
        kinds += ["sin", "cos"]
    return JointTerms(joints=tuple(joints), kinds=tuple(kinds))


def term_basis(terms: JointTerms, nominal: RobotModel, q: FloatArray) -> FloatArray:
    """The basis values of every term at joints ``q (n, n_joints)``, shape ``(n, len(terms))``."""
    out = np.zeros((q.shape[0], len(terms)))
    grav = [i for i, k in enumerate(terms.kinds) if k == "gravity"]
    if grav:
        out[:, grav] = gravity_torques(nominal, q, [terms.joints[i] for i in grav])
    for i, (j, k) in enumerate(zip(terms.joints, terms.kinds, strict=True)):
        if k == "sin":
            out[:, i] = np.sin(q[:, j - 1])
        elif k == "cos":
            out[:, i] = np.cos(q[:, j - 1])
    return out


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
_BASE_KEYS = ("rx", "ry", "rz", "tx", "ty", "tz")


# ------------------------------------------------------------------------------------- helpers


def _flange_rotations(frame: tuple[FloatArray, ...]) -> FloatArray:
    """Rotation matrices ``(n, 3, 3)`` of a chain frame given as (x, y, z, o) columns ``(3, n)``."""
    return np.stack(frame[:3], axis=1).transpose(2, 0, 1)


def _rotation_columns(
    frames: Sequence[tuple[FloatArray, ...]],
    convention: str,
    nj: int,
    base_axes: tuple[FloatArray, FloatArray] | None = None,
) -> FloatArray:
    """Angular Jacobian of the flange frame w.r.t. the DH deviations of joints 1..nj.

    Returns an array of shape ``(4 nj, 3, n)``: the base-frame rotation increment [rad/rad] per
    flat parameter (row-major ``theta, d, a, alpha``); zero for the lengths ``d`` and ``a``.
    ``base_axes`` as in :func:`robacc.identification.param_columns_from_frames`.
    """
    n = frames[0][0].shape[1]
    out = np.zeros((4 * nj, 3, n))
    for i in range(nj):
        x, _, z, _ = frames[i]
        if i:
            px, _, pz, _ = frames[i - 1]
        elif base_axes is not None:
            px, pz = base_axes
        else:
            px = np.zeros((3, n))
            px[0] = 1.0
            pz = np.zeros((3, n))
            pz[2] = 1.0
        if convention == "dh":
            out[4 * i], out[4 * i + 3] = pz, x  # theta about z_{i-1}, alpha about x_i
        else:
            out[4 * i], out[4 * i + 3] = z, px  # theta about z_i, alpha about x_{i-1}
    return out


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


def tool_row_from_offset(offset: ArrayLike) -> FloatArray:
    """The tool row ``(theta, d, a, alpha)`` of a flange-frame offset ``(x, y, z)`` [m]."""
    x, y, z = (float(v) for v in np.asarray(offset, dtype=float).reshape(3))
    return np.array([math.atan2(y, x), z, math.hypot(x, y), 0.0])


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


def gravity_torques(model: RobotModel, q: ArrayLike, joints: Sequence[int] = (2, 3)) -> FloatArray:
    """Gravity torque about each joint's axis [N m] from the nominal kinematics, ``(n, len(joints))``.

    Link k's mass sits halfway between its DH frame origins k-1 and k (joint 1 onwards); gravity
    points along -z of the base. Where the model has no masses, every link weighs 1 kg (a lever-arm
    proxy: the compliance coefficient then absorbs the unknown scale).
    """
    q = np.asarray(q, dtype=float)
    n, nj = q.shape
    frames, _ = chain_columns(
        model.rows, q, model.convention, keep=True
    )  # (x, y, z, o) of frames 1..
    # origins o_0..o_nj and joint axes z_0..z_{nj-1}, as (3, n) columns
    origins = [np.zeros((3, n))] + [f[3] for f in frames[:nj]]
    ez = np.zeros((3, n))
    ez[2] = 1.0
    axes = [ez] + [f[2] for f in frames[:nj]]
    assert model.masses is not None
    m = np.where(np.isfinite(model.masses), model.masses, 1.0)
    com = [0.5 * (origins[k] + origins[k + 1]) for k in range(nj)]  # link k+1 (1-based)
    out = np.zeros((n, len(joints)))
    for col, j in enumerate(joints):
        o, z = origins[j - 1], axes[j - 1]
        for k in range(j, nj + 1):
            lever = com[k - 1] - o
            # (lever x (0, 0, -g)) . z = g (lever_x z_y - lever_y z_x)
            out[:, col] += m[k - 1] * GRAVITY * (lever[0] * z[1] - lever[1] * z[0])
    return out


def gravity_moments(model: RobotModel, q: ArrayLike) -> FloatArray:
    """Gravity moment of the arm about the base x and y axes through the base origin [N m].

    The same mass model as :func:`gravity_torques` (link k's mass halfway between DH frame origins
    k-1 and k, 1 kg where the model has none), gravity along -z of the base: for a mass ``m`` at
    ``r``, ``r x (0, 0, -m g) = m g (-r_y, r_x, 0)``.

    Parameters
    ----------
    model : RobotModel
    q : array_like, shape (n, n_joints)
        Joint values [rad].

    Returns
    -------
    ndarray, shape (n, 2)
        ``(M_x, M_y)`` [N m] in the base frame.
    """
    q = np.asarray(q, dtype=float)
    n, nj = q.shape
    frames, _ = chain_columns(model.rows, q, model.convention, keep=True)
    origins = [np.zeros((3, n))] + [f[3] for f in frames[:nj]]
    assert model.masses is not None
    m = np.where(np.isfinite(model.masses), model.masses, 1.0)
    out = np.zeros((n, 2))
    for k in range(nj):
        com = 0.5 * (origins[k] + origins[k + 1])
        out[:, 0] -= m[k] * GRAVITY * com[1]
        out[:, 1] += m[k] * GRAVITY * com[0]
    return out


def _tilted(frames: list[Any], tilt: FloatArray, moments: FloatArray) -> list[Any]:
    """The chain frames turned about the base origin by the base tilt ``(t_x M_x, t_y M_y, 0)``."""
    phi = np.zeros((moments.shape[0], 3))
    phi[:, :2] = moments * tilt
    R = matrix_from_rotvec(phi)  # (n, 3, 3)
    return [tuple(np.einsum("nij,jn->in", R, v) for v in f) for f in frames]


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

    def predict_base(self, q: ArrayLike) -> FloatArray:
        """Probe positions [m] in the base frame for joints ``q (n, n_joints)``."""
        q = np.asarray(q, dtype=float)
        return _positions(self.model, self.nominal, q, self.compliance, self.terms, self.base_tilt)

    @property
    def predictor(self) -> Predictor:
        """The calibrated predictor alone (what ``calibration.json`` and ``model.toml`` hold)."""
        return Predictor(
            model=self.model,
            nominal=self.nominal,
            terms=self.terms,
            coefficients=self.compliance,
            base_tilt=self.base_tilt,
        )


@dataclass(frozen=True, eq=False)
class Predictor:
    """The full calibrated predictor of the probe position: DH + probe + joint terms + base tilt.

    ``predict_base`` is :meth:`CalibrationResult.predict_base`: the joints deflect by
    ``coefficients[i] * basis_i(q)`` (see :class:`JointTerms`), the chain of ``model`` is evaluated
    at the deflected joints and turned about the base origin by ``(tilt_x M_x(q), tilt_y M_y(q), 0)``
    (:func:`gravity_moments`). The torques and moments come from ``nominal`` at the commanded joints.
    :func:`load_calibration` reads one from the output directory of ``robacc calibrate``.

    Attributes
    ----------
    model : RobotModel
        The calibrated geometry; its tool row is the identified probe (``model.toml``).
    nominal : RobotModel
        The model the torque and moment bases are computed from: the input model of the
        calibration with the start probe as its tool row, and its link masses.
    terms : JointTerms
        The joint-deflection terms.
    coefficients : ndarray, shape (len(terms),) or None
        Their coefficients (compliances [rad/(N m)], harmonics [rad]); None without terms.
    base_tilt : ndarray, shape (2,) or None
        Tilt compliances ``(tilt_x, tilt_y)`` [rad/(N m)] of the mounting, or None.
    source : str
        Where it was read from (empty for one made in memory).
    """

    model: RobotModel
    nominal: RobotModel
    terms: JointTerms = field(default_factory=JointTerms)
    coefficients: FloatArray | None = None
    base_tilt: FloatArray | None = None
    source: str = ""

    def predict_base(self, q: ArrayLike) -> FloatArray:
        """Probe positions ``(n, 3)`` [m] in the base frame for joints ``q (n, n_joints)`` [rad]."""
        q = np.asarray(q, dtype=float)
        return _positions(
            self.model, self.nominal, q, self.coefficients, self.terms, self.base_tilt
        )

    def predict_pose(self, q: ArrayLike) -> FloatArray:
        """Probe poses ``T_base_tcp (n, 4, 4)`` [m] for joints ``q (n, n_joints)`` [rad].

        The same chain as :meth:`predict_base` (its translation is ``predict_base(q)``); the
        rotation is the tool frame's, deflected and tilted like the position.
        """
        q = np.asarray(q, dtype=float)
        q_eff = q.copy()
        if self.coefficients is not None and len(self.terms):
            basis = term_basis(self.terms, self.nominal, q)
            for col, j in enumerate(self.terms.joints):
                q_eff[:, j - 1] += self.coefficients[col] * basis[:, col]
        frames, _ = chain_columns(self.model.rows, q_eff, self.model.convention, keep=False)
        if self.base_tilt is not None:
            frames = _tilted(frames, self.base_tilt, gravity_moments(self.nominal, q))
        T = np.zeros((q.shape[0], 4, 4))
        for k in range(4):
            T[:, :3, k] = frames[-1][k].T
        T[:, 3, 3] = 1.0
        return T

    def describe(self) -> str:
        """What the predictor holds, e.g. ``DH + probe + gravity compliance of joints 2, 3``."""
        parts = ["DH + probe"]
        grav = [
            j for j, k in zip(self.terms.joints, self.terms.kinds, strict=True) if k == "gravity"
        ]
        if grav and self.coefficients is not None:
            parts.append(
                f"gravity compliance of joint{'s' if len(grav) > 1 else ''} "
                + ", ".join(str(j) for j in grav)
            )
        harm = sorted(
            {j for j, k in zip(self.terms.joints, self.terms.kinds, strict=True) if k != "gravity"}
        )
        if harm and self.coefficients is not None:
            parts.append(
                f"first harmonic of joint{'s' if len(harm) > 1 else ''} "
                + ", ".join(str(j) for j in harm)
            )
        if self.base_tilt is not None:
            parts.append("mounting tilt under the gravity moment")
        return " + ".join(parts)

    def to_report_dict(self) -> dict[str, Any]:
        """Summary for a report: the terms and their values, units in the keys."""
        names = list(self.terms.names)
        values: dict[str, float] = {}
        if self.coefficients is not None:
            values = dict(zip(names, self.coefficients.tolist(), strict=True))
        if self.base_tilt is not None:
            values.update({"tilt_x": float(self.base_tilt[0]), "tilt_y": float(self.base_tilt[1])})
        return {
            "source": self.source,
            "predictor": self.describe(),
            "terms": names + (["tilt_x", "tilt_y"] if self.base_tilt is not None else []),
            "coefficients": _with_units(values),
        }


def _positions(
    model: RobotModel,
    nominal: RobotModel,
    q: FloatArray,
    c: FloatArray | None,
    terms: JointTerms,
    tilt: FloatArray | None = None,
) -> FloatArray:
    q_eff = q.copy()
    if c is not None and len(terms):
        basis = term_basis(terms, nominal, q)
        for col, j in enumerate(terms.joints):
            q_eff[:, j - 1] += c[col] * basis[:, col]
    frames, _ = chain_columns(model.rows, q_eff, model.convention, keep=False)
    if tilt is not None:
        frames = _tilted(frames, tilt, gravity_moments(nominal, q))
    return np.ascontiguousarray(frames[-1][3].T)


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


# OpenBLAS runs a product on several threads above m * n * k = 262144 (gemm) or m * n = 9216 (gemv,
# and the Householder updates inside LAPACK's QR). The Jacobian products below are thin (some 35
# columns) and long (10^4..10^5 rows); on a shared or busy machine, threaded BLAS on them was up to
# 10x slower than one thread. So they are cut into blocks small enough to run single-threaded (and
# to stay in cache), as one batched call where possible.
_GEMM_SINGLE = 200_000
_GEMV_SINGLE = 8192


def _gram(Jt: FloatArray, r: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(Jt Jt^T, Jt r)`` for a wide ``Jt (k, m)`` and ``r (m,)``, in single-threaded blocks."""
    k, m = Jt.shape
    ch = max(16, _GEMM_SINGLE // (k * k))
    nb = m // ch
    m0 = nb * ch
    blocks = Jt[:, :m0].reshape(k, nb, ch).transpose(1, 0, 2)  # views, no copy
    A = np.matmul(blocks, blocks.transpose(0, 2, 1)).sum(axis=0)
    g = np.matmul(blocks, r[:m0].reshape(nb, ch, 1)).sum(axis=0)[:, 0]
    if m0 < m:
        A += Jt[:, m0:] @ Jt[:, m0:].T
        g += Jt[:, m0:] @ r[m0:]
    return A, g


def _r_factor(Jt: FloatArray) -> FloatArray:
    """Square ``R`` with ``R^T R = Jt Jt^T`` for a wide ``Jt (k, m)``: a tall-skinny QR of ``Jt^T``.

    Blocks of rows are factored one by one and their ``R`` factors stacked and factored again
    (TSQR, recursively): as accurate as one Householder QR of the whole matrix, and it is the
    singular values of ``R`` that the rank test needs, at the accuracy of an SVD of ``J`` (squaring
    into ``J^T J`` would lose the directions below 1e-8).
    """
    k, m = Jt.shape
    ch = max(2 * k, _GEMV_SINGLE // k)
    if m <= ch:
        return np.asarray(np.linalg.qr(Jt.T, mode="r"))
    blocks = [np.linalg.qr(Jt[:, i : i + ch].T, mode="r") for i in range(0, m, ch)]
    return _r_factor(np.vstack(blocks).T)


def _drop_redundant(
    J: FloatArray, names: list[str], protected: set[int]
) -> tuple[list[int], list[int], list[list[str]], float]:
    """Rank test on column-scaled ``J``: returns (free, dropped, nearly-redundant groups, cond).

    ``J`` may be any matrix with the Jacobian's ``J^T J``, e.g. the square ``R`` of its QR
    decomposition (:func:`_r_factor`): column norms, singular values and right singular vectors
    are the same.
    """
    norms = np.linalg.norm(J, axis=0)
    free = [i for i in range(J.shape[1]) if norms[i] > 0 or i in protected]
    dropped = [i for i in range(J.shape[1]) if i not in free]
    pref = {n: k for k, n in enumerate(DROP_PREFERENCE)}
    Js = J / np.where(norms > 0, norms, 1.0)
    while True:
        _, s, Vt = np.linalg.svd(Js[:, free], full_matrices=False)
        rel = s / s[0]
        if rel[-1] >= REDUNDANT_TOL:
            break
        v = np.abs(Vt[-1])
        cand = [k for k, i in enumerate(free) if i not in protected]
        if not cand:
            raise EstimationError(
                "Expected identifiable base registrations, got a rank-deficient base"
            )
        vmax = max(v[k] for k in cand)
        near = [k for k in cand if v[k] >= 0.5 * vmax]
        k_drop = min(near, key=lambda k: (pref.get(names[free[k]], len(pref)), -v[k]))
        dropped.append(free.pop(k_drop))
    weak: list[list[str]] = []
    for idx in np.nonzero(rel < WEAK_TOL)[0]:
        v = np.abs(Vt[idx])
        group = [names[free[k]] for k in np.argsort(-v) if v[k] >= 0.3 * v.max()]
        weak.append(group)
    return free, dropped, weak, float(s[0] / s[-1])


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
    nj = model.n_joints
    probe0_arr = np.asarray(probe0, dtype=float).reshape(3).copy()
    probe = probe0_arr.copy()
    rows0 = model.rows.copy()
    rows0[-1] = tool_row_from_offset(probe)
    nominal = model.with_rows(rows0)
    terms = joint_terms(compliance=compliance, harmonics=tuple(harmonics))
    nc = len(terms)
    R_meas = _check_rotations(rotations, data)
    L = float(orientation_scale)
    if R_meas is not None and not (math.isfinite(L) and L > 0):
        raise EstimationError(f"Expected a positive finite orientation_scale [m/rad], got {L!r}")
    n_rot = 3 if R_meas is not None else 0
    n_tilt = 2 if base_tilt else 0
    moments = [gravity_moments(nominal, q) for _, q, _ in data] if n_tilt else []
    n_rows = 6 if R_meas is not None else 3  # residual rows per point
    taus = [term_basis(terms, nominal, q) for _, q, _ in data]

    S = len(data)
    dh_names = [f"d{k}{j + 1}" for j in range(nj) for k in PARAM_KINDS]
    names = [f"base_{s}_{k}" for s in names_s for k in _BASE_KEYS]
    names += [*dh_names, "probe_x", "probe_y", "probe_z"]
    names += terms.names
    names += ["tilt_x", "tilt_y"][:n_tilt]
    names += ["probe_rx", "probe_ry", "probe_rz"][:n_rot]
    i_dh = 6 * S
    i_probe = i_dh + 4 * nj
    i_c = i_probe + 3
    i_rot = i_c + nc + n_tilt  # c holds the joint-term coefficients, then the tilt compliances
    n_par = i_rot + n_rot

    delta = np.zeros((nj, 4))
    c = np.zeros(nc + n_tilt)
    # Per series, the Jacobian has 6 base columns of its own and n_shared columns shared by all:
    # it is kept as local blocks (k_local, 3 n) whose Gram matrices are assembled into the global
    # (n_par, n_par) normal matrix, never as the stacked (3 n_total, n_par) matrix.
    n_shared = n_par - i_dh
    local_index = [np.r_[6 * s : 6 * s + 6, i_dh:n_par] for s in range(S)]
    dh_flat = list(range(4 * nj))
    theta_cols = [4 * (j - 1) for j in terms.joints]
    p_cols = [np.ascontiguousarray(p.T) for _, _, p in data]  # (3, n) measured

    # delta, probe, c, bases, R_flange_probe
    State = tuple[FloatArray, FloatArray, FloatArray, list[FloatArray], FloatArray]

    def forward(state: State) -> tuple[float, list[FloatArray], list[Any], list[FloatArray]]:
        """Cost, residuals (n_rows, n), chain frames and predictions (3, n) of every series.

        Residual rows 0..2 are positions [m], rows 3..5 (with rotations) the scaled orientation
        error ``L log(R_meas R_pred^T)`` [m], both in the tracker frame."""
        delta, probe, c, bases, Rfp = state
        rows = rows0.copy()
        rows[:nj] += delta
        rows[-1] = tool_row_from_offset(probe)
        res, frames_all, preds = [], [], []
        cost = 0.0
        for s, ((_, q, _), tau) in enumerate(zip(data, taus, strict=True)):
            q_eff = q.copy()
            for col in range(nc):
                q_eff[:, terms.joints[col] - 1] += c[col] * tau[:, col]
            # keep=True costs nothing extra: the frames are computed anyway
            frames, _ = chain_columns(rows, q_eff, model.convention, keep=True)
            if n_tilt:
                frames = _tilted(frames, c[nc:], moments[s])
            T = bases[s]
            pred = T[:3, :3] @ frames[-1][3] + T[:3, 3:4]  # (3, n), tracker frame
            r = p_cols[s] - pred
            if R_meas is not None:
                R_pred = T[:3, :3] @ _flange_rotations(frames[nj - 1]) @ Rfp  # (n, 3, 3)
                e = rotvec_from_matrix(R_meas[s] @ np.swapaxes(R_pred, 1, 2))
                r = np.vstack([r, L * e.T])
            cost += float(np.einsum("ij,ij->", r, r))
            res.append(r)
            frames_all.append(frames)
            preds.append(pred)
        return cost, res, frames_all, preds

    def normal(
        bases: list[FloatArray],
        res: list[FloatArray],
        frames_all: list[Any],
        preds: list[FloatArray],
        c_now: FloatArray,
        want_factor: bool = False,
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """Normal matrix ``J^T J``, gradient ``J^T r`` and, if asked, a square factor ``F`` with
        ``F^T F = J^T J`` (R of a QR decomposition, for the rank tests: as accurate as an SVD of
        ``J`` itself, which squaring into ``J^T J`` would not be)."""
        A = np.zeros((n_par, n_par))
        g = np.zeros(n_par)
        factors = []
        for s, tau in enumerate(taus):
            frames, pred, r, R = frames_all[s], preds[s], res[s], bases[s][:3, :3]
            n = pred.shape[1]
            # base-frame columns of the shared parameters: DH, probe (flange axes), compliance
            Bc = np.empty((n_shared, 3, n))
            Bc[n_shared - n_rot :] = 0.0  # the probe rotation does not move the probe point
            axes0 = None
            if n_tilt:
                # the tilt turns the chain's start frame too: row 1's axes are the tilted ones
                phi = np.zeros((n, 3))
                phi[:, :2] = moments[s] * c_now[nc:]
                R0 = matrix_from_rotvec(phi)
                axes0 = (np.ascontiguousarray(R0[:, :, 0].T), np.ascontiguousarray(R0[:, :, 2].T))
            Bc[: 4 * nj] = param_columns_from_frames(frames, model.convention, dh_flat, axes0)
            fx, fy, fz, _ = frames[nj - 1]
            Bc[4 * nj], Bc[4 * nj + 1], Bc[4 * nj + 2] = fx, fy, fz
            for col, k in enumerate(theta_cols):
                Bc[4 * nj + 3 + col] = Bc[k] * tau[:, col]
            if n_tilt:
                # d p / d tilt_k = M_k (e_k x p), to first order in the (mrad) tilt
                px, py, pz = frames[-1][3]
                i_t = 4 * nj + 3 + nc
                Bc[i_t] = np.stack([np.zeros(n), -pz, py]) * moments[s][:, 0]
                Bc[i_t + 1] = np.stack([pz, np.zeros(n), -px]) * moments[s][:, 1]
            # The normal equations are those of the residuals rotated into the base frame,
            # R^T r (the same norm, and J^T J is unchanged by rotating every 3-row block): the
            # shared columns then need no rotation, only the six base columns do.
            Jl = np.zeros((6 + n_shared, n_rows, n))
            pb = R.T @ pred  # = p_base + R^T t
            for k in range(3):
                # left twist of T_tracker_base: d pred = e_k x pred -> base frame: R_k x pb
                _cross_into(Jl[k, :3], np.broadcast_to(R[k][:, None], (3, n)), pb)
                Jl[3 + k, :3] = R[k][:, None]
            Jl[6:, :3] = Bc
            if n_rot:
                # angular increments of the probe frame, base frame, scaled by L: the base
                # rotation turns it by R^T e_k = R_k; theta (and the joint terms) about the joint
                # axis, alpha about x_i; d, a and the probe position not at all; the probe
                # rotation (R_flange_probe <- exp(w) R_flange_probe) about the flange axes
                for k in range(3):
                    Jl[k, 3:] = L * R[k][:, None]
                Ja = L * _rotation_columns(frames, model.convention, nj, axes0)
                Jl[6 : 6 + 4 * nj, 3:] = Ja
                for col, k in enumerate(theta_cols):
                    Jl[6 + 4 * nj + 3 + col, 3:] = Ja[k] * tau[:, col]
                for k in range(n_tilt):
                    Jl[6 + 4 * nj + 3 + nc + k, 3 + k] = L * moments[s][:, k]
                for k in range(3):
                    Jl[6 + n_shared - 3 + k, 3:] = L * frames[nj - 1][k]
            r = np.vstack([R.T @ r[i : i + 3] for i in range(0, n_rows, 3)])
            J2 = Jl.reshape(6 + n_shared, n_rows * n)
            li = local_index[s]
            A_l, g_l = _gram(J2, r.reshape(-1))
            A[np.ix_(li, li)] += A_l
            g[li] += g_l
            if want_factor:
                Rl = _r_factor(J2)
                F = np.zeros((Rl.shape[0], n_par))
                F[:, li] = Rl
                factors.append(F)
        F_all = _r_factor(np.vstack(factors).T) if want_factor else None
        return A, g, F_all

    def factor_at(state: State) -> FloatArray:
        _, res, frames_all, preds = forward(state)
        F = normal(state[3], res, frames_all, preds, state[2], want_factor=True)[2]
        assert F is not None
        return F

    # start: nominal model, Kabsch base per series
    bases: list[FloatArray] = []
    for _, q, p in data:
        bases.append(_kabsch(_positions(nominal, nominal, q, None, terms), p))
    Rfp = np.eye(3)
    if R_meas is not None:
        # start: the rotation that best maps the nominal flange orientations onto the measured
        # probe orientations (the chordal mean of R_pred^T R_meas over all points)
        acc = np.zeros((3, 3))
        for s, (_, q, _) in enumerate(data):
            frames, _ = chain_columns(rows0, q, model.convention, keep=True)
            R_tf = bases[s][:3, :3] @ _flange_rotations(frames[nj - 1])
            acc += np.einsum("nji,njk->ik", R_tf, R_meas[s])
        Rfp = nearest_rotation(acc)
    protected = set(range(6 * S))
    free: list[int] = []
    dropped_idx: list[int] = []
    weak: list[list[str]] = []
    cond = float("nan")
    it_total = 0
    success = False
    message = "maximum number of iterations reached"
    # The rank test runs at the start point and again at the solution: at the start the probe may
    # sit exactly on the flange axis, which makes a few nearly redundant parameters exactly so.
    # It uses the nominal DH table (structural redundancy: joints 2, 3, 4 exactly parallel).
    for _pass in range(3):
        F = factor_at((np.zeros_like(delta), probe, np.zeros_like(c), bases, Rfp))
        new_free, dropped_idx, weak, cond = _drop_redundant(F, names, protected)
        if new_free == free:
            break
        free = new_free
        fixed = np.ones(n_par, dtype=bool)
        fixed[free] = False
        delta.reshape(-1)[fixed[i_dh:i_probe]] = 0.0
        probe[fixed[i_probe:i_c]] = probe0_arr[fixed[i_probe:i_c]]
        c[fixed[i_c:i_rot]] = 0.0
        cost, res, frames_all, preds = forward((delta, probe, c, bases, Rfp))
        A, g, _ = normal(bases, res, frames_all, preds, c)
        lam = 1e-3
        for _it in range(1, max_iter + 1):
            it_total += 1
            Af = A[np.ix_(free, free)]
            sc = np.sqrt(np.diag(Af))
            sc[sc == 0] = 1.0
            As = Af / np.outer(sc, sc)
            gs = g[free] / sc
            improved = False
            for _ in range(20):
                step_s = np.linalg.solve(As + lam * np.diag(np.diag(As)), gs)
                step = np.zeros(n_par)
                step[free] = step_s / sc
                nb = []
                for s in range(S):
                    tw = step[6 * s : 6 * s + 6]
                    T = np.eye(4)
                    T[:3, :3] = matrix_from_rotvec(tw[:3])
                    T[:3, 3] = tw[3:]
                    nb.append(T @ bases[s])
                trial = (
                    delta + step[i_dh:i_probe].reshape(nj, 4),
                    probe + step[i_probe:i_c],
                    c + step[i_c:i_rot],
                    nb,
                    matrix_from_rotvec(step[i_rot:]) @ Rfp if n_rot else Rfp,
                )
                cost_new, res_new, frames_new, preds_new = forward(trial)
                if cost_new <= cost:
                    improved = True
                    break
                lam *= 10.0
            if not improved:
                success = True
                message = "no further decrease of the cost"
                break
            rel = (cost - cost_new) / max(cost, 1e-300)
            delta, probe, c, bases, Rfp = trial
            cost, res, frames_all, preds = cost_new, res_new, frames_new, preds_new
            lam = max(lam / 10.0, 1e-9)
            A, g, _ = normal(bases, res, frames_all, preds, c)
            if rel < tol or cost < 1e-24:
                success = True
                message = "relative cost decrease below tolerance"
                break
        else:
            success = False
            message = "maximum number of iterations reached"
    it = it_total
    r = np.concatenate([rr[:3].T.reshape(-1) for rr in res])  # positions only
    n_res = sum(rr.size for rr in res)

    # statistics from the column-scaled normal matrix at the solution (cond ~ 1e4 after the rank
    # test, so squaring costs ~1e-8 relative accuracy in the standard errors, harmless)
    Af = A[np.ix_(free, free)]
    sc = np.sqrt(np.diag(Af))
    sc[sc == 0] = 1.0
    eig, V = np.linalg.eigh(Af / np.outer(sc, sc))
    dof = max(n_res - len(free), 1)
    sigma2 = cost / dof
    cov_s = (V / eig) @ V.T * sigma2
    std = np.full(n_par, np.nan)
    std[free] = np.sqrt(np.diag(cov_s)) / sc
    std[dropped_idx] = 0.0

    rot = rotvec_from_matrix(Rfp) if n_rot else np.zeros(0)
    values = np.concatenate([np.zeros(6 * S), delta.reshape(-1), probe, c, rot])
    keep = range(6 * S, n_par)
    parameters = {names[i]: float(values[i]) for i in keep if i not in dropped_idx}
    std_errors = {names[i]: float(std[i]) for i in keep if i not in dropped_idx}
    rows = rows0.copy()
    rows[:nj] += delta
    rows[-1] = tool_row_from_offset(probe)
    calibrated = model.with_rows(rows)
    residuals: dict[str, FloatArray] = {}
    off = 0
    for name, q, _ in data:
        n3 = 3 * q.shape[0]
        residuals[name] = r[off : off + n3].reshape(-1, 3)
        off += n3
    orientation_rms_deg = {
        name: math.degrees(math.sqrt(float(np.mean(np.sum(rr[3:] ** 2, axis=0))))) / L
        for name, rr in zip(names_s, res, strict=True)
        if n_rot
    }
    return CalibrationResult(
        model=calibrated,
        nominal=nominal,
        probe=probe,
        compliance=c[:nc].copy() if nc else None,
        base_tilt=c[nc:].copy() if n_tilt else None,
        terms=terms,
        delta=delta,
        T_tracker_base=dict(zip(names_s, bases, strict=True)),
        parameters=parameters,
        std_errors=std_errors,
        dropped=[names[i] for i in dropped_idx],
        nearly_redundant=[g for g in weak if not all(n.startswith("base_") for n in g)],
        condition_number=cond,
        train={k: error_stats(v) for k, v in residuals.items()},
        residuals=residuals,
        success=success,
        message=message,
        iterations=it,
        R_flange_probe=Rfp.copy() if n_rot else None,
        orientation_rms_deg=orientation_rms_deg,
    )


def nominal_result(model: RobotModel, probe: ArrayLike) -> CalibrationResult:
    """The uncalibrated model with ``probe`` as its tool (for registration-only validation)."""
    rows = model.rows.copy()
    rows[-1] = tool_row_from_offset(probe)
    m = model.with_rows(rows)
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


# ------------------------------------------------------------------------------------------ output

_ANGLE_KINDS = {"theta", "alpha"}


def _with_units(parameters: Mapping[str, float]) -> dict[str, float]:
    out = {}
    for name, v in parameters.items():
        if name.startswith("tilt_"):
            out[f"{name}_rad_per_Nm"] = v
        elif name.startswith("probe_r"):
            out[f"{name}_deg"] = math.degrees(v)
        elif name.startswith("probe_"):
            out[f"{name}_mm"] = v * 1e3
        elif name.startswith("c") and name[1:].isdigit():
            out[f"{name}_rad_per_Nm"] = v
        elif name.startswith("h") and name[1:-1].isdigit() and name[-1] in "sc":
            out[f"{name}_deg"] = math.degrees(v)
        elif any(name.startswith(f"d{k}") for k in _ANGLE_KINDS):
            out[f"{name}_deg"] = math.degrees(v)
        else:
            out[f"{name}_mm"] = v * 1e3
    return out


def _stats_only(stats: Mapping[str, Any]) -> dict[str, Any]:
    return {k: stats[k] for k in ("n", "mean_mm", "rms_mm", "p95_mm", "max_mm")}


PREDICTOR_FORMAT = 1
"""Version of the ``predictor`` section of ``calibration.json`` (:func:`predictor_document`)."""
_TERM_UNITS = {"gravity": "rad/(N m)", "sin": "rad", "cos": "rad"}
_ROW_COLUMNS = ["theta_rad", "d_m", "a_m", "alpha_rad"]


def predictor_document(predictor: Predictor) -> dict[str, Any]:
    """The ``predictor`` section of ``calibration.json``: what ``model.toml`` cannot carry.

    Everything :meth:`Predictor.predict_base` needs beyond the calibrated geometry and probe of
    ``model.toml``, in SI units (lengths m, angles rad, masses kg; each coefficient's unit is given
    with it): the joint terms and their coefficients, the base tilt, and the nominal model that
    the torque and moment bases are computed from (its DH rows, the start probe as tool row last,
    its link masses, ``null`` where unknown, and gravity).
    """
    nom = predictor.nominal
    assert nom.masses is not None
    coef = [] if predictor.coefficients is None else [float(v) for v in predictor.coefficients]
    terms = [
        {"name": name, "joint": int(j), "kind": k, "coefficient": c, "unit": _TERM_UNITS[k]}
        for name, j, k, c in zip(
            predictor.terms.names, predictor.terms.joints, predictor.terms.kinds, coef, strict=True
        )
    ]
    return {
        "format": PREDICTOR_FORMAT,
        "units": "SI: lengths m, angles rad, masses kg, gravity m/s^2; coefficients in their unit",
        "formula": (
            "p_base = R(t_x M_x(q), t_y M_y(q), 0) FK_model.toml(q + sum_i coefficient_i "
            "basis_i(q) e_joint_i) (robacc.calibration.Predictor.predict_base); basis: the gravity "
            "torque about the joint [N m] or sin/cos of its angle; M: the arm's gravity moment "
            "about the base x, y axes [N m]; torques and moments from the nominal model"
        ),
        "n_joints": nom.n_joints,
        "convention": nom.convention,
        "joint_terms": terms,
        "base_tilt_rad_per_Nm": None
        if predictor.base_tilt is None
        else [float(v) for v in predictor.base_tilt],
        "nominal_rows_columns": list(_ROW_COLUMNS),
        "nominal_rows": [[float(v) for v in row] for row in nom.rows],
        "nominal_masses_kg": [float(m) if math.isfinite(m) else None for m in nom.masses],
        "gravity_m_per_s2": GRAVITY,
    }


def calibration_document(
    result: CalibrationResult, validation: Mapping[str, Mapping[str, Any]]
) -> dict[str, Any]:
    """The ``calibration.json`` content (see DESIGN.md)."""
    return {
        "robot": result.model.name,
        "train": {k: _stats_only(v) for k, v in result.train.items()},
        "test": {k: _stats_only(v) for k, v in validation.items()},
        "parameters": _with_units(result.parameters),
        "std_errors": _with_units(result.std_errors),
        "dropped": list(result.dropped),
        "nearly_redundant": [list(g) for g in result.nearly_redundant],
        "condition_number": result.condition_number,
        "orientation_rms_deg": dict(result.orientation_rms_deg),
        "T_tracker_base": {k: v.tolist() for k, v in result.T_tracker_base.items()},
        "success": result.success,
        "message": result.message,
        "iterations": result.iterations,
        "predictor": predictor_document(result.predictor),
    }


def write_calibration(
    result: CalibrationResult,
    validation: Mapping[str, Mapping[str, Any]],
    out_dir: str | Path,
    *,
    model_only: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[Path]:
    """Write ``out_dir/model.toml`` and ``out_dir/calibration.json``; returns the paths.

    ``model_only`` (test statistics of the model file alone, without compliance) is recorded in
    the JSON when given.
    """
    from robacc.atomic import check_output_dir, check_output_file, write_text_atomic
    from robacc.model import model_to_toml

    out = Path(out_dir)
    check_output_dir(out)
    model_path = out / "model.toml"
    json_path = out / "calibration.json"
    # both checked before either is written: the two files are read as a pair (load_calibration)
    check_output_file(model_path)
    check_output_file(json_path)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(model_path, model_to_toml(result.model))
    doc = calibration_document(result, validation)
    if result.compliance is not None or result.base_tilt is not None:
        extra = list(result.terms.names) + (
            ["tilt_x", "tilt_y"] if result.base_tilt is not None else []
        )
        doc["notes"] = [
            "model.toml holds the calibrated geometry and probe; the model-file format has no "
            f"joint deflection terms, so {', '.join(extra)} (in parameters) apply on "
            "top of it: 'predictor' holds them (robacc.calibration.load_calibration; "
            "robacc assess --calibration DIR)"
        ]
        if model_only:
            doc["test_model_file_only"] = {k: _stats_only(v) for k, v in model_only.items()}
    write_text_atomic(json_path, json.dumps(doc, indent=2, allow_nan=True) + "\n")
    return [model_path, json_path]


def _json_number(value: Any, *, path: str, key: str) -> float:
    from robacc.errors import ModelFileError

    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ModelFileError(
            f"expected a number, got {type(value).__name__} {value!r}", path=path, key=key
        )
    if not math.isfinite(value):
        raise ModelFileError(f"expected a finite number, got {value!r}", path=path, key=key)
    return float(value)


def _json_list(value: Any, n: int, *, path: str, key: str) -> list[Any]:
    from robacc.errors import ModelFileError

    if not isinstance(value, list) or len(value) != n:
        got = f"a list of {len(value)}" if isinstance(value, list) else type(value).__name__
        raise ModelFileError(f"expected a list of {n} entries, got {got}", path=path, key=key)
    return value


def _json_int(value: Any, *, path: str, key: str) -> int:
    from robacc.errors import ModelFileError

    if isinstance(value, bool) or not isinstance(value, int):
        raise ModelFileError(f"expected an integer, got {value!r}", path=path, key=key)
    return int(value)


def load_calibration(directory: str | Path) -> Predictor:
    """The full calibrated predictor from the output directory of ``robacc calibrate``.

    Reads the calibrated geometry and probe from ``directory/model.toml`` and the rest (joint
    terms, base tilt, the nominal model of the torque and moment bases) from the ``predictor``
    section of ``directory/calibration.json`` (:func:`predictor_document`). Its
    :meth:`Predictor.predict_base` equals the :meth:`CalibrationResult.predict_base` of the
    calibration that wrote the files (to the rounding of model.toml's decimal mm/deg, ~1e-16 m).

    Parameters
    ----------
    directory : str or Path
        The ``-o`` directory of ``robacc calibrate``.

    Raises
    ------
    ModelFileError
        Naming the file and key: a missing or unreadable file, a missing key, a wrong type or
        shape, a non-finite number, files that disagree (joints, convention), or a
        calibration.json without the ``predictor`` section (written by an older robacc: re-run
        ``robacc calibrate``).
    """
    from robacc.errors import ModelFileError
    from robacc.model import parse_model

    d = Path(directory)
    if not d.is_dir():
        raise ModelFileError(
            "expected the output directory of robacc calibrate (model.toml, calibration.json), "
            "got no such directory",
            path=str(d),
        )
    model_path, json_path = d / "model.toml", d / "calibration.json"
    texts = []
    for p in (model_path, json_path):
        if not p.is_file():
            raise ModelFileError(
                "missing file (robacc calibrate -o DIR writes model.toml and calibration.json)",
                path=str(p),
            )
        try:
            texts.append(p.read_text(encoding="utf-8-sig"))
        except (OSError, UnicodeDecodeError) as exc:
            raise ModelFileError(f"cannot read: {exc}", path=str(p)) from None
    model = parse_model(texts[0], source=str(model_path))
    src = str(json_path)
    try:
        doc = json.loads(texts[1])
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"not valid JSON: {exc}", path=src) from None
    if not isinstance(doc, dict):
        raise ModelFileError(f"expected a JSON object, got {type(doc).__name__}", path=src)
    if "predictor" not in doc:
        raise ModelFileError(
            "missing key: this calibration.json was written by an older robacc without the "
            "calibrated predictor's terms; re-run robacc calibrate",
            path=src,
            key="predictor",
        )
    pred = doc["predictor"]
    if not isinstance(pred, dict):
        raise ModelFileError("expected a JSON object", path=src, key="predictor")

    def get(key: str) -> Any:
        if key not in pred:
            raise ModelFileError("missing key", path=src, key=f"predictor.{key}")
        return pred[key]

    fmt = _json_int(get("format"), path=src, key="predictor.format")
    if fmt != PREDICTOR_FORMAT:
        raise ModelFileError(
            f"expected format {PREDICTOR_FORMAT}, got {fmt} (written by another robacc version; "
            "re-run robacc calibrate)",
            path=src,
            key="predictor.format",
        )
    nj = _json_int(get("n_joints"), path=src, key="predictor.n_joints")
    if nj != model.n_joints:
        raise ModelFileError(
            f"expected {model.n_joints} (the joints of {model_path}), got {nj}",
            path=src,
            key="predictor.n_joints",
        )
    convention = get("convention")
    if convention != model.convention:
        raise ModelFileError(
            f"expected {model.convention!r} (the convention of {model_path}), got {convention!r}",
            path=src,
            key="predictor.convention",
        )
    rows_doc = _json_list(get("nominal_rows"), nj + 1, path=src, key="predictor.nominal_rows")
    rows = np.array(
        [
            [
                _json_number(v, path=src, key=f"predictor.nominal_rows[{i}][{k}]")
                for k, v in enumerate(
                    _json_list(row, 4, path=src, key=f"predictor.nominal_rows[{i}]")
                )
            ]
            for i, row in enumerate(rows_doc)
        ]
    )
    masses_doc = _json_list(
        get("nominal_masses_kg"), nj, path=src, key="predictor.nominal_masses_kg"
    )
    masses = np.full(nj, np.nan)
    for i, m in enumerate(masses_doc):
        if m is not None:
            key = f"predictor.nominal_masses_kg[{i}]"
            masses[i] = _json_number(m, path=src, key=key)
            if masses[i] < 0:
                raise ModelFileError(f"expected a mass >= 0 kg, got {m!r}", path=src, key=key)
    g = _json_number(get("gravity_m_per_s2"), path=src, key="predictor.gravity_m_per_s2")
    if g != GRAVITY:
        raise ModelFileError(
            f"expected {GRAVITY} (the gravity this robacc computes torques with), got {g!r}",
            path=src,
            key="predictor.gravity_m_per_s2",
        )
    terms_doc = get("joint_terms")
    if not isinstance(terms_doc, list):
        raise ModelFileError("expected a list", path=src, key="predictor.joint_terms")
    joints, kinds, coef = [], [], []
    for i, t in enumerate(terms_doc):
        key = f"predictor.joint_terms[{i}]"
        if not isinstance(t, dict):
            raise ModelFileError("expected a JSON object", path=src, key=key)
        for k in ("joint", "kind", "coefficient"):
            if k not in t:
                raise ModelFileError("missing key", path=src, key=f"{key}.{k}")
        j = _json_int(t["joint"], path=src, key=f"{key}.joint")
        if not 1 <= j <= nj:
            raise ModelFileError(
                f"expected a joint between 1 and {nj}, got {j}", path=src, key=f"{key}.joint"
            )
        if not isinstance(t["kind"], str) or t["kind"] not in _TERM_UNITS:
            raise ModelFileError(
                f"expected one of {', '.join(_TERM_UNITS)}, got {t['kind']!r}",
                path=src,
                key=f"{key}.kind",
            )
        joints.append(j)
        kinds.append(str(t["kind"]))
        coef.append(_json_number(t["coefficient"], path=src, key=f"{key}.coefficient"))
    tilt_doc = get("base_tilt_rad_per_Nm")
    tilt = None
    if tilt_doc is not None:
        key = "predictor.base_tilt_rad_per_Nm"
        tilt = np.array(
            [
                _json_number(v, path=src, key=f"{key}[{k}]")
                for k, v in enumerate(_json_list(tilt_doc, 2, path=src, key=key))
            ]
        )
    try:
        nominal = RobotModel(
            name=model.name,
            dh=rows[:-1],
            tool=rows[-1],
            convention=model.convention,
            limits=model.limits,
            masses=masses,
        )
    except ValueError as exc:
        raise ModelFileError(str(exc), path=src, key="predictor.nominal_rows") from None
    predictor = Predictor(
        model=model,
        nominal=nominal,
        terms=JointTerms(joints=tuple(joints), kinds=tuple(kinds)),
        coefficients=np.array(coef) if coef else None,
        base_tilt=tilt,
        source=str(d),
    )
    # Finite but absurd numbers (1e300) pass the checks above and would surface later as NaN,
    # far from this file: evaluate the predictor once, at the zero pose and at the joint limits'
    # centre, and refuse it here if it does not give a plausible position.
    lim = np.asarray(model.joint_limits, dtype=float)
    q_try = np.vstack([np.zeros(nj), 0.5 * (lim[:, 0] + lim[:, 1])])
    with np.errstate(all="ignore"):
        p_try = predictor.predict_base(q_try)
        # deflections and tilt beyond a radian are no compliance: sin/cos would hide them
        dq = np.zeros(1)
        if predictor.coefficients is not None and len(predictor.terms):
            dq = predictor.coefficients * term_basis(predictor.terms, nominal, q_try)
        tilt_rad = np.zeros(1)
        if predictor.base_tilt is not None:
            tilt_rad = predictor.base_tilt * gravity_moments(nominal, q_try)
        big = max(float(np.max(np.abs(dq))), float(np.max(np.abs(tilt_rad))))
    if not (np.all(np.isfinite(p_try)) and np.max(np.abs(p_try)) < 1e3 and big < 1.0):
        raise ModelFileError(
            "the predictor does not give a plausible probe position (non-finite, beyond 1 km, "
            "or joints deflected or the base tilted by over 1 rad): a coefficient, tilt, mass "
            "or row is absurd",
            path=src,
            key="predictor",
        )
    robot = doc.get("robot")
    if robot is not None and robot != model.name:
        raise ModelFileError(
            f"expected the robot of {model_path} ({model.name!r}), got {robot!r}: the two files "
            "come from different calibrations",
            path=src,
            key="robot",
        )
    return predictor


# --------------------------------------------------------------------------------------------- CLI


def _letters(text: str) -> list[str]:
    return [t.strip() for t in str(text).split(",") if t.strip()]


def cli_calibrate(args: Any, say: Callable[[str], None]) -> int:
    """``robacc calibrate --robot R (--data FILE ... | --ipa DIR) --train A,B,C --test D
    [--compliance] [--no-base-tilt] [--harmonics J,...] [--orientation-scale M] -o OUTDIR``.

    ``--data`` files are joint/measurement pairs of one's own, one file per tracker set-up
    (:mod:`robacc.io.calibration_data`, which also explains the default train/test split);
    ``--ipa`` reads the IPA data set's series by letter.

    ``--compliance`` estimates the gravity compliance of joints 2, 3 and the tilt of the mounting
    (``base_tilt`` of :func:`calibrate`) unless ``--no-base-tilt``. ``--orientation-scale`` [m/rad]
    adds the T-Mac orientation residuals with that weight (0, the default, fits positions only;
    :data:`ORIENTATION_SCALE` is the noise ratio).
    """
    from robacc.errors import DataFileError
    from robacc.model import load_model

    model = load_model(args.robot)
    data_files = getattr(args, "data", None) or []
    if data_files and getattr(args, "ipa", None):
        raise RobaccError("expected either --data FILE ... or --ipa DIR, not both")
    series_q: dict[str, tuple[FloatArray, FloatArray, FloatArray | None]] = {}
    sources: dict[str, str] = {}
    unused: list[str] = []
    if data_files:
        from robacc.io.calibration_data import read_calibration_data, split_calibration_data
        from robacc.kinematics import fk_tool

        own = read_calibration_data(data_files, n_joints=model.n_joints, limits=model.joint_limits)
        tr_s, te_s = split_calibration_data(own, train=args.train, test=args.test)
        for c in (*tr_s, *te_s):
            series_q[c.name] = (c.q, c.p_tracker, c.R_tracker)
            sources[c.name] = c.source
        train_l, test_l = [c.name for c in tr_s], [c.name for c in te_s]
        used = {c.source for c in (*tr_s, *te_s)}
        unused = [v.source for v in own.values() if v.source not in used]
        # the model's tool row is the start of the probe (the tracked point on the flange)
        probe0 = fk_tool(model)[:3, 3]
    else:
        from robacc.io.ipa import ipa_series_dir, read_ipa_series

        if not getattr(args, "ipa", None):
            raise DataFileError("expected --data FILE ... or --ipa DIR (the IPA data set folder)")
        train_l, test_l = _letters(args.train or ""), _letters(args.test or "")
        if not train_l:
            raise DataFileError("expected --train with at least one series letter, e.g. A,B,C")
        if not test_l:
            raise DataFileError("expected --test with at least one series letter, e.g. D")
        ipa = {
            k: read_ipa_series(ipa_series_dir(args.ipa, k)) for k in dict.fromkeys(train_l + test_l)
        }
        series_q = {k: (v.q, v.p_tracker, v.R_tracker) for k, v in ipa.items()}
        sources = {k: str(ipa_series_dir(args.ipa, k)) for k in ipa}
        probe0 = ipa[train_l[0]].T_flange_probe_init[:3, 3]
    train = [(k, series_q[k][0], series_q[k][1]) for k in train_l]
    harmonics = [int(j) for j in _letters(getattr(args, "harmonics", None) or "")]
    # T-Mac orientations only when asked (--orientation-scale M, e.g. 0.3): they make the wrist
    # identifiable, but on top of the base tilt they do not lower the held-out RMS on every fold
    scale = getattr(args, "orientation_scale", None)
    scale = 0.0 if scale is None else float(scale)
    if not (math.isfinite(scale) and scale >= 0):
        raise RobaccError(f"expected --orientation-scale >= 0 [m/rad], got {scale!r}")
    rotations = None
    if scale > 0:
        missing = [k for k in train_l if series_q[k][2] is None]
        if missing:
            raise DataFileError(
                "--orientation-scale needs measured orientations (rx_deg, ry_deg, rz_deg), "
                f"none in series {missing[0]!r}",
                path=sources.get(missing[0]),
            )
        rotations = {k: R for k in train_l if (R := series_q[k][2]) is not None}
    compliance = bool(args.compliance)
    if getattr(args, "output", None):
        from robacc.atomic import check_output_dir, check_output_file

        # before the fit: a bad output path must not cost the work, nor change anything
        check_output_dir(Path(args.output))
        check_output_file(Path(args.output) / "model.toml")
        check_output_file(Path(args.output) / "calibration.json")

    def named(exc: EstimationError, names: Sequence[str]) -> EstimationError:
        where = ", ".join(dict.fromkeys(sources.get(k, k) for k in names))
        return EstimationError(f"{where}: {exc}")

    try:
        result = calibrate(
            model,
            train,
            compliance=compliance,
            harmonics=harmonics,
            probe0=probe0,
            rotations=rotations,
            orientation_scale=scale if scale > 0 else ORIENTATION_SCALE,
            # the mounting tilt comes with the gravity compliance (lower held-out RMS on every
            # leave-one-out fold of the IPA data); --no-base-tilt leaves it out
            base_tilt=compliance and bool(getattr(args, "base_tilt", True)),
        )
    except EstimationError as exc:
        raise named(exc, train_l) from None
    validation = {}
    for k in test_l:
        try:
            validation[k] = validate(result, (k, series_q[k][0], series_q[k][1]))
        except EstimationError as exc:
            raise named(exc, [k]) from None
    model_only: dict[str, dict[str, Any]] = {}
    if result.compliance is not None or result.base_tilt is not None:
        # model.toml cannot carry joint terms: say what the file alone predicts on the test series
        geometric = nominal_result(result.model, result.probe)
        model_only = {k: validate(geometric, (k, series_q[k][0], series_q[k][1])) for k in test_l}
    say(f"calibrated {model.name} on {','.join(train_l)}: {result.message}")
    if unused:
        say(f"not used (in neither --train nor --test): {', '.join(unused)}")
    say(f"dropped as redundant: {', '.join(result.dropped) or 'none'}")
    say(f"condition number {result.condition_number:.3g}")
    if result.orientation_rms_deg:
        say(
            "orientation residual RMS: "
            + ", ".join(f"{k} {v * 1e3:.1f} mdeg" for k, v in result.orientation_rms_deg.items())
        )
    say(format_table(result.train, validation))
    if model_only:
        say(
            "model.toml alone (without the deflection terms) on the test series: "
            + ", ".join(f"{k} {v['rms_mm']:.3f} mm RMS" for k, v in model_only.items())
        )
    if getattr(args, "output", None):
        for path in write_calibration(result, validation, args.output, model_only=model_only):
            say(f"wrote {path}")
    return 0


def format_table(
    train: Mapping[str, Mapping[str, Any]], test: Mapping[str, Mapping[str, Any]]
) -> str:
    """A plain-text table of error statistics per series."""
    lines = [
        f"{'set':6s} {'series':6s} {'n':>6s} {'mean':>7s} {'rms':>7s} {'p95':>7s} {'max':>7s} [mm]"
    ]
    for label, group in (("train", train), ("test", test)):
        for k, v in group.items():
            lines.append(
                f"{label:6s} {k:6s} {v['n']:6d} {v['mean_mm']:7.3f} {v['rms_mm']:7.3f} "
                f"{v['p95_mm']:7.3f} {v['max_mm']:7.3f}"
            )
    return "\n".join(lines)
