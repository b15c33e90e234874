"""Cross sections along the skeleton (paper, Section 3.2).

Along a skeleton arc from node ``c_i`` to node ``c_j``, the cross section at vertex ``s_k`` is the
profile interpolated by arc length between the arc's end profiles,

    X_k = (1 - λ_k) C_i + λ_k C_j,    λ_k = |c_i s_k| / |c_i c_j|  (lengths along the polyline),

placed in the local frame ``R_k``: profile ``u`` along ``t_k`` (across the crack), profile ``v``
along ``-n_k`` (into the object), both scaled from pattern units to object units.
"""

from __future__ import annotations

import numpy as np

from pipeline.profile import matched_samples
from pipeline.skeleton import Skeleton, SkeletonArc
from pipeline.template import CrackTemplate

#: Points per cross section.
SECTION_POINTS = 24


def arc_sections(arc: SkeletonArc, template: CrackTemplate, scale: float, count: int = SECTION_POINTS) -> np.ndarray:
    """The cross sections of one skeleton arc.

    Args:
        arc: the arc on the surface.
        template: the template whose pattern was mapped (for the arc's end profiles).
        scale: object units per pattern unit.
        count: points per section.

    Returns:
        ``(k, count, 3)`` section polygons in object space, one per polyline vertex.
    """
    start, end = template.arc_profiles(arc.arc)
    a, b = matched_samples(start, end, count)
    lengths = arc.arc_lengths
    total = lengths[-1]
    fraction = lengths / total if total > 0 else np.zeros_like(lengths)
    planar = (1.0 - fraction)[:, None, None] * a[None] + fraction[:, None, None] * b[None]  # (k, count, 2)
    planar = planar * scale
    across, down = arc.binormals, -arc.normals
    return arc.points[:, None, :] + planar[..., :1] * across[:, None, :] + planar[..., 1:] * down[:, None, :]


def skeleton_sections(skeleton: Skeleton, template: CrackTemplate, scale: float, count: int = SECTION_POINTS) -> list[np.ndarray]:
    """:func:`arc_sections` of every arc of ``skeleton``, in its order."""
    return [arc_sections(arc, template, scale, count) for arc in skeleton.arcs]
