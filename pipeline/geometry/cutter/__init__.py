"""The carving volume: the whole crack as one valid closed mesh, subtracted once (paper, Section 3.3).

Chains (:mod:`pipeline.geometry.sweep`) meet at n-ary nodes, where their tubes overlap. A mesh
of overlapping tubes is not a valid solid: a Boolean engine gives silently wrong answers on it
(manifold3d does), or must take the union of every tube first, which costs a Boolean the size of
the whole crack. Instead, at every n-ary node:

* each chain end there is cut where its tube has left the others (the *trim distance*: the
  smallest distance from the node beyond which no two tubes of the node come within their half
  widths of each other, with a margin, measured between spines: top-to-bottom segments of the
  sections, since tubes that lean differ most at depth); the part from the node to the cut is a
  *stub*, closed at the cut by a flat cap, and at the node by its end volume;
* the stubs of the node are united (a small Boolean: a few rings each) into a *junction solid*;
  its caps are removed, leaving open rings that are exactly the cut rings;
* each chain's *body* (between its cuts, with end volumes at leaves) is glued to the junction
  solids at those rings: the same vertices, so the pieces share faces instead of overlapping.

A chain whose tube crosses itself (:func:`folding_chains`: an exact check of the chains whose
rings fall out of order or whose frames turn sharply) is built instead as the union of the convex
hulls of its sweep's steps (:func:`hull_tube`), whole and inside its junctions' union: the set its
section sweeps, and a valid solid however the sweep folds.

A chain too short to leave its junctions becomes part of them whole, merging their unions; a
chain of (almost) no length is dropped and the nodes at its ends become one. The
result is one closed mesh whose parts (bodies and junction solids) meet only at shared rings: it
is checked (every edge shared by two faces, opposite ways) and, where gluing does not close it,
the affected component falls back to the union of whole tubes. :func:`carving_volume` returns it
with per-face part labels, so :mod:`pipeline.geometry.solid_check` can verify independently that
no part crosses itself or another.

The modules: :mod:`~pipeline.geometry.cutter.volume` (:func:`carving_volume`, :func:`joined_volume`),
:mod:`~pipeline.geometry.cutter.junctions` (trims, stubs, junction solids, assembly),
:mod:`~pipeline.geometry.cutter.folding` (tubes that cross themselves, and hull tubes),
:mod:`~pipeline.geometry.cutter.solid` (the volume as a labelled mesh, unions and closed-edge checks).
"""
