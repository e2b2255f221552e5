"""``residual_model.npz`` beside ``calibration.json``: the residual model of ``robacc calibrate
--residual kernel`` (:mod:`robacc.estimation.residual_model`), read back and checked.

A calibration directory with a residual model holds

- ``residual_model.npz``: the arrays of :meth:`ResidualModel.to_arrays` (centres, per output group
  the hyperparameters ``k<i>_hyper``, the mean weights ``k<i>_w``, the upper half of the variance
  matrix ``k<i>_Q_upper``, and the check poses ``anchor_q``/``anchor_p_base``: the physics'
  predictions [m] at a few training joints [rad]);
- the ``residual_model`` section of ``calibration.json`` (:meth:`ResidualModel.summary` plus
  ``file``, ``applies`` and the held-out ``test`` statistics).

:func:`load_residual_model` refuses a file that is missing, unreadable, not this format, or that does
not match the section beside it (another run's file); :func:`load_hybrid` also refuses one that was
fitted on another calibration (its check poses disagree with the physics of ``model.toml`` +
``calibration.json`` by more than :data:`~robacc.estimation.residual_model.ANCHOR_TOL_M`).
SI in the arrays (m, rad).
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from robacc.errors import EstimationError, ModelFileError
from robacc.estimation.residual_model import HybridPredictor, ResidualModel
from robacc.kinematics.predictor import Predictor

RESIDUAL_FILE = "residual_model.npz"
SECTION = "residual_model"
APPLIES = "p_base = predictor(q) + correction(q) where coverage(q) > min_coverage"

__all__ = [
    "RESIDUAL_FILE",
    "has_residual_model",
    "load_hybrid",
    "load_residual_model",
    "save_residual_model",
]


def has_residual_model(directory: str | Path) -> bool:
    """Whether ``directory`` (a ``robacc calibrate -o`` directory) holds a residual model file."""
    return (Path(directory) / RESIDUAL_FILE).is_file()


def save_residual_model(
    directory: str | Path, model: ResidualModel, *, test: dict[str, Any] | None = None
) -> Path:
    """Write ``residual_model.npz`` and the ``residual_model`` section of ``calibration.json``.

    The same files as ``robacc calibrate --residual kernel`` writes; ``calibration.json`` must
    exist already (the residual belongs to its calibration).

    Parameters
    ----------
    directory : str or Path
        A ``robacc calibrate -o`` directory.
    model : ResidualModel
        Fitted on that calibration (:func:`~robacc.estimation.residual_model.fit_on_calibration`).
    test : dict, optional
        Held-out statistics per series (``validate_hybrid``) for the section.

    Returns
    -------
    Path
        The npz file.
    """
    from robacc.io.atomic import write_bytes_atomic, write_text_atomic

    d = Path(directory)
    doc_path = d / "calibration.json"
    doc = _read_json(doc_path)
    buf = io.BytesIO()
    arrays: dict[str, Any] = dict(model.to_arrays())
    np.savez(buf, **arrays)
    path = d / RESIDUAL_FILE
    write_bytes_atomic(path, buf.getvalue())
    doc[SECTION] = {**model.summary(), "file": path.name, "applies": APPLIES, "test": test or {}}
    write_text_atomic(doc_path, json.dumps(doc, indent=2, allow_nan=True) + "\n")
    return path


def _read_json(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ModelFileError(
            "expected the calibration.json of robacc calibrate, got no such file", path=str(path)
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"expected a readable JSON file, got {exc}", path=str(path)) from None
    if not isinstance(doc, dict):
        raise ModelFileError("expected a JSON object", path=str(path))
    return doc


def _section(directory: Path) -> dict[str, Any]:
    doc_path = directory / "calibration.json"
    sec = _read_json(doc_path).get(SECTION)
    if not isinstance(sec, dict):
        raise ModelFileError(
            f"expected a {SECTION} section beside {RESIDUAL_FILE} (both are written by robacc "
            "calibrate --residual kernel), got none: the npz belongs to another calibration run",
            path=str(doc_path),
            key=SECTION,
        )
    return sec


def _read_arrays(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {k: np.asarray(npz[k]) for k in npz.files}
    except FileNotFoundError:
        raise ModelFileError(
            "expected the residual model of robacc calibrate --residual kernel, got no such file",
            path=str(path),
        ) from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ModelFileError(
            f"expected a numpy .npz archive, got an unreadable file ({exc})", path=str(path)
        ) from None


def _same(a: float, b: Any) -> bool:
    try:
        b = float(b)
    except (TypeError, ValueError):
        return False
    return a == b or (math.isfinite(a) and math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-300))


def _check_against_section(model: ResidualModel, sec: dict[str, Any], where: str) -> None:
    """The npz's settings must be the ones calibration.json records for it."""
    summ = model.summary()
    diffs = [
        k
        for k in ("n_train", "n_centres", "min_coverage")
        if k not in sec or not _same(float(summ[k]), sec[k])
    ]
    kern_doc = sec.get("kernels")
    if not isinstance(kern_doc, list) or len(kern_doc) != len(summ["kernels"]):
        diffs.append("kernels")
    else:
        for i, (a, b) in enumerate(zip(summ["kernels"], kern_doc, strict=True)):
            if not isinstance(b, dict):
                diffs.append(f"kernels[{i}]")
                continue
            for key in ("signal_std_m", "noise_std_m"):
                if not _same(float(a[key]), b.get(key)):
                    diffs.append(f"kernels[{i}].{key}")
            ell = b.get("length_scales")
            if not isinstance(ell, list) or len(ell) != len(a["length_scales"]):
                diffs.append(f"kernels[{i}].length_scales")
            elif not all(_same(x, y) for x, y in zip(a["length_scales"], ell, strict=True)):
                diffs.append(f"kernels[{i}].length_scales")
    if diffs:
        raise ModelFileError(
            f"expected the residual model that calibration.json's {SECTION} section describes, got "
            f"one that differs in {', '.join(diffs)}: the npz was written by another run",
            path=where,
        )


def load_residual_model(directory: str | Path) -> ResidualModel:
    """The residual model of a ``robacc calibrate -o`` directory, checked against its section.

    Raises
    ------
    ModelFileError
        Naming the file: no such file, not an npz, arrays missing or malformed, no
        ``residual_model`` section in calibration.json, or a section that describes another model.
    """
    d = Path(directory)
    path = d / RESIDUAL_FILE
    arrays = _read_arrays(path)
    sec = _section(d)
    try:
        model = ResidualModel.from_arrays(arrays, cv=sec.get("cv"))
    except KeyError as exc:
        raise ModelFileError(
            f"expected the arrays of a residual model, got none named {exc}", path=str(path)
        ) from None
    except (EstimationError, ValueError, TypeError, IndexError) as exc:
        raise ModelFileError(f"expected a residual model, got {exc}", path=str(path)) from None
    _check_arrays(model, str(path))
    _check_against_section(model, sec, str(path))
    return model


def _check_arrays(model: ResidualModel, where: str) -> None:
    """Shapes and finiteness of what prediction uses."""
    m, d = model.centres.shape if model.centres.ndim == 2 else (0, 0)
    ok = m > 0 and d == 2 * len(model.joints) and np.isfinite(model.centres).all()
    for k, f in zip(model.kernels, model.factors, strict=True):
        ok &= f.w.shape == (m, len(k.axes)) and f.Q.shape[0] <= m
        ok &= bool(np.isfinite(f.w).all() and np.isfinite(f.Q).all())
        ok &= k.signal_std_m > 0 and k.noise_std_m > 0 and min(k.length_scales) > 0
    axes = sorted(a for k in model.kernels for a in k.axes)
    if not ok or axes != [0, 1, 2] or not 0.0 <= model.min_coverage <= 1.0:
        raise ModelFileError(
            "expected finite centres (m, 2 x joints), weights (m, axes), a variance matrix of at "
            "most m rows, positive hyperparameters, every base axis once and a gate in [0, 1], got "
            "other arrays (a damaged or foreign file)",
            path=where,
        )


def load_hybrid(directory: str | Path, predictor: Predictor | None = None) -> HybridPredictor:
    """The calibrated physics of ``directory`` plus its residual model.

    Parameters
    ----------
    directory : str or Path
        A ``robacc calibrate --residual kernel -o`` directory.
    predictor : Predictor, optional
        Its physics if already read (:func:`robacc.io.calibration_file.load_calibration`).

    Raises
    ------
    ModelFileError
        As :func:`load_residual_model`, or a residual model fitted on another calibration (its
        check poses disagree with this physics), naming the npz.
    """
    if predictor is None:
        from robacc.io.calibration_file import load_calibration

        predictor = load_calibration(directory)
    model = load_residual_model(directory)
    try:
        return HybridPredictor.from_physics(predictor, model)
    except EstimationError as exc:
        raise ModelFileError(str(exc), path=str(Path(directory) / RESIDUAL_FILE)) from None
