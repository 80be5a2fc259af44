"""Quantiles of a stream in bounded memory: a log-bucket histogram (DDSketch, Masson et al.,
VLDB 2019) with a fixed relative accuracy.

The Monitor reports the median and 99th percentile of every received message's latency and
every step's duration of a run; kept as lists they grew with the run (about 50 KB/s at N = 20,
docs/failures.md "Soak").  Here a value ``x`` counts in bucket ``ceil(log_gamma |x|)`` of its
sign, ``gamma = (1 + alpha) / (1 - alpha)``, whose representative is within ``alpha`` of every
value in it (relative).  The buckets a run can fill are bounded by the range of its values
(``log_gamma(max / min)``: about 1600 for 1 us .. 10 s at ``alpha = 0.5%``), not by its length.

:meth:`QuantileSketch.quantile` interpolates between the order statistics as ``np.percentile``
(its default, linear) does, on their representatives, so it is within ``alpha`` (relative to
the larger of the two order statistics' magnitudes) of the exact answer; values below
:data:`ZERO` in magnitude count as 0.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable

ALPHA = 0.005  #: relative accuracy of every quantile
ZERO = 1e-9  #: magnitudes below this count as 0 (in the unit of the values)


class QuantileSketch:
    """Counts of values by bucket; :meth:`add` is O(1), :meth:`quantile` O(buckets)."""

    def __init__(self, alpha: float = ALPHA) -> None:
        if not 0.0 < alpha < 1.0:
            raise ValueError(f"alpha must be in (0, 1): {alpha}")
        self.alpha = alpha
        self.gamma = (1.0 + alpha) / (1.0 - alpha)
        self._log_gamma = math.log(self.gamma)
        self.count = 0  #: values added (exact)
        self.zeros = 0
        self.positive: Counter[int] = Counter()  #: bucket -> count
        self.negative: Counter[int] = Counter()  #: bucket of |x| -> count
        self.skipped = 0  #: NaN or infinite values, not counted

    def __len__(self) -> int:
        return self.count

    def buckets(self) -> int:
        """How many buckets hold something: the memory it takes."""
        return len(self.positive) + len(self.negative) + (self.zeros > 0)

    def _bucket(self, magnitude: float) -> int:
        return math.ceil(math.log(magnitude) / self._log_gamma)

    def _value(self, bucket: int) -> float:
        """The representative of ``bucket``: within alpha of each value in
        (gamma^(bucket - 1), gamma^bucket]."""
        return 2.0 * self.gamma**bucket / (self.gamma + 1.0)

    def add(self, x: float) -> None:
        if not math.isfinite(x):
            self.skipped += 1
            return
        self.count += 1
        if abs(x) < ZERO:
            self.zeros += 1
        elif x > 0:
            self.positive[self._bucket(x)] += 1
        else:
            self.negative[self._bucket(-x)] += 1

    def extend(self, xs: Iterable[float]) -> None:
        for x in xs:
            self.add(float(x))

    def _ranked(self, rank: int) -> float:
        """The representative of the value of 0-based ``rank`` in sorted order."""
        seen = 0
        for bucket in sorted(self.negative, reverse=True):  # most negative first
            seen += self.negative[bucket]
            if rank < seen:
                return -self._value(bucket)
        seen += self.zeros
        if rank < seen:
            return 0.0
        for bucket in sorted(self.positive):
            seen += self.positive[bucket]
            if rank < seen:
                return self._value(bucket)
        raise IndexError(rank)

    def quantile(self, q: float) -> float:
        """The ``q``-quantile (0..1) as ``np.percentile(xs, 100 q)`` computes it (linear
        interpolation at rank ``q (count - 1)``), on the buckets' representatives."""
        if self.count == 0:
            raise ValueError("no values")
        if not 0.0 <= q <= 1.0:
            raise ValueError(f"q must be in [0, 1]: {q}")
        h = q * (self.count - 1)
        lo, hi = math.floor(h), math.ceil(h)
        a = self._ranked(lo)
        return a if hi == lo else a + (h - lo) * (self._ranked(hi) - a)
