"""The calibrated robot as URDF: joint origins (xyz/rpy) from the DH chain, the tool as a fixed joint.

Each DH row is split at its joint rotation so that every URDF joint is ``origin * Rz(q)`` (URDF's
order: fixed origin, then the motion about ``axis``). Standard DH, ``Rz(theta0 + q) Tz(d) Tx(a)
Rx(alpha)``: joint i's origin is the fixed part of row i-1, ``Rz(theta0) Tz(d) Tx(a) Rx(alpha)``
moved behind the joint rotation of row i (identity for joint 1); link i is DH frame i-1 turned by q_i.
Modified DH, ``Rx(alpha) Tx(a) Rz(theta0 + q) Tz(d)``: joint i's origin is ``Tz(d_{i-1}) Rx(alpha_i)
Tx(a_i) Rz(theta0_i)``. After the last joint, a fixed joint ``flange`` (the rest of the last row) and
a fixed joint ``tcp`` (the tool row). The composition is the model's forward kinematics exactly; the
numbers are written with 17 significant digits, so a URDF parser's FK reproduces it to ~1e-15 m.

URDF's ``rpy`` is ``Rz(yaw) Ry(pitch) Rx(roll)``, robacc's RPY (:func:`robacc.geometry.frames.rpy_from_matrix`).
Limits are carried (``revolute`` with ``lower``/``upper`` [rad]; a joint without limits is
``continuous``); URDF requires ``effort`` and ``velocity``, which a kinematic model does not know:
they are written as 0 with a comment. Links carry no inertia or geometry.

Hayati's parallel-axis ``beta_i`` of a calibration (``Ry(beta_i)`` after DH row i) is a fixed
rotation: it goes into the origin of the next joint. URDF cannot carry the joint compliance, the
joint harmonics or the mounting tilt of a calibration (:class:`robacc.kinematics.predictor.Predictor`):
:func:`urdf_not_carried` names them, and the file says so in a comment.
"""

from __future__ import annotations

from collections.abc import Mapping
from xml.sax.saxutils import escape, quoteattr

import numpy as np
from numpy.typing import NDArray

from robacc._version import __version__
from robacc.geometry.frames import (
    rpy_from_matrix,
    transform_rot_x,
    transform_rot_z,
    transform_trans_x,
    transform_trans_z,
)
from robacc.kinematics.chain import fk_tool
from robacc.kinematics.model import RobotModel
from robacc.kinematics.predictor import Predictor, check_beta

FloatArray = NDArray[np.float64]


def joint_origins(
    model: RobotModel, beta: Mapping[int, float] | None = None
) -> tuple[list[FloatArray], FloatArray, FloatArray]:
    """Fixed transforms of the URDF chain: joint origins, the flange joint and the tool joint.

    ``beta`` (Hayati's parallel-axis parameters [rad] by 1-based row) appends ``Ry(beta_i)`` to
    the fixed part of row i (:func:`robacc.kinematics.predictor.chain_with_beta`): it moves into
    the origin of joint i + 1 (or the flange joint after the last row).

    Returns
    -------
    origins : list of ndarray (4, 4)
        ``T_link{i-1}_joint{i}`` of joints 1..n (``link0`` = ``base_link``).
    flange : ndarray, shape (4, 4)
        ``T_link{n}_flange``: the rest of the last DH row (DH frame n).
    tool : ndarray, shape (4, 4)
        ``T_flange_tcp``, the tool row.

    The product ``origins[0] Rz(q1) origins[1] Rz(q2) ... Rz(qn) flange tool`` equals
    :func:`robacc.kinematics.chain.fk` of ``model`` (with ``beta``: the predictor's chain).
    """
    dh = model.dh
    n = model.n_joints
    b = check_beta(beta, n) or {}
    origins: list[FloatArray] = []
    if model.convention == "dh":
        prev = np.eye(4)
        for i in range(n):
            origins.append(prev)
            th, d, a, al = dh[i]
            prev = (
                transform_rot_z(th)
                @ transform_trans_z(d)
                @ transform_trans_x(a)
                @ transform_rot_x(al)
                @ _rot_y(b.get(i + 1, 0.0))
            )
        flange = prev
    else:
        carry = np.eye(4)
        for i in range(n):
            th, d, a, al = dh[i]
            origins.append(carry @ transform_rot_x(al) @ transform_trans_x(a) @ transform_rot_z(th))
            carry = transform_trans_z(d) @ _rot_y(b.get(i + 1, 0.0))
        flange = carry
    return origins, flange, fk_tool(model)


def _rot_y(beta: float) -> FloatArray:
    """``Ry(beta)`` as a 4x4 transform (the identity, exactly, for 0)."""
    T = np.eye(4)
    if beta:
        c, s = np.cos(beta), np.sin(beta)
        T[0, 0], T[0, 2], T[2, 0], T[2, 2] = c, s, -s, c
    return T


def urdf_not_carried(predictor: Predictor | None) -> list[str]:
    """What of a calibration a URDF (or a DH table) cannot carry, in words; empty for a plain model."""
    if predictor is None:
        return []
    out = []
    names = predictor.terms.names
    if predictor.coefficients is not None and len(predictor.terms):
        for name, j, k, c in zip(
            names,
            predictor.terms.joints,
            predictor.terms.kinds,
            predictor.coefficients,
            strict=True,
        ):
            what = "gravity compliance" if k == "gravity" else f"{k} harmonic"
            unit = "rad/(N m)" if k == "gravity" else "rad"
            out.append(f"{what} of joint {j} ({name} = {c:.6g} {unit})")
    if predictor.base_tilt is not None:
        tx, ty = predictor.base_tilt
        out.append(
            f"mounting tilt under the gravity moment (tilt_x = {tx:.6g}, tilt_y = {ty:.6g} rad/(N m))"
        )
    return out


def _fmt(x: float) -> str:
    v = float(x) + 0.0
    return repr(v)


def _origin(T: FloatArray) -> str:
    xyz = " ".join(_fmt(v) for v in T[:3, 3])
    rpy = " ".join(_fmt(v) for v in rpy_from_matrix(T[:3, :3]))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def urdf_from_model(model: RobotModel, *, predictor: Predictor | None = None) -> str:
    """URDF text of ``model`` (links ``base_link``, ``link1..n``, ``flange``, ``tcp``).

    Parameters
    ----------
    model : RobotModel
        The (calibrated) model: ``model.toml`` of a calibration.
    predictor : Predictor, optional
        The calibration: its parallel-axis ``beta`` goes into the joint origins; what the URDF
        cannot carry is named in a comment.
    """
    beta = predictor.beta if predictor is not None else None
    origins, flange, tool = joint_origins(model, beta)
    lost = urdf_not_carried(predictor)
    lines = [
        '<?xml version="1.0"?>',
        f"<!-- {escape(model.name)}: generated by robacc {__version__} from its DH model "
        f"({model.convention}"
        + (
            ", with Hayati's parallel-axis Ry(beta) after rows " + ", ".join(str(i) for i in beta)
            if beta
            else ""
        )
        + f"); joints 1..{model.n_joints} rotate about their z axis. -->",
        "<!-- effort and velocity limits are not part of a kinematic model: written as 0. -->",
    ]
    if lost:
        lines.append(
            "<!-- Not carried by URDF (apply them on top, see calibration.json 'predictor'): "
            + escape("; ".join(lost)).replace("--", "- -")
            + ". -->"
        )
    lines.append(f"<robot name={quoteattr(model.name)}>")
    links = ["base_link", *(f"link{i + 1}" for i in range(model.n_joints)), "flange", "tcp"]
    lines += [f'  <link name="{name}"/>' for name in links]
    lim = model.joint_limits
    for i, T in enumerate(origins):
        lo, hi = lim[i]
        finite = bool(np.isfinite(lo) and np.isfinite(hi))
        kind = "revolute" if finite else "continuous"
        lines += [
            f'  <joint name="joint{i + 1}" type="{kind}">',
            f'    <parent link="{links[i]}"/>',
            f'    <child link="{links[i + 1]}"/>',
            f"    {_origin(T)}",
            '    <axis xyz="0 0 1"/>',
        ]
        if finite:
            lines.append(
                f'    <limit lower="{_fmt(lo)}" upper="{_fmt(hi)}" effort="0" velocity="0"/>'
            )
        lines.append("  </joint>")
    for name, parent, child, T in (
        ("flange_joint", links[model.n_joints], "flange", flange),
        ("tcp_joint", "flange", "tcp", tool),
    ):
        lines += [
            f'  <joint name="{name}" type="fixed">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{child}"/>',
            f"    {_origin(T)}",
            "  </joint>",
        ]
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
