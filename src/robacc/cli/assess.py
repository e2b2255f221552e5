"""``robacc assess``: read the files, run an assessment method, write the reports.

The order matters for the user's data: everything is read, assessed, checked (plausibility gates
and outlier screening, :mod:`robacc.assessment.plausibility`) and rendered in memory first; only
then are report.json, report.md and report.html written, so a late failure (a bad figure backend,
an implausible result) leaves no partial set behind.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from robacc.cli._common import say
from robacc.errors import RobaccError

if TYPE_CHECKING:
    from robacc.assessment.result import Conditions
    from robacc.kinematics.model import RobotModel
    from robacc.kinematics.predictor import Predictor

MAX_ITERATIONS = 100_000
"""Bound on ``--iterations`` (the paper runs 1000)."""


def _calibrated(args: argparse.Namespace) -> Predictor:
    """The predictor of ``--calibration DIR``, after checking the options that go with it.

    ``--method`` must be one of :data:`CALIBRATED_METHODS` (``registration``, the default with
    ``--calibration``); ``--fiducials`` is refused (the base is the poses' rigid best fit). The
    robot comes from ``DIR/model.toml``: ``--robot`` may be left out; given, it must be that same
    file or a model of the same name and number of joints (e.g. the built-in model the calibration
    started from), and is only checked, never used.
    """
    from robacc.assessment.methods import CALIBRATED_METHODS
    from robacc.io.calibration_file import load_calibration
    from robacc.io.model_file import load_model

    method = args.method if getattr(args, "method_given", True) else "registration"
    if method not in CALIBRATED_METHODS:
        raise RobaccError(
            f"--calibration supports --method {' or '.join(CALIBRATED_METHODS)} only (the "
            f"calibrated predictor is assessed with a rigid base fit), got --method {method}"
        )
    args.method = method
    if getattr(args, "fiducials", None):
        raise RobaccError(
            "--fiducials is not used with --calibration (the base is the rigid best fit of the "
            "calibrated predictor to the poses)"
        )
    predictor = load_calibration(args.calibration)
    if not getattr(args, "no_residual", False):
        from robacc.io.residual_file import has_residual_model, load_hybrid

        if has_residual_model(args.calibration):
            # the physics plus DIR/residual_model.npz where it covers (refused if not this
            # calibration's)
            predictor = load_hybrid(args.calibration, predictor)
    robot = getattr(args, "robot", None)
    if robot:
        toml = Path(args.calibration) / "model.toml"
        same_file = Path(robot).is_file() and Path(robot).resolve() == toml.resolve()
        if not same_file:
            other = load_model(robot)
            cal = predictor.model
            if other.name != cal.name or other.n_joints != cal.n_joints:
                raise RobaccError(
                    f"--robot {robot} ({other.name!r}, {other.n_joints} joints) does not match "
                    f"{toml} ({cal.name!r}, {cal.n_joints} joints): leave --robot out, "
                    "--calibration brings the robot"
                )
    return predictor


def _probe_offset(model: RobotModel) -> tuple[float, float, float]:
    """The measured point in the flange frame [m]: the translation of the model's tool row."""
    import math

    theta, d, a, alpha = (float(v) for v in model.tool)
    if model.convention == "mdh":  # Rx(alpha) Tx(a) Rz(theta) Tz(d)
        return (a, -d * math.sin(alpha), d * math.cos(alpha))
    return (a * math.cos(theta), a * math.sin(theta), d)  # Rz(theta) Tz(d) Tx(a) Rx(alpha)


def _conditions(args: argparse.Namespace, model: RobotModel, meas: Any) -> Conditions:
    """Stated conditions (``--conditions``) plus those read from the data."""
    import numpy as np

    from robacc.assessment.result import Conditions
    from robacc.io.conditions import read_conditions

    stated: dict[str, Any] = {}
    u = None
    src = getattr(args, "conditions", None)
    if src:
        stated, u = read_conditions(src)
    temp = None
    t = getattr(meas, "temperature_c", None)
    if t is not None and np.isfinite(t).any():
        temp = (float(np.nanmin(t)), float(np.nanmax(t)))
    elif isinstance(stated.get("temperature_c"), int | float):
        temp = (float(stated["temperature_c"]), float(stated["temperature_c"]))
    return Conditions(
        stated=stated,
        instrument_u=u,
        temperature_c=temp,
        probe_flange=_probe_offset(model),
        source=str(src) if src else None,
    )


def _inputs(args: argparse.Namespace) -> list[Path]:
    """Every input file of this run, for the provenance (model, data, calibration, conditions)."""
    files: list[Path] = []
    robot = getattr(args, "robot", None)
    if robot and Path(robot).is_file():
        files.append(Path(robot))
    for opt in ("poses", "measurements", "fiducials", "conditions"):
        v = getattr(args, opt, None)
        if v:
            files.append(Path(v))
    cal = getattr(args, "calibration", None)
    if cal:
        files += [Path(cal) / "model.toml", Path(cal) / "calibration.json"]
    return files


def _provenance(files: list[Path]) -> Any:
    import shlex
    import sys
    from datetime import UTC, datetime

    from robacc._version import __version__
    from robacc.assessment.result import Provenance
    from robacc.io.conditions import sha256_file

    return Provenance(
        robacc_version=__version__,
        date_utc=datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        command="robacc " + shlex.join(sys.argv[1:]),
        inputs=tuple((str(f), sha256_file(f)) for f in files if f.is_file()),
    )


def _assess_ipa(
    args: argparse.Namespace, model: RobotModel, predictor: Any
) -> tuple[Any, list[Path]]:
    from robacc.assessment.cube_series import assess_cube_series, probe_model
    from robacc.io import ipa_series_dir, read_ipa_series

    series = read_ipa_series(ipa_series_dir(args.ipa, args.series))
    if predictor is None and not Path(args.robot).is_file():
        # a built-in model's tool row is its planning TCP; the tracker sees the T-Mac probe
        model = probe_model(model)
    method = "registration" if args.method == "joint" and not args.method_given else args.method
    cond = _conditions(args, model, series)
    result = assess_cube_series(model, series, method=method, predictor=predictor, conditions=cond)
    if getattr(predictor, "residual", None) is not None:
        from robacc.assessment.cube_series import cube_dataset

        poses, _, _ = cube_dataset(model, series)
        args.residual_joints = (poses.points, poses.q)
    return result, [Path(str(series.source))]


def _assess_files(args: argparse.Namespace, model: RobotModel, predictor: Any) -> tuple[Any, Any]:
    """The CSV route: read, screen and gate (helper D's hooks), assess."""
    from robacc.assessment.methods import assess
    from robacc.assessment.plausibility import gate_assessment
    from robacc.io import read_measurements, read_poses

    if not (args.poses and args.measurements):
        raise RobaccError("expected --poses and --measurements (or --ipa DIR --series X)")
    poses = read_poses(Path(args.poses), n_joints=model.n_joints, limits=model.joint_limits)
    meas = read_measurements(Path(args.measurements))
    fiducials = None
    if getattr(args, "fiducials", None):
        from robacc.io.fiducials import read_fiducials

        fiducials = read_fiducials(Path(args.fiducials))
    # ---- gates before the fit: outlier screening and campaign plausibility
    meas, gate = gate_assessment(
        model,
        poses,
        meas,
        poses_source=str(args.poses),
        keep_outliers=bool(getattr(args, "keep_outliers", False)),
        accept=bool(getattr(args, "accept_implausible", False)),
        calibrated=predictor is not None or _is_calibrated_model_file(args.robot),
    )
    result = assess(
        model,
        poses,
        meas,
        method=args.method,
        n_iter=args.iterations,
        poses_source=str(args.poses),
        fiducials=fiducials,
        plane_z=float(getattr(args, "plane_z_mm", 0.0)) * 1e-3,
        predictor=predictor,
        conditions=_conditions(args, model, meas),
    )
    args.residual_joints = (poses.points, poses.q)
    return result, gate


def _add_residual(doc: dict[str, Any], predictor: Any, args: argparse.Namespace) -> None:
    """Per pose the hybrid predictor's predicted std and coverage (report.json, report.md)."""
    if getattr(predictor, "residual", None) is None:
        return
    from robacc.report.json import add_residual_columns

    points, q = args.residual_joints
    pred = predictor.residual_at(q)
    add_residual_columns(doc, points, pred.std_3d, pred.applied, predictor.residual.summary())


def render_outputs(doc: dict[str, Any], *, html: bool, verbose: bool = False) -> dict[str, str]:
    """Every output file's text by name, rendered in memory (nothing written)."""
    from robacc.report.json import report_json
    from robacc.report.markdown import report_markdown

    pending = None
    if html:
        # the page's figures render in a forked child on the other core meanwhile; it sees the
        # document as it is now, and the JSON and Markdown renderers do not change it
        from robacc.report.html import start_report_html

        pending = start_report_html(doc)
    texts = {"report.json": report_json(doc), "report.md": report_markdown(doc)}
    if pending is not None:
        texts["report.html"] = pending()
    return texts


def summary_lines(doc: dict[str, Any]) -> list[str]:
    """The few lines ``assess`` prints: method, registration RMS, max/mean AP and RP."""
    from robacc.report.markdown import summary_rows

    return [f"{doc['robot']}"] + [f"  {k}: {v}" for k, v in summary_rows(doc)]


def run_assess(args: argparse.Namespace, say: Callable[[str], None]) -> int:
    """The CLI command."""
    import dataclasses

    from robacc.assessment.plausibility import finish_assessment
    from robacc.io.atomic import check_output_dir, write_text_atomic
    from robacc.io.model_file import load_model
    from robacc.report.json import report_document

    if not 1 <= int(args.iterations) <= MAX_ITERATIONS:
        raise RobaccError(f"--iterations: expected 1..{MAX_ITERATIONS}, got {args.iterations}")
    predictor = None
    if getattr(args, "calibration", None):
        predictor = _calibrated(args)
        model = predictor.model
    elif not getattr(args, "robot", None):
        raise RobaccError("expected --robot R (a built-in name or model file) or --calibration DIR")
    else:
        model = load_model(args.robot)
    out = Path(args.output)
    check_output_dir(out)
    gate = None
    if getattr(args, "ipa", None):
        result, data_files = _assess_ipa(args, model, predictor)
    else:
        result, gate = _assess_files(args, model, predictor)
        data_files = []
    result = dataclasses.replace(result, provenance=_provenance(_inputs(args) + data_files))
    doc: dict[str, Any] = report_document(result)
    _add_residual(doc, predictor, args)
    # ---- gates after the fit (plausibility of the result; records screening and overrides)
    finish_assessment(doc, model, gate, accept=bool(getattr(args, "accept_implausible", False)))
    texts = render_outputs(doc, html=not getattr(args, "no_html", False))
    check_output_dir(out)
    for name, text in texts.items():
        write_text_atomic(out / name, text)
    if getattr(args, "verbose", False):
        say(texts["report.md"])
    else:
        for line in summary_lines(doc):
            say(line)
    say("wrote " + ", ".join(str(out / n) for n in texts))
    return 0


def register(sub: Any) -> None:
    """Add the command's parser to ``sub`` (argparse subparsers)."""
    s = sub.add_parser("assess", help="register, estimate and report positioning errors")
    s.add_argument(
        "--robot",
        help="built-in model name or model file (TOML); optional with --calibration, which "
        "brings its own (given, it must be DIR/model.toml or a model of the same name)",
    )
    s.add_argument(
        "--calibration",
        metavar="DIR",
        help="assess with the full calibrated predictor of `robacc calibrate -o DIR` (model.toml "
        "plus the joint terms and mounting tilt of calibration.json); --method registration only",
    )
    s.add_argument(
        "--no-residual",
        action="store_true",
        help="with --calibration: ignore DIR/residual_model.npz (robacc calibrate --residual "
        "kernel) and assess the physics alone (default: physics plus the residual model where it "
        "covers a pose, and its predicted std per pose in the report)",
    )
    s.add_argument("--poses", help="Poses CSV (commanded poses with joints)")
    s.add_argument("--measurements", help="Measurements CSV (tracker shots)")
    s.add_argument(
        "--ipa", metavar="DIR", help="assess an IPA cube series instead (only Series_D holds cubes)"
    )
    s.add_argument("--series", default="D", help="IPA series letter (default: %(default)s)")
    s.add_argument(
        "--method",
        choices=("joint", "registration", "full", "cpa", "paper"),
        default=None,
        help="joint: base + joint offsets (default); registration: base only (default for --ipa "
        "and --calibration); full: every identifiable DH deviation; cpa: base from circle-point "
        "analysis of joints 1 and 2 (J1_*/J2_* poses); paper: the paper's 2-stage iteration",
    )
    s.add_argument(
        "--iterations",
        type=int,
        default=1000,
        help=f"iterations of --method paper (1..{MAX_ITERATIONS}; default: %(default)s)",
    )
    s.add_argument(
        "--fiducials",
        metavar="CSV",
        help="base coordinates of fiducials measured in --measurements (point,x_mm,y_mm,z_mm)",
    )
    s.add_argument(
        "--plane-z-mm",
        type=float,
        default=0.0,
        help="height of the mounting plane (shots BP_*) in the base frame (default: %(default)s)",
    )
    s.add_argument(
        "--conditions",
        metavar="TOML",
        help="test conditions for the report: robot_serial, instrument, instrument_u_mm "
        "(standard uncertainty, enters U(AP)), load_kg, speed_pct, dwell_s, operator, ...",
    )
    s.add_argument("--no-html", action="store_true", help="skip report.html")
    s.add_argument(
        "--accept-implausible",
        action="store_true",
        help="write the report even when the plausibility gates fail (the report says so)",
    )
    s.add_argument(
        "--keep-outliers",
        action="store_true",
        help="keep the shots the outlier screening flags (they are listed either way)",
    )
    s.add_argument(
        "-v", "--verbose", action="store_true", help="print the whole report, not the summary"
    )
    s.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="DIR",
        help="output directory for report.json/md/html",
    )
    s.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from robacc.cli.assess import run_assess

    args.method_given = args.method is not None
    if args.method is None:
        # with --calibration only the base is fitted: registration is the one method there
        args.method = "registration" if getattr(args, "calibration", None) else "joint"
    return run_assess(args, say)


def _is_calibrated_model_file(robot: object) -> bool:
    """``--robot DIR/model.toml`` written by ``robacc calibrate`` (a calibration.json beside it).

    Its FK differs from the model that planned the poses by the calibration itself (mm), so the
    poses' Cartesian columns are held to the accuracy class instead of the planner's 1 mm.
    """
    path = Path(str(robot)) if robot else None
    return bool(path and path.suffix == ".toml" and (path.parent / "calibration.json").is_file())
