"""What to tell a user whose crack anchor or direction does not fit the object, in world space.

A scene places a crack with world-space numbers; a message in object space (after the object's
scale, rotation and translation) is of no use to the person who typed them. Each function here
returns the message and a hint ready to paste (``ray = [...]``, ``at = [...]``, ``toward = [...]``),
rounded to the precision the user typed, and checked: a suggested ray is cast again after
rounding, and is only offered when it hits. Pure numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pipeline.geometry.object_frame import apply_transform, world_scale
from pipeline.geometry.surface import SurfaceMesh
from pipeline.geometry.vectors import lengths

#: Most decimals a hint is printed with (the precision of any scene a person types).
MAX_DECIMALS = 6


def typed_decimals(values: Sequence[float]) -> int:
    """Decimals of the most precise of ``values`` as a person typed them (their shortest repr):
    ``[0.0, -4.0, 2.5]`` -> 1, ``[1, 2, 3]`` -> 0, ``[1e-3]`` -> 3; at most :data:`MAX_DECIMALS`."""
    most = 0
    for value in values:
        text = repr(float(value))
        if not math.isfinite(float(value)):
            continue
        mantissa, _, exponent = text.partition("e")
        digits = mantissa.partition(".")[2].rstrip("0")
        most = max(most, len(digits) - (int(exponent) if exponent else 0))
    return min(max(most, 0), MAX_DECIMALS)


def shown(values: Sequence[float] | np.ndarray, decimals: int) -> str:
    """``values`` as a TOML array with ``decimals`` decimals (at least one, so it reads as floats)."""
    places = max(decimals, 1)
    parts = []
    for value in np.asarray(values, dtype=np.float64).ravel():
        text = f"{value:.{places}f}"
        if "." in text:
            text = text.rstrip("0")
            text = text + "0" if text.endswith(".") else text
        parts.append("0.0" if float(text) == 0 else text)
    return "[" + ", ".join(parts) + "]"


def _world_mesh(mesh: SurfaceMesh, to_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(n, 3)`` world-space vertices and ``(m, 3)`` face centroids of ``mesh``."""
    vertices = apply_transform(to_world, mesh.vertices)
    return vertices, vertices[mesh.faces].mean(axis=1)


def _ray_distances(points: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """``(n,)`` distance of each point from the ray (the half line ``t >= 0``)."""
    along = np.maximum((points - origin) @ direction, 0.0)
    return lengths(points - (origin + along[:, None] * direction))


def _hits(mesh: SurfaceMesh, to_object: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> bool:
    return mesh.cast_ray(apply_transform(to_object, origin), to_object[:3, :3] @ direction) is not None


def ray_miss_message(mesh: SurfaceMesh, to_world: np.ndarray, origin: Sequence[float], direction: Sequence[float]) -> str:
    """Why a world-space ray misses the object, where the object comes closest to it, and a ray
    from the same origin that hits it.

    Args:
        mesh: the object, object space.
        to_world: ``(4, 4)`` object-to-world matrix.
        origin, direction: ``(3,)`` the ray as the scene gives it, world space.
    """
    typed = list(origin) + list(direction)
    decimals = max(typed_decimals(typed), 2)
    origin = np.asarray(origin, dtype=np.float64)
    direction = np.asarray(direction, dtype=np.float64)
    length = float(np.linalg.norm(direction))
    if not (np.isfinite(length) and length > 0):
        return f"the ray's direction {shown(direction, decimals)} is zero: give a direction towards the object"
    unit = direction / length
    to_object = np.linalg.inv(to_world)
    vertices, centroids = _world_mesh(mesh, to_world)
    message = f"the ray from {shown(origin, decimals)} along {shown(direction, decimals)} misses the object"
    distances = _ray_distances(vertices, origin, unit)
    near = int(np.argmin(distances))
    gap = float(distances[near])
    if np.all((vertices - origin) @ unit <= 0):
        message += " (it points away from the object)"
    message += f"; the object's nearest point to it is {shown(vertices[near], decimals)}, {gap:.3g} from the ray"
    # Aim at the face centroid nearest the ray: inside a face, so the ray cannot graze an edge.
    for face in np.argsort(_ray_distances(centroids, origin, unit))[:8]:
        aim = centroids[face] - origin
        if not np.linalg.norm(aim) > 0:
            continue
        aim = aim / np.abs(aim).max()
        for places in range(decimals, MAX_DECIMALS + 1):
            rounded_origin, rounded_aim = np.round(origin, places), np.round(aim, places)
            if np.linalg.norm(rounded_aim) > 0 and _hits(mesh, to_object, rounded_origin, rounded_aim):
                return message + f"; this ray hits it: ray = {shown(np.concatenate([rounded_origin, rounded_aim]), places)}"
    return message + "; aim the ray at that point"


def off_surface_message(
    mesh: SurfaceMesh, to_world: np.ndarray, point: Sequence[float], distance: float, tolerance: float
) -> str:
    """Why a world-space anchor point is not on the object, and the surface point nearest to it.

    Args:
        point: ``(3,)`` the anchor as the scene gives it, world space.
        distance, tolerance: object units (converted to world units here).
    """
    decimals = max(typed_decimals(point), 2)
    scale = world_scale(to_world)
    to_object = np.linalg.inv(to_world)
    face, weights, _ = mesh.closest_point(apply_transform(to_object, np.asarray(point, dtype=np.float64)))
    nearest = apply_transform(to_world, weights @ mesh.vertices[mesh.faces[face]])
    return (
        f"anchor {shown(point, decimals)} is {distance * scale:.4g} from the surface "
        f"(tolerance {tolerance * scale:.4g}, world units); the nearest surface point is "
        f"at = {shown(nearest, max(decimals, 3))}, or give a ray to cast onto the object"
    )


def world_normal(to_world: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """``(3,)`` unit world-space normal of an object-space ``normal`` (the inverse transpose)."""
    turned = np.linalg.inv(to_world[:3, :3]).T @ np.asarray(normal, dtype=np.float64)
    return turned / np.linalg.norm(turned)


def toward_message(toward: Sequence[float], normal: np.ndarray) -> str:
    """Why ``toward`` cannot orient a crack whose anchor has world-space ``normal`` ``(3,)``, and a
    direction along the surface to use instead (the world axis most across the normal, flattened)."""
    decimals = max(typed_decimals(toward), 2)
    axes = np.eye(3)
    axis = axes[int(np.argmin(np.abs(axes @ normal)))]
    along = axis - (axis @ normal) * normal
    along = along / np.abs(along).max()
    return (
        f"toward {shown(toward, decimals)} is zero or along the surface normal at the anchor "
        f"({shown(normal, 3)}, world space): give a direction along the surface, e.g. toward = {shown(along, decimals)}"
    )
