"""The bounded quantiles the Monitor reports (groundstation.record.sketch): within alpha of
``np.percentile`` whatever the values, in memory bounded by their range, not their count."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from groundstation.record.sketch import ALPHA, ZERO, QuantileSketch

values = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


@given(st.lists(values, min_size=1, max_size=300), st.floats(min_value=0.0, max_value=1.0))
def test_every_quantile_is_within_alpha_of_numpys(xs: list[float], q: float) -> None:
    sketch = QuantileSketch()
    sketch.extend(xs)
    exact = sorted(xs)
    h = q * (len(xs) - 1)
    scale = max(abs(exact[math.floor(h)]), abs(exact[math.ceil(h)]))
    bound = ALPHA * scale * (1 + 1e-9) + ZERO
    assert abs(sketch.quantile(q) - float(np.percentile(xs, 100 * q))) <= bound
    assert len(sketch) == len(xs)


def test_exact_answers() -> None:
    sketch = QuantileSketch()
    sketch.extend([0.0, 0.0, 0.0])
    assert (sketch.quantile(0.5), sketch.quantile(0.99), len(sketch)) == (0.0, 0.0, 3)
    sketch.extend([float("nan"), math.inf])  # not values: skipped, counted apart
    assert (len(sketch), sketch.skipped) == (3, 2)
    one = QuantileSketch()
    one.add(1.0)  # 1 = gamma^0: bucket 0, whose representative is 2 / (gamma + 1) = 1 - alpha
    assert one.quantile(0.5) == pytest.approx(1 - ALPHA, rel=1e-12)
    minus = QuantileSketch()
    minus.extend([-1.0, 1.0])  # the mean of the two representatives
    assert minus.quantile(0.5) == pytest.approx(0.0, abs=1e-12)
    assert minus.quantile(0.0) == pytest.approx(-(1 - ALPHA), rel=1e-12)


def test_memory_is_bounded_by_the_range_not_the_count() -> None:
    sketch = QuantileSketch()
    rng = np.random.default_rng(1)
    for _ in range(5):  # 1 us .. 10 s in ms, 10^6 values: at most log_gamma(10^7) buckets
        sketch.extend(rng.uniform(1e-3, 1e4, 200_000).tolist())
    assert len(sketch) == 1_000_000
    assert sketch.buckets() <= math.ceil(math.log(1e7) / math.log(sketch.gamma)) + 1


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="no values"):
        QuantileSketch().quantile(0.5)
    with pytest.raises(ValueError, match="alpha"):
        QuantileSketch(alpha=1.0)
    sketch = QuantileSketch()
    sketch.add(1.0)
    with pytest.raises(ValueError, match="q must be"):
        sketch.quantile(1.5)
