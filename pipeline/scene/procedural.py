"""Images crackle makes itself (numpy only, seeded): marble and wood-grain textures that tile, and
a studio lighting environment, so scenes need no downloaded assets.

Every function is pure: the same arguments give the same array, bit for bit.
"""

from __future__ import annotations

import numpy as np


def tiling_noise(size: int, cells: int, rng: np.random.Generator) -> np.ndarray:
    """Smooth value noise ``(size, size)`` in [0, 1] that tiles: a ``cells x cells`` lattice of random
    values, wrapped at the edges and interpolated with a quintic fade."""
    lattice = rng.random((cells, cells))
    coordinate = np.arange(size) * cells / size
    cell = np.floor(coordinate).astype(np.int64)
    fraction = coordinate - cell
    fade = fraction**3 * (fraction * (fraction * 6 - 15) + 10)
    i0, i1 = cell % cells, (cell + 1) % cells
    rows0 = lattice[i0][:, i0] * (1 - fade)[None, :] + lattice[i0][:, i1] * fade[None, :]
    rows1 = lattice[i1][:, i0] * (1 - fade)[None, :] + lattice[i1][:, i1] * fade[None, :]
    return rows0 * (1 - fade)[:, None] + rows1 * fade[:, None]


def turbulence(size: int, seed: int, octaves: int = 5, base_cells: int = 4) -> np.ndarray:
    """Fractal sum of :func:`tiling_noise` octaves ``(size, size)``, about [0, 1], tiling."""
    rng = np.random.default_rng(seed)
    total = np.zeros((size, size))
    weight_sum = 0.0
    for octave in range(octaves):
        weight = 0.5**octave
        total += weight * tiling_noise(size, base_cells * 2**octave, rng)
        weight_sum += weight
    return total / weight_sum


def marble(size: int, seed: int, color: tuple[float, float, float], veins: int = 3, contrast: float = 0.75) -> np.ndarray:
    """A tiling marble texture ``(size, size, 3)`` float32, linear RGB: ``color`` with darker veins
    that wander (sine bands distorted by turbulence; ``veins`` bands per repeat)."""
    noise = turbulence(size, seed)
    y, x = np.mgrid[0:size, 0:size] / size
    # Integer band counts along both axes keep the sine periodic over the tile.
    phase = 2 * np.pi * (veins * x + y) + 7.0 * noise
    band = np.abs(np.sin(phase)) ** 0.35  # narrow dark veins where the sine crosses zero
    fine = turbulence(size, seed + 1, octaves=4, base_cells=16)
    shade = (1 - contrast) + contrast * band
    shade *= 0.92 + 0.08 * fine
    vein_colour = np.array(color) * np.array([0.45, 0.45, 0.5])
    image = vein_colour + (np.array(color) - vein_colour) * shade[..., None]
    return np.clip(image, 0.0, 1.0).astype(np.float32)


def chessboard(size: int, seed: int, color: tuple[float, float, float], squares: int = 8) -> np.ndarray:
    """A tiling chessboard of marble ``(size, size, 3)`` float32, linear RGB: ``squares`` x ``squares``
    squares (an even count, so the tile repeats), light ones of ``color`` with dark veins, dark ones
    near black (5 % of ``color``) with light veins, as black marble has (the paper's Fig. 16: a
    marble chessboard)."""
    light = marble(size, seed, color)
    # The veins of a white marble of another seed, turned light on black: 1 on a vein, 0 between.
    veins = (1.0 - marble(size, seed + 7, (1.0, 1.0, 1.0), contrast=0.6)[..., :1]) / 0.6
    dark = np.array(color) * (0.05 + 0.3 * np.clip(veins, 0.0, 1.0))
    y, x = np.mgrid[0:size, 0:size] * squares // size
    return np.where(((x + y) % 2 == 0)[..., None], light, dark).astype(np.float32)


def wood(size: int, seed: int, color: tuple[float, float, float], rings: int = 12, contrast: float = 0.45) -> np.ndarray:
    """A tiling wood-grain texture ``(size, size, 3)`` float32, linear RGB: growth rings as bands
    across ``v`` (``rings`` per repeat) distorted by turbulence, the grain running along ``u``."""
    rng_seed = seed
    noise = turbulence(size, rng_seed, octaves=4, base_cells=2)
    streaks = turbulence(size, rng_seed + 1, octaves=3, base_cells=8)
    y, _ = np.mgrid[0:size, 0:size] / size
    ring = (rings * y + 2.5 * noise) % 1.0
    # Late wood (dark) is a narrow band; early wood (light) the rest.
    late = np.clip((ring - 0.7) / 0.3, 0.0, 1.0) ** 2
    shade = 1.0 - contrast * late - 0.12 * (streaks - 0.5)
    image = np.array(color)[None, None, :] * shade[..., None]
    return np.clip(image, 0.0, 1.0).astype(np.float32)


def baked_texture(kind: str, size: int, seed: int, color: tuple[float, float, float]) -> np.ndarray:
    """A procedural texture of ``kind`` (``marble``, ``wood``, ``chessboard``) baked at ``size``
    pixels from ``color`` with ``seed``: what a renderer and an export both take."""
    return {"marble": marble, "wood": wood, "chessboard": chessboard}[kind](size, seed, color)


def relief_normals(size: int, seed: int, strength: float, ridges: int = 6) -> np.ndarray:
    """A tiling normal map ``(size, size, 3)`` float32 of fracture-wall relief, encoded as Mitsuba's
    ``normalmap`` reads it (``(n + 1) / 2`` in the wall's tangent frame).

    The height is ``ridges`` wavy ridges per repeat running along ``u`` (Wallner lines and hackle
    cross a crack's wall in bands; their phase wanders with turbulence) plus fine noise; its slope
    is scaled so that the steepest normals lean ``atan(2 * strength)`` from the wall's (strength 0.5:
    45 degrees), and the mean lean is about a third of that.
    """
    y = np.mgrid[0:size, 0:size][0] / size
    wander = turbulence(size, seed, octaves=4, base_cells=4)
    height = 0.65 * np.sin(2 * np.pi * ridges * y + 5.0 * wander)  # periodic: an integer ridge count, tiling noise
    height = height + 0.35 * (2.0 * turbulence(size, seed + 1, octaves=4, base_cells=16) - 1.0)
    # Slopes by central differences that wrap, so the map tiles.
    du = 0.5 * (np.roll(height, -1, axis=1) - np.roll(height, 1, axis=1))
    dv = 0.5 * (np.roll(height, -1, axis=0) - np.roll(height, 1, axis=0))
    steepest = float(np.max(np.hypot(du, dv))) or 1.0
    normals = np.stack([-du / steepest * 2.0 * strength, -dv / steepest * 2.0 * strength, np.ones_like(du)], axis=-1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    return (0.5 * (normals + 1.0)).astype(np.float32)


def studio_environment(width: int = 512, height: int = 256) -> np.ndarray:
    """A studio lighting environment, latitude-longitude ``(height, width, 3)`` float32, +z up at
    the top row: a dim grey cyclorama (darker floor) lit by a large key soft box high front-left, a
    fill on the right, a strip light behind and a soft top light. Column ``width / 2`` faces -y
    (see :class:`pipeline.scene.model.Environment`)."""
    v = (np.arange(height) + 0.5) / height
    u = (np.arange(width) + 0.5) / width
    elevation = (0.5 - v)[:, None] * np.pi  # +pi/2 at the top
    azimuth = (u[None, :] - 0.5) * 2 * np.pi  # 0 at the centre column (facing -y)
    image = np.empty((height, width, 3), dtype=np.float64)
    wall = 0.06 + 0.05 * np.clip(np.sin(elevation), 0, 1)
    floor = 0.025
    base = np.where(elevation >= 0, wall, floor)
    image[:] = base[..., None] * np.array([1.0, 1.0, 1.02])

    def soft_box(
        centre_azimuth: float,
        centre_elevation: float,
        half_width: float,
        half_height: float,
        radiance: tuple[float, float, float],
        softness: float = 0.35,
    ) -> np.ndarray:
        da = (azimuth - np.radians(centre_azimuth) + np.pi) % (2 * np.pi) - np.pi
        de = elevation - np.radians(centre_elevation)
        # A rounded rectangle in angle, with a smooth falloff of ``softness`` of its size.
        qa = np.abs(da) / np.radians(half_width)
        qe = np.abs(de) / np.radians(half_height)
        edge = np.maximum(qa, qe)
        mask = np.clip((1 + softness - edge) / softness, 0.0, 1.0)
        mask = mask * mask * (3 - 2 * mask)
        return mask[..., None] * np.array(radiance)

    image += soft_box(-40.0, 35.0, 22.0, 16.0, (9.0, 8.8, 8.4))  # key, front-left, warm
    image += soft_box(60.0, 20.0, 18.0, 14.0, (2.4, 2.5, 2.7))  # fill, right, cool
    image += soft_box(180.0, 15.0, 40.0, 4.0, (5.0, 5.0, 5.2))  # strip behind: rim light
    image += soft_box(0.0, 85.0, 180.0, 8.0, (1.6, 1.6, 1.6), 0.8)  # soft top light
    return image.astype(np.float32)
