"""Choosing, per crack and per frame, whether a crack is carved or drawn as maps (issue 39), and
how fine its maps are: by what the camera sees (numpy only).

A crack's width on screen is its widest cross section (at the surface, full grown) over the
width a pixel spans at the crack's nearest point to the camera (pinhole, horizontal ``fov``):

    pixels = width / (2 d tan(fov / 2) / image_width)

``lod = "auto"`` draws it as maps where that is below ``render.lod_pixels`` and as geometry where it
is above :data:`BAND` times that; in between it keeps the frame before's choice. The plan runs
from the scene's first frame in order, so every frame's choice is a function of the scene alone
(a farm's chunks agree) and a monotone camera move switches a crack once.

A crack's maps get texels of at most :data:`TEXELS_PER_PIXEL`-th of a pixel where the object is
nearest while drawn with maps: ``resolution`` is the smallest power of two from
:data:`MIN_RESOLUTION` to :data:`MAX_RESOLUTION` whose texel (the atlas's mean) is that fine.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.geometry.crack_maps import opening
from pipeline.geometry.object_frame import apply_transform, world_scale
from pipeline.scene.model import Scene

#: Above ``lod_pixels`` times this, an ``auto`` crack drawn as maps becomes geometry.
BAND = 1.5
#: Texels per pixel of the screen (at the object's nearest) that maps get: two, so the bump
#: map's slope is resolved where a crack is a pixel wide.
TEXELS_PER_PIXEL = 2.0
MIN_RESOLUTION = 256
MAX_RESOLUTION = 4096


@dataclass(frozen=True)
class CrackExtent:
    """Where a crack is and how wide it is, world space: the centre and radius of a sphere
    holding its skeleton, and its widest opening at the surface."""

    centre: np.ndarray
    radius: float
    widest: float


def crack_extent(chains: Sequence, to_world: np.ndarray) -> CrackExtent:
    """The extent of a crack's chains (object space, full grown) placed by ``to_world``."""
    scale = world_scale(to_world)
    points = np.concatenate([chain.points for chain in chains]) if chains else np.zeros((1, 3))
    world = apply_transform(to_world, points)
    centre = 0.5 * (world.min(axis=0) + world.max(axis=0))
    radius = float(np.linalg.norm(world - centre, axis=1).max())
    widest = 0.0
    for chain in chains:
        for section, level in zip(chain.sections, chain.levels):
            low, high = opening(section, float(level))
            widest = max(widest, high - low)
    return CrackExtent(centre, radius, widest * scale)


def pixel_span(scene: Scene, time: float, point: np.ndarray, radius: float = 0.0) -> float:
    """World units one pixel spans at ``point`` (its nearest, ``radius`` closer) at ``time``."""
    key = scene.camera.at(time)
    distance = max(float(np.linalg.norm(np.asarray(point) - np.asarray(key.origin))) - radius, 1e-9)
    return 2.0 * distance * math.tan(math.radians(scene.camera.fov) / 2.0) / scene.render.resolution[0]


def pixels_wide(scene: Scene, time: float, extent: CrackExtent) -> float:
    """How many pixels the crack's widest section spans at its nearest point."""
    return extent.widest / pixel_span(scene, time, extent.centre, extent.radius)


def plan(
    scene: Scene, extents: dict[tuple[int, int], CrackExtent], first: int, last: int
) -> dict[int, dict[tuple[int, int], str]]:
    """How each crack (object index, crack index) is drawn at each frame ``first..last``.

    Cracks whose ``lod`` is ``geometry`` or ``maps`` are that at every frame; ``auto`` ones
    follow the band (module docstring), from the choice at ``first``: maps below ``lod_pixels``,
    else geometry.
    """
    lower = scene.render.lod_pixels
    upper = BAND * lower
    chosen: dict[int, dict[tuple[int, int], str]] = {}
    state: dict[tuple[int, int], str] = {}
    for frame in range(first, last + 1):
        time = scene.frame_time(frame)
        row = {}
        for (index, k), extent in extents.items():
            lod = scene.objects[index].cracks[k].lod
            if lod != "auto":
                row[(index, k)] = lod
                continue
            wide = pixels_wide(scene, time, extent)
            before = state.get((index, k))
            if before is None:
                now = "maps" if wide < lower else "geometry"
            elif before == "maps":
                now = "geometry" if wide > upper else "maps"
            else:
                now = "maps" if wide < lower else "geometry"
            state[(index, k)] = row[(index, k)] = now
        chosen[frame] = row
    return chosen


def map_resolution(
    scene: Scene, frames: dict[int, str], extent: CrackExtent, area: float, coverage: float, frame_times: dict[int, float]
) -> int:
    """Texels per side of an object's crack maps.

    Args:
        frames: frame -> how the object's nearest crack is drawn (``maps`` frames count).
        extent: the object's cracks' extent (world).
        area: the object's surface area, world units squared.
        coverage: the share of its atlas its charts cover.
        frame_times: frame -> seconds.
    """
    spans = [
        pixel_span(scene, frame_times[frame], extent.centre, extent.radius) for frame, how in frames.items() if how == "maps"
    ]
    if not spans:
        return MIN_RESOLUTION
    texel = min(spans) / TEXELS_PER_PIXEL
    needed = math.sqrt(area / max(coverage, 1e-6)) / max(texel, 1e-12)
    resolution = MIN_RESOLUTION
    while resolution < needed and resolution < MAX_RESOLUTION:
        resolution *= 2
    return resolution
