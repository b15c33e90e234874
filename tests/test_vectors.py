"""pipeline.geometry.vectors: numpy's norms, diffs and cross products, bit for bit (issue 34)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from pipeline.geometry.vectors import cross, lengths, segment_lengths

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, width=64)


@given(hnp.arrays(np.float64, st.tuples(st.integers(1, 40), st.just(3)), elements=finite))
def test_lengths_and_segments_are_numpys(points: np.ndarray) -> None:
    assert np.array_equal(lengths(points), np.linalg.norm(points, axis=1))
    assert np.array_equal(lengths(points, keepdims=True), np.linalg.norm(points, axis=1, keepdims=True))
    assert np.array_equal(segment_lengths(points), np.linalg.norm(np.diff(points, axis=0), axis=1))


@given(
    hnp.arrays(np.float64, st.tuples(st.integers(1, 40), st.just(3)), elements=finite),
    hnp.arrays(np.float64, st.tuples(st.integers(1, 40), st.just(3)), elements=finite),
)
def test_cross_is_numpys(a: np.ndarray, b: np.ndarray) -> None:
    b = np.resize(b, a.shape)
    assert np.array_equal(cross(a, b), np.cross(a, b))
    assert np.array_equal(cross(a, b[0]), np.cross(a, b[0]))  # broadcast against one vector


@pytest.mark.parametrize("dtype", [np.float32, np.int64])
def test_other_types_as_numpy_gives_them(dtype: type) -> None:
    values = (np.arange(24).reshape(2, 4, 3) - 7).astype(dtype)
    for axis in (1, 2):
        expected = np.linalg.norm(values, axis=axis)
        assert lengths(values, axis=axis).dtype == expected.dtype and np.array_equal(lengths(values, axis=axis), expected)
    assert np.array_equal(segment_lengths(values[0]), np.linalg.norm(np.diff(values[0], axis=0), axis=1))
    assert np.array_equal(cross(values[0], values[1]), np.cross(values[0], values[1]))
