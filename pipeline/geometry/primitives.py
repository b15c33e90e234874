"""Built-in closed meshes for scenes: boxes, panes, spheres and turned solids (object space).

Turned solids are profiles revolved about the z axis: a closed outline in the ``(r, z)``
half-plane from the axis at the bottom to the axis at the top (the outer wall up, the inner wall
back down for a cup), drawn as a centripetal Catmull-Rom spline through control points with
sharp corners where listed, so that the surface is smooth enough for smooth shading.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pipeline.crack.profile import catmull_rom, resample_polyline
from pipeline.errors import MeshError
from pipeline.geometry.surface import SurfaceMesh
from pipeline.geometry.vectors import segment_lengths

if TYPE_CHECKING:  # trimesh takes a second to import: loaded when a primitive is built, not for a scene's sizes
    import trimesh

#: Sizes each primitive takes, and their defaults.
PRIMITIVE_SIZES: dict[str, tuple[str, tuple[float, ...]]] = {
    "box": ("[x, y, z] extents", (1.0, 1.0, 1.0)),
    "pane": ("[x, y, z] extents", (1.0, 1.0, 0.02)),
    "sphere": ("[radius]", (1.0,)),
    "vase": ("[radius, height, wall]", (0.5, 1.2, 0.04)),
    "wineglass": ("[radius, height, wall]", (0.4, 1.0, 0.02)),
    "egg": ("[radius, height] or [radius, height, wall] (a shell)", (0.35, 1.0)),
    "mushroom": ("[cap radius, height, stem radius]", (0.5, 0.8, 0.12)),
}


def primitive_size_problem(kind: str, size: tuple[float, ...]) -> str | None:
    """What is wrong with ``size`` for primitive ``kind`` (None when it makes a valid solid)."""
    what, default = PRIMITIVE_SIZES[kind]
    if kind == "egg" and len(size) == 3:
        if any(not (value > 0) for value in size):
            return f"an egg's sizes must be > 0, got {list(size)}"
        if not size[2] < 0.25 * min(size[0], size[1]):
            return f"the eggshell's wall ({size[2]:g}) must be thinner than a quarter of its radius ({0.25 * size[0]:g})"
        return None
    if size and len(size) != len(default):
        return f"a {kind} takes size = {what} ({len(default)} number(s)), got {len(size)}"
    if any(not (value > 0) for value in size):
        return f"a {kind}'s sizes must be > 0, got {list(size)}"
    if kind == "mushroom" and size and not size[2] < 0.8 * size[0]:
        return f"the mushroom's stem ({size[2]:g}) must be thinner than 0.8 of its cap radius ({0.8 * size[0]:g})"
    if kind in ("vase", "wineglass") and size:
        radius, height, wall = size
        if not wall < 0.5 * radius:
            return f"the vase's wall ({wall:g}) must be thinner than half its radius ({0.5 * radius:g})"
        if not wall < 0.5 * height:
            return f"the vase's wall ({wall:g}) must be thinner than half its height ({0.5 * height:g})"
    return None


def turned(outline: np.ndarray, corners: tuple[int, ...] = (), sections: int = 128, samples: int = 96) -> trimesh.Trimesh:
    """A solid of revolution about z.

    Args:
        outline: ``(k, 2)`` control points ``(r, z)``, from ``(0, z_bottom)`` on the axis round to
            ``(0, z_top)`` on the axis; ``r > 0`` in between.
        corners: indices of sharp control points.
        sections: segments around the axis.
        samples: points along the outline (evenly spaced by length, control points kept exactly).
    """
    dense = catmull_rom(outline, closed=False, samples_per_segment=32, corners=corners)
    # Even spacing along the outline, with every control point kept so corners stay sharp.
    pieces = []
    lengths = segment_lengths(outline)
    for k in range(len(outline) - 1):
        segment = dense[32 * k : 32 * (k + 1) + 1]
        count = max(2, int(round(samples * lengths[k] / lengths.sum())) + 1)
        pieces.append(resample_polyline(segment, count, closed=False)[:-1])
    line = np.vstack(pieces + [outline[-1:]])
    line[0, 0] = line[-1, 0] = 0.0  # exactly on the axis: revolve closes the poles
    import trimesh

    return trimesh.creation.revolve(line, sections=sections)


def vase_outline(radius: float, height: float, wall: float) -> tuple[np.ndarray, tuple[int, ...]]:
    """The vase's outline (a cup with a flat foot, a belly and a narrower rim) and its sharp corners."""
    outline = np.array(
        [
            [0.0, 0.0],
            [0.55 * radius, 0.0],  # the foot
            [0.8 * radius, 0.25 * height],
            [radius, 0.7 * height],
            [0.9 * radius, height],  # outer wall up
            [0.9 * radius - wall, height],  # the rim
            [radius - wall, 0.7 * height],
            [0.8 * radius - wall, 0.25 * height],  # inner wall down
            [0.55 * radius - wall, wall],
            [0.0, wall],  # the inside bottom
        ]
    )
    return outline, (0, 1, 4, 5, 9)


def wineglass_outline(radius: float, height: float, wall: float) -> tuple[np.ndarray, tuple[int, ...]]:
    """A wine glass (paper, Fig. 12): a round foot, a thin stem, a tulip bowl open at the top."""
    stem = max(0.06 * radius, 2.5 * wall)
    outline = np.array(
        [
            [0.0, 0.0],
            [0.75 * radius, 0.0],
            [0.75 * radius, 0.02 * height],  # the foot
            [stem, 0.06 * height],
            [stem, 0.36 * height],  # the stem
            [0.75 * radius, 0.46 * height],
            [radius, 0.68 * height],
            [0.85 * radius, height],  # bowl, outside up
            [0.85 * radius - wall, height],  # the rim
            [radius - wall, 0.68 * height],
            [0.75 * radius - wall, 0.47 * height + wall],  # bowl, inside down
            [0.0, 0.40 * height],  # the bowl's bottom
        ]
    )
    return outline, (0, 1, 2, 7, 8, 11)


def egg_outline(radius: float, height: float) -> tuple[np.ndarray, tuple[int, ...]]:
    """An egg: wider below, a sharper top (paper, Fig. 11)."""
    t = np.linspace(0.0, np.pi, 17)
    z = 0.5 * height * (1 - np.cos(t))
    r = radius * np.sin(t) * (1 + 0.12 * np.cos(t))  # fuller at the bottom
    return np.column_stack([r, z]), ()


def mushroom_outline(cap: float, height: float, stem: float) -> tuple[np.ndarray, tuple[int, ...]]:
    """A mushroom (paper, Fig. 14): a stem flaring at its foot, a domed cap with a rim beneath."""
    outline = np.array(
        [
            [0.0, 0.0],
            [1.3 * stem, 0.0],
            [stem, 0.1 * height],
            [0.9 * stem, 0.55 * height],  # the stem
            [0.95 * stem, 0.62 * height],
            [0.8 * cap, 0.6 * height],
            [cap, 0.66 * height],  # under the cap
            [0.95 * cap, 0.78 * height],
            [0.6 * cap, 0.95 * height],
            [0.0, height],  # the cap's dome
        ]
    )
    return outline, (0, 1, 4, 6, 9)


def primitive_mesh(kind: str, size: tuple[float, ...]) -> SurfaceMesh:
    """A built-in closed mesh in object space (see :data:`PRIMITIVE_SIZES`).

    * ``box``: ``size = [x, y, z]`` extents; ``pane``: a box, default 1 x 1 x 0.02.
    * ``sphere``: ``size = [radius]``, an icosphere of 5,120 triangles.
    * ``vase``: ``size = [radius, height, wall]``, a cup turned on the z axis; ``wineglass`` the same
      sizes, a foot, a stem and a bowl; ``egg``: ``[radius, height]``; ``mushroom``:
      ``[cap radius, height, stem radius]``, a stem and a domed cap (all turned on z, base at z = 0).

    Raises:
        MeshError: an unknown kind, or a size that does not make a valid solid.
    """
    if kind not in PRIMITIVE_SIZES:
        raise MeshError(f"unknown primitive {kind!r}; known: {', '.join(PRIMITIVE_SIZES)}")
    problem = primitive_size_problem(kind, size)
    if problem:
        raise MeshError(problem)
    size = size or PRIMITIVE_SIZES[kind][1]
    import trimesh

    if kind in ("box", "pane"):
        mesh = trimesh.creation.box(extents=size)
    elif kind == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=4, radius=size[0])
    elif kind == "egg" and len(size) == 3:
        # A shell: the egg, and inside it a smaller egg turned inside out (the cavity).
        radius, height, wall = size
        outer = turned(*egg_outline(radius, height))
        inner = turned(*egg_outline(radius - wall, height - 2 * wall))
        inner.apply_translation([0.0, 0.0, wall])
        vertices = np.vstack([outer.vertices, inner.vertices])
        faces = np.vstack([outer.faces, inner.faces[:, ::-1] + len(outer.vertices)])
        return SurfaceMesh(vertices, faces)
    else:
        outline, corners = {
            "vase": vase_outline,
            "wineglass": wineglass_outline,
            "egg": egg_outline,
            "mushroom": mushroom_outline,
        }[kind](*size)
        mesh = turned(outline, corners, samples=160 if kind == "wineglass" else 96)
    return SurfaceMesh(np.asarray(mesh.vertices), np.asarray(mesh.faces))
