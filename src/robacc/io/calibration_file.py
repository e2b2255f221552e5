"""calibration.json and model.toml of ``robacc calibrate``: writing them, and reading them back as a predictor."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from robacc.estimation.calibration import (
    CalibrationResult,
)
from robacc.kinematics.model import RobotModel
from robacc.kinematics.predictor import (
    GRAVITY,
    JointTerms,
    Predictor,
    gravity_moments,
    parameters_with_units,
    term_basis,
)


def _stats_only(stats: Mapping[str, Any]) -> dict[str, Any]:
    return {k: stats[k] for k in ("n", "mean_mm", "rms_mm", "p95_mm", "max_mm")}


PREDICTOR_FORMAT = 1
"""Version of the ``predictor`` section of ``calibration.json`` (:func:`predictor_document`)
without parallel-axis parameters."""

PREDICTOR_FORMAT_BETA = 2
"""Version of a ``predictor`` section with Hayati's parallel-axis ``beta`` (``parallel_axes``):
written only then, so that a robacc that cannot evaluate beta refuses the file instead of
predicting without it; files without beta stay format 1 and read everywhere."""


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
    doc: dict[str, Any] = {
        "format": PREDICTOR_FORMAT_BETA if predictor.beta else PREDICTOR_FORMAT,
        "units": "SI: lengths m, angles rad, masses kg, gravity m/s^2; coefficients in their unit",
        "formula": (
            "p_base = R(t_x M_x(q), t_y M_y(q), 0) FK_model.toml(q + sum_i coefficient_i "
            "basis_i(q) e_joint_i) (robacc.kinematics.predictor.Predictor.predict_base); basis: the gravity "
            "torque about the joint [N m] or sin/cos of its angle; M: the arm's gravity moment "
            "about the base x, y axes [N m]; torques and moments from the nominal model"
            + (
                "; FK with Ry(beta_i) after DH row i for the rows of parallel_axes "
                "(robacc.kinematics.predictor.chain_with_beta)"
                if predictor.beta
                else ""
            )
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
    if predictor.beta:
        # also in model.toml (beta of the joint tables): load_calibration checks they agree
        doc["parallel_axes"] = [
            {"row": int(i), "beta_rad": float(b)} for i, b in predictor.beta.items()
        ]
    return doc


def calibration_document(
    result: CalibrationResult,
    validation: Mapping[str, Mapping[str, Any]],
    *,
    protocols: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``calibration.json`` content (see docs/formats.md).

    ``protocols`` (JSON-ready: how every held-out number was obtained, and the within-series
    hold-out's results, :func:`robacc.estimation.protocols.holdout_document`) is recorded when
    given.
    """
    doc = {
        "robot": result.model.name,
        "train": {k: _stats_only(v) for k, v in result.train.items()},
        "test": {k: _stats_only(v) for k, v in validation.items()},
        "parameters": parameters_with_units(result.parameters),
        "std_errors": parameters_with_units(result.std_errors),
        "dropped": list(result.dropped),
        # what the data cannot see, how it was set and why (CalibrationResult.unobservable)
        "unobservable": [dict(u) for u in result.unobservable],
        "nearly_redundant": [list(g) for g in result.nearly_redundant],
        "condition_number": result.condition_number,
        "orientation_rms_deg": dict(result.orientation_rms_deg),
        "T_tracker_base": {k: v.tolist() for k, v in result.T_tracker_base.items()},
        "success": result.success,
        "message": result.message,
        "iterations": result.iterations,
        "predictor": predictor_document(result.predictor),
    }
    if protocols:
        doc["protocols"] = dict(protocols)
    return doc


def write_calibration(
    result: CalibrationResult,
    validation: Mapping[str, Mapping[str, Any]],
    out_dir: str | Path,
    *,
    model_only: Mapping[str, Mapping[str, Any]] | None = None,
    protocols: Mapping[str, Any] | None = None,
) -> list[Path]:
    """Write ``out_dir/model.toml`` and ``out_dir/calibration.json``; returns the paths.

    ``model_only`` (test statistics of the model file's DH rows alone, without the deflection
    terms, tilt and beta) and ``protocols`` (see :func:`calibration_document`) are recorded in the
    JSON when given. Parallel-axis ``beta`` goes into both files (model.toml: ``beta`` of the
    joint tables; calibration.json: ``predictor.parallel_axes``).
    """
    from robacc.io.atomic import check_output_dir, check_output_file, write_text_atomic
    from robacc.io.model_file import model_to_toml

    out = Path(out_dir)
    check_output_dir(out)
    model_path = out / "model.toml"
    json_path = out / "calibration.json"
    # both checked before either is written: the two files are read as a pair (load_calibration)
    check_output_file(model_path)
    check_output_file(json_path)
    out.mkdir(parents=True, exist_ok=True)
    model_text = model_to_toml(result.model, beta=result.beta)
    doc = calibration_document(result, validation, protocols=protocols)
    # ties the pair: an interrupted run, or a model.toml of another run, fails load_calibration
    doc["model_sha256"] = model_sha256(model_text)
    write_text_atomic(model_path, model_text)
    notes = []
    if result.compliance is not None or result.base_tilt is not None:
        extra = list(result.terms.names) + (
            ["tilt_x", "tilt_y"] if result.base_tilt is not None else []
        )
        notes.append(
            "model.toml holds the calibrated geometry and probe; the model-file format has no "
            f"joint deflection terms, so {', '.join(extra)} (in parameters) apply on "
            "top of it: 'predictor' holds them (robacc.io.calibration_file.load_calibration; "
            "robacc assess --calibration DIR)"
        )
    if result.beta:
        notes.append(
            "model.toml carries the parallel-axis beta of rows "
            + ", ".join(str(i) for i in result.beta)
            + " (beta of those joint tables; predictor.parallel_axes here): a reader of the DH "
            "rows alone (robacc --robot DIR/model.toml) does not evaluate it; "
            "load_calibration and --calibration DIR do"
        )
    if notes:
        doc["notes"] = notes
        if model_only:
            doc["test_model_file_only"] = {k: _stats_only(v) for k, v in model_only.items()}
    write_text_atomic(json_path, json.dumps(doc, indent=2, allow_nan=True) + "\n")
    return [model_path, json_path]


def model_sha256(text: str) -> str:
    """SHA-256 (hex) of a model file's text as written (UTF-8, BOM excluded)."""
    import hashlib

    return hashlib.sha256(text.encode("utf-8")).hexdigest()


MAX_CALIBRATION_BYTES = 64 << 20
"""Largest model.toml or calibration.json read by :func:`load_calibration` (64 MiB)."""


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
    from robacc.io.model_file import parse_model_beta

    d = Path(directory)
    if not d.is_dir():
        raise ModelFileError(
            "expected the output directory of robacc calibrate (model.toml, calibration.json), "
            "got no such directory",
            path=str(d),
        )
    model_path, json_path = d / "model.toml", d / "calibration.json"
    model_text, json_text = _read_calibration_texts(model_path, json_path)
    model, beta = parse_model_beta(model_text, source=str(model_path))
    src = str(json_path)
    doc = _calibration_json(json_text, model_text, model_path, src)
    pred = _predictor_section(doc, src)
    nj = _check_predictor_header(pred, model, model_path, src)
    _check_parallel_axes(pred, beta, model_path, src)
    rows = _nominal_rows(pred, nj, src)
    masses = _nominal_masses(pred, nj, src)
    _check_gravity(pred, src)
    joints, kinds, coef = _joint_terms(pred, nj, src)
    tilt = _base_tilt(pred, src)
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
        beta=beta,
        source=str(d),
    )
    _check_plausible(predictor, src)
    robot = doc.get("robot")
    if robot is not None and robot != model.name:
        raise ModelFileError(
            f"expected the robot of {model_path} ({model.name!r}), got {robot!r}: the two files "
            "come from different calibrations",
            path=src,
            key="robot",
        )
    return predictor


def _read_calibration_texts(model_path: Path, json_path: Path) -> tuple[str, str]:
    """The texts of model.toml and calibration.json (BOM dropped); each must exist and be small."""
    from robacc.errors import ModelFileError

    texts = []
    for p in (model_path, json_path):
        if not p.is_file():
            raise ModelFileError(
                "missing file (robacc calibrate -o DIR writes model.toml and calibration.json)",
                path=str(p),
            )
        try:
            if p.stat().st_size > MAX_CALIBRATION_BYTES:
                raise ModelFileError(
                    f"larger than the {MAX_CALIBRATION_BYTES >> 20} MiB accepted (a wrong file?)",
                    path=str(p),
                )
            texts.append(p.read_text(encoding="utf-8-sig"))
        except (OSError, UnicodeDecodeError) as exc:
            raise ModelFileError(f"cannot read: {exc}", path=str(p)) from None
    return texts[0], texts[1]


def _calibration_json(text: str, model_text: str, model_path: Path, src: str) -> dict[str, Any]:
    """calibration.json parsed: a JSON object whose ``model_sha256`` (if any) fits model.toml."""
    from robacc.errors import ModelFileError

    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"not valid JSON: {exc}", path=src) from None
    except RecursionError:
        raise ModelFileError("not valid JSON: nested too deeply", path=src) from None
    if not isinstance(doc, dict):
        raise ModelFileError(f"expected a JSON object, got {type(doc).__name__}", path=src)
    digest = doc.get("model_sha256")
    if digest is not None and digest != model_sha256(model_text):
        raise ModelFileError(
            f"does not belong to {model_path.name} beside it (model_sha256 differs: the files "
            "come from two runs, or one was edited); re-run robacc calibrate",
            path=src,
            key="model_sha256",
        )
    return doc


def _predictor_section(doc: dict[str, Any], src: str) -> dict[str, Any]:
    """The ``predictor`` object of calibration.json (missing: an older robacc wrote it)."""
    from robacc.errors import ModelFileError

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
    return pred


def _pred_get(pred: dict[str, Any], key: str, src: str) -> Any:
    """``pred[key]``, or a ModelFileError naming ``predictor.<key>`` when it is missing."""
    from robacc.errors import ModelFileError

    if key not in pred:
        raise ModelFileError("missing key", path=src, key=f"predictor.{key}")
    return pred[key]


def _check_predictor_header(
    pred: dict[str, Any], model: RobotModel, model_path: Path, src: str
) -> int:
    """Check format, joint count and convention against model.toml; returns the joint count."""
    from robacc.errors import ModelFileError

    fmt = _json_int(_pred_get(pred, "format", src), path=src, key="predictor.format")
    if fmt not in (PREDICTOR_FORMAT, PREDICTOR_FORMAT_BETA):
        raise ModelFileError(
            f"expected format {PREDICTOR_FORMAT} or {PREDICTOR_FORMAT_BETA}, got {fmt} (written "
            "by another robacc version; re-run robacc calibrate)",
            path=src,
            key="predictor.format",
        )
    nj = _json_int(_pred_get(pred, "n_joints", src), path=src, key="predictor.n_joints")
    if nj != model.n_joints:
        raise ModelFileError(
            f"expected {model.n_joints} (the joints of {model_path}), got {nj}",
            path=src,
            key="predictor.n_joints",
        )
    convention = _pred_get(pred, "convention", src)
    if convention != model.convention:
        raise ModelFileError(
            f"expected {model.convention!r} (the convention of {model_path}), got {convention!r}",
            path=src,
            key="predictor.convention",
        )
    return nj


def _check_parallel_axes(
    pred: dict[str, Any], beta: Mapping[int, float] | None, model_path: Path, src: str
) -> None:
    """``predictor.parallel_axes`` (format 2; absent in format 1) must be model.toml's beta."""
    from robacc.errors import ModelFileError

    key = "predictor.parallel_axes"
    listed: dict[int, float] = {}
    if pred.get("format") == PREDICTOR_FORMAT_BETA:
        doc = _pred_get(pred, "parallel_axes", src)
        if not isinstance(doc, list) or not doc:
            raise ModelFileError("expected a non-empty list (format 2)", path=src, key=key)
        for i, entry in enumerate(doc):
            where = f"{key}[{i}]"
            if not isinstance(entry, dict) or not {"row", "beta_rad"} <= set(entry):
                raise ModelFileError("expected {row, beta_rad}", path=src, key=where)
            row = _json_int(entry["row"], path=src, key=f"{where}.row")
            listed[row] = _json_number(entry["beta_rad"], path=src, key=f"{where}.beta_rad")
    elif "parallel_axes" in pred:
        raise ModelFileError(
            f"parallel_axes needs format {PREDICTOR_FORMAT_BETA}, got format {pred.get('format')}",
            path=src,
            key=key,
        )
    own = dict(beta or {})
    agree = set(own) == set(listed) and all(abs(own[i] - listed[i]) <= 1e-12 for i in own)
    if not agree:
        raise ModelFileError(
            f"expected the parallel-axis beta of {model_path.name} "
            f"({_beta_words(own)}), got {_beta_words(listed)}: the files disagree",
            path=src,
            key=key,
        )


def _beta_words(beta: Mapping[int, float]) -> str:
    if not beta:
        return "none"
    return ", ".join(f"beta{i} = {b:.6g} rad" for i, b in sorted(beta.items()))


def _nominal_rows(pred: dict[str, Any], nj: int, src: str) -> np.ndarray:
    """The nominal DH rows and tool row, shape (nj + 1, 4), SI."""
    rows_doc = _json_list(
        _pred_get(pred, "nominal_rows", src), nj + 1, path=src, key="predictor.nominal_rows"
    )
    return np.array(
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


def _nominal_masses(pred: dict[str, Any], nj: int, src: str) -> np.ndarray:
    """The nominal link masses [kg], shape (nj,), NaN where ``null`` (unknown)."""
    from robacc.errors import ModelFileError

    masses_doc = _json_list(
        _pred_get(pred, "nominal_masses_kg", src), nj, path=src, key="predictor.nominal_masses_kg"
    )
    masses = np.full(nj, np.nan)
    for i, m in enumerate(masses_doc):
        if m is not None:
            key = f"predictor.nominal_masses_kg[{i}]"
            masses[i] = _json_number(m, path=src, key=key)
            if masses[i] < 0:
                raise ModelFileError(f"expected a mass >= 0 kg, got {m!r}", path=src, key=key)
    return masses


def _check_gravity(pred: dict[str, Any], src: str) -> None:
    """The recorded gravity must be the one this robacc computes torques with."""
    from robacc.errors import ModelFileError

    g = _json_number(
        _pred_get(pred, "gravity_m_per_s2", src), path=src, key="predictor.gravity_m_per_s2"
    )
    if g != GRAVITY:
        raise ModelFileError(
            f"expected {GRAVITY} (the gravity this robacc computes torques with), got {g!r}",
            path=src,
            key="predictor.gravity_m_per_s2",
        )


def _joint_terms(
    pred: dict[str, Any], nj: int, src: str
) -> tuple[list[int], list[str], list[float]]:
    """The joint terms: their joints (1-based), kinds and coefficients, in file order."""
    from robacc.errors import ModelFileError

    terms_doc = _pred_get(pred, "joint_terms", src)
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
    return joints, kinds, coef


def _base_tilt(pred: dict[str, Any], src: str) -> np.ndarray | None:
    """The base tilt coefficients [rad/(N m)], shape (2,), or None when not calibrated."""
    tilt_doc = _pred_get(pred, "base_tilt_rad_per_Nm", src)
    if tilt_doc is None:
        return None
    key = "predictor.base_tilt_rad_per_Nm"
    return np.array(
        [
            _json_number(v, path=src, key=f"{key}[{k}]")
            for k, v in enumerate(_json_list(tilt_doc, 2, path=src, key=key))
        ]
    )


def _check_plausible(predictor: Predictor, src: str) -> None:
    """Refuse a predictor whose finite but absurd numbers would surface later as NaN.

    Finite but absurd numbers (1e300) pass the per-key checks and would surface later as NaN,
    far from this file: evaluate the predictor once, at the zero pose and at the joint limits'
    centre, and refuse it here if it does not give a plausible position.
    """
    from robacc.errors import ModelFileError

    model, nominal = predictor.model, predictor.nominal
    lim = np.asarray(model.joint_limits, dtype=float)
    q_try = np.vstack([np.zeros(model.n_joints), 0.5 * (lim[:, 0] + lim[:, 1])])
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
