"""Keeping a sweep clear of its object: vertices added where the object dips below the straight sweep
under a carrier, and each vertex's gap measured again down its own normal."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pipeline.geometry.carrier import gaps_along_normals
from pipeline.geometry.surface import SurfaceMesh, ray_hits
from pipeline.geometry.sweep.chain import Chain, interpolated, releveled, segment_steps
from pipeline.geometry.sweep.sections import raised, surface_clearance
from pipeline.geometry.vectors import lengths

#: Under a carrier, how far the object may dip below the straight sweep between two vertices, as
#: a share of the section's depth below the surface there, before a vertex is added; at most
#: DIP_SAMPLES places per segment are probed (one per edge of the object), DIP_PASSES times.
OBJECT_DIP = 0.25


DIP_SAMPLES = 8


DIP_PASSES = 3


#: The gap down a turned normal may be up to this many times the gap as mapped (where the normal
#: has turned far from the carrier's: see docs/explanation/carving-volumes.md).
GAP_SLACK = 3.0


#: How far up its normal, in its section's radii, the object's surface is looked for above a
#: vertex of a chain swept on the object itself (see :func:`clear_of_object`).
SINK_REACH = 4.0


def on_object(chain: Chain, beneath: SurfaceMesh) -> Chain:
    """A carrier chain whose sections hang from the object's surface down each final normal,
    with vertices added where the object dips below the straight sweep between two vertices by
    more than :data:`OBJECT_DIP` of the section's depth there (a shallow tip over a bump of the
    object would otherwise cut through it)."""
    if len(chain.points) == 0:
        return chain
    chain = releveled(chain, gaps_along_normals(beneath, chain.points, chain.normals, chain.levels, _gap_reach(chain)))
    for _ in range(DIP_PASSES):
        deeper = _with_dips(chain, beneath)
        if deeper is chain:
            break
        chain = deeper
    return chain


def clear_of_object(chains: list[Chain], mesh: SurfaceMesh) -> list[Chain]:
    """Chains swept on ``mesh`` itself, each lid raised by how far the object's surface lies above
    its vertex and above the segments next to it, up their normals (rays that leave the object
    within :data:`SINK_REACH` radii; the segments probed at up to :data:`DIP_SAMPLES` places, one
    per edge of the object).

    The skeleton lies on the surface, but resampling merges vertices into weighted means, which
    lie under a curved surface, and the rings added later lie on their chords: below lids sized
    for the vertex, part of the crack would not open the surface. Between vertices a rough surface
    can rise over the chord with no turn of the normals to tell. Each section's part above the vertex is
    stretched up (:func:`pipeline.geometry.sweep.sections.raised`) to clear the highest of those by the
    clearance the vertex's own lid had; a chain with nothing under the surface is returned as it is.
    """
    if not chains:
        return chains
    sampled = [_segment_probes(chain, mesh) for chain in chains]
    probes = [probe for *_, probe in sampled]
    points = np.concatenate([chain.points for chain in chains] + [probe.points for probe in probes])
    normals = np.concatenate([chain.normals for chain in chains] + [probe.normals for probe in probes])
    reach = SINK_REACH * np.concatenate([chain.radii for chain in chains] + [probe.radii for probe in probes])
    faces, distances = ray_hits(mesh.corners, points, normals, reach, mesh.face_bounds)
    # Only a ray that leaves the object started inside it; one that enters another part (a leg
    # beside the crack) started outside.
    leaving = (faces >= 0) & (np.einsum("ij,ij->i", mesh.face_normals[np.maximum(faces, 0)], normals) > 0)
    counts = [len(chain.points) for chain in chains] + [len(probe.points) for probe in probes]
    sinks = np.split(np.where(leaving, distances, 0.0), np.cumsum(counts)[:-1])
    lifted = []
    for chain, sink, probe_sink, (a, b, which, _, _) in zip(chains, sinks[: len(chains)], sinks[len(chains) :], sampled):
        if not (sink > 0).any() and not (probe_sink > 0).any():
            lifted.append(chain)
            continue
        # A segment's highest surface is cleared by the lids at both its ends (the lid between
        # two rings is their blend).
        over_segment = np.zeros(len(a))
        np.maximum.at(over_segment, which, probe_sink)
        need = sink.copy()
        np.maximum.at(need, a, over_segment)
        np.maximum.at(need, b, over_segment)
        clearance = np.where(need > 0, surface_clearance(chain.points, chain.normals, chain.sections) + need, 0.0)
        lifted.append(replace(chain, sections=raised(chain.sections, clearance, chain.levels)))
    return lifted


def _gap_reach(chain: Chain) -> np.ndarray:
    """How far down each vertex's normal the object is looked for: GAP_SLACK times the gap as
    measured, plus the section's depth below it. Further down, the ray has slipped past the
    object's edge where its normal grazes the surface, and the measured gap is kept."""
    return GAP_SLACK * chain.levels + np.maximum(chain.sections[..., 1].max(axis=1) - chain.levels, 0.0)


def _segment_probes(chain: Chain, mesh: SurfaceMesh) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Chain]:
    """Where the object is probed between a chain's vertices: up to :data:`DIP_SAMPLES` places
    per segment, one per edge of ``mesh``, evenly inside it.

    Returns:
        Each segment's start and end vertex ``(s,)``, the segment of each probe and its ``λ``
        ``(j,)``, and the probes as a chain of interpolated vertices (:func:`interpolated`).
    """
    n = len(chain.points)
    a = np.arange(n if chain.loop and n > 2 else max(n - 1, 0))
    b = (a + 1) % max(n, 1)
    steps = lengths(chain.points[b] - chain.points[a])
    per = np.clip(np.ceil(steps / mesh.mean_edge), 1, DIP_SAMPLES).astype(np.int64)
    which, rank = segment_steps(per)
    lam = (rank + 1.0) / (per[which] + 1.0)
    return a, b, which, lam, interpolated(chain, a[which], b[which], lam)


def _with_dips(chain: Chain, beneath: SurfaceMesh) -> Chain:
    """One pass of :func:`on_object`'s added vertices: in each segment, the sample where the
    object lies deepest below the straight sweep, if deeper than allowed; else ``chain`` itself."""
    n = len(chain.points)
    if (n if chain.loop and n > 2 else n - 1) <= 0:
        return chain
    a, b, which, lam, probe = _segment_probes(chain, beneath)
    gaps = gaps_along_normals(beneath, probe.points, probe.normals, probe.levels, _gap_reach(probe))
    depth = probe.sections[..., 1].max(axis=1) - probe.levels
    excess = (gaps - probe.levels) - OBJECT_DIP * np.maximum(depth, 0.0)
    deep = np.flatnonzero(excess > 0)
    if len(deep) == 0:
        return chain
    by_segment = deep[np.lexsort((excess[deep], which[deep]))]
    chosen = by_segment[np.append(which[by_segment][1:] != which[by_segment][:-1], True)]  # each segment's deepest
    # The new vertex order: each vertex, then its segment's added sample (lambda 0 copies a vertex).
    order = np.argsort(np.concatenate([np.arange(n), which[chosen] + 0.5]), kind="stable")
    ends_a = np.concatenate([np.arange(n), a[which[chosen]]])[order]
    ends_b = np.concatenate([np.arange(n), b[which[chosen]]])[order]
    grown = interpolated(chain, ends_a, ends_b, np.concatenate([np.zeros(n), lam[chosen]])[order])
    return releveled(grown, np.concatenate([chain.levels, gaps[chosen]])[order])
