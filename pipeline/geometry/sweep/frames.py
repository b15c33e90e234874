"""Section frames along a chain: rolled a little towards the surface normal at each vertex, and their
tilts refined so that consecutive sections do not cross."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from pipeline.geometry.skeleton import cross3, dot3, unit3
from pipeline.geometry.sweep.chain import Chain, subdivided
from pipeline.geometry.vectors import cross, lengths


def frame_blend(
    normal_a: np.ndarray, normal_b: np.ndarray, direction_a: np.ndarray, direction_b: np.ndarray, weight_a: float, weight_b: float
) -> tuple[np.ndarray, np.ndarray]:
    """The weighted mean of two frames, re-orthonormalized (plain floats: called per vertex)."""
    na, nb, da, db = normal_a.tolist(), normal_b.tolist(), direction_a.tolist(), direction_b.tolist()
    n = [weight_a * a + weight_b * b for a, b in zip(na, nb)]
    length = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    n = [x / length for x in n]
    d = [weight_a * a + weight_b * b for a, b in zip(da, db)]
    along = d[0] * n[0] + d[1] * n[1] + d[2] * n[2]
    d = [x - along * y for x, y in zip(d, n)]
    length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    return np.array(n), (np.array([x / length for x in d]) if length > 1e-12 else direction_a)


def steady_frames(chain: Chain) -> Chain:
    """The chain's frames with their roll (rotation about the direction of travel) limited.

    Frames are carried from vertex to vertex by the smallest rotation that turns one direction of
    travel into the next (they do not twist on their own), then rolled towards the surface normal
    there, by at most a quarter of the section's width over its depth (the glass templates' blades
    are a thousand times deeper than wide). The limit was set when :func:`tube_mesh` split the
    walls by outline order and a roll bent them into each other; split by depth they bow together,
    but off the blend of the two rings by about the roll times the depth between outline points,
    so a frame free to roll needs rings no more than about ``2 w / dv`` apart in roll to keep its
    slot where its rings put it (1.6 degrees for the 1:500 blades). On a thin blade the limit lets
    the frame drift off the surface normal where the surface banks under the chain; past a right
    angle it is set back in one step
    (below). A surface normal that jitters from face to face is thereby smoothed; a surface that
    really twists the crack is followed a little later.
    The directions of travel are taken from the polyline (central differences), so that the
    frames, the end volumes and the rings agree with where the chain really goes.
    """
    count = len(chain.points)
    if count < 2:
        return chain
    # Directions of travel from the polyline itself (central differences), in each tangent plane.
    points = chain.points
    if chain.loop:
        tangent = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)
    else:
        tangent = (
            np.vstack([points[1] - points[0], points[2:] - points[:-2], points[-1] - points[-2]])
            if count > 2
            else np.vstack([points[1] - points[0]] * 2)
        )
    normals = chain.normals.copy()
    tangent = tangent - np.einsum("ij,ij->i", tangent, normals)[:, None] * normals
    size = lengths(tangent, keepdims=True)
    directions = np.where(size > 1e-300, tangent / np.where(size > 1e-300, size, 1.0), chain.directions)
    width = np.ptp(chain.sections[..., 0], axis=1)
    reach = np.maximum(np.abs(chain.sections[..., 1]).max(axis=1), 1e-300)
    limit = 0.25 * width / reach
    frame_n = normals[0] - (normals[0] @ directions[0]) * directions[0]
    frame_n /= np.linalg.norm(frame_n)
    # Plain floats in the loop: it runs once per vertex, and numpy's per-call cost on 3-vectors
    # was a quarter of the whole sweep.
    dirs, norms, limits = directions.tolist(), normals.tolist(), limit.tolist()
    n = frame_n.tolist()
    out = [n]
    for k in range(1, count):
        a, b = dirs[k - 1], dirs[k]
        cosine = dot3(a, b)
        if cosine > -0.999999:
            s = [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
            f, g = dot3(s, n) / (1.0 + cosine), 2.0 * dot3(a, n)
            n = [n[i] - f * s[i] + g * b[i] for i in range(3)]  # rotation taking a to b
        along = dot3(n, b)
        n = unit3([n[i] - along * b[i] for i in range(3)])
        target_along = dot3(norms[k], b)
        target = [norms[k][i] - target_along * b[i] for i in range(3)]
        size = math.sqrt(dot3(target, target))
        if size > 0:
            target = [x / size for x in target]
            angle = math.atan2(dot3(b, cross3(n, target)), dot3(n, target))
            # A frame carried more than a right angle off the surface normal has been turned over
            # by the transport (a sharp turn that also pitches): it is set back onto the normal,
            # since a section upside down folds whatever the roll limit.
            if abs(angle) <= math.pi / 2:
                angle = max(-limits[k], min(limits[k], angle))
            side = cross3(b, n)
            c, si = math.cos(angle), math.sin(angle)
            n = [c * n[i] + si * side[i] for i in range(3)]
        out.append(n)
    new_normals = np.array(out)
    new_directions = directions - np.einsum("ij,ij->i", directions, new_normals)[:, None] * new_normals
    new_directions /= lengths(new_directions, keepdims=True)
    return replace(chain, normals=new_normals, directions=new_directions)


#: Most rings inserted into one segment by :func:`refine_tilts`.
MAX_TILT_STEPS = 32


def _tilt_excess(chain: Chain) -> np.ndarray:
    """``(k - 1,)`` per segment, how far its rings lean against each other across the section
    (see :func:`refine_tilts`) as a multiple of half the section's width: above 1 the walls of a
    thin section may cross between the rings."""
    across = cross(chain.normals, chain.directions)
    width = np.ptp(chain.sections[..., 0], axis=1)
    reach = np.abs(chain.sections[..., 1]).max(axis=1)
    lean = np.maximum(
        np.abs(np.einsum("ij,ij->i", chain.normals[1:], across[:-1])),
        np.abs(np.einsum("ij,ij->i", chain.normals[:-1], across[1:])),
    )
    return lean * np.maximum(reach[:-1], reach[1:]) / np.maximum(0.5 * np.minimum(width[:-1], width[1:]), 1e-300)


def refine_tilts(chain: Chain) -> Chain:
    """Insert rings into segments where consecutive rings tilt against each other by more than
    half the section's width at its depth.

    Where a chain turns across the surface and over it at once, the depth direction of one ring
    leans towards the across direction of the next (by about the product of the two turns): a
    section a thousand times deeper than wide then crosses itself between the rings. The lean
    falls with the square of the turn, so ``m`` rings per segment cut it by ``m²`` once the frames
    are carried over the shorter steps again (:func:`steady_frames`); the new rings here are plain
    interpolations, for that.

    Since :func:`tube_mesh` splits both walls' quads the same way in depth, a lean no longer bends
    the two walls into each other between rings; the rings added here still keep thin blades open
    and whole on curved meshes (without them, less of a thin crack opens the surface).
    """
    count = len(chain.points)
    if count < 2:
        return chain
    excess = _tilt_excess(chain)
    pieces = np.clip(np.ceil(np.sqrt(np.maximum(excess, 1.0))), 1, MAX_TILT_STEPS).astype(np.int64)
    if pieces.max() == 1:
        return chain
    return subdivided(chain, pieces)


#: Most rounds of :func:`settle_tilts`.
TILT_ROUNDS = 2


def settle_tilts(chain: Chain) -> Chain:
    """:func:`refine_tilts` and :func:`steady_frames` in turn until no segment needs more rings
    (or :data:`TILT_ROUNDS` rounds): carrying the frames again over the shorter steps changes
    their roll, which can leave a segment that tilts too much once more."""
    for _ in range(TILT_ROUNDS):
        refined = refine_tilts(chain)
        if len(refined.points) == len(chain.points):
            break
        chain = steady_frames(refined)  # frames carried again over the new, shorter steps
    return chain
