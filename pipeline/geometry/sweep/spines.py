"""Spines: the top-to-bottom segments of a chain's sections, and the pairs of them that come within
their half widths of each other (tubes that lean differ most at depth)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from pipeline.geometry.sweep.chain import Chain
from pipeline.geometry.vectors import lengths, segment_lengths

#: Tubes of one node count as apart when their centres are this many times their radii apart.
SEPARATION = 1.25


#: Spines sampled per segment at most (see :func:`section_spines`).
SPINES_PER_SEGMENT = 8


def section_spines(chain: Chain, along: bool = False) -> tuple[np.ndarray, ...]:
    """The tube as *spines*: segments from a ring's highest point to its deepest along the normal,
    at every ring and between rings (as many as make them no farther apart than the ring's width,
    up to :data:`SPINES_PER_SEGMENT`), each with the half width across plus half the spacing, so
    that the tube lies within them: tops ``(s, 3)``, bottoms ``(s, 3)``, half widths ``(s,)``;
    with ``along``, each spine's distance from the chain's start along it ``(s,)`` too."""
    sections = chain.sections
    top = chain.points - (sections[..., 1].min(axis=1))[:, None] * chain.normals
    bottom = chain.points - (sections[..., 1].max(axis=1))[:, None] * chain.normals
    half = np.abs(sections[..., 0]).max(axis=1)
    # An end volume reaches one half width beyond the end.
    ends = half.copy()
    ends[1:-1] = 0.0
    if len(top) < 2:
        return (top, bottom, half + ends) + ((np.zeros(len(top)),) if along else ())
    steps = segment_lengths(chain.points)
    width = np.minimum(half[:-1], half[1:]) * 2.0
    count = np.clip(np.ceil(steps / np.maximum(width, 1e-300)), 1, SPINES_PER_SEGMENT).astype(np.int64)
    segment = np.repeat(np.arange(len(steps)), count)
    s = ((np.arange(len(segment)) - np.repeat(np.cumsum(count) - count, count)) / count[segment])[:, None]
    tops = np.vstack([(1 - s) * top[segment] + s * top[segment + 1], top[-1:]])
    bottoms = np.vstack([(1 - s) * bottom[segment] + s * bottom[segment + 1], bottom[-1:]])
    spacing = np.append(steps[segment] / count[segment], 0.0)
    halves = np.append((1 - s[:, 0]) * half[segment] + s[:, 0] * half[segment + 1], half[-1])
    reach = np.append((1 - s[:, 0]) * ends[segment] + s[:, 0] * ends[segment + 1], ends[-1])
    widths = halves + 0.5 * np.maximum(spacing, np.roll(spacing, 1)) + reach
    if along:
        return tops, bottoms, widths, np.concatenate([[0.0], np.cumsum(spacing[:-1])])
    return tops, bottoms, widths


def segment_distances(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Distances ``(k,)`` between segments ``p0 p1`` and ``q0 q1`` (``(k, 3)`` each)."""
    u, v, w = p1 - p0, q1 - q0, p0 - q0
    a, b, c = np.einsum("ij,ij->i", u, u), np.einsum("ij,ij->i", u, v), np.einsum("ij,ij->i", v, v)
    d, e = np.einsum("ij,ij->i", u, w), np.einsum("ij,ij->i", v, w)
    denominator = a * c - b * b
    s = np.where(denominator > 1e-300, (b * e - c * d) / np.where(denominator > 1e-300, denominator, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    t_ = np.where(c > 1e-300, (b * s + e) / np.where(c > 1e-300, c, 1.0), 0.0)
    t_ = np.clip(t_, 0.0, 1.0)
    s = np.where(a > 1e-300, np.clip((b * t_ - d) / np.where(a > 1e-300, a, 1.0), 0.0, 1.0), 0.0)
    return lengths(p0 + s[:, None] * u - q0 - t_[:, None] * v)


def spine_reach(top: np.ndarray, bottom: np.ndarray, half: np.ndarray) -> np.ndarray:
    """``(s,)`` how far from its middle each spine's tube may reach: half its length plus
    :data:`SEPARATION` times its half width."""
    return 0.5 * lengths(top - bottom) + SEPARATION * half


def close_spine_pairs(
    top: np.ndarray, bottom: np.ndarray, half: np.ndarray, wanted: Callable[[np.ndarray, np.ndarray], np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """The pairs ``i < j`` of spines (:func:`section_spines`: tops, bottoms, half widths ``(s, ...)``)
    whose tubes come within :data:`SEPARATION` times the sum of their half widths of each other,
    among those ``wanted(i, j)`` (a ``(k,)`` mask) keeps; the mask is applied before the exact
    segment distances, which cost the most."""
    empty = np.zeros(0, dtype=np.int64)
    if len(top) < 2:
        return empty, empty
    middle = 0.5 * (top + bottom)
    reach = spine_reach(top, bottom, half)
    pairs = cKDTree(middle).query_pairs(r=2.0 * float(reach.max()), output_type="ndarray")
    if len(pairs) == 0:
        return empty, empty
    i, j = pairs[:, 0], pairs[:, 1]
    keep = wanted(i, j) & (lengths(middle[i] - middle[j]) < reach[i] + reach[j])
    i, j = i[keep], j[keep]
    close = segment_distances(top[i], bottom[i], top[j], bottom[j]) < SEPARATION * (half[i] + half[j])
    return i[close], j[close]
