"""Summaries of Monte-Carlo samples: exact (GUM S1 order statistics) and streamed (bounded memory).

:func:`describe` sorts the whole sample (JCGM 101:2008 7.7). :class:`StreamingSample` sees the
sample chunk by chunk and keeps, per column, exact moments (Chan's pairwise update of the mean and
the sum of squared deviations) and a histogram of ``STREAM_BINS`` equal bins over a range fixed from
the first ``STREAM_WARMUP`` rows (their span, widened by half of it on each side), with two outer bins
from the running minimum to the range and from the range to the running maximum. Its memory does
not grow with the number of rows.

Error bound of the streamed intervals
-------------------------------------
The coverage intervals are the order statistics of GUM S1 7.7 (same ranks as :func:`coverage_intervals`).
A histogram knows each order statistic ``y_(r)`` to the bin that holds it, so

* each endpoint of the probabilistically symmetric interval is the midpoint of its bin, within
  half a bin width of the exact value;
* for the shortest interval, every rank ``r`` whose interval ``[y_(r), y_(r+q)]`` could be the
  shortest (its smallest possible width, from the bin edges, does not exceed the largest possible
  width of the best candidate) is a candidate; the exact shortest interval is among them, so each
  of its endpoints lies in the span of the candidates' bins. The reported endpoint is the middle
  of that span, the bound half its length.

These bounds are guaranteed (not statistical): ``|streamed - exact| <= bound`` for every endpoint,
where *exact* is :func:`coverage_intervals` on all rows; a small allowance for the rounding of the
bin index is included. They are returned with each :class:`Distribution` (``bounds``). With the
defaults (2^15 bins over twice the span of the first 4096 rows) a normal sample gets bins of about
5e-4 standard deviations; the bound of the symmetric interval is half that, the shortest interval's
usually a few bins (it depends on how flat the width of the interval is near its minimum).
A stream whose later rows leave the first rows' range (a drift) keeps a guaranteed but wider
bound: the outer bins then hold more than a few rows.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robacc.errors import EstimationError

FloatArray = NDArray[np.float64]

__all__ = [
    "STREAM_BINS",
    "STREAM_WARMUP",
    "Distribution",
    "StreamingSample",
    "coverage_intervals",
    "coverage_ranks",
    "describe",
]

STREAM_BINS = 2**15
"""Equal bins of a :class:`StreamingSample` histogram (per column)."""
STREAM_WARMUP = 4096
"""Rows a :class:`StreamingSample` buffers before it fixes the histogram range."""


@dataclass(frozen=True)
class Distribution:
    """Summary of a Monte-Carlo sample, GUM Supplement 1 (JCGM 101:2008) 7.6-7.7.

    Attributes
    ----------
    n : int
        Sample size (successful trials).
    mean, sd : float
        Mean and standard deviation (n - 1).
    symmetric_95 : (float, float)
        Probabilistically symmetric 95 % coverage interval (the 2.5 % and 97.5 % order statistics).
    shortest_95 : (float, float)
        Shortest 95 % coverage interval.
    bounds : (float, float) or None
        None when the intervals are the exact order statistics; for a streamed sample the largest
        error of an endpoint of ``symmetric_95`` and of ``shortest_95`` (guaranteed, same unit as
        the values; see the module docstring).
    """

    n: int
    mean: float
    sd: float
    symmetric_95: tuple[float, float]
    shortest_95: tuple[float, float]
    bounds: tuple[float, float] | None = None

    def to_dict(self, scale: float = 1.0) -> dict[str, Any]:
        out: dict[str, Any] = {
            "n": self.n,
            "mean": self.mean * scale,
            "sd": self.sd * scale,
            "symmetric_95": [v * scale for v in self.symmetric_95],
            "shortest_95": [v * scale for v in self.shortest_95],
        }
        if self.bounds is not None:
            out["bound_symmetric_95"] = self.bounds[0] * abs(scale)
            out["bound_shortest_95"] = self.bounds[1] * abs(scale)
        return out


def coverage_ranks(M: int, p: float = 0.95) -> tuple[int, int]:
    """GUM S1 7.7 ranks for ``M`` samples: ``q`` (interval length in ranks) and the symmetric ``r``.

    ``q = pM`` if that is an integer, else ``int(pM + 1/2)``; ``r = (M - q)/2`` if an integer,
    else ``int((M - q + 1)/2)`` (1-based), both clipped to valid ranks.
    """
    pm = float(p) * M
    q = round(pm) if abs(pm - round(pm)) < 1e-9 else int(pm + 0.5)
    q = min(max(q, 1), M - 1)
    half = (M - q) / 2.0
    r = int(half) if half == int(half) else int((M - q + 1) / 2.0)
    return q, min(max(r, 1), M - q)


def _check_p(p: float) -> None:
    if not (isinstance(p, numbers.Real) and 0.0 < float(p) < 1.0):
        raise EstimationError(f"Expected 0 < p < 1, got {p!r}")


def coverage_intervals(
    values: ArrayLike, p: float = 0.95
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """GUM S1 7.7 coverage intervals from the order statistics of ``M`` samples, per column.

    With the sorted values ``y_(1) <= ... <= y_(M)`` and ``q = pM`` if that is an integer, else
    ``int(pM + 1/2)``, every ``[y_(r), y_(r+q)]`` (r = 1..M - q) is a 100p % coverage interval; the
    probabilistically symmetric one has ``r = (M - q)/2`` if that is an integer, else
    ``int((M - q + 1)/2)``; the shortest one has the r minimising ``y_(r+q) - y_(r)``.

    Parameters
    ----------
    values : array_like, shape (M,) or (M, k)
        Samples (finite), M >= 2, along the first axis.
    p : float
        Coverage probability, 0 < p < 1.

    Returns
    -------
    sym_low, sym_high, short_low, short_high : ndarray, shape () or (k,)
    """
    y = np.asarray(values, dtype=float)
    if y.ndim not in (1, 2) or y.shape[0] < 2:
        raise EstimationError(f"Expected at least 2 samples along axis 0, got shape {y.shape}")
    if not np.all(np.isfinite(y)):
        raise EstimationError("Expected finite samples, got NaN or inf")
    _check_p(p)
    M = y.shape[0]
    y = np.sort(y, axis=0)
    q, r = coverage_ranks(M, p)
    # 1-based r -> 0-based index r - 1
    sym_low, sym_high = y[r - 1], y[r - 1 + q]
    widths = y[q:] - y[: M - q]  # r = 1..M-q
    best = np.argmin(widths, axis=0)
    short_low = np.take_along_axis(y[: M - q], np.expand_dims(best, 0), axis=0)[0]
    short_high = np.take_along_axis(y[q:], np.expand_dims(best, 0), axis=0)[0]
    return sym_low, sym_high, short_low, short_high


def describe(values: ArrayLike) -> list[Distribution | None]:
    """:class:`Distribution` of each column of ``values`` (M, k); None for a column with M < 2."""
    y = np.asarray(values, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    M, k = y.shape
    if M < 2:
        return [None] * k
    lo, hi, slo, shi = coverage_intervals(y)
    mean = y.mean(axis=0)
    sd = y.std(axis=0, ddof=1)
    return [
        Distribution(
            n=M,
            mean=float(mean[j]),
            sd=float(sd[j]),
            symmetric_95=(float(lo[j]), float(hi[j])),
            shortest_95=(float(slo[j]), float(shi[j])),
        )
        for j in range(k)
    ]


# --------------------------------------------------------------------------------------------------
# Streaming


class StreamingSample:
    """Mean, sd and GUM S1 95 % coverage intervals of a sample seen in chunks, in bounded memory.

    Holds, per column, the count, mean and sum of squared deviations (Chan et al.'s pairwise
    update, exact to rounding) and a histogram (module docstring). Until ``warmup`` rows have been
    seen the rows are kept and :meth:`describe` is exact (:func:`describe`); from then on the
    intervals come from the histogram with a guaranteed error bound. Memory: ``8 (bins + 2)`` bytes
    per column after the warm-up.

    Parameters
    ----------
    k : int
        Columns, >= 1.
    bins : int
        Equal histogram bins per column, >= 16.
    warmup : int
        Rows buffered (exactly) before the histogram range is fixed, >= 2.
    """

    def __init__(self, k: int, *, bins: int = STREAM_BINS, warmup: int = STREAM_WARMUP) -> None:
        if k < 1 or bins < 16 or warmup < 2:
            raise EstimationError(
                f"Expected k >= 1, bins >= 16, warmup >= 2, got {k}, {bins}, {warmup}"
            )
        self.k, self.bins, self.warmup = int(k), int(bins), int(warmup)
        self.n = 0
        self._mean = np.zeros(self.k)
        self._m2 = np.zeros(self.k)
        self._buffer: list[FloatArray] | None = []
        self._lo = self._w = self._min = self._max = np.zeros(self.k)
        self._counts = np.zeros((0, 0), dtype=np.int64)

    def update(self, values: ArrayLike) -> None:
        """Add rows ``values`` (m, k) (or (m,) for k = 1); finite."""
        y = np.asarray(values, dtype=float)
        if y.ndim == 1 and self.k == 1:
            y = y[:, None]
        if y.ndim != 2 or y.shape[1] != self.k:
            raise EstimationError(f"Expected rows of shape (m, {self.k}), got {y.shape}")
        if y.shape[0] == 0:
            return
        if not np.all(np.isfinite(y)):
            raise EstimationError("Expected finite samples, got NaN or inf")
        self._merge_moments(y)
        if self._buffer is not None:
            self._buffer.append(y.copy())
            if self.n >= self.warmup:
                buffered = np.concatenate(self._buffer, axis=0)
                self._buffer = None
                self._start_histogram(buffered)
            return
        self._add_to_histogram(y)

    def _merge_moments(self, y: FloatArray) -> None:
        nb = y.shape[0]
        mean_b = y.mean(axis=0)
        m2_b = ((y - mean_b) ** 2).sum(axis=0)
        n = self.n + nb
        delta = mean_b - self._mean
        self._mean = self._mean + delta * (nb / n)
        self._m2 = self._m2 + m2_b + delta**2 * (self.n * nb / n)
        self.n = n

    def _start_histogram(self, y: FloatArray) -> None:
        lo, hi = y.min(axis=0), y.max(axis=0)
        span = hi - lo
        # a constant warm-up still gets a range: a tiny one about its value
        span = np.where(span > 0.0, span, np.maximum(np.abs(lo) * 1e-9, 1e-300))
        self._lo = lo - 0.5 * span
        self._w = 2.0 * span / self.bins
        self._min, self._max = lo.copy(), hi.copy()
        self._counts = np.zeros((self.k, self.bins + 2), dtype=np.int64)
        self._add_to_histogram(y)

    def _add_to_histogram(self, y: FloatArray) -> None:
        self._min = np.minimum(self._min, y.min(axis=0))
        self._max = np.maximum(self._max, y.max(axis=0))
        # bin 0: [min, lo), bins 1..B: the equal bins, bin B + 1: [lo + B w, max]
        idx = np.floor((y - self._lo) / self._w)
        idx = np.clip(idx, -1.0, float(self.bins)).astype(np.int64) + 1
        idx += np.arange(self.k, dtype=np.int64) * (self.bins + 2)
        self._counts += np.bincount(idx.ravel(), minlength=self._counts.size).reshape(
            self._counts.shape
        )

    def describe(self, p: float = 0.95) -> list[Distribution | None]:
        """:class:`Distribution` per column (None with fewer than 2 rows); exact while buffered."""
        _check_p(p)
        if self.n < 2:
            return [None] * self.k
        if self._buffer is not None:
            return describe(np.concatenate(self._buffer, axis=0))
        sd = np.sqrt(self._m2 / (self.n - 1))
        out: list[Distribution | None] = []
        for j in range(self.k):
            sym, short, bounds = self._intervals(j, p)
            out.append(
                Distribution(
                    n=self.n,
                    mean=float(self._mean[j]),
                    sd=float(sd[j]),
                    symmetric_95=sym,
                    shortest_95=short,
                    bounds=bounds,
                )
            )
        return out

    def _edges(self, j: int) -> FloatArray:
        """Bin edges of column j (bins + 3,): min, lo, lo + w, ..., lo + B w, max (monotone)."""
        inner = self._lo[j] + self._w[j] * np.arange(self.bins + 1)
        e = np.concatenate([[min(self._min[j], inner[0])], inner, [max(self._max[j], inner[-1])]])
        return e

    def _intervals(
        self, j: int, p: float
    ) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        e = self._edges(j)
        cum = np.concatenate([[0], np.cumsum(self._counts[j])])  # samples below edge i
        M = self.n
        q, r_sym = coverage_ranks(M, p)
        # allowance for the rounding of floor((y - lo) / w) at a bin edge
        slack = 4.0 * np.finfo(float).eps * max(abs(e[0]), abs(e[-1])) + 1e-9 * self._w[j]

        def bin_of(rank: NDArray[np.int64]) -> NDArray[np.int64]:
            """Bin holding the 1-based order statistic ``rank``: cum[b] < rank <= cum[b + 1]."""
            return np.searchsorted(cum, rank, side="left").astype(np.int64) - 1

        b_lo, b_hi = bin_of(np.array([r_sym, r_sym + q]))
        sym = (0.5 * (e[b_lo] + e[b_lo + 1]), 0.5 * (e[b_hi] + e[b_hi + 1]))
        bound_sym = 0.5 * max(e[b_lo + 1] - e[b_lo], e[b_hi + 1] - e[b_hi]) + slack
        # ranks where bin_of(r) or bin_of(r + q) changes: the pieces of r = 1..M - q
        starts = np.concatenate([[1], cum + 1, cum + 1 - q])
        starts = np.unique(starts[(starts >= 1) & (starts <= M - q)])
        bl, bh = bin_of(starts), bin_of(starts + q)
        w_min = e[bh] - e[bl + 1]  # smallest possible width of each piece's intervals
        w_max = e[bh + 1] - e[bl]  # largest possible width
        cand = w_min <= w_max.min()
        low_span = (e[bl[cand]].min(), e[bl[cand] + 1].max())
        high_span = (e[bh[cand]].min(), e[bh[cand] + 1].max())
        short = (0.5 * (low_span[0] + low_span[1]), 0.5 * (high_span[0] + high_span[1]))
        bound_short = 0.5 * max(low_span[1] - low_span[0], high_span[1] - high_span[0]) + slack
        return (
            (float(sym[0]), float(sym[1])),
            (float(short[0]), float(short[1])),
            (float(bound_sym), float(bound_short)),
        )
