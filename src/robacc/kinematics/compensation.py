"""Compensation: inverse kinematics of the full calibrated predictor, in the nominal solution's branch.

A controller runs its *nominal* kinematics. To make the real robot put its TCP on a target pose
``T_base_tcp``, command the joints ``q`` at which the *calibrated* predictor (DH geometry, probe,
joint compliance, harmonics, mounting tilt: :class:`robacc.kinematics.predictor.Predictor`) reaches the
target; a controller that only takes Cartesian targets gets the *filtered* target, the nominal forward
kinematics of those joints (it then solves its nominal IK back to the same joints).

The compensated TCP frame
-------------------------
A position-only calibration (what ``robacc calibrate`` fits) sees the probe point, never the tool's
orientation in the flange frame. The compensated TCP is therefore the calibrated chain up to the
flange (deflected and tilted like the predictor's) followed by the *reference* model's tool (the
controller's nominal tool row) for the orientation, and for the position either the calibrated probe
(``tcp="probe"``: the TCP is the measured point) or the reference tool's own offset (``tcp="tool"``:
another point on the flange, e.g. a planning TCP beside a tracker probe); see :func:`tcp_offset`.

The solver is a batched Newton iteration on the six pose components (position [m], rotation vector
[rad]) with a forward-difference Jacobian of the full predictor, started from the nominal joints; it
is vectorised over targets, so 10^4 targets cost a few predictor evaluations of 7 * 10^4 joint vectors
each (``benchmarks/bench_compensate.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robacc.errors import EstimationError
from robacc.geometry.frames import invert_transform, rotation_angle, rotvec_from_matrix, skew
from robacc.kinematics.chain import fk, fk_tool, jacobian_params
from robacc.kinematics.ik import has_spherical_wrist, ik_analytic, ik_numeric
from robacc.kinematics.model import RobotModel
from robacc.kinematics.predictor import Predictor

FloatArray = NDArray[np.float64]

SEED_TOL_M = 1e-3
SEED_TOL_RAD = np.radians(0.1)
"""How closely the nominal FK of given joint values must reach the target (1 mm, 0.1 deg: a
planner's IK tolerance, as :mod:`robacc.assessment.plausibility` allows) for them to be the nominal
solution (else the targets were planned for another robot or tool). The Newton iteration starts
from them and solves for the target itself."""

UNOBSERVABLE_TOL = 1e-6
"""Singular values of the unobservable-direction map below this count as zero [m or rad per unit
null-space parameter change]: genuine ones are of order 1 (an angle moving the TCP's rotation one for
one); they come from 3x3 Gram matrices, whose rounding (~1e-16) leaves square roots of ~1e-8."""

HOW_SET = (
    "kept at the calibrated model's values (the nominal ones for what the data cannot see); the IK "
    "matches all six pose components of the target with them, so these components are as good as "
    "the nominal model"
)


@dataclass(frozen=True, eq=False)
class Compensation:
    """Compensated joints of a batch of target poses.

    Attributes
    ----------
    q : ndarray, shape (n, n_joints)
        Compensated joints [rad] (NaN where ``errors[i]`` is set).
    q_nominal : ndarray, shape (n, n_joints)
        The nominal solution in the chosen branch [rad] (NaN where there is none).
    T_target : ndarray, shape (n, 4, 4)
        Target TCP poses, base frame [m].
    T_filtered : ndarray, shape (n, 4, 4)
        Nominal (reference-model) forward kinematics of ``q``: the Cartesian target to send to a
        controller that runs the nominal kinematics.
    branch : tuple of str
        Branch label of each solution (``front/up/noflip``; docs/conventions.md), the nominal
        solution's.
    iterations : ndarray of int, shape (n,)
        Newton iterations.
    residual_m, residual_rad : ndarray, shape (n,)
        Position [m] and rotation [rad] error of the calibrated model at ``q`` against the target.
    correction_m, correction_rad : ndarray, shape (n,)
        Distance [m] and rotation angle [rad] between the filtered target and the target.
    unobservable : tuple of dict
        Per point, the pose components the calibration cannot observe (see
        :func:`unobservable_directions`).
    errors : tuple of (str or None)
        Why a point has no compensation (unreachable, beyond a joint limit, singular, ...).
    position_correction_m : ndarray, shape (n, 3)
        The base-frame position correction [m] added to the calibrated TCP position at ``q``
        (``compensate(position_correction=...)``, e.g. a residual model's); zero without one,
        NaN where ``errors[i]`` is set.
    """

    q: FloatArray
    q_nominal: FloatArray
    T_target: FloatArray
    T_filtered: FloatArray
    branch: tuple[str, ...]
    iterations: NDArray[np.int64]
    residual_m: FloatArray
    residual_rad: FloatArray
    correction_m: FloatArray
    correction_rad: FloatArray
    unobservable: tuple[dict[str, list[list[float]]], ...]
    errors: tuple[str | None, ...]
    position_correction_m: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def ok(self) -> NDArray[np.bool_]:
        return np.array([e is None for e in self.errors], dtype=bool)


# ------------------------------------------------------------------------------------------------
# The compensated TCP frame


PROBE_AS_TCP_M = 1e-3
"""``tcp="auto"`` takes the calibrated probe as the TCP when the reference tool's translation is
within this distance of it [m]; else the reference tool on the calibrated flange."""


def tcp_mode(predictor: Predictor, reference: RobotModel, tcp: str = "auto") -> str:
    """``"probe"`` or ``"tool"``: which point the compensated TCP is (see :func:`tcp_offset`)."""
    if tcp not in ("auto", "probe", "tool"):
        raise EstimationError(f"Expected tcp 'auto', 'probe' or 'tool', got {tcp!r}")
    if tcp != "auto":
        return tcp
    gap = np.linalg.norm(fk_tool(reference)[:3, 3] - fk_tool(predictor.model)[:3, 3])
    return "probe" if gap <= PROBE_AS_TCP_M else "tool"


def tcp_offset(predictor: Predictor, reference: RobotModel, tcp: str = "auto") -> FloatArray:
    """The constant ``X`` with ``T_base_tcp(q) = predictor.predict_pose(q) @ X``, shape (4, 4).

    ``predict_pose`` ends in the calibrated tool row (the probe); ``X`` undoes it back to the
    calibrated flange and applies ``T_flange_tcp``: with ``tcp="probe"`` the calibrated probe
    position with the reference tool's rotation (the TCP *is* the measured point, as in a campaign
    that measures the TCP); with ``tcp="tool"`` the reference model's tool as it is (the TCP is
    another point on the flange, e.g. a planning TCP beside a tracker probe); ``"auto"``: ``probe``
    when the reference tool lies within :data:`PROBE_AS_TCP_M` of the calibrated probe.
    """
    if reference.n_joints != predictor.model.n_joints:
        raise EstimationError(
            f"Expected a reference model of {predictor.model.n_joints} joints, got "
            f"{reference.n_joints} ({reference.name})"
        )
    T_flange_probe = fk_tool(predictor.model)
    T_flange_tcp = fk_tool(reference).copy()
    if tcp_mode(predictor, reference, tcp) == "probe":
        T_flange_tcp[:3, 3] = T_flange_probe[:3, 3]
    return np.asarray(invert_transform(T_flange_probe) @ T_flange_tcp)


def calibrated_pose(predictor: Predictor, q: ArrayLike, X: FloatArray) -> FloatArray:
    """The compensated TCP pose ``predict_pose(q) @ X``, shape (n, 4, 4)."""
    return np.asarray(predictor.predict_pose(q) @ X)


def _pose_error(T_target: FloatArray, T: FloatArray) -> FloatArray:
    ep = T_target[..., :3, 3] - T[..., :3, 3]
    ew = rotvec_from_matrix(T_target[..., :3, :3] @ np.swapaxes(T[..., :3, :3], -1, -2))
    return np.concatenate([ep, ew], axis=-1)


def _deflection_and_tilt(
    predictor: Predictor, q: FloatArray
) -> tuple[FloatArray, FloatArray | None]:
    """Deflected joints and the tilt rotation ``(n, 3, 3)`` (or None) from one nominal chain pass.

    The formulas of :func:`robacc.kinematics.predictor.gravity_torques`, :func:`gravity_moments` and
    :func:`term_basis` (the same mass model; checked against :meth:`Predictor.predict_pose` in the
    tests), sharing the nominal chain that both the torques and the moments need.
    """
    from robacc.geometry.frames import matrix_from_rotvec
    from robacc.kinematics.chain import chain_columns
    from robacc.kinematics.predictor import GRAVITY

    terms, c = predictor.terms, predictor.coefficients
    has_terms = c is not None and len(terms) > 0
    if not has_terms and predictor.base_tilt is None:
        return q, None
    nominal = predictor.nominal
    n, nj = q.shape
    grav = [i for i, k in enumerate(terms.kinds) if k == "gravity"] if has_terms else []
    q_eff = q.copy()
    R = None
    if grav or predictor.base_tilt is not None:
        frames, _ = chain_columns(nominal.rows, q, nominal.convention, keep=True)
        origins = [np.zeros((3, n))] + [f[3] for f in frames[:nj]]
        assert nominal.masses is not None
        m = np.where(np.isfinite(nominal.masses), nominal.masses, 1.0)
        com = [0.5 * (origins[k] + origins[k + 1]) for k in range(nj)]
        if grav:
            ez = np.zeros((3, n))
            ez[2] = 1.0
            axes = [ez] + [f[2] for f in frames[:nj]]
            assert c is not None
            for i in grav:
                j = terms.joints[i]
                o, z = origins[j - 1], axes[j - 1]
                tau = np.zeros(n)
                for k in range(j, nj + 1):
                    lever = com[k - 1] - o
                    tau += m[k - 1] * GRAVITY * (lever[0] * z[1] - lever[1] * z[0])
                q_eff[:, j - 1] += c[i] * tau
        if predictor.base_tilt is not None:
            moments = np.zeros((n, 2))
            for k in range(nj):
                moments[:, 0] -= m[k] * GRAVITY * com[k][1]
                moments[:, 1] += m[k] * GRAVITY * com[k][0]
            phi = np.zeros((n, 3))
            phi[:, :2] = moments * predictor.base_tilt
            R = matrix_from_rotvec(phi)
    if has_terms:
        assert c is not None
        for i, (j, kind) in enumerate(zip(terms.joints, terms.kinds, strict=True)):
            if kind == "sin":
                q_eff[:, j - 1] += c[i] * np.sin(q[:, j - 1])
            elif kind == "cos":
                q_eff[:, j - 1] += c[i] * np.cos(q[:, j - 1])
    return q_eff, R


def pose_and_jacobian(
    predictor: Predictor, q: FloatArray, X: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The compensated TCP pose and its joint Jacobian from one pass over the chain.

    The pose is ``predict_pose(q) @ X`` (to rounding). The Jacobian ``(n, 6, n_joints)`` (position
    rows [m/rad] at the TCP point, then the angular velocity [rad/rad], base frame) is that of the
    deflected, tilted chain at the deflected joints; it leaves out the derivatives of the
    deflection and tilt terms themselves (a relative 1e-4..1e-3 of the whole), which only slows
    Newton's convergence from quadratic to a fast linear rate, never moves the solution.

    Returns
    -------
    T : ndarray, shape (n, 4, 4)
    J : ndarray, shape (n, 6, n_joints)
    """
    from robacc.kinematics.predictor import chain_with_beta

    model = predictor.model
    nj = model.n_joints
    n = q.shape[0]
    q_eff, R = _deflection_and_tilt(predictor, q)
    frames = chain_with_beta(model.rows, q_eff, model.convention, predictor.beta, keep=True)
    x, y, z, p = frames[-1]
    T_probe = np.zeros((n, 4, 4))
    T_probe[:, :3, 0], T_probe[:, :3, 1], T_probe[:, :3, 2], T_probe[:, :3, 3] = x.T, y.T, z.T, p.T
    T_probe[:, 3, 3] = 1.0
    T = T_probe @ X
    p_tcp = T[:, :3, 3].T  # (3, n), untilted
    ez = np.zeros((3, n))
    ez[2] = 1.0
    J = np.empty((n, 6, nj))
    for i in range(nj):
        if model.convention == "dh":
            axis, origin = (ez, 0.0) if i == 0 else (frames[i - 1][2], frames[i - 1][3])
        else:
            axis, origin = frames[i][2], frames[i][3]
        J[:, :3, i] = np.cross(axis, p_tcp - origin, axis=0).T
        J[:, 3:, i] = axis.T
    if R is not None:
        # the tilt turns the whole chain about the base origin
        T[:, :3, :] = R @ T[:, :3, :]
        J[:, :3] = R @ J[:, :3]
        J[:, 3:] = R @ J[:, 3:]
    return T, J


# ------------------------------------------------------------------------------------------------
# Branches


def branch_labels(model: RobotModel, q: ArrayLike) -> tuple[str, ...]:
    """Branch labels ``shoulder/elbow/wrist`` of joint vectors ``q (n, n_joints)``.

    :func:`robacc.kinematics.ik.branch_labels` (the one definition, docs/conventions.md) for 6R arms;
    ``"n/a"`` for others.
    """
    from robacc.kinematics.ik import branch_labels as labels

    q = np.asarray(q, dtype=float)
    if model.n_joints != 6:
        return tuple("n/a" for _ in range(q.shape[0]))
    return labels(model, q) if q.shape[0] else ()


def _nominal_solution(reference: RobotModel, T: FloatArray) -> tuple[FloatArray | None, str]:
    """The nominal IK solution of one target in the planner's branch, or (None, why)."""
    if has_spherical_wrist(reference):
        sols = [s for s in ik_analytic(reference, T) if s.within_limits]
        if not sols:
            return None, "unreachable under the nominal model (no IK solution within the limits)"
        pref = [s for s in sols if s.shoulder == "front" and s.elbow == "up"] or sols
        pref.sort(key=lambda s: abs(float(s.q[3])))
        return pref[0].q, ""
    found = [
        s
        for s in ik_numeric(reference, T, q0=np.zeros(reference.n_joints))
        if reference.within_limits(s)
    ]
    if not found:
        return None, "unreachable under the nominal model (no IK solution within the limits)"
    return found[0], ""


# ------------------------------------------------------------------------------------------------
# What the calibration cannot see


def _identification_null_space(
    predictor: Predictor, rng: np.random.Generator, n_poses: int = 64
) -> FloatArray:
    """Null space ``(27, k)`` of position-only identification over well-spread poses.

    Parameters: the 24 DH parameters of the joint rows and the probe offset (flange frame, 3),
    with a free rigid registration of the instrument (6): what ``robacc calibrate`` fits; theta1
    and d1 are held (they define the base frame).
    """
    model = predictor.model
    lim = np.clip(model.joint_limits, -np.pi, np.pi)
    q = rng.uniform(lim[:, 0], lim[:, 1], size=(n_poses, model.n_joints))
    # theta1 and d1 define the base frame (a free registration absorbs them): held nominal
    J = _probe_jacobian(predictor, q)[:, :3, 2:]  # (n, 3, 25)
    p = fk(model, q)[:, :3, 3]  # the chain the Jacobian is of (no deflection)
    reg = np.concatenate([np.broadcast_to(np.eye(3), (n_poses, 3, 3)), -skew(p)], axis=-1)
    A = np.concatenate([J, reg], axis=-1).reshape(3 * n_poses, -1)
    scale = np.maximum(np.linalg.norm(A, axis=0), 1e-12)
    _, s, vt = np.linalg.svd(A / scale, full_matrices=False)  # (p, p): all of them, as 3n > p
    rank = int(np.sum(s > 1e-9 * s[0]))
    null = np.zeros((27, vt.shape[0] - rank))
    null[2:] = (vt[rank:].T / scale[:, None])[:25]  # parameter part, unscaled
    if null.shape[1] == 0:
        return null
    # Orthonormal basis of the parameter part (the registration part is not a pose direction).
    u, sv, _ = np.linalg.svd(null, full_matrices=False)
    return np.asarray(u[:, sv > 1e-12 * max(float(sv[0]), 1e-300)])


def _probe_jacobian(
    predictor: Predictor, q: FloatArray, T_probe: FloatArray | None = None
) -> FloatArray:
    """Probe pose Jacobian ``(n, 6, 27)`` w.r.t. the joint rows' DH parameters and the probe.

    ``T_probe``: ``fk(predictor.model, q)`` if already known.
    """
    model = predictor.model
    nj = model.n_joints
    J = jacobian_params(model, q, orientation=True)[:, :, : 4 * nj]  # (n, 6, 24)
    T = fk(model, q) if T_probe is None else T_probe
    R_flange = T[:, :3, :3] @ fk_tool(model)[:3, :3].T
    probe = np.concatenate([R_flange, np.zeros_like(R_flange)], axis=1)  # (n, 6, 3)
    return np.concatenate([J, probe], axis=-1)


def unobservable_directions(
    predictor: Predictor,
    q: ArrayLike,
    X: FloatArray,
    *,
    rng: np.random.Generator | None = None,
) -> tuple[dict[str, list[list[float]]], ...]:
    """The pose components of the compensated TCP that a position-only calibration cannot observe.

    A component is unobservable when a change of the model's parameters that no probe measurement
    can detect (the null space of the identification with a free instrument registration, see
    :func:`_identification_null_space`) moves the TCP along it: with a probe off the flange axis,
    typically the rotations about two axes through the probe that the wrist's ``theta6``/``alpha6``
    trade against the probe offset; for a TCP other than the probe, also what the probe cannot tell
    about it. The base frame's own definition (its height ``d1`` and heading ``theta1``, which a
    free registration absorbs) is a convention, not part of this list: the calibration keeps them
    nominal, and the base frame is that of the nominal model.

    Parameters
    ----------
    q : array_like, shape (n, n_joints)
        Compensated joints [rad].
    X : ndarray, shape (4, 4)
        :func:`tcp_offset`.
    rng : numpy.random.Generator, optional
        Draws the spread poses of the null-space computation (default ``default_rng(0)``).

    Returns
    -------
    tuple (per point) of dict
        ``rotation_axes_tcp``: orthonormal axes (TCP frame) of the unobservable rotations;
        ``translation_axes_base``: orthonormal directions (base frame) of the unobservable
        displacements of the TCP point. Empty lists when everything is observable.
    """
    q = np.asarray(q, dtype=float)
    rng = np.random.default_rng(0) if rng is None else rng
    N = _identification_null_space(predictor, rng)
    empty: dict[str, list[list[float]]] = {"rotation_axes_tcp": [], "translation_axes_base": []}
    if N.shape[1] == 0 or q.shape[0] == 0:
        return tuple(dict(empty) for _ in range(q.shape[0]))
    # the geometry at the commanded joints: the directions, not the deflection, matter here
    T_probe = fk(predictor.model, q)
    Jp = _probe_jacobian(predictor, q, T_probe)  # (n, 6, 27), probe point
    T_tcp = T_probe @ X
    r = T_tcp[:, :3, 3] - T_probe[:, :3, 3]  # probe -> TCP, base frame
    Jv = Jp[:, :3] - skew(r) @ Jp[:, 3:]  # velocity of the TCP point
    Uv = Jv @ N  # (n, 3, k) [m per unit]
    Uw = np.swapaxes(T_tcp[:, :3, :3], 1, 2) @ (Jp[:, 3:] @ N)  # (n, 3, k), TCP frame
    found = []
    for M in (Uw, Uv):
        # left singular vectors of (n, 3, k) from the 3x3 Gram matrices (cheaper than an SVD)
        w, u = np.linalg.eigh(M @ np.swapaxes(M, 1, 2))
        big = np.argmax(np.abs(u), axis=1, keepdims=True)
        u = u * np.where(np.take_along_axis(u, big, axis=1) > 0, 1.0, -1.0)
        keep = np.sqrt(np.maximum(w, 0.0)) > UNOBSERVABLE_TOL
        found.append(((np.round(np.swapaxes(u, 1, 2), 6) + 0.0).tolist(), keep.tolist()))
    (rot, rot_keep), (tra, tra_keep) = found
    out = []
    for i in range(q.shape[0]):
        out.append(
            {
                "rotation_axes_tcp": [a for a, k in zip(rot[i], rot_keep[i], strict=True) if k][
                    ::-1
                ],
                "translation_axes_base": [a for a, k in zip(tra[i], tra_keep[i], strict=True) if k][
                    ::-1
                ],
            }
        )
    return tuple(out)


# ------------------------------------------------------------------------------------------------
# The solver


def _wrap(a: FloatArray) -> FloatArray:
    return np.asarray((a + np.pi) % (2 * np.pi) - np.pi)


def _check_nominal_joints(
    ref: RobotModel, T: FloatArray, q_nominal: ArrayLike, errors: list[str | None]
) -> FloatArray:
    """The given nominal joints ``(n, n_joints)`` [rad]; ``errors`` set where they miss the target."""
    n, nj = T.shape[0], ref.n_joints
    qn = np.asarray(q_nominal, dtype=float)
    if qn.shape != (n, nj) or not np.all(np.isfinite(qn)):
        raise EstimationError(
            f"Expected finite nominal joints of shape ({n}, {nj}), got {qn.shape}"
        )
    e = _pose_error(T, fk(ref, qn)) if n else np.zeros((0, 6))
    dp = np.linalg.norm(e[:, :3], axis=1)
    dr = np.linalg.norm(e[:, 3:], axis=1)
    for i in map(int, np.flatnonzero((dp > SEED_TOL_M) | (dr > SEED_TOL_RAD))):
        errors[i] = (
            f"its joint values do not command the target under {ref.name} (off by "
            f"{dp[i] * 1e3:.3f} mm, {np.degrees(dr[i]):.3f} deg): targets planned for another "
            "robot or tool? (give the controller's model)"
        )
    return qn


def _seed_joints(
    ref: RobotModel, T: FloatArray, q_nominal: ArrayLike | None, errors: list[str | None]
) -> FloatArray:
    """The nominal solution ``(n, n_joints)`` [rad] the Newton iteration starts from.

    NaN where there is none; ``errors`` set for targets without a usable nominal solution.
    """
    n = T.shape[0]
    q0 = np.full((n, ref.n_joints), np.nan)
    if q_nominal is not None:
        q0[:] = _check_nominal_joints(ref, T, q_nominal, errors)
    else:
        for i in range(n):
            sol, why = _nominal_solution(ref, T[i])
            if sol is None:
                errors[i] = why
            else:
                q0[i] = sol
    inside = ref.within_limits(np.nan_to_num(q0)) if n else np.zeros(0, dtype=bool)
    for i in map(int, np.flatnonzero(~inside)):
        if errors[i] is None:
            errors[i] = "its nominal joint values are beyond the joint limits"
    return q0


def _newton(
    predictor: Predictor,
    T: FloatArray,
    X: FloatArray,
    q0: FloatArray,
    active: NDArray[np.bool_],
    *,
    max_iter: int,
    tol_m: float,
    tol_rad: float,
) -> tuple[FloatArray, NDArray[np.int64], NDArray[np.bool_]]:
    """Batched damped Newton iteration from ``q0`` on the ``active`` targets.

    Returns the joints ``(n, n_joints)`` [rad], the iterations ``(n,)`` and which converged ``(n,)``.
    """
    n, nj = q0.shape
    q = q0.copy()
    iters = np.zeros(n, dtype=np.int64)
    converged = np.zeros(n, dtype=bool)
    for _ in range(max_iter + 1):
        idx = np.flatnonzero(active & ~converged)
        if idx.size == 0:
            break
        Tq, J = pose_and_jacobian(predictor, q[idx], X)
        e = _pose_error(T[idx], Tq)
        done = (np.max(np.abs(e[:, :3]), axis=1) < tol_m) & (
            np.max(np.abs(e[:, 3:]), axis=1) < tol_rad
        )
        converged[idx[done]] = True
        go = ~done & (iters[idx] < max_iter)
        idx, e, J = idx[go], e[go], J[go]
        if idx.size == 0:
            break
        JT = np.swapaxes(J, 1, 2)
        A = JT @ J + 1e-14 * np.eye(nj)
        dq = np.linalg.solve(A, (JT @ e[:, :, None]))[:, :, 0]
        step = np.max(np.abs(dq), axis=1, keepdims=True)
        dq *= np.minimum(1.0, 0.2 / np.maximum(step, 1e-300))
        q[idx] += dq
        iters[idx] += 1
    return q, iters, converged


def _relative_smallest_sv(J: FloatArray, ref: RobotModel, singular_tol: float) -> FloatArray:
    """Relative smallest singular value ``(m,)`` of pose Jacobians ``(m, 6, n_joints)``.

    The position rows are taken per metre of the reference's reach (``J`` is scaled in place);
    exact (SVD) where it is below ``singular_tol``, a lower bound elsewhere.
    """
    reach = max(float(np.sum(np.abs(ref.dh[:, 1:3]))), 1e-3)
    J[:, :3] /= reach
    # sigma_min / sigma_max >= |det J| / |J|_F^6: the SVD only where that bound is small
    rel = np.abs(np.linalg.det(J)) / np.maximum(np.sum(J**2, axis=(1, 2)), 1e-300) ** 3
    check = rel < singular_tol
    if check.any():
        sv = np.linalg.svd(J[check], compute_uv=False)
        rel[check] = sv[:, -1] / np.maximum(sv[:, 0], 1e-300)
    return np.asarray(rel)


def _final_state(
    predictor: Predictor,
    ref: RobotModel,
    T: FloatArray,
    X: FloatArray,
    q: FloatArray,
    active: NDArray[np.bool_],
    singular_tol: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Residual position [m] and rotation [rad] at ``q``, and the relative smallest singular value
    (1 where not ``active``), each ``(n,)``."""
    n, nj = q.shape
    if n:
        Tq, J_all = pose_and_jacobian(predictor, np.nan_to_num(q), X)
        e = _pose_error(T, Tq)
    else:
        J_all, e = np.zeros((0, 6, nj)), np.zeros((0, 6))
    res_m = np.linalg.norm(e[:, :3], axis=1)
    res_rad = np.linalg.norm(e[:, 3:], axis=1)
    rel_all = np.ones(n)
    ok_idx = np.flatnonzero(active)
    if ok_idx.size:
        rel_all[ok_idx] = _relative_smallest_sv(J_all[ok_idx], ref, singular_tol)
    return res_m, res_rad, rel_all


def _check_solutions(
    ref: RobotModel,
    q0: FloatArray,
    q: FloatArray,
    errors: list[str | None],
    *,
    active: NDArray[np.bool_],
    converged: NDArray[np.bool_],
    iters: NDArray[np.int64],
    residuals: tuple[FloatArray, FloatArray],
    rel: FloatArray,
    singular_tol: float,
    max_joint_change_rad: float,
) -> tuple[str, ...]:
    """Set ``errors`` for the active solutions that fail; return the nominal branch labels."""
    res_m, res_rad = residuals
    nom_labels = branch_labels(ref, np.nan_to_num(q0))
    labels = branch_labels(ref, np.nan_to_num(q))
    lim = ref.joint_limits
    change = np.abs(_wrap(q - q0))
    outside = (q < lim[:, 0] - 1e-9) | (q > lim[:, 1] + 1e-9)
    failing = ~converged | (np.max(change, axis=1) > max_joint_change_rad)
    failing |= (rel < singular_tol) | outside.any(axis=1)
    failing |= np.array([a != b for a, b in zip(labels, nom_labels, strict=True)], dtype=bool)
    for i in map(int, np.flatnonzero(active & failing)):
        if not converged[i]:
            errors[i] = (
                f"unreachable by the calibrated robot: no IK solution after {iters[i]} iterations "
                f"(left {res_m[i] * 1e3:.3g} mm, {np.degrees(res_rad[i]):.3g} deg)"
            )
        elif np.max(change[i]) > max_joint_change_rad:
            j = int(np.argmax(change[i]))
            errors[i] = (
                f"the compensation moves q{j + 1} by {np.degrees(change[i, j]):.2f} deg: too near "
                "a singularity to compensate"
            )
        elif rel[i] < singular_tol:
            errors[i] = f"singular (relative smallest singular value {rel[i]:.1e})"
        elif outside[i].any():
            j = int(np.flatnonzero(outside[i])[0])
            lo, hi = np.degrees(lim[j])
            errors[i] = (
                f"q{j + 1} = {np.degrees(q[i, j]):.4f} deg is beyond its limits [{lo:g}, {hi:g}] deg"
            )
        else:
            errors[i] = f"the calibrated solution leaves the branch {nom_labels[i]} ({labels[i]})"
    return nom_labels


def _unobservable_of(
    predictor: Predictor, q: FloatArray, X: FloatArray, bad: NDArray[np.bool_], enabled: bool
) -> tuple[dict[str, list[list[float]]], ...]:
    """Per point :func:`unobservable_directions` (an empty dict where ``bad`` or not ``enabled``)."""
    n = q.shape[0]
    good = np.flatnonzero(~bad)
    if not (enabled and good.size):
        return tuple({} for _ in range(n))
    found = unobservable_directions(predictor, q[good], X)
    lst: list[dict[str, list[list[float]]]] = [{} for _ in range(n)]
    for i, d in zip(map(int, good), found, strict=True):
        lst[i] = d
    return tuple(lst)


def compensate(
    predictor: Predictor,
    T_target: ArrayLike,
    *,
    reference: RobotModel | None = None,
    q_nominal: ArrayLike | None = None,
    max_iter: int = 30,
    tol_m: float = 1e-10,
    tol_rad: float = 1e-10,
    singular_tol: float = 1e-6,
    max_joint_change_rad: float = 0.1,
    unobservable: bool = True,
    tcp: str = "auto",
    position_correction: Callable[[FloatArray], ArrayLike] | None = None,
) -> Compensation:
    """Compensated joints: the inverse kinematics of the full calibrated predictor.

    Parameters
    ----------
    predictor : Predictor
        The calibration (:func:`robacc.io.calibration_file.load_calibration`).
    T_target : array_like, shape (n, 4, 4)
        Target TCP poses ``T_base_tcp`` [m], base frame.
    reference : RobotModel, optional
        The controller's nominal model (its tool is the TCP; its FK gives the filtered targets).
        Default ``predictor.nominal``.
    q_nominal : array_like, shape (n, n_joints), optional
        Nominal joints of the targets [rad] (a Poses CSV's joint columns): they choose the branch.
        They must reach the target under ``reference`` within 1 mm and 0.1 deg. Without them,
        the nominal IK solution in the planner's branch (front, up, smallest |q4|, within limits).
    max_iter : int
        Newton iterations at most.
    tol_m, tol_rad : float
        Convergence: every position component below ``tol_m`` [m], rotation below ``tol_rad``.
    singular_tol : float
        A solution whose pose Jacobian (position rows per metre of reach) has a relative smallest
        singular value below this is singular: an error for that point.
    max_joint_change_rad : float
        Largest joint change from the nominal solution accepted [rad]; a larger one means the
        target is too near a singularity for a compensation to mean anything.
    unobservable : bool
        Also work out the unobservable pose directions of every point (:func:`unobservable_directions`).
    tcp : {"auto", "probe", "tool"}
        Which point is the TCP (:func:`tcp_offset`).
    position_correction : callable, optional
        ``c(q (k, n_joints) [rad]) -> (k, 3) [m]``: a base-frame correction the TCP position gets
        on top of the predictor (a residual model's, :class:`robacc.io.residual_file`; it is the
        probe's, so with ``tcp="tool"`` it is taken as the same translation of the tool point). The
        joints then solve ``predict(q) + c(q) = target``: Newton on the target moved by ``-c(q)``,
        repeated with ``c`` at the new joints until ``c`` changes by less than ``tol_m`` (``c``
        varies over tenths of a radian and the joints move by milliradians, so two or three
        rounds do). ``residual_m`` is measured against the corrected prediction.

    Returns
    -------
    Compensation
        Per point the solution or the reason there is none (``errors``); nothing is raised for a
        single bad point.

    Raises
    ------
    EstimationError
        Malformed input (shapes, non-finite values).
    """
    ref = predictor.nominal if reference is None else reference
    T = np.asarray(T_target, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or not np.all(np.isfinite(T)):
        raise EstimationError(f"Expected finite target poses of shape (n, 4, 4), got {T.shape}")
    n = T.shape[0]
    X = tcp_offset(predictor, ref, tcp)
    errors: list[str | None] = [None] * n
    q0 = _seed_joints(ref, T, q_nominal, errors)
    active = np.array([e is None for e in errors], dtype=bool)
    q, iters, converged = _newton(
        predictor, T, X, q0, active, max_iter=max_iter, tol_m=tol_m, tol_rad=tol_rad
    )
    T_goal, offsets = T, np.zeros((n, 3))
    if position_correction is not None:
        T_goal, offsets, q, iters, converged = _with_correction(
            predictor,
            T,
            X,
            q,
            active,
            position_correction,
            iters=iters,
            converged=converged,
            max_iter=max_iter,
            tol_m=tol_m,
            tol_rad=tol_rad,
        )
    res_m, res_rad, rel = _final_state(predictor, ref, T_goal, X, q, active, singular_tol)
    nom_labels = _check_solutions(
        ref,
        q0,
        q,
        errors,
        active=active,
        converged=converged,
        iters=iters,
        residuals=(res_m, res_rad),
        rel=rel,
        singular_tol=singular_tol,
        max_joint_change_rad=max_joint_change_rad,
    )
    bad = np.array([err is not None for err in errors], dtype=bool)
    q[bad] = np.nan
    T_f = fk(ref, np.nan_to_num(q)) if n else np.zeros((0, 4, 4))
    T_f[bad] = np.nan
    corr_rad = rotation_angle(T_f[:, :3, :3] @ np.swapaxes(T[:, :3, :3], 1, 2))
    corr_rad[bad] = np.nan
    res_m[bad] = np.nan
    res_rad[bad] = np.nan
    offsets[bad] = np.nan
    return Compensation(
        q=q,
        q_nominal=q0,
        T_target=T,
        T_filtered=T_f,
        branch=tuple(nom_labels),
        iterations=iters,
        residual_m=res_m,
        residual_rad=res_rad,
        correction_m=np.linalg.norm(T_f[:, :3, 3] - T[:, :3, 3], axis=1),
        correction_rad=corr_rad,
        unobservable=_unobservable_of(predictor, q, X, bad, unobservable),
        errors=tuple(errors),
        position_correction_m=offsets,
    )


#: Rounds of the position-correction fixed point at most (see ``compensate``).
CORRECTION_ROUNDS = 6


def _correction_at(
    correction: Callable[[FloatArray], ArrayLike], q: FloatArray, active: NDArray[np.bool_]
) -> FloatArray:
    """``correction(q)`` on the active rows (zero elsewhere), checked: shape (n, 3) [m]."""
    out = np.zeros((q.shape[0], 3))
    idx = np.flatnonzero(active)
    if idx.size:
        c = np.asarray(correction(q[idx]), dtype=float)
        if c.shape != (idx.size, 3) or not np.all(np.isfinite(c)):
            raise EstimationError(
                f"Expected the position correction to give finite (n, 3) [m], got {c.shape}"
            )
        out[idx] = c
    return out


def _with_correction(
    predictor: Predictor,
    T: FloatArray,
    X: FloatArray,
    q: FloatArray,
    active: NDArray[np.bool_],
    correction: Callable[[FloatArray], ArrayLike],
    *,
    iters: NDArray[np.int64],
    converged: NDArray[np.bool_],
    max_iter: int,
    tol_m: float,
    tol_rad: float,
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.int64], NDArray[np.bool_]]:
    """Joints with ``predict(q) X + c(q)`` on the targets: the fixed point of Newton on the targets
    moved by ``-c(q)``. Returns the moved targets, ``c`` at the joints, joints, iterations and
    convergence (a row whose ``c`` has not settled after :data:`CORRECTION_ROUNDS` is not
    converged)."""
    c = np.zeros((q.shape[0], 3))
    settled = np.zeros(q.shape[0], dtype=bool)
    T_goal = T
    for _ in range(CORRECTION_ROUNDS):
        live = active & converged
        c_new = _correction_at(correction, np.nan_to_num(q), live)
        settled = np.max(np.abs(c_new - c), axis=1) < tol_m
        c = c_new
        if settled[live].all():
            break
        T_goal = T.copy()
        T_goal[:, :3, 3] -= c
        q, more, converged = _newton(
            predictor, T_goal, X, q, live, max_iter=max_iter, tol_m=tol_m, tol_rad=tol_rad
        )
        iters = iters + more
    return T_goal, c, q, iters, converged & settled


def joint_changes(comp: Compensation) -> FloatArray:
    """Compensated minus nominal joints [rad], wrapped to (-pi, pi], shape (n, n_joints)."""
    return _wrap(comp.q - comp.q_nominal)


__all__: Sequence[str] = [
    "Compensation",
    "branch_labels",
    "calibrated_pose",
    "compensate",
    "joint_changes",
    "tcp_mode",
    "tcp_offset",
    "unobservable_directions",
]
