"""Folds (paper, Fig. 7): segments whose start ring lies ahead of their end ring, and the shrinking of
sections that removes them."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pipeline.geometry.sweep.chain import Chain

#: Factor sections are shrunk by per round of unfolding, and the most rounds.
UNFOLD_SHRINK = 0.8


UNFOLD_ROUNDS = 20


def _segment_moves(chain: Chain) -> np.ndarray:
    """``(segments, p)`` how far each ring point moves along its segment's chord (a loop's closing
    segment last): a point that does not move forward folds the tube there."""
    rings = chain.rings()
    chords = np.diff(chain.points, axis=0)
    moves = np.einsum("kpi,ki->kp", rings[1:] - rings[:-1], chords)
    if chain.loop:
        closing = np.einsum("pi,i->p", rings[0] - rings[-1], chain.points[0] - chain.points[-1])
        moves = np.vstack([moves, closing[None]])
    return moves


def folded_segments(chain: Chain) -> int:
    """Number of segments whose generalized cylinder turns inside out (see the module docstring)."""
    if len(chain.points) < 2:
        return 0
    return int(np.sum(np.any(_segment_moves(chain) <= 0.0, axis=1)))


def unfold_chain(chain: Chain) -> tuple[Chain, int]:
    """Shrink the sections at both ends of every folded segment (about their skeleton vertices)
    until no segment folds, or :data:`UNFOLD_ROUNDS` rounds have passed.

    Returns:
        The chain, and the number of segments still folded (0 unless the skeleton itself doubles
        back onto a point).
    """
    if len(chain.points) < 2:
        return chain, 0
    sections = chain.sections.copy()
    count = len(chain.points)
    segments = count if chain.loop else count - 1
    for _ in range(UNFOLD_ROUNDS):
        trial = replace(chain, sections=sections)
        folded = np.flatnonzero(np.any(_segment_moves(trial) <= 0.0, axis=1))
        if len(folded) == 0:
            return trial, 0
        shrink = np.zeros(count, dtype=bool)
        shrink[folded] = True
        shrink[(folded + 1) % count if chain.loop else np.minimum(folded + 1, segments)] = True
        sections[shrink] *= UNFOLD_SHRINK
    final = replace(chain, sections=sections)
    return final, folded_segments(final)
