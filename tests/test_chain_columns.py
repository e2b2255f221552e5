"""``chain_columns`` (written with output arrays and one scratch array for speed) against the
plain formulas it composes: the same frames bit for bit, both conventions, shared and per-sample
rows, every frame kept or only the last."""

from __future__ import annotations

import numpy as np
import pytest

from robacc.kinematics.chain import chain_columns


def _reference(rows, q, convention, keep):
    n_batch, n_joints = q.shape
    per_sample = rows.ndim == 3
    x, y, z, p = (np.zeros((3, n_batch)) for _ in range(4))
    x[0] = y[1] = z[2] = 1.0
    frames = []
    n_rows = rows.shape[-2]
    for i in range(n_rows):
        r = rows[:, i, :].T if per_sample else rows[i]
        th = r[0] + q[:, i] if i < n_joints else np.broadcast_to(r[0], (n_batch,))
        d, a, al = r[1], r[2], r[3]
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        if convention == "dh":
            p = p + d * z
            xn = ct * x + st * y
            yr = -st * x + ct * y
            p = p + a * xn
            x, y, z = xn, ca * yr + sa * z, -sa * yr + ca * z
        else:
            yr = ca * y + sa * z
            zr = -sa * y + ca * z
            p = p + a * x
            x, y, z = ct * x + st * yr, -st * x + ct * yr, zr
            p = p + d * z
        if keep or i == n_rows - 1:
            frames.append((x, y, z, p))
    return frames


@pytest.mark.parametrize("convention", ["dh", "mdh"])
@pytest.mark.parametrize("keep", [True, False])
@pytest.mark.parametrize("per_sample", [False, True])
def test_chain_columns_bit_for_bit(convention: str, keep: bool, per_sample: bool) -> None:
    rng = np.random.default_rng(11)
    n = 257
    q = rng.uniform(-3.0, 3.0, (n, 6))
    rows = rng.normal(size=(n, 7, 4) if per_sample else (7, 4))
    rows[..., 0, 1] = 0.0  # exact zeros (offsets, lengths) as in real tables
    got, shape = chain_columns(rows, q, convention, keep=keep)
    want = _reference(rows, q, convention, keep)
    assert shape == (n,) and len(got) == len(want)
    for f, g in zip(got, want, strict=True):
        for u, v in zip(f, g, strict=True):
            assert u.tobytes() == v.tobytes()
