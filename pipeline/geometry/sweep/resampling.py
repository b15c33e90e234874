"""Adaptive resampling (paper, Section 3.4): merge vertices closer than their sections' reach, split
segments too long for them."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pipeline.geometry.sweep.chain import Chain, subdivided
from pipeline.geometry.sweep.sections import raised, surface_clearance
from pipeline.geometry.vectors import lengths, segment_lengths


def _merge_pass(
    p: np.ndarray, n: np.ndarray, d: np.ndarray, x: np.ndarray, r: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """One pass of pairwise merging: every pair of neighbours closer than ``r_i + r_j`` that
    shares no vertex with a pair merged before it (from the start) becomes one vertex. The end
    vertices stay where they are: an end absorbs its neighbour. ``c`` ``(k, m)`` are values carried
    along (coordinates, levels), blended with the same weights."""
    count = len(p)
    gaps = segment_lengths(p)
    close = gaps < r[:-1] + r[1:]
    if not close.any():
        return p, n, d, x, r, c, False
    # Within each run of close pairs take every other one, so that no vertex is merged twice.
    run_start = np.flatnonzero(close & ~np.concatenate([[False], close[:-1]]))
    run_id = np.cumsum(close & ~np.concatenate([[False], close[:-1]])) - 1
    position = np.arange(len(close)) - run_start[np.maximum(run_id, 0)]
    pair = np.flatnonzero(close & (position % 2 == 0))
    if count == 2:
        return p, n, d, x, r, c, False
    keep = np.ones(count, dtype=bool)
    i, j = pair, pair + 1
    at_start = i == 0
    at_end = j == count - 1
    keep[j[at_start]] = False  # the start absorbs its neighbour
    keep[i[at_end & ~at_start]] = False  # so does the end
    middle = ~at_start & ~at_end
    a, b = i[middle], j[middle]
    total = r[a] + r[b]
    wa = np.where(total > 0, r[a] / np.where(total > 0, total, 1.0), 0.5)
    wb = 1.0 - wa
    p, n, d, x, c = p.copy(), n.copy(), d.copy(), x.copy(), c.copy()
    p[a] = wa[:, None] * p[a] + wb[:, None] * p[b]
    c[a] = wa[:, None] * c[a] + wb[:, None] * c[b]
    x[a] = wa[:, None, None] * x[a] + wb[:, None, None] * x[b]
    blend_n = wa[:, None] * n[a] + wb[:, None] * n[b]
    blend_n /= lengths(blend_n, keepdims=True)
    blend_d = wa[:, None] * d[a] + wb[:, None] * d[b]
    blend_d -= np.einsum("ij,ij->i", blend_d, blend_n)[:, None] * blend_n
    length = lengths(blend_d, keepdims=True)
    d[a] = np.where(length > 1e-12, blend_d / np.where(length > 1e-12, length, 1.0), d[a])
    n[a] = blend_n
    keep[b] = False
    r = r.copy()
    r[a] = np.sqrt((x[a] ** 2).sum(axis=2).max(axis=1))
    return p[keep], n[keep], d[keep], x[keep], r[keep], c[keep], True


def resample_chain(chain: Chain) -> Chain:
    """Merge vertices whose sections may intersect, then split segments too long for their
    sections (see the module docstring). The chain's end vertices stay where they are.

    Merging is pairwise, in passes: each pass merges disjoint pairs of close neighbours into their
    weighted mean, until no neighbours are closer than ``r_i + r_j``. (Merging greedily into one
    running vertex lets it crawl along a densely sampled chain and swallow it: its mean then lies
    on a long chord, buried under a curved surface.)
    """
    p, n, d, x, r = chain.points, chain.normals, chain.directions, chain.sections, chain.radii
    c = np.column_stack([chain.along, chain.levels])
    for _ in range(64):  # each pass halves the runs of close pairs: a handful of passes suffice
        p, n, d, x, r, c, merged = _merge_pass(p, n, d, x, r, c)
        if not merged:
            break
    # The lids were raised for the segments as mapped: merged vertices are farther apart, and a
    # longer chord lies deeper under a curved surface, so they are raised again for these (never
    # lowered): lids sized for the segments as mapped leave merged chains unopened.
    x = raised(x, surface_clearance(p, n, x), c[:, 1])
    merged_chain = replace(chain, points=p, normals=n, directions=d, sections=x, along=c[:, 0], levels=c[:, 1])
    # Splitting, all segments at once: the fewest equal pieces no longer than 2 (r_i + r_j).
    gaps = segment_lengths(p)
    reach = r[:-1] + r[1:]
    pieces = np.where((reach > 0) & (gaps > 2 * reach), np.ceil(gaps / np.where(reach > 0, 2 * reach, 1.0)), 1).astype(np.int64)
    if len(pieces) == 0 or pieces.max() == 1:
        return merged_chain
    return subdivided(merged_chain, pieces)
