"""Lengths and cross products of many small vectors, as numpy computes them, without its overhead.

``np.linalg.norm(x, axis=1)`` is ``sqrt(add.reduce(x * x, axis=1))`` after several checks and a copy,
and ``np.cross`` moves axes before it multiplies: on the sweep's short arrays (a chain's dozen
vertices) the overhead is most of the cost (issue 34: 79,000 norms, 38,000 diffs and 5,400 cross
products on a 6,845-node pattern). These do the same arithmetic in the same order, so their results
are the same bits (tests/test_vectors.py checks them against numpy).
"""

from __future__ import annotations

import numpy as np


def _inexact(values: np.ndarray) -> np.ndarray:
    if type(values) is not np.ndarray:
        values = np.asarray(values)
    # As numpy's norm: integers are measured as floats (dtype kinds: np.issubdtype costs more
    # than the arithmetic here).
    return values if values.dtype.kind in "fc" else values.astype(float)


def lengths(vectors: np.ndarray, axis: int = 1, keepdims: bool = False) -> np.ndarray:
    """Euclidean lengths along ``axis``: ``np.linalg.norm(vectors, axis=axis, keepdims=keepdims)``
    for real arrays. ``(k, 3)`` -> ``(k,)`` (or ``(k, 1)`` with ``keepdims``)."""
    vectors = _inexact(vectors)
    return np.sqrt(np.add.reduce(vectors * vectors, axis=axis, keepdims=keepdims))


def segment_lengths(points: np.ndarray) -> np.ndarray:
    """``(k, d)`` polyline points -> ``(k - 1,)`` lengths of its segments, as
    ``np.linalg.norm(np.diff(points, axis=0), axis=1)``."""
    points = _inexact(points)
    steps = points[1:] - points[:-1]
    return np.sqrt(np.add.reduce(steps * steps, axis=1))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross(a, b)`` of 3-vectors on the last axis (broadcast): ``(..., 3)`` each."""
    a, b = np.asarray(a), np.asarray(b)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.result_type(a, b))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out
