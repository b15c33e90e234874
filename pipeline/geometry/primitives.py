"""Built-in closed meshes for scenes: boxes, panes, spheres and a turned vase (object space)."""

from __future__ import annotations

import numpy as np
import trimesh

from pipeline.errors import MeshError
from pipeline.geometry.surface import SurfaceMesh


def primitive_mesh(kind: str, size: tuple[float, ...]) -> SurfaceMesh:
    """A built-in closed mesh in object space.

    * ``box``: ``size = [x, y, z]`` extents (default 1, 1, 1); ``pane``: a box, default 1 x 1 x 0.02.
    * ``sphere``: ``size = [radius]`` (default 1), an icosphere of 5,120 triangles.
    * ``vase``: ``size = [radius, height, wall]`` (default 0.5, 1.2, 0.04), a cup turned on the z axis.
    """
    if kind in ("box", "pane"):
        extents = size if len(size) == 3 else ((1.0, 1.0, 1.0) if kind == "box" else (1.0, 1.0, 0.02))
        mesh = trimesh.creation.box(extents=extents)
    elif kind == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=4, radius=size[0] if size else 1.0)
    elif kind == "vase":
        radius, height, wall = size if len(size) == 3 else (0.5, 1.2, 0.04)
        profile = np.array([[0.0, 0.0], [0.55 * radius, 0.0], [0.8 * radius, 0.25 * height], [radius, 0.75 * height],
                            [0.9 * radius, height], [0.9 * radius - wall, height], [radius - wall, 0.75 * height],
                            [0.8 * radius - wall, 0.25 * height], [0.55 * radius - wall, wall], [0.0, wall]])
        mesh = trimesh.creation.revolve(profile, sections=96)
    else:
        raise MeshError(f"unknown primitive {kind!r}")
    return SurfaceMesh(np.asarray(mesh.vertices), np.asarray(mesh.faces))
