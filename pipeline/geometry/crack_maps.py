"""Cracks as maps (issue 39, the paper's Section 7): a height map and a mask baked from the
mapped skeleton and its cross sections, instead of carved geometry (numpy and scipy only).

"Our method could directly generate a texture map and a corresponding bump map after the
description of the crack pattern": for every texel of the surface's atlas
(:mod:`pipeline.geometry.uv_atlas`) the bake finds the nearest point of the crack's chains as
grown at ``t0`` (the same ``F(t0)`` the carve sweeps, so growth animates), reads the cross
section there across the crack, and writes

* the **mask**: the share of the texel inside the crack's opening at the surface (where the
  section crosses the surface level), antialiased over one texel;
* the **height**: minus the section's depth below the surface at the texel (object units, 0
  outside), which a renderer's bump map turns into the walls' shading.

A section is ``(u, v)`` across the crack and into the object (``v`` grows inward, the surface at
the chain's ``level``), placed at a chain vertex ``s`` with binormal ``b`` as ``s + u b - v n``
(:meth:`pipeline.geometry.sweep.chain.Chain.rings`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from pipeline.geometry.sweep.chain import Chain, surface_crossings
from pipeline.geometry.uv_atlas import Texels, UVAtlas, gutter_texels, spread_into_gutters

#: Points of each section's depth profile across its opening (linear between them).
PROFILE_SAMPLES = 33
#: Texels per side of crack maps where no camera chose (see :mod:`pipeline.stages.lod`).
DEFAULT_MAP_RESOLUTION = 1024


@dataclass(frozen=True)
class MapSurface:
    """A surface ready to bake crack maps on: its atlas, the texels it covers at one resolution,
    their surface points (object space, ``(t, 3)``) and the object units a texel spans."""

    atlas: UVAtlas
    texels: Texels
    points: np.ndarray
    texel: float


@dataclass(frozen=True)
class CrackMaps:
    """A surface's crack maps at one time, over its atlas: kept sparse (a crack covers a few
    texels in a thousand; the frame cache stores every frame's).

    Attributes:
        resolution: texels per side.
        rows, columns: ``(k,)`` int32 the texels where either map is not 0.
        heights: ``(k,)`` float32 object units there, 0 on the surface, negative in the crack.
        masks: ``(k,)`` float32 in [0, 1] there, 1 inside the crack's opening.
        texel: object units one texel spans on the surface (mean).
    """

    resolution: int
    rows: np.ndarray
    columns: np.ndarray
    heights: np.ndarray
    masks: np.ndarray
    texel: float

    @property
    def height(self) -> np.ndarray:
        """``(r, r)`` float32 the height map (row 0 at ``v`` = 0)."""
        return self._image(self.heights)

    @property
    def mask(self) -> np.ndarray:
        """``(r, r)`` float32 the mask."""
        return self._image(self.masks)

    def _image(self, values: np.ndarray) -> np.ndarray:
        image = np.zeros((self.resolution, self.resolution), dtype=np.float32)
        image[self.rows, self.columns] = values
        return image


def opening(section: np.ndarray, level: float) -> tuple[float, float]:
    """Where a section ``(p, 2)`` crosses the surface ``v = level``: its ``(u_min, u_max)``
    there (equal when it does not reach the surface)."""
    low, high, found = surface_crossings(section[None], np.array([float(level)]))
    return (float(low[0]), float(high[0])) if found[0] else (0.0, 0.0)


def depth_profile(section: np.ndarray, level: float, samples: int = PROFILE_SAMPLES) -> tuple[float, float, np.ndarray]:
    """A section's opening and its depth below the surface at ``samples`` evenly spaced points
    across it (the deepest point of the section on each vertical line, object units, >= 0)."""
    low, high = opening(section, level)
    if high <= low:
        return low, high, np.zeros(samples)
    u, v = section[:, 0], section[:, 1] - level
    nu, nv = np.roll(u, -1), np.roll(v, -1)
    at = np.linspace(low, high, samples)[:, None]
    spans = (np.minimum(u, nu) <= at) & (at <= np.maximum(u, nu)) & (u != nu)
    t = (at - u) / np.where(nu != u, nu - u, 1.0)
    depth = np.where(spans, v + t * (nv - v), -np.inf).max(axis=1)
    return low, high, np.clip(depth, 0.0, None)


def _chain_profiles(chain: Chain) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per vertex: the surface point under the section's frame origin, the opening's ``(k, 2)``
    bounds, and the ``(k, PROFILE_SAMPLES)`` depth profile."""
    bounds, profiles = [], []
    for section, level in zip(chain.sections, chain.levels):
        low, high, profile = depth_profile(section, float(level))
        bounds.append((low, high))
        profiles.append(profile)
    base = chain.points - chain.levels[:, None] * chain.normals
    return base, np.array(bounds).reshape(-1, 2), np.array(profiles).reshape(-1, PROFILE_SAMPLES), chain.binormals


def bake_values(points: np.ndarray, chains: Sequence[Chain], texel: float) -> tuple[np.ndarray, np.ndarray]:
    """The crack's height and mask at surface points.

    Args:
        points: ``(t, 3)`` points on the surface, object space (texel centres).
        chains: the crack's chains as grown (object space).
        texel: object units a texel spans (the mask's antialiasing width).

    Returns:
        ``height (t,)`` (<= 0, object units) and ``mask (t,)`` in [0, 1].
    """
    height = np.zeros(len(points))
    mask = np.zeros(len(points))
    segments = []
    for chain in chains:
        if len(chain.points) < 2:
            continue
        base, bounds, profiles, binormals = _chain_profiles(chain)
        if chain.loop:
            base, bounds = np.concatenate([base, base[:1]]), np.concatenate([bounds, bounds[:1]])
            profiles, binormals = np.concatenate([profiles, profiles[:1]]), np.concatenate([binormals, binormals[:1]])
        segments.append((base, bounds, profiles, binormals))
    if not segments or not len(points):
        return height, mask
    starts = np.concatenate([base[:-1] for base, *_ in segments])
    ends = np.concatenate([base[1:] for base, *_ in segments])
    b0 = np.concatenate([bounds[:-1] for _, bounds, *_ in segments])
    b1 = np.concatenate([bounds[1:] for _, bounds, *_ in segments])
    p0 = np.concatenate([profiles[:-1] for _, _, profiles, _ in segments])
    p1 = np.concatenate([profiles[1:] for _, _, profiles, _ in segments])
    n0 = np.concatenate([binormals[:-1] for *_, binormals in segments])
    n1 = np.concatenate([binormals[1:] for *_, binormals in segments])
    reach = float(np.abs(np.concatenate([b0, b1])).max()) + 2.0 * texel
    # Only points in the crack's box can be in it (a wall's atlas has millions of texels).
    low = np.minimum(starts.min(axis=0), ends.min(axis=0)) - reach
    high = np.maximum(starts.max(axis=0), ends.max(axis=0)) + reach
    nearby = np.flatnonzero(np.all((points >= low) & (points <= high), axis=1))
    if not len(nearby):
        return height, mask
    # Candidate segments per point: those whose midpoint lies within half their length plus the reach.
    middle = 0.5 * (starts + ends)
    half = 0.5 * np.linalg.norm(ends - starts, axis=1)
    tree = cKDTree(points[nearby])
    best = np.full(len(points), np.inf)
    for k in range(len(starts)):
        near = tree.query_ball_point(middle[k], half[k] + reach)
        if not near:
            continue
        near = nearby[np.asarray(near)]
        axis = ends[k] - starts[k]
        length2 = float(axis @ axis)
        t = np.clip(((points[near] - starts[k]) @ axis) / length2 if length2 > 0 else np.zeros(len(near)), 0.0, 1.0)
        foot = starts[k] + t[:, None] * axis
        offset = points[near] - foot
        distance = np.linalg.norm(offset, axis=1)
        closer = distance < best[near]
        if not closer.any():
            continue
        near, t, offset, distance = near[closer], t[closer], offset[closer], distance[closer]
        binormal = (1 - t)[:, None] * n0[k] + t[:, None] * n1[k]
        binormal /= np.maximum(np.linalg.norm(binormal, axis=1, keepdims=True), 1e-12)
        u = np.einsum("td,td->t", offset, binormal)
        low = (1 - t) * b0[k, 0] + t * b1[k, 0]
        high = (1 - t) * b0[k, 1] + t * b1[k, 1]
        width = high - low
        inside = np.clip((np.minimum(u - low, high - u) / max(texel, 1e-12)) + 0.5, 0.0, 1.0)
        inside = np.where(width > 0, inside, 0.0)
        s = np.clip((u - low) / np.where(width > 0, width, 1.0), 0.0, 1.0) * (PROFILE_SAMPLES - 1)
        i = np.minimum(s.astype(np.int64), PROFILE_SAMPLES - 2)
        f = s - i
        depth0 = (1 - f) * p0[k, i] + f * p0[k, i + 1]
        depth1 = (1 - f) * p1[k, i] + f * p1[k, i + 1]
        depth = np.where(inside > 0, (1 - t) * depth0 + t * depth1, 0.0)
        best[near] = distance
        mask[near] = inside
        height[near] = -depth * inside
    return height, mask


def bake(texels: Texels, points: np.ndarray, chains: Sequence[Chain], texel: float) -> CrackMaps:
    """Crack maps over an atlas: :func:`bake_values` at every covered texel, written into images
    and spread into the gutters around the charts (so bilinear lookups at a chart's edge read the
    chart's own values).

    Args:
        texels: the atlas's covered texels at the maps' resolution.
        points: ``(t, 3)`` their surface points, object space.
        chains: the crack's chains as grown, object space (several cracks: all their chains).
        texel: object units per texel.
    """
    height, mask = bake_values(points, chains, texel)
    size = texels.resolution
    marked = (height != 0) | (mask != 0)
    if not marked.any():
        empty = np.zeros(0, dtype=np.int32)
        return CrackMaps(size, empty, empty, np.zeros(0, np.float32), np.zeros(0, np.float32), float(texel))
    # Spread into the gutters only round the crack's texels (a full-size distance transform of a
    # 4096-texel map costs seconds): a box of them and a margin wider than any gutter.
    margin = 2 + int(np.ceil(gutter_texels(size)))
    top = max(int(texels.rows[marked].min()) - margin, 0)
    bottom = min(int(texels.rows[marked].max()) + margin + 1, size)
    left = max(int(texels.columns[marked].min()) - margin, 0)
    right = min(int(texels.columns[marked].max()) + margin + 1, size)
    inside = (texels.rows >= top) & (texels.rows < bottom) & (texels.columns >= left) & (texels.columns < right)
    rows, columns = texels.rows[inside] - top, texels.columns[inside] - left
    covered = np.zeros((bottom - top, right - left), dtype=bool)
    covered[rows, columns] = True
    images = []
    for values in (height, mask):
        image = np.zeros(covered.shape, dtype=np.float32)
        image[rows, columns] = values[inside]
        images.append(image)
    height_image, mask_image = spread_into_gutters(images, covered)
    found_rows, found_columns = np.nonzero((height_image != 0) | (mask_image != 0))
    return CrackMaps(
        size,
        (found_rows + top).astype(np.int32),
        (found_columns + left).astype(np.int32),
        height_image[found_rows, found_columns],
        mask_image[found_rows, found_columns],
        float(texel),
    )


def texel_size(vertices: np.ndarray, faces: np.ndarray, uvs: np.ndarray, atlas_faces: np.ndarray, resolution: int) -> float:
    """Object units one texel spans: the square root of the surface's area over its area in
    texels (the charts' mean scale; xatlas keeps it nearly even across them)."""
    corners = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1).sum()
    uv = uvs[atlas_faces] * resolution
    uv_area = (
        0.5
        * np.abs(
            (uv[:, 1, 0] - uv[:, 0, 0]) * (uv[:, 2, 1] - uv[:, 0, 1]) - (uv[:, 1, 1] - uv[:, 0, 1]) * (uv[:, 2, 0] - uv[:, 0, 0])
        ).sum()
    )
    return float(np.sqrt(area / max(uv_area, 1e-30)))


def same_maps(first: CrackMaps, second: CrackMaps) -> bool:
    """Whether two crack maps are the same (they are sparse: comparing them costs little)."""
    if first is second:
        return True
    return first.resolution == second.resolution and all(
        np.array_equal(getattr(first, name), getattr(second, name)) for name in ("rows", "columns", "heights", "masks")
    )
