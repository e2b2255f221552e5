"""``robacc calibrate``: kinematic calibration from joint/measurement pairs."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    FloatArray = NDArray[np.float64]


from robacc.cli._common import say
from robacc.errors import EstimationError, RobaccError


def _letters(text: str) -> list[str]:
    return [t.strip() for t in str(text).split(",") if t.strip()]


class _Input:
    """The series of a ``calibrate`` run: ``series[name] = (q [rad], p_tracker [m], R or None)``.

    A plain class, not a dataclass: this module is imported for every ``robacc --help``, and
    ``dataclasses`` alone costs about 15 ms of start-up.
    """

    __slots__ = ("probe0", "series", "sources", "test", "train", "unused")

    def __init__(
        self,
        *,
        series: dict[str, tuple[FloatArray, FloatArray, FloatArray | None]],
        sources: dict[str, str],
        train: list[str],
        test: list[str],
        probe0: FloatArray,
        unused: list[str] | None = None,
    ) -> None:
        self.series = series
        self.sources = sources
        self.train = train
        self.test = test
        self.probe0 = probe0
        self.unused = [] if unused is None else unused

    def pairs(self, name: str) -> tuple[str, FloatArray, FloatArray]:
        q, p, _ = self.series[name]
        return (name, q, p)

    def named(self, exc: EstimationError, names: Sequence[str]) -> EstimationError:
        """The error with the files of ``names`` in front."""
        where = ", ".join(dict.fromkeys(self.sources.get(k, k) for k in names))
        return EstimationError(f"{where}: {exc}")


def _read_own(args: Any, model: Any) -> _Input:
    """``--data FILE ...``: joint/measurement pairs of one's own (:mod:`robacc.io.calibration_data`)."""
    from robacc.io.calibration_data import read_calibration_data, split_calibration_data
    from robacc.kinematics.chain import fk_tool

    own = read_calibration_data(args.data, n_joints=model.n_joints, limits=model.joint_limits)
    tr_s, te_s = split_calibration_data(own, train=args.train, test=args.test)
    used = {c.source for c in (*tr_s, *te_s)}
    return _Input(
        series={c.name: (c.q, c.p_tracker, c.R_tracker) for c in (*tr_s, *te_s)},
        sources={c.name: c.source for c in (*tr_s, *te_s)},
        train=[c.name for c in tr_s],
        test=[c.name for c in te_s],
        # the model's tool row is the start of the probe (the tracked point on the flange)
        probe0=fk_tool(model)[:3, 3],
        unused=[v.source for v in own.values() if v.source not in used],
    )


def _read_ipa(args: Any) -> _Input:
    """``--ipa DIR --train A,B,C --test D``: series of the IPA data set by letter."""
    from robacc.errors import DataFileError
    from robacc.io.ipa import ipa_series_dir, read_ipa_series

    if not getattr(args, "ipa", None):
        raise DataFileError("expected --data FILE ... or --ipa DIR (the IPA data set folder)")
    train_l, test_l = _letters(args.train or ""), _letters(args.test or "")
    if not train_l:
        raise DataFileError("expected --train with at least one series letter, e.g. A,B,C")
    if not test_l and getattr(args, "holdout_groups", None) is None:
        raise DataFileError(
            "expected --test with at least one series letter, e.g. D (or --holdout-groups F "
            "to hold out pose groups within the training series)"
        )
    ipa = {k: read_ipa_series(ipa_series_dir(args.ipa, k)) for k in dict.fromkeys(train_l + test_l)}
    return _Input(
        series={k: (v.q, v.p_tracker, v.R_tracker) for k, v in ipa.items()},
        sources={k: str(ipa_series_dir(args.ipa, k)) for k in ipa},
        train=train_l,
        test=test_l,
        probe0=_start_probe([ipa[k] for k in train_l]),
    )


def _start_probe(series: Any) -> FloatArray:
    """The probe's start value [m]: the first training series' hand-eye translation that has one.

    Series B and C of the IPA set ship only a rotation (``Trafo_TM_F_init_calib.txt``); starting
    the probe at the flange origin, 93 mm off, made the nominal rigid fit of the plausibility gate
    leave 16 mm and refuse an honest campaign (fold B,C,D -> A). Without any translation the T-Mac's
    measured offset (``TMAC_PROBE_M``) is the start.
    """
    import numpy as np

    from robacc.assessment.cube_series import TMAC_PROBE_M

    for s in series:
        p = np.asarray(s.T_flange_probe_init[:3, 3], dtype=float)
        if np.linalg.norm(p) > 1e-3:
            return p
    return np.asarray(TMAC_PROBE_M, dtype=float)


def _rotations(args: Any, inp: _Input) -> tuple[float, dict[str, FloatArray] | None]:
    """``--orientation-scale M``: (M, the training series' measured orientations) or (0, None).

    T-Mac orientations only when asked (e.g. 0.3): they make the wrist identifiable, but on top of
    the base tilt they do not lower the held-out RMS on every fold.
    """
    from robacc.errors import DataFileError

    scale = getattr(args, "orientation_scale", None)
    scale = 0.0 if scale is None else float(scale)
    if not (math.isfinite(scale) and scale >= 0):
        raise RobaccError(f"expected --orientation-scale >= 0 [m/rad], got {scale!r}")
    if scale == 0:
        return scale, None
    missing = [k for k in inp.train if inp.series[k][2] is None]
    if missing:
        raise DataFileError(
            "--orientation-scale needs measured orientations (rx_deg, ry_deg, rz_deg), "
            f"none in series {missing[0]!r}",
            path=inp.sources.get(missing[0]),
        )
    return scale, {k: R for k in inp.train if (R := inp.series[k][2]) is not None}


def _check_outputs(args: Any) -> None:
    """Before the fit: a bad output path must not cost the work, nor change anything."""
    if getattr(args, "output", None):
        from robacc.io.atomic import check_output_dir, check_output_file

        check_output_dir(Path(args.output))
        check_output_file(Path(args.output) / "model.toml")
        check_output_file(Path(args.output) / "calibration.json")
        if getattr(args, "residual", None):
            check_output_file(Path(args.output) / "residual_model.npz")


def _fit(args: Any, model: Any, inp: _Input) -> Any:
    """The calibration of the training series with the options of ``args``."""
    from robacc.estimation.calibration import calibrate

    try:
        return calibrate(model, [inp.pairs(k) for k in inp.train], **_options(args, inp))
    except EstimationError as exc:
        raise inp.named(exc, inp.train) from None


PARALLEL_AXES_DEFAULT = True
"""Whether ``calibrate`` fits Hayati's parallel-axis beta without ``--parallel-axes`` /
``--no-parallel-axes``: on by default since it lowered every leave-one-series-out fold of the
IPA data (A 0.473 -> 0.462, B 0.427 -> 0.420, C 0.490 -> 0.487, D 0.436 -> 0.433 mm) and the
within-series hold-out (pooled 0.436 -> 0.434 mm); the rows are chosen from the model (none for
a robot without nominally parallel consecutive axes, which then calibrates as before)."""


def _parallel_axes(args: Any) -> bool:
    value = getattr(args, "parallel_axes", None)
    return PARALLEL_AXES_DEFAULT if value is None else bool(value)


def _options(args: Any, inp: _Input) -> dict[str, Any]:
    """The keyword options of :func:`calibrate` that ``args`` asks for."""
    from robacc.estimation.calibration import ORIENTATION_SCALE

    scale, rotations = _rotations(args, inp)
    compliance = bool(args.compliance)
    return {
        "compliance": compliance,
        "harmonics": [int(j) for j in _letters(getattr(args, "harmonics", None) or "")],
        "probe0": inp.probe0,
        "rotations": rotations,
        "orientation_scale": scale if scale > 0 else ORIENTATION_SCALE,
        # the mounting tilt comes with the gravity compliance (lower held-out RMS on every
        # leave-one-out fold of the IPA data without beta; with beta on B and C, not on A and D:
        # A 0.462/0.457, B 0.420/0.433, C 0.487/0.501, D 0.433/0.429 mm with/without the tilt);
        # --no-base-tilt leaves it out
        "base_tilt": compliance and bool(getattr(args, "base_tilt", True)),
        "parallel_axes": _parallel_axes(args),
    }


def _parallel_line(args: Any, model: Any, result: Any) -> str | None:
    """What ``--parallel-axes`` fitted, or that the robot has no nominally parallel axes."""
    from robacc.kinematics.predictor import parallel_rows

    if not _parallel_axes(args):
        return None
    if not parallel_rows(model):
        return (
            f"parallel-axis beta: {model.name} has no nominally parallel consecutive joint axes "
            "(none fitted)"
        )
    assert result.beta is not None
    return "parallel-axis beta (rows with nominally parallel axes, Hayati): " + ", ".join(
        f"beta{i} {b * 1e3:+.3f} +- {result.std_errors.get(f'beta{i}', float('nan')) * 1e3:.3f} mrad"
        for i, b in result.beta.items()
    )


def _validate(result: Any, inp: _Input) -> tuple[dict[str, Any], dict[str, Any]]:
    """Held-out statistics of the full predictor and, with deflection terms, of model.toml alone
    (the model file cannot carry them: say what the file alone predicts)."""
    from robacc.estimation.calibration import nominal_result, validate

    validation = {}
    for k in inp.test:
        try:
            validation[k] = validate(result, inp.pairs(k))
        except EstimationError as exc:
            raise inp.named(exc, [k]) from None
    model_only: dict[str, Any] = {}
    if result.compliance is not None or result.base_tilt is not None or result.beta:
        geometric = nominal_result(result.model, result.probe)
        model_only = {k: validate(geometric, inp.pairs(k)) for k in inp.test}
    return validation, model_only


def _summary(
    result: Any, inp: _Input, validation: Mapping[str, Any], model_only: Mapping[str, Any]
) -> list[str]:
    """The lines ``calibrate`` prints."""
    lines = [f"calibrated {result.model.name} on {','.join(inp.train)}: {result.message}"]
    if inp.unused:
        lines.append(f"not used (in neither --train nor --test): {', '.join(inp.unused)}")
    lines.append(f"dropped as redundant: {', '.join(result.dropped) or 'none'}")
    lines.append(f"condition number {result.condition_number:.3g}")
    if result.orientation_rms_deg:
        lines.append(
            "orientation residual RMS: "
            + ", ".join(f"{k} {v * 1e3:.1f} mdeg" for k, v in result.orientation_rms_deg.items())
        )
    lines.append(format_table(result.train, validation))
    if model_only:
        lines.append(
            "model.toml's DH rows alone (without the deflection terms, tilt and beta) on the test "
            "series: " + ", ".join(f"{k} {v['rms_mm']:.3f} mm RMS" for k, v in model_only.items())
        )
    return lines


def cli_calibrate(args: Any, say: Callable[[str], None]) -> int:
    """``robacc calibrate --robot R (--data FILE ... | --ipa DIR) --train A,B,C --test D
    [--compliance] [--no-base-tilt] [--harmonics J,...] [--orientation-scale M] -o OUTDIR``.

    ``--data`` files are joint/measurement pairs of one's own, one file per tracker set-up
    (:mod:`robacc.io.calibration_data`, which also explains the default train/test split);
    ``--ipa`` reads the IPA data set's series by letter.

    ``--compliance`` estimates the gravity compliance of joints 2, 3 and the tilt of the mounting
    (``base_tilt`` of :func:`calibrate`) unless ``--no-base-tilt``. ``--orientation-scale`` [m/rad]
    adds the T-Mac orientation residuals with that weight (0, the default, fits positions only;
    :data:`ORIENTATION_SCALE` is the noise ratio). ``--parallel-axes`` adds Hayati's beta of the
    rows with nominally parallel axes (:data:`PARALLEL_AXES_DEFAULT` without the flag).

    Protocols: ``--test`` series are held out whole (leave-series-out: only their base re-fitted);
    ``--holdout-groups F [--seed N]`` also runs the within-series hold-out of a fraction of the
    pose groups of every training series (:mod:`robacc.estimation.protocols`); with
    ``--residual kernel`` the residual model is fitted on the training part of that split too
    (settings from it only, its gate cross-validated over its pose groups, drawn from seed + 1)
    and judged on the held-out groups beside the physics. Both protocols are printed with the
    repeatability floor of every series and recorded in calibration.json ``protocols``.
    """
    from robacc.io.calibration_file import write_calibration
    from robacc.io.model_file import load_model

    model = load_model(args.robot)
    if getattr(args, "data", None) and getattr(args, "ipa", None):
        raise RobaccError("expected either --data FILE ... or --ipa DIR, not both")
    inp = _read_own(args, model) if getattr(args, "data", None) else _read_ipa(args)
    # plausibility gate before the fit: units, mirrored axes, robot model (robacc.assessment.plausibility)
    from robacc.assessment.plausibility import check_calibration, check_calibration_data

    accept = bool(getattr(args, "accept_implausible", False))
    plaus = check_calibration_data(
        model,
        {k: (inp.series[k][0], inp.series[k][1]) for k in dict.fromkeys(inp.train + inp.test)},
        probe=inp.probe0,
        sources=inp.sources,
    ).enforce(accept=accept)
    _rotations(args, inp)  # bad options and missing orientations fail before anything else
    fraction = _holdout_fraction(args)
    _check_outputs(args)
    result = _fit(args, model, inp)
    # and after it: deviations within physical bounds, finite, a plausible residual
    plaus = plaus + check_calibration(
        model, result.parameters, result.train, result.std_errors
    ).enforce(accept=accept)
    if plaus.findings:
        import dataclasses

        result = dataclasses.replace(result, message=f"{result.message}; {plaus.note()}")
    validation, model_only = _validate(result, inp)
    for line in _summary(result, inp, validation, model_only):
        say(line)
    parallel = _parallel_line(args, model, result)
    if parallel:
        say(parallel)
    protocols = _protocols(args, model, inp, fraction, validation)
    for line in _protocol_lines(protocols):
        say(line)
    residual = _fit_residual(args, result, inp, say) if getattr(args, "residual", None) else None
    if getattr(args, "output", None):
        for path in write_calibration(
            result, validation, args.output, model_only=model_only, protocols=protocols
        ):
            say(f"wrote {path}")
        if residual is not None:
            say(f"wrote {_write_residual(Path(args.output), *residual)}")
    return 0


def _fit_residual(
    args: Any, result: Any, inp: _Input, say: Callable[[str], None]
) -> tuple[Any, dict[str, Any]]:
    """``--residual kernel``: the residual model (:mod:`robacc.estimation.residual_model`) on the
    training series after the physics, and its held-out statistics (the test bases re-fitted)."""
    from robacc.estimation.residual_model import fit_on_calibration, validate_hybrid

    try:
        hm = fit_on_calibration(
            result, [inp.pairs(k) for k in inp.train], cv=getattr(args, "residual_cv", "auto")
        )
        test = {k: validate_hybrid(result, hm, inp.pairs(k)) for k in inp.test}
    except EstimationError as exc:
        raise inp.named(exc, inp.train) from None
    say(
        f"residual model (coverage gate {hm.min_coverage:g} by cross-validation over "
        f"{hm.cv['over']} of the training data): "
        + ", ".join(
            f"{k} {v['rms_mm']:.3f} mm RMS ({100 * v['applied_fraction']:.0f} % corrected, "
            f"predicted std {v['predicted_std_rms_mm']:.3f} mm)"
            for k, v in test.items()
        )
    )
    return hm, test


def _write_residual(out: Path, hm: Any, test: dict[str, Any]) -> Path:
    """``OUT/residual_model.npz`` and the ``residual_model`` section of ``OUT/calibration.json``."""
    import io
    import json

    import numpy as np

    from robacc.io.atomic import write_bytes_atomic, write_text_atomic

    buf = io.BytesIO()
    np.savez(buf, **hm.to_arrays())
    path = out / "residual_model.npz"
    write_bytes_atomic(path, buf.getvalue())
    doc_path = out / "calibration.json"
    doc = json.loads(doc_path.read_text(encoding="utf-8"))
    doc["residual_model"] = {
        **hm.summary(),
        "file": path.name,
        "applies": "p_base = predictor(q) + correction(q) where coverage(q) > min_coverage",
        "test": test,
    }
    write_text_atomic(doc_path, json.dumps(doc, indent=2, allow_nan=True) + "\n")
    return path


def _holdout_fraction(args: Any) -> float | None:
    """``--holdout-groups F`` checked (0 < F < 1), or None."""
    f = getattr(args, "holdout_groups", None)
    if f is None:
        return None
    f = float(f)
    if not (math.isfinite(f) and 0.0 < f < 1.0):
        raise RobaccError(f"expected --holdout-groups between 0 and 1 (e.g. 0.2), got {f!r}")
    return f


def _protocols(
    args: Any, model: Any, inp: _Input, fraction: float | None, validation: Mapping[str, Any]
) -> dict[str, Any]:
    """The protocol of every held-out number (``calibration.json`` protocols): leave-series-out
    on ``--test``, the within-series hold-out with ``--holdout-groups``, and the repeatability
    floor of every series."""
    import numpy as np

    from robacc.estimation.protocols import repeatability_floors, within_series_holdout

    names = list(dict.fromkeys(inp.train + inp.test))
    out: dict[str, Any] = {
        "repeatability_floor": repeatability_floors([inp.pairs(k) for k in names]),
    }
    if validation:
        out["leave_series_out"] = {
            "protocol": "calibrated on the training series (all their rows); on each test "
            "series only its rigid base is re-fitted (Kabsch)",
            "train": list(inp.train),
            "test": {k: {"rms_mm": v["rms_mm"], "n": v["n"]} for k, v in validation.items()},
        }
    if fraction is not None:
        seed = int(getattr(args, "seed", 0) or 0)
        options = _options(args, inp)
        try:
            hold = within_series_holdout(
                model,
                [inp.pairs(k) for k in inp.train],
                fraction=fraction,
                rng=np.random.default_rng(seed),
                seed=seed,
                # the residual model's subsets and folds from the next seed (as
                # benchmarks/experiments/residual_protocols.py draws them)
                residual={"rng": np.random.default_rng(seed + 1)}
                if getattr(args, "residual", None)
                else None,
                **options,
            )
        except EstimationError as exc:
            raise inp.named(exc, inp.train) from None
        out["within_series"] = hold.document()
    return out


def _protocol_lines(protocols: Mapping[str, Any]) -> list[str]:
    """The within-series table and the repeatability floors, as ``calibrate`` prints them."""
    from robacc.estimation.protocols import format_floor

    lines = []
    within = protocols.get("within_series")
    loso = protocols.get("leave_series_out")
    if within:
        lines.append(
            f"within-series hold-out ({100 * within['fraction']:g} % of the pose groups of every "
            f"training series held out, seed {within['seed']}; calibrated on the rest):"
        )
        lines.extend(_within_rows(within))
    if loso:
        lines.append(
            "leave-series-out (train "
            + ",".join(loso["train"])
            + "; base re-fitted): "
            + ", ".join(f"{k} {v['rms_mm']:.3f} mm" for k, v in loso["test"].items())
        )
    floors = protocols.get("repeatability_floor", {})
    if floors and (within or loso):
        lines.append(
            "repeatability floor (3-D scatter of revisited poses): "
            + ", ".join(f"{k} {format_floor(v)}" for k, v in floors.items())
        )
    return lines


def _within_rows(within: Mapping[str, Any]) -> list[str]:
    """The rows of the within-series table: held-out RMS of the physics and, with
    ``--residual``, of physics + residual model (its share of corrected rows, its predicted std)."""
    g, hyb = within["groups"], within.get("residual_model")
    head = f"  {'series':6s} {'groups':>11s} {'n test':>7s} {'physics':>8s}"
    if hyb:
        head += f" {'+residual':>9s} {'corrected':>9s} {'pred.std':>8s}"
    lines = [head + " [mm]"]
    for k, v in within["test"].items():
        held = f"{g[k]['held_out']}/{g[k]['total']}"
        row = f"  {k:6s} {held:>11s} {v['n']:7d} {v['rms_mm']:8.3f}"
        if hyb:
            row += (
                f" {hyb['test'][k]['rms_mm']:9.3f} {100 * hyb['applied_fraction'][k]:8.1f}%"
                f" {hyb['predicted_std_rms_mm'][k]:8.3f}"
            )
        lines.append(row)
    pooled = (
        f"  {'pooled':6s} {'':>11s} {within['pooled']['n']:7d} {within['pooled']['rms_mm']:8.3f}"
    )
    if hyb:
        pooled += f" {hyb['pooled']['rms_mm']:9.3f}"
        lines.append(pooled)
        lines.append(
            f"  residual model fitted on the training rows of the split (coverage gate "
            f"{hyb['min_coverage']:g} by cross-validation over their pose groups)"
        )
    else:
        lines.append(pooled)
    return lines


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


def register(sub: Any) -> None:
    """Add the command's parser to ``sub`` (argparse subparsers)."""
    s = sub.add_parser(
        "calibrate", help="identify DH parameters, probe and base; validate held out"
    )
    s.add_argument(
        "--robot", required=True, help="built-in model name (robacc robots) or model file (TOML)"
    )
    s.add_argument(
        "--data",
        action="append",
        metavar="FILE",
        help="Measurements CSV with joint columns, one per tracker set-up (repeatable)",
    )
    s.add_argument("--ipa", metavar="DIR", help="the IPA data set folder")
    s.add_argument(
        "--train",
        help="training series: IPA letters (A,B,C) or --data file stems (default: the rest)",
    )
    s.add_argument(
        "--test",
        help="held-out series, e.g. D; with one --data file and no --test every 5th pose is held out",
    )
    s.add_argument(
        "--compliance",
        action="store_true",
        help="gravity compliance of joints 2, 3 and the tilt of the mounting",
    )
    s.add_argument(
        "--no-base-tilt",
        dest="base_tilt",
        action="store_false",
        help="with --compliance: leave out the mounting tilt under the arm's gravity moment",
    )
    s.add_argument(
        "--orientation-scale",
        type=float,
        default=0.0,
        metavar="M",
        help="also fit the T-Mac orientations, weighted M [m/rad] against positions "
        "(0.3 = their noise ratio); 0 = positions only (default)",
    )
    s.add_argument(
        "--harmonics",
        metavar="J,...",
        help="also a first-harmonic angle error (a sin q + b cos q) of these joints, e.g. 1",
    )
    s.add_argument(
        "--parallel-axes",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="also fit Hayati's parallel-axis beta (a tilt about the link's y axis) of every row "
        "whose consecutive joint axes are nominally parallel (UR10: rows 2, 3), chosen "
        "automatically; carried by model.toml and calibration.json"
        + (" (default)" if PARALLEL_AXES_DEFAULT else " (default: off)"),
    )
    s.add_argument(
        "--holdout-groups",
        type=float,
        metavar="F",
        help="also the within-series protocol: hold out a random fraction F (e.g. 0.2) of the "
        "pose groups of every training series, calibrate on the rest, print the held-out RMS "
        "per series and pooled beside --test (recorded in calibration.json protocols); "
        "--test may then be left out",
    )
    s.add_argument(
        "--seed",
        type=int,
        default=0,
        metavar="N",
        help="seed of the --holdout-groups split (default 0)",
    )
    s.add_argument(
        "--residual",
        choices=["kernel"],
        help="also fit a residual model over joint space after the physics (kernel: a Gaussian "
        "process with a per-target std; it corrects only where the training data cover): "
        "OUT/residual_model.npz and calibration.json residual_model",
    )
    s.add_argument(
        "--residual-cv",
        choices=["auto", "series", "poses"],
        default="auto",
        help="what the residual model's coverage gate is cross-validated over: series (for new "
        "set-ups or regions), poses (new poses among the measured ones); auto = series with two "
        "or more training series",
    )
    s.add_argument(
        "--accept-implausible",
        action="store_true",
        help="write the calibration even when the plausibility gates fail (its message says so)",
    )
    s.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="DIR",
        help="output directory for model.toml and calibration.json",
    )
    s.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from robacc.cli.calibrate import cli_calibrate

    return int(cli_calibrate(args, say))
