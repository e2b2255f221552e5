"""The Measurements CSV: tracker shots in the instrument frame (what a tracker gives, ``assess`` reads).

Format (docs/formats.md): one row per shot, ``point,cycle,x_mm,y_mm,z_mm``; optionally ``rx_deg,ry_deg,rz_deg``
(orientation of a 6-DoF probe), ``q1_deg .. qN_deg`` (joint readings logged with the shot) and
``temperature_c``. ``point`` links a shot to its commanded pose in the Poses CSV; ``cycle`` is a whole
number >= 1, and each (point, cycle) pair occurs once. Extra columns are allowed and ignored.

Probe orientation convention: ``rx_deg, ry_deg, rz_deg`` are RPY, ``R = Rz(rz) Ry(ry) Rx(rx)``, i.e.
extrinsic x-y-z, the same convention as the Poses CSV (and :func:`robacc.geometry.frames.matrix_from_rpy`).
Trackers that report other angle sets (the IPA T-Mac: intrinsic X-Y-Z) need converting, see
:mod:`robacc.io.ipa`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from robacc.datasets import Measurements
from robacc.geometry.frames import matrix_from_rpy, rpy_from_matrix
from robacc.io.atomic import write_text_atomic
from robacc.io.csvtable import (
    MAX_ANGLE_DEG,
    MAX_LENGTH_MM,
    ColumnSpec,
    Table,
    check_columns,
    check_finite,
    check_magnitude,
    check_writable_name,
    format_column,
    parse_cycles,
    parse_floats,
    parse_names,
    quote_cell,
    read_table,
    render,
)

IntArray = NDArray[np.int64]

POSITION_COLUMNS = ("x_mm", "y_mm", "z_mm")
ANGLE_COLUMNS = ("rx_deg", "ry_deg", "rz_deg")
MEASUREMENTS_SPEC = ColumnSpec(
    required=("point", "cycle", *POSITION_COLUMNS),
    optional=(*ANGLE_COLUMNS, "temperature_c"),
    groups=(ANGLE_COLUMNS,),
    joints=True,
)


def read_measurements(path: str | Path) -> Measurements:
    """Read a Measurements CSV.

    Parameters
    ----------
    path : str or Path
        The file (UTF-8, optional BOM, LF or CRLF line ends, ``,`` separated, ``.`` decimal point).

    Returns
    -------
    Measurements
        ``p_tracker`` (m, 3) [m], instrument frame; ``R_tracker`` (m, 3, 3) from
        ``Rz(rz) Ry(ry) Rx(rx)`` if the angle columns are present, else None; ``q`` (m, n_joints) [rad]
        or None; ``temperature_c`` (m,) [°C] or None; ``rows`` the 1-based line of each shot (header =
        line 1); ``source`` the file name.

    Raises
    ------
    DataFileError
        Naming file, row and column: as :func:`robacc.io.read_poses`, plus a cycle that is not a whole
        number >= 1, a duplicated (point, cycle) pair, an incomplete ``rx/ry/rz`` triple, a temperature
        below absolute zero.
    """
    table = read_table(path, text_columns=("point",))
    joints, _ = check_columns(table, MEASUREMENTS_SPEC)
    points = parse_names(table, "point")
    cycle = parse_cycles(table, "cycle")
    _check_unique_shots(table, points, cycle)
    p = np.empty((len(table), 3))
    for k, c in enumerate(POSITION_COLUMNS):  # column by column: one column's copy at a time
        p[:, k] = parse_floats(table, c, scale=1e-3, max_abs=MAX_LENGTH_MM)
    R = None
    if table.has(ANGLE_COLUMNS[0]):
        angles = np.column_stack(
            [parse_floats(table, c, max_abs=MAX_ANGLE_DEG) for c in ANGLE_COLUMNS]
        )
        R = matrix_from_rpy(np.radians(angles))
    q = (
        np.radians(np.column_stack([parse_floats(table, c, max_abs=MAX_ANGLE_DEG) for c in joints]))
        if joints
        else None
    )
    temperature = None
    if table.has("temperature_c"):
        temperature = parse_floats(table, "temperature_c", max_abs=1e4)
        cold = np.flatnonzero(temperature < -273.15)
        if cold.size:
            i = int(cold[0])
            raise table.error(
                f"temperature {temperature[i]} °C is below absolute zero",
                row=i,
                column="temperature_c",
            )
    source, rows = table.path, np.asarray(table.lines, dtype=np.int64)
    del table  # memory: every column is parsed, and Measurements copies the arrays
    return Measurements(
        point=points,
        cycle=cycle,
        p_tracker=p,
        R_tracker=R,
        q=q,
        temperature_c=temperature,
        source=source,
        rows=rows,
    )


def _check_unique_shots(table: Table, points: tuple[str, ...], cycle: IntArray) -> None:
    """Raise on the first row (in file order) whose (point, cycle) pair an earlier row holds."""
    if not len(points):
        return
    # fast: distinct (hash of the name, cycle) keys mean distinct pairs; any equal key (a repeat,
    # or rarely two names of one hash) takes the exact pass below, which finds the first repeat
    key = np.fromiter(map(hash, points), dtype=np.int64, count=len(points))
    key *= np.int64(1_000_003)
    key += cycle
    key.sort()
    if not (key[1:] == key[:-1]).any():
        return
    del key
    code = {p: k for k, p in enumerate(dict.fromkeys(points))}
    index = np.fromiter(map(code.__getitem__, points), dtype=np.int64, count=len(points))
    order = np.lexsort((cycle, index))  # stable: equal pairs stay in row order
    same = (np.diff(index[order]) == 0) & (np.diff(cycle[order]) == 0)
    group_start = np.maximum.accumulate(np.where(np.r_[False, same], 0, np.arange(len(order))))
    first = np.empty(len(order), dtype=np.int64)
    first[order] = order[group_start]
    repeated = np.flatnonzero(first != np.arange(len(points)))
    if repeated.size:
        i = int(repeated[0])
        raise table.error(
            f"duplicated shot: point {points[i]!r}, cycle {int(cycle[i])} is also on row "
            f"{int(table.lines[int(first[i])])}",
            row=i,
            column="cycle",
        )


def write_measurements(path: str | Path, m: Measurements) -> None:
    """Write a Measurements CSV atomically (LF line ends, UTF-8), byte-for-byte reproducible.

    Positions in mm, angles in degrees, with the number formatting of :func:`robacc.io.write_poses`.
    Orientations are written as ``rx_deg, ry_deg, rz_deg`` with ``R = Rz(rz) Ry(ry) Rx(rx)`` (ry in
    [-90°, 90°]; at the gimbal lock rx = 0), so they read back as the same rotation, not necessarily
    the same angles.

    Parameters
    ----------
    path : str or Path
        Output file.
    m : Measurements
        ``p_tracker`` (m, 3) [m]; optional ``R_tracker`` (m, 3, 3), ``q`` (m, n_joints) [rad],
        ``temperature_c`` (m,) [°C].

    Raises
    ------
    ValueError
        Non-finite or implausibly large values (beyond the readers' bounds), names that would not
        read back, cycles < 1, a duplicated (point, cycle)
        pair, rotation matrices that are not orthonormal.
    OutputError
        The file cannot be written.
    """
    if not isinstance(m, Measurements):
        raise TypeError(f"Expected Measurements, got {type(m).__name__}")
    n = len(m)
    check_finite(
        {
            "p_tracker": m.p_tracker,
            "R_tracker": m.R_tracker,
            "q": m.q,
            "temperature_c": m.temperature_c,
        }
    )
    check_magnitude({"p_tracker": m.p_tracker * 1e3}, MAX_LENGTH_MM, "mm")
    check_magnitude({"q": None if m.q is None else np.degrees(m.q)}, MAX_ANGLE_DEG, "deg")
    check_magnitude({"temperature_c": m.temperature_c}, 1e4, "degC")
    for p in m.point:
        check_writable_name(p, "point names")
    if n and int(m.cycle.min()) < 1:
        raise ValueError(f"Expected cycles >= 1, got {int(m.cycle.min())}")
    pairs = set(zip(m.point, m.cycle.tolist(), strict=True))
    if len(pairs) != n:
        raise ValueError("Expected unique (point, cycle) pairs")
    header = ["point", "cycle", *POSITION_COLUMNS]
    columns: list[list[str]] = [
        [quote_cell(p) for p in m.point],
        [str(c) for c in m.cycle.tolist()],
    ]
    columns += [format_column(m.p_tracker[:, k] * 1e3) for k in range(3)]
    if m.R_tracker is not None:
        R = m.R_tracker
        off = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(initial=0.0)
        if off > 1e-6 or (n and np.any(np.linalg.det(R) < 0)):
            raise ValueError(
                f"Expected rotation matrices in R_tracker, got R^T R - I up to {off:.2g}"
            )
        angles = np.degrees(rpy_from_matrix(R)) if n else np.zeros((0, 3))
        header += list(ANGLE_COLUMNS)
        columns += [format_column(angles[:, k]) for k in range(3)]
    if m.q is not None:
        header += [f"q{j + 1}_deg" for j in range(m.q.shape[1])]
        columns += [format_column(np.degrees(m.q[:, j])) for j in range(m.q.shape[1])]
    if m.temperature_c is not None:
        if m.temperature_c.shape != (n,):
            raise ValueError(f"Expected temperature_c of shape ({n},), got {m.temperature_c.shape}")
        header.append("temperature_c")
        columns.append(format_column(m.temperature_c))
    write_text_atomic(Path(path), render(header, columns))
