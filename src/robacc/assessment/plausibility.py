"""Plausibility gates: never sign a report that the data contradict.

Every fit finds *some* answer; these checks compare what a fit leaves with what the data can
explain, and name the likely mistake when they disagree. Each check is a pure function of arrays;
:func:`check_poses`, :func:`check_campaign`, :func:`check_report` and :func:`check_calibration`
combine them into a :class:`Plausibility`, whose :meth:`~Plausibility.enforce` raises an
:class:`ImplausibleError` (exit 2, one line) unless an expert accepts (``--accept-implausible``),
in which case the report says so. The thresholds are the module constants, documented with their
reasons in ``docs/plausibility.md``.

The checks, in the order they diagnose (the first that fires names the cause):

1. joints in radians under ``q*_deg``, and Cartesian columns that disagree with FK of the joints
   (:func:`fk_disagreement`, naming the row);
2. the model's own units (:func:`model_unit_problem`: a reach of kilometres or millimetres, angles
   beyond 2 pi under ``angle_unit = "rad"``);
3. unit scale: point spacings of the measurements against the commanded ones
   (:func:`spacing_scale`; metres, centimetres, inches, micrometres named);
4. mirrored or swapped axes: a reflected fit explains the data (:func:`procrustes_rms`);
5. swapped labels: exchanging two points' names explains the data (:func:`find_label_swap`);
6. what a rigid fit of the nominal model leaves against the robot's accuracy class (wrong robot
   model or poses file), and single poses that the fit contradicts;
7. identified deviations beyond physical bounds (:func:`deviation_problems`, naming the
   parameter), non-finite results.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robacc.errors import RobaccError

if TYPE_CHECKING:
    from robacc.datasets import Measurements, PoseSet
    from robacc.kinematics.model import RobotModel

FloatArray = NDArray[np.float64]

ACCURACY_CLASS_M = 10e-3
"""[m] the RMS a rigid best fit of the nominal model may leave: an industrial robot's absolute
accuracy before calibration (a few mm; the KR 6 of the paper 1.8 mm, the IPA UR10 1.0 mm).
Beyond it, the model, the poses file or the measurements are not those of this campaign."""
POINT_BOUND_FACTOR = 2.5
"""One pose may sit up to this many accuracy classes from the rigid fit before it is named."""
SCATTER_FACTOR = 20.0
"""...or that many times the cycles' robust scatter, when the robot is that unrepeatable."""
SCALE_TOL = 0.02
"""Relative tolerance of the point spacings (measured against commanded): 2 % of a 500 mm spacing
is 10 mm, the accuracy class."""
UNIT_FACTORS = {
    1e-3: "metres",
    1e-2: "centimetres",
    1 / 25.4: "inches",
    1e3: "micrometres",
}
"""Measured/commanded spacing ratio -> the unit the ``*_mm`` columns then hold."""
UNIT_MATCH_TOL = 0.1
"""A spacing ratio within 10 % of a factor above names that unit."""
MIRROR_RATIO = 0.2
"""A reflected (or label-swapped) fit explains the data when its RMS is below this fraction of the
proper fit's (and within the accuracy class)."""
SWAP_CANDIDATES = 8
"""Label swaps are searched among this many worst-fitting points."""
FK_POSITION_TOL_M = 1e-3
"""[m] ``x_mm..z_mm`` of a pose may differ this much from FK of its joints (rounded files)."""
FK_ANGLE_TOL_RAD = math.radians(0.1)
"""[rad] ``roll_deg..yaw_deg`` likewise."""
RADIANS_MAX_DEG = 2 * math.pi
"""Joint columns whose every value is within +-2 pi "degrees" are suspected to hold radians."""
DEVIATION_LENGTH_FRACTION = 0.05
"""An identified length deviation (dd, da) beyond 5 % of its link..."""
DEVIATION_LENGTH_FLOOR_M = 0.1
"""...taken as at least 100 mm long (5 mm), is not a manufacturing error."""
DEVIATION_ANGLE_RAD = math.radians(3.0)
"""An identified angle deviation (dtheta, dalpha) beyond 3 deg is not a manufacturing error."""
MODEL_REACH_M = (0.05, 20.0)
"""A model whose summed link lengths fall outside this range [m] has the wrong length unit."""
CUBE_MIN_DIAGONAL_MM = 10.0
"""An IPA series whose "cubes" have body diagonals below this holds no ISO cubes (a grid or random
poses)."""
SPACING_MAX_POINTS = 400
"""Point spacings are computed on at most this many points (evenly chosen)."""


class ImplausibleError(RobaccError, ValueError):
    """The data contradict the result: a fit would sign a confident wrong answer."""


@dataclass(frozen=True)
class Finding:
    """One implausibility, with the one-line diagnosis the user sees.

    Attributes
    ----------
    check : str
        ``joints_unit``, ``cartesian_fk``, ``model_units``, ``unit_scale``, ``mirrored``,
        ``swapped_labels``, ``residual``, ``point_residual``, ``deviation``, ``not_finite`` or
        ``cube_series``.
    message : str
        The diagnosis, one line, naming the file/row/point/parameter.
    value, threshold : float or None
        The measured quantity and its bound (units in the message).
    """

    check: str
    message: str
    value: float | None = None
    threshold: float | None = None

    def to_report_dict(self) -> dict[str, Any]:
        return {
            "check": self.check,
            "message": self.message,
            "value": self.value,
            "threshold": self.threshold,
        }


@dataclass(frozen=True)
class Plausibility:
    """The checks that ran and what they found.

    Attributes
    ----------
    checks : tuple of str
        Names of the checks run.
    findings : tuple of Finding
        Empty when the result is plausible.
    accepted : bool
        True when findings were overridden (``--accept-implausible``).
    """

    checks: tuple[str, ...] = ()
    findings: tuple[Finding, ...] = ()
    accepted: bool = False
    facts: Mapping[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.findings

    def __add__(self, other: Plausibility) -> Plausibility:
        return Plausibility(
            checks=tuple(dict.fromkeys(self.checks + other.checks)),
            findings=self.findings + other.findings,
            accepted=self.accepted or other.accepted,
            facts={**self.facts, **other.facts},
        )

    def enforce(self, *, accept: bool = False) -> Plausibility:
        """Raise :class:`ImplausibleError` on the first finding unless ``accept``; returns self
        (marked accepted when there were findings)."""
        if not self.findings:
            return self
        if not accept:
            raise ImplausibleError(
                f"{self.findings[0].message} (--accept-implausible overrides, the report then "
                "says so)"
            )
        return replace(self, accepted=True)

    def note(self) -> str | None:
        if not self.findings:
            return None
        return "IMPLAUSIBLE, accepted with --accept-implausible: " + "; ".join(
            f.message for f in self.findings
        )

    def to_report_dict(self) -> dict[str, Any]:
        return {
            "checks": list(self.checks),
            "findings": [f.to_report_dict() for f in self.findings],
            "accepted_implausible": self.accepted,
            "facts": {k: float(v) for k, v in self.facts.items()},
            "thresholds": thresholds(),
        }


def thresholds() -> dict[str, float]:
    """The documented thresholds, in report units."""
    return {
        "accuracy_class_mm": ACCURACY_CLASS_M * 1e3,
        "point_bound_factor": POINT_BOUND_FACTOR,
        "scatter_factor": SCATTER_FACTOR,
        "spacing_scale_tol": SCALE_TOL,
        "mirror_ratio": MIRROR_RATIO,
        "fk_position_tol_mm": FK_POSITION_TOL_M * 1e3,
        "fk_angle_tol_deg": math.degrees(FK_ANGLE_TOL_RAD),
        "deviation_length_fraction": DEVIATION_LENGTH_FRACTION,
        "deviation_length_floor_mm": DEVIATION_LENGTH_FLOOR_M * 1e3,
        "deviation_angle_deg": math.degrees(DEVIATION_ANGLE_RAD),
    }


# ------------------------------------------------------------------------------ array checks


def _even_subset(n: int, k: int = SPACING_MAX_POINTS) -> NDArray[np.int64]:
    return np.unique(np.linspace(0, n - 1, min(n, k)).round().astype(np.int64))


def spacing_scale(*, p_commanded: ArrayLike, p_measured: ArrayLike) -> float:
    """Least-squares ratio of measured to commanded point spacings (frame-free), or NaN.

    Parameters
    ----------
    p_commanded : array_like, shape (n, 3)
        Commanded positions [m], base frame.
    p_measured : array_like, shape (n, 3)
        Measured positions of the same points [m], any frame.

    Only pairs at least a tenth of the largest commanded spacing apart count; at most
    :data:`SPACING_MAX_POINTS` points (evenly chosen) enter.
    """
    c = np.asarray(p_commanded, dtype=float)
    m = np.asarray(p_measured, dtype=float)
    idx = _even_subset(len(c))
    c, m = c[idx], m[idx]
    iu = np.triu_indices(len(c), 1)
    dc = np.linalg.norm(c[:, None] - c[None], axis=-1)[iu]
    dm = np.linalg.norm(m[:, None] - m[None], axis=-1)[iu]
    if dc.size == 0 or not np.all(np.isfinite(dm)):
        return math.nan
    use = dc > 0.1 * dc.max()
    if not use.any() or dc.max() <= 0:
        return math.nan
    return float(np.sum(dm[use] * dc[use]) / np.sum(dc[use] ** 2))


def unit_name(scale: float) -> str | None:
    """The unit that a measured/commanded spacing ratio ``scale`` points to (:data:`UNIT_FACTORS`)."""
    for factor, name in UNIT_FACTORS.items():
        if abs(scale / factor - 1) < UNIT_MATCH_TOL:
            return name
    return None


def procrustes_rms(*, p_from: ArrayLike, p_to: ArrayLike, proper: bool = True) -> float:
    """RMS [m] left by the best orthogonal fit ``p_to ~ R p_from + t``: a rotation (``proper``) or a
    reflection (det R = -1, i.e. the data mirrored or two axes swapped).

    Parameters
    ----------
    p_from, p_to : array_like, shape (n, 3)
    """
    a = np.asarray(p_from, dtype=float)
    b = np.asarray(p_to, dtype=float)
    a0, b0 = a - a.mean(axis=0), b - b.mean(axis=0)
    U, _, Vt = np.linalg.svd(a0.T @ b0)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    D = np.diag([1.0, 1.0, d if proper else -d])
    R = Vt.T @ D @ U.T
    r = b0 - a0 @ R.T
    return float(np.sqrt(np.mean(np.sum(r**2, axis=1))))


def rigid_residuals(*, p_from: ArrayLike, p_to: ArrayLike) -> FloatArray:
    """Per-point residual distances [m] of the best rigid fit, shape (n,)."""
    a = np.asarray(p_from, dtype=float)
    b = np.asarray(p_to, dtype=float)
    a0, b0 = a - a.mean(axis=0), b - b.mean(axis=0)
    U, _, Vt = np.linalg.svd(a0.T @ b0)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return np.asarray(np.linalg.norm(b0 - a0 @ R.T, axis=1), dtype=float)


def find_label_swap(
    *, p_commanded: ArrayLike, p_measured: ArrayLike
) -> tuple[int, int, float] | None:
    """The exchange of two points' labels that best explains the data, or None.

    Parameters
    ----------
    p_commanded, p_measured : array_like, shape (n, 3)

    Returns
    -------
    (i, j, rms) or None
        Indices of the two points and the RMS [m] of the rigid fit after exchanging them; None when
        no exchange lowers the RMS below :data:`MIRROR_RATIO` of the unswapped fit.
    """
    c = np.asarray(p_commanded, dtype=float)
    m = np.asarray(p_measured, dtype=float)
    if len(c) < 4:
        return None
    r0 = rigid_residuals(p_from=c, p_to=m)
    rms0 = float(np.sqrt(np.mean(r0**2)))
    worst = np.argsort(-r0)[:SWAP_CANDIDATES]
    best: tuple[int, int, float] | None = None
    for k, i in enumerate(worst):
        for j in worst[k + 1 :]:
            mm = m.copy()
            mm[[i, j]] = mm[[j, i]]
            rms = procrustes_rms(p_from=c, p_to=mm)
            if best is None or rms < best[2]:
                best = (int(min(i, j)), int(max(i, j)), rms)
    if best is None or best[2] >= MIRROR_RATIO * rms0:
        return None
    return best


def fk_disagreement(model: RobotModel, poses: PoseSet, q: ArrayLike | None = None) -> FloatArray:
    """Per pose, the distance [m] and angle [rad] between the Cartesian columns and FK of the joints.

    Parameters
    ----------
    q : array_like, shape (n, n_joints), optional
        Joints to use instead of ``poses.q`` [rad].

    Returns
    -------
    ndarray, shape (n, 2)
    """
    from robacc.geometry.frames import matrix_from_rpy, rotation_angle
    from robacc.kinematics.chain import fk

    qq = poses.q if q is None else np.asarray(q, dtype=float)
    assert qq is not None
    T = fk(model, qq)
    dp = np.linalg.norm(T[:, :3, 3] - poses.p_base, axis=1)
    R = matrix_from_rpy(poses.rpy)
    ang = rotation_angle(np.swapaxes(R, -1, -2) @ T[:, :3, :3])
    return np.column_stack([dp, ang])


def model_unit_problem(model: RobotModel) -> str | None:
    """A model whose numbers betray a wrong ``length_unit`` or ``angle_unit``, or None."""
    rows = np.vstack([model.dh, np.asarray(model.tool, dtype=float)[None]])
    reach = float(np.sum(np.abs(rows[:, 1])) + np.sum(np.abs(rows[:, 2])))
    if reach > MODEL_REACH_M[1]:
        return f'model {model.name!r} reaches {reach:.4g} m: lengths in mm under length_unit = "m"?'
    if reach < MODEL_REACH_M[0]:
        return (
            f"model {model.name!r} reaches {reach * 1e3:.4g} mm: lengths in m under "
            'length_unit = "mm"?'
        )
    angles = np.abs(np.concatenate([rows[:, 0], rows[:, 3]]))
    if np.any(angles > 2 * math.pi + 1e-9):
        return (
            f"model {model.name!r} has DH angles up to {angles.max():.4g} rad: degrees under "
            'angle_unit = "rad"?'
        )
    return None


_PARAM = re.compile(r"^d(theta|d|a|alpha)(\d+)$")


def deviation_problems(
    model: RobotModel,
    parameters: Mapping[str, float],
    std_errors: Mapping[str, float] | None = None,
) -> list[Finding]:
    """Identified DH deviations beyond physical bounds, or not finite, each a :class:`Finding`.

    Parameters
    ----------
    parameters : mapping of str to float
        SI values by name (``dtheta2`` [rad], ``da3`` [m], ...; row ``n_joints + 1`` is the tool
        row). Other names are checked for finiteness only.
    std_errors : mapping of str to float, optional
        Their standard errors (same units): a value beyond its bound whose standard error exceeds
        half the bound is diagnosed as not determined by the poses rather than as a wrong model.
    """
    std = dict(std_errors or {})
    rows = np.vstack([model.dh, np.asarray(model.tool, dtype=float)[None]])
    out: list[Finding] = []
    for name, value in parameters.items():
        v = float(value)
        if not math.isfinite(v):
            out.append(Finding("not_finite", f"identified {name} is {v}: the fit diverged"))
            continue
        m = _PARAM.match(name)
        if m is None or not 1 <= int(m.group(2)) <= len(rows):
            continue
        kind, k = m.group(1), int(m.group(2)) - 1
        angle = kind in ("theta", "alpha")
        if angle:
            bound, scale, unit = DEVIATION_ANGLE_RAD, 180 / math.pi, "deg"
            what = ""
        else:
            link = max(math.hypot(rows[k, 1], rows[k, 2]), DEVIATION_LENGTH_FLOOR_M)
            bound, scale, unit = DEVIATION_LENGTH_FRACTION * link, 1e3, "mm"
            what = f" ({DEVIATION_LENGTH_FRACTION:.0%} of the link)"
        if abs(v) <= bound:
            continue
        s_v = std.get(name)
        if s_v is not None and math.isfinite(s_v) and s_v > bound / 2:
            why = ": these poses do not determine it (more, better spread poses), or a wrong robot model"
        else:
            why = ", no manufacturing error: wrong robot model, units or poses"
        pm = "" if s_v is None or not math.isfinite(s_v) else f" +- {s_v * scale:.3g}"
        out.append(
            Finding(
                "deviation",
                f"identified {name} = {v * scale:+.4g}{pm} {unit} is beyond {bound * scale:.3g} "
                f"{unit}{what}{why}",
                value=v * scale,
                threshold=bound * scale,
            )
        )
    return out


# ------------------------------------------------------------------------------ combined gates


def check_poses(
    model: RobotModel,
    poses: PoseSet,
    *,
    source: str = "<poses>",
    position_tol: float = FK_POSITION_TOL_M,
    angle_tol: float = FK_ANGLE_TOL_RAD,
) -> Plausibility:
    """Joints in radians under ``q*_deg``; Cartesian columns against FK of the joints (row named).

    Both need joint columns; a file without them passes (nothing to compare). ``position_tol`` [m]
    and ``angle_tol`` [rad] bound the disagreement (a calibrated ``model`` differs from the
    controller's nominal one that wrote the file by its corrections: :func:`gate_assessment`
    widens them to the accuracy class and the deviation bound).
    """
    checks = ("model_units", "joints_unit", "cartesian_fk")
    problem = model_unit_problem(model)
    if problem is not None:
        return Plausibility(checks=checks, findings=(Finding("model_units", problem),))
    if poses.q is None or len(poses) == 0:
        return Plausibility(checks=checks)
    err = fk_disagreement(model, poses)
    bad = (err[:, 0] > position_tol) | (err[:, 1] > angle_tol)
    if not bad.any():
        return Plausibility(checks=checks)
    q_deg = np.degrees(poses.q)
    if np.max(np.abs(q_deg)) <= RADIANS_MAX_DEG + 1e-9:
        as_rad = fk_disagreement(model, poses, q=q_deg)
        fits = bool(np.all(as_rad[:, 0] <= position_tol) and np.all(as_rad[:, 1] <= angle_tol))
        why = (
            "FK of the values read as radians matches x_mm..yaw_deg at every row"
            if fits
            else f"all within +-{RADIANS_MAX_DEG:.4g}, and x_mm..yaw_deg disagree with their FK"
        )
        return Plausibility(
            checks=checks,
            findings=(
                Finding(
                    "joints_unit",
                    f"{source}: the joint columns q1_deg..q{model.n_joints}_deg hold radians "
                    f"({why}); convert them to degrees",
                    value=float(np.max(np.abs(q_deg))),
                    threshold=RADIANS_MAX_DEG,
                ),
            ),
        )
    i = int(np.argmax(bad))
    n_bad = int(bad.sum())
    others = f" ({n_bad - 1} more pose(s) likewise)" if n_bad > 1 else ""
    return Plausibility(
        checks=checks,
        findings=(
            Finding(
                "cartesian_fk",
                f"{source}, data row {i + 1} (point {poses.points[i]!r}): x_mm..yaw_deg are "
                f"{err[i, 0] * 1e3:.4g} mm and {math.degrees(err[i, 1]):.3g} deg from FK of its "
                f"joints with {model.name!r} (tolerance {position_tol * 1e3:g} mm, "
                f"{math.degrees(angle_tol):g} deg){others}: wrong columns, joints or "
                "robot model",
                value=float(err[i, 0] * 1e3),
                threshold=position_tol * 1e3,
            ),
        ),
    )


def check_campaign(
    *,
    p_commanded: ArrayLike,
    p_measured: ArrayLike,
    names: Sequence[str],
    source: str = "<measurements>",
    scatter_m: float = 0.0,
    model: RobotModel | None = None,
    commanded_by: str = "poses file",
) -> Plausibility:
    """Unit scale, mirrored axes, swapped labels and the rigid fit's residual of a campaign.

    Parameters
    ----------
    p_commanded : array_like, shape (n, 3)
        Positions the nominal model predicts [m], base frame.
    p_measured : array_like, shape (n, 3)
        Cycle-averaged measured positions of the same points [m], instrument frame.
    names : sequence of str, length n
        Point names (for the messages).
    source : str
        The measurements file (for the messages).
    scatter_m : float
        Robust scatter of the cycles [m] (:attr:`ScreeningResult.sigma_mm`); the residual bound is
        ``max(ACCURACY_CLASS_M, SCATTER_FACTOR * scatter_m)``.
    model : RobotModel, optional
        Checked for wrong units first (:func:`model_unit_problem`).
    commanded_by : str
        What gave the commanded positions, for the messages ("poses file", "joint columns").
    """
    c = np.asarray(p_commanded, dtype=float)
    m = np.asarray(p_measured, dtype=float)
    checks = ("model_units", "unit_scale", "mirrored", "swapped_labels", "residual")
    if model is not None:
        problem = model_unit_problem(model)
        if problem is not None:
            return Plausibility(checks=checks, findings=(Finding("model_units", problem),))
    if len(c) < 3:
        return Plausibility(checks=checks)
    bound = max(ACCURACY_CLASS_M, SCATTER_FACTOR * scatter_m)
    facts: dict[str, float] = {}
    scale = spacing_scale(p_commanded=c, p_measured=m)
    if math.isfinite(scale):
        facts["spacing_scale"] = scale
        if abs(scale - 1) > SCALE_TOL:
            unit = unit_name(scale)
            if unit is not None:
                msg = (
                    f"{source}: point spacings are {scale:.4g} x the commanded ones: the "
                    f"x_mm, y_mm, z_mm columns hold {unit}, not millimetres"
                )
            else:
                msg = (
                    f"{source}: point spacings are {scale:.4g} x the commanded ones (no unit "
                    f"factor): wrong robot model (--robot) or {commanded_by} of another campaign"
                )
            return Plausibility(
                checks=checks,
                findings=(Finding("unit_scale", msg, value=scale, threshold=SCALE_TOL),),
                facts=facts,
            )
    rank = np.linalg.matrix_rank(c - c.mean(axis=0), tol=1e-6)
    if rank < 2:
        return Plausibility(checks=checks, facts=facts)
    r = rigid_residuals(p_from=c, p_to=m)
    rms = float(np.sqrt(np.mean(r**2)))
    facts["rigid_rms_mm"] = rms * 1e3
    if rms > bound:
        mirrored = procrustes_rms(p_from=c, p_to=m, proper=False)
        if rank == 3 and mirrored < MIRROR_RATIO * rms and mirrored <= bound:
            msg = (
                f"{source}: the measurements are mirrored (a reflected fit leaves "
                f"{mirrored * 1e3:.3g} mm RMS, a rigid one {rms * 1e3:.3g} mm): two of x_mm, "
                "y_mm, z_mm swapped or one sign flipped"
            )
            return Plausibility(
                checks=checks,
                findings=(Finding("mirrored", msg, value=rms * 1e3, threshold=bound * 1e3),),
                facts=facts,
            )
        swap = find_label_swap(p_commanded=c, p_measured=m)
        if swap is not None and swap[2] <= bound:
            i, j, rms_s = swap
            msg = (
                f"{source}: points {names[i]!r} and {names[j]!r} look swapped (exchanging their "
                f"labels leaves {rms_s * 1e3:.3g} mm RMS instead of {rms * 1e3:.3g} mm)"
            )
            return Plausibility(
                checks=checks,
                findings=(Finding("swapped_labels", msg, value=rms * 1e3, threshold=bound * 1e3),),
                facts=facts,
            )
        msg = (
            f"{source}: a rigid fit of the nominal model leaves {rms * 1e3:.4g} mm RMS (plausible "
            f"<= {bound * 1e3:.3g} mm, the accuracy class): wrong robot model (--robot) or "
            f"{commanded_by}"
        )
        return Plausibility(
            checks=checks,
            findings=(Finding("residual", msg, value=rms * 1e3, threshold=bound * 1e3),),
            facts=facts,
        )
    point_bound = POINT_BOUND_FACTOR * bound
    k = int(np.argmax(r))
    if r[k] > point_bound:
        msg = (
            f"{source}: point {names[k]!r} is {r[k] * 1e3:.4g} mm from the rigid fit of the "
            f"others (plausible <= {point_bound * 1e3:.3g} mm): a wrong row in the "
            f"{commanded_by} or a mislabelled point"
        )
        return Plausibility(
            checks=checks,
            findings=(
                Finding("point_residual", msg, value=r[k] * 1e3, threshold=point_bound * 1e3),
            ),
            facts=facts,
        )
    return Plausibility(checks=checks, facts=facts)


def check_report(doc: Mapping[str, Any], model: RobotModel) -> Plausibility:
    """After an ``assess`` fit: residual, identified deviations, non-finite numbers, cube series.

    Parameters
    ----------
    doc : mapping
        The ``report.json`` document (keys in docs/formats.md).
    """
    findings: list[Finding] = []
    rms_mm = float(doc.get("registration", {}).get("rms_residual_mm", 0.0))
    ref = doc.get("base_reference") or {}
    ref_mm = float(ref.get("rms_residual_mm", 0.0) or 0.0)
    if ref and (not math.isfinite(ref_mm) or ref_mm > ACCURACY_CLASS_M * 1e3):
        findings.append(
            Finding(
                "base_reference",
                f"the base reference ({ref.get('kind')}) disagrees with the poses by {ref_mm:.4g} mm "
                f"RMS (plausible <= {ACCURACY_CLASS_M * 1e3:g} mm): shots not on the mounting plane, "
                "a wrong --plane-z-mm or wrong fiducial coordinates",
                value=ref_mm,
                threshold=ACCURACY_CLASS_M * 1e3,
            )
        )
    if not math.isfinite(rms_mm):
        findings.append(Finding("not_finite", f"the fit's RMS residual is {rms_mm}"))
    elif rms_mm > ACCURACY_CLASS_M * 1e3 and doc.get("method") != "cpa":
        cause = (
            f"the base reference ({ref.get('kind')}) contradicts the poses: shots not on the "
            "mounting plane, a wrong --plane-z-mm or wrong fiducial coordinates"
            if ref
            else "wrong robot model (--robot) or data"
        )
        findings.append(
            Finding(
                "residual",
                f"the {doc.get('method')} fit leaves {rms_mm:.4g} mm RMS (plausible <= "
                f"{ACCURACY_CLASS_M * 1e3:g} mm, the accuracy class): {cause}",
                value=rms_mm,
                threshold=ACCURACY_CLASS_M * 1e3,
            )
        )
    si: dict[str, float] = {}
    std: dict[str, float] = {}
    for key, v in (doc.get("identified") or {}).items():
        if "observed" in key:
            continue
        name, _, unit = key.rpartition("_")
        value = math.radians(v) if unit == "deg" else float(v) * 1e-3
        if name.endswith("_std"):
            std[name[: -len("_std")]] = value
        else:
            si[name] = value
    findings.extend(deviation_problems(model, si, std))
    dist = doc.get("distances")
    if dist:
        diag = float(np.median([float(d["D_commanded_mm"]) for d in dist]))
        if diag < CUBE_MIN_DIAGONAL_MM:
            series = doc.get("series", "?")
            findings.append(
                Finding(
                    "cube_series",
                    f"series {series} holds no ISO cubes: its nine-pose blocks have body "
                    f"diagonals of {diag:.3g} mm (ISO cubes: >= {CUBE_MIN_DIAGONAL_MM:g} mm); "
                    "only Series D is a cube series",
                    value=diag,
                    threshold=CUBE_MIN_DIAGONAL_MM,
                )
            )
    return Plausibility(
        checks=("base_reference", "residual", "deviation", "not_finite", "cube_series"),
        findings=tuple(findings),
    )


def flange_points(model: RobotModel, q: ArrayLike, probe: ArrayLike) -> FloatArray:
    """Base-frame positions [m] of a point ``probe`` (3,) fixed in the flange frame, shape (n, 3)."""
    from robacc.kinematics.chain import fk, fk_tool

    T = fk(model, q) @ np.linalg.inv(fk_tool(model))
    return np.asarray(T[:, :3, :3] @ np.asarray(probe, dtype=float) + T[:, :3, 3], dtype=float)


def check_calibration_data(
    model: RobotModel,
    series: Mapping[str, tuple[FloatArray, FloatArray]],
    *,
    probe: ArrayLike,
    sources: Mapping[str, str] | None = None,
) -> Plausibility:
    """Before a calibration: each series' joints against its tracker points (units, mirror, model).

    Parameters
    ----------
    series : mapping of str to (q, p_tracker)
        Joints ``(n, n_joints)`` [rad] and measured points ``(n, 3)`` [m] of each series.
    probe : array_like, shape (3,)
        Start value of the tracked point in the flange frame [m].
    """
    out = Plausibility()
    for name, (q, p) in series.items():
        c = flange_points(model, q, probe)
        src = (sources or {}).get(name, name)
        names = [f"{name}[{i + 1}]" for i in range(len(c))]
        sub = _even_subset(len(c), 2000)
        out = out + check_campaign(
            p_commanded=c[sub],
            p_measured=np.asarray(p)[sub],
            names=[names[i] for i in sub],
            source=src,
            model=model,
            commanded_by="joint columns",
        )
        if out.findings:
            break
    return out


def check_calibration(
    model: RobotModel,
    parameters: Mapping[str, float],
    train: Mapping[str, Mapping[str, Any]],
    std_errors: Mapping[str, float] | None = None,
) -> Plausibility:
    """After a calibration: identified deviations within bounds, finite, the train RMS plausible.

    Parameters
    ----------
    model : RobotModel
        The nominal (start) model.
    parameters : mapping of str to float
        ``CalibrationResult.parameters`` (SI).
    train : mapping
        ``CalibrationResult.train`` (per series ``rms_mm``...).
    std_errors : mapping, optional
        ``CalibrationResult.std_errors`` (SI), for the diagnosis (:func:`deviation_problems`).
    """
    findings = deviation_problems(model, parameters, std_errors)
    for k, stats in train.items():
        rms = float(stats.get("rms_mm", 0.0))
        if not math.isfinite(rms) or rms > ACCURACY_CLASS_M * 1e3:
            findings.append(
                Finding(
                    "residual",
                    f"training series {k}: the calibrated model leaves {rms:.4g} mm RMS "
                    f"(plausible <= {ACCURACY_CLASS_M * 1e3:g} mm): wrong robot model or data",
                    value=rms,
                    threshold=ACCURACY_CLASS_M * 1e3,
                )
            )
    return Plausibility(checks=("deviation", "not_finite", "residual"), findings=tuple(findings))


def check_corrections(
    points: Sequence[str],
    correction_m: ArrayLike,
    correction_rad: ArrayLike,
    *,
    source: str = "<targets>",
) -> Plausibility:
    """After ``compensate``: a correction beyond what a calibrated robot can need is implausible.

    Parameters
    ----------
    points : sequence of str, length n
    correction_m, correction_rad : array_like, shape (n,)
        Distance [m] and angle [rad] between each filtered target and its target.

    The bounds are :data:`POINT_BOUND_FACTOR` accuracy classes (25 mm) and
    :data:`DEVIATION_ANGLE_RAD` (3 deg): a robot that far off needs repair, not compensation, or the
    calibration is another robot's.
    """
    d = np.asarray(correction_m, dtype=float)
    a = np.asarray(correction_rad, dtype=float)
    bound = POINT_BOUND_FACTOR * ACCURACY_CLASS_M
    checks = ("correction",)
    bad = ~np.isfinite(d) | ~np.isfinite(a) | (d > bound) | (a > DEVIATION_ANGLE_RAD)
    if not bad.any():
        return Plausibility(checks=checks)
    i = int(np.argmax(bad))
    more = f" ({int(bad.sum()) - 1} more target(s) likewise)" if bad.sum() > 1 else ""
    msg = (
        f"{source}: target {points[i]!r} needs a correction of {d[i] * 1e3:.4g} mm and "
        f"{math.degrees(a[i]):.3g} deg (plausible <= {bound * 1e3:g} mm, "
        f"{math.degrees(DEVIATION_ANGLE_RAD):g} deg){more}: the calibration is not this robot's, "
        "or the targets are in another frame or unit"
    )
    return Plausibility(
        checks=checks,
        findings=(Finding("correction", msg, value=float(d[i] * 1e3), threshold=bound * 1e3),),
    )


# ------------------------------------------------------------------------------ the assess gate


@dataclass(frozen=True)
class AssessGate:
    """What :func:`gate_assessment` found before the fit, to finish in :func:`finish_assessment`."""

    plausibility: Plausibility
    screening: Any  # ScreeningResult (robacc.assessment.screening)


def gate_assessment(
    model: RobotModel,
    poses: PoseSet,
    meas: Measurements,
    *,
    poses_source: str = "<poses>",
    keep_outliers: bool = False,
    accept: bool = False,
    calibrated: bool = False,
) -> tuple[Measurements, AssessGate]:
    """Screen the shots and check the campaign before ``assess``; returns the shots to assess.

    ``calibrated``: ``model`` is a calibrated one (``assess --calibration``), whose FK differs from
    the controller's that wrote the poses file by up to the accuracy class and the deviation bound.
    Linear in the shots: the shots are grouped by pose once per screening stage
    (:func:`robacc.datasets.group_by_point`).

    Raises
    ------
    ImplausibleError
        When a check fails and not ``accept``.
    """
    from robacc.assessment.screening import screen_cycles, screen_poses_against_fit

    tol = (
        (ACCURACY_CLASS_M, DEVIATION_ANGLE_RAD)
        if calibrated
        else (FK_POSITION_TOL_M, FK_ANGLE_TOL_RAD)
    )
    plaus = check_poses(
        model, poses, source=poses_source, position_tol=tol[0], angle_tol=tol[1]
    ).enforce(accept=accept)
    screening = screen_cycles(meas, exclude=not keep_outliers)
    # the campaign is judged without its outliers, kept (--keep-outliers) or not
    if poses.q is not None:
        names, c, m, groups = _kept_barycentres(model, poses, meas, screening.outlier_mask)
        if len(names) >= 3:
            hits = screen_poses_against_fit(
                p_commanded=c, p_measured=m, n_shots=groups.counts.tolist()
            )
            if hits:
                screening = screening.merged(_fit_outliers(meas, names, groups, hits, screening))
                names, c, m, _ = _kept_barycentres(model, poses, meas, screening.outlier_mask)
            plaus = plaus + check_campaign(
                p_commanded=c,
                p_measured=m,
                names=names,
                source=meas.source,
                scatter_m=screening.sigma_mm * 1e-3,
                model=model,
            ).enforce(accept=accept)
    return screening.apply(meas), AssessGate(plausibility=plaus, screening=screening)


def _kept_barycentres(
    model: RobotModel, poses: PoseSet, meas: Measurements, outlier: NDArray[np.bool_]
) -> tuple[list[str], FloatArray, FloatArray, Any]:
    """The poses with shots left after ``outlier`` (in poses order), their commanded TCP
    positions (n, 3) [m, base], the mean of their kept shots (n, 3) [m, instrument], and the
    grouping of ``meas`` by them without the outliers (a PointGroups)."""
    from robacc.datasets import group_by_point, groups_from_index
    from robacc.kinematics.chain import tcp_position

    index = np.where(outlier, -1, group_by_point(meas, poses.points).index)
    idx = np.flatnonzero(np.bincount(index[index >= 0], minlength=len(poses)) > 0)
    names = [poses.points[i] for i in idx]
    remap = np.full(len(poses), -1, dtype=np.int64)
    remap[idx] = np.arange(len(idx))
    groups = groups_from_index(tuple(names), np.where(index >= 0, remap[index], -1))
    q = np.zeros((0, model.n_joints)) if poses.q is None else poses.q[idx]
    return names, tcp_position(model, q), groups.mean(meas.p_tracker), groups


def _fit_outliers(
    meas: Measurements,
    names: list[str],
    groups: Any,
    hits: list[tuple[int, float, float]],
    screening: Any,
) -> Any:
    """The shots of the poses the fit contradicts (``hits`` of ``screen_poses_against_fit``) as a
    ScreeningResult over ``meas``."""
    from robacc.assessment.screening import Outlier, ScreeningResult

    mask = np.zeros(len(meas), dtype=bool)
    found = []
    for i, rr, thr in hits:
        shots = groups.shots(i)  # file order, the outliers of the cycles left out
        mask[shots] = True
        for s in shots:
            row = None if meas.rows is None else int(meas.rows[s])
            at = f" (row {row})" if row is not None else ""
            found.append(
                Outlier(
                    point=names[i],
                    cycle=int(meas.cycle[s]),
                    row=row,
                    distance_mm=rr * 1e3,
                    threshold_mm=thr * 1e3,
                    reason=(
                        f"{names[i]} cycle {int(meas.cycle[s])}{at} is {rr * 1e3:.3g} mm "
                        f"from the rigid fit of the other poses (threshold "
                        f"{thr * 1e3:.3g} mm)"
                    ),
                )
            )
    return ScreeningResult(
        outliers=tuple(found),
        outlier_mask=mask,
        sigma_mm=screening.sigma_mm,
        excluded=screening.excluded,
    )


def check_result(result: Any, model: RobotModel) -> Plausibility:
    """:func:`check_report` on an :class:`~robacc.assessment.result.AssessmentResult` (SI fields)."""
    identified = {
        k: (math.degrees(v) if _is_angle_name(k) else v * 1e3)
        for k, v in dict(result.identified).items()
    }
    identified.update(
        {
            f"{k}_std": (math.degrees(v) if _is_angle_name(k) else v * 1e3)
            for k, v in dict(getattr(result, "identified_std", {}) or {}).items()
        }
    )
    doc = {
        "method": result.method,
        "registration": {"rms_residual_mm": float(result.registration.rms) * 1e3},
        "identified": {
            f"{k}_{'deg' if _is_angle_name(k) else 'mm'}": v for k, v in identified.items()
        },
    }
    return check_report(doc, model)


def _is_angle_name(name: str) -> bool:
    return name.startswith(("dtheta", "dalpha", "alpha", "theta"))


def finish_assessment(
    result: Any, model: RobotModel, gate: AssessGate | None, *, accept: bool = False
) -> Any:
    """After ``assess``: the post-fit checks; records the screening and any override in the result.

    Parameters
    ----------
    result : AssessmentResult or dict
        What ``assess`` returned: an :class:`~robacc.assessment.result.AssessmentResult` (its
        ``screening`` and ``gate_overrides`` are filled, a note added) or a ``report.json``
        document (sections ``plausibility``, ``screening`` and ``gate_overrides`` added).
    gate : AssessGate or None
        What :func:`gate_assessment` found before the fit (None: no screening was done).

    Returns
    -------
    The result, completed (a new object; the dict is completed in place).

    Raises
    ------
    ImplausibleError
        When a check fails and not ``accept``.
    """
    pre = Plausibility() if gate is None else gate.plausibility
    is_doc = isinstance(result, dict)
    post = (check_report(result, model) if is_doc else check_result(result, model)).enforce(
        accept=accept
    )
    plaus = pre + post
    notes: list[str] = []
    excluded: tuple[Any, ...] = ()
    if gate is not None:
        note = gate.screening.note()
        if note:
            notes.append(note)
        if gate.screening.excluded:
            excluded = gate.screening.outliers
    overrides = tuple(
        f"{f.check}: {f.message} (accepted with --accept-implausible)" for f in plaus.findings
    )
    if is_doc:
        result["plausibility"] = plaus.to_report_dict()
        if (
            gate is not None
        ):  # the screening's scale, thresholds and every flagged shot, kept or not
            result["plausibility"]["screening"] = gate.screening.to_report_dict()
        result["screening"] = [o.to_report_dict() for o in excluded]
        result["gate_overrides"] = list(overrides)
        result["notes"] = [*notes, *result.get("notes", [])]
        if overrides:
            result["notes"].insert(0, plaus.note())
        return result
    from dataclasses import replace as _replace

    if overrides:
        notes.insert(0, str(plaus.note()))
    return _replace(
        result,
        screening=tuple(result.screening) + excluded,
        gate_overrides=tuple(result.gate_overrides) + overrides,
        notes=(*notes, *result.notes),
    )
