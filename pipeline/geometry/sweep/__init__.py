"""The sweep: cross sections along the skeleton, joined into chains and tubes (paper, Sections 3.2-3.4).

The skeleton's arcs are joined into *chains*: maximal runs of arcs through binary nodes (a chain
ends at every leaf, n-ary node and boundary stop; a cycle of binary nodes is a loop). Each chain
is swept into pieces of tube: rings (the cross sections placed in their frames) joined by strips,
with an end volume at a leaf and an open or capped end where :mod:`pipeline.geometry.cutter`
joins the chains meeting at an n-ary node.

Cross sections (Section 3.2): along an arc from ``c_i`` to ``c_j`` the section at ``s_k`` is the
profile interpolated by arc length, ``X_k = (1 - λ_k) C_i + λ_k C_j``, placed in the frame
``R_k``: ``u`` along ``t_k``, ``v`` along ``-n_k``. Open profiles are closed with a lid above the
surface, high enough to clear the surface's deviation from the section's plane (its curvature
across the crack and along the chord between skeleton vertices), and at least half the section's
radius, so that the tube opens the surface all along the crack; closed profiles that reach above
the surface (glass, ice) have that part stretched up to the same clearance. On a carrier surface (Section
3.5) every section is lowered by the gap between the carrier and the object, so that depths are
measured from the object's surface while the lid stays above the carrier.

End volumes (Fig. 6): the end section swept forward about the end vertex's normal axis, as a
quarter-ellipse dome of a few rings, then closed by a flat triangulated cap. A section that has
shrunk to a point (leaves of animated patterns) ends in an apex instead.

Adaptive resampling (Section 3.4), per chain with its end vertices fixed:

* merge two consecutive vertices when ``δ_ij < r_i + r_j`` into
  ``s_k = (r_i s_i + r_j s_j) / (r_i + r_j)``, ``X_k = (r_i X_i + r_j X_j) / (r_i + r_j)``;
* split a segment that is too long for its sections. The paper prints the split condition as
  ``r_i + r_j < 2 δ_ij``, which with the merge condition leaves no stable length at all; we read
  it as ``2 (r_i + r_j) < δ_ij`` and split into the fewest equal pieces no longer than
  ``2 (r_i + r_j)`` (each then at least ``r_i + r_j``, so merging does not undo it).

A segment *folds* when some point of its start ring lies ahead of the matching point of its end
ring along the segment: the generalized cylinder then turns inside out and intersects itself
(Fig. 7). Merging leaves folds only where the skeleton turns by more than about 90 degrees within
a section's width; :func:`unfold_chain` shrinks the sections there (about their skeleton vertex)
until no segment folds: the paper's intent, a volume swept along the skeleton, is kept, with a
crack narrower at a hairpin than its profile says.

Frames roll towards the surface normal a little at each vertex (:func:`steady_frames`); where a
thin section's frame is set back onto the normal in one step instead, the strip over that step
would twist the section through itself, so the chain is cut there (:func:`split_at_rolls`) and the
section turns in place, at a junction of the two pieces.

The modules, one concern each: :mod:`~pipeline.geometry.sweep.chain` (the chain and the chains made
from it), :mod:`~pipeline.geometry.sweep.sections` (cross sections and lids),
:mod:`~pipeline.geometry.sweep.building` (chains from a skeleton), :mod:`~pipeline.geometry.sweep.resampling`
(Section 3.4), :mod:`~pipeline.geometry.sweep.frames` (section frames and tilts),
:mod:`~pipeline.geometry.sweep.cuts` (where chains are cut), :mod:`~pipeline.geometry.sweep.folds` (Fig. 7),
:mod:`~pipeline.geometry.sweep.tubes` (tubes and their end volumes).
"""
