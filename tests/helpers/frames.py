"""Synthetic EXR frames for the image checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.render.exr import write_exr

H, W = 24, 32


def frame(
    seed: int = 0,
    brightness: float = 1.0,
    crack_shift: int = 0,
    depth_scale: float = 1.0,
    layers: tuple[str, ...] = ("albedo", "N", "depth", "crack"),
    size: tuple[int, int] = (H, W),
    noise: float = 0.0,
) -> dict[str, np.ndarray]:
    """A frame of smooth gradients with a crack band; ``seed`` adds small render-like noise."""
    h, w = size
    y, x = np.mgrid[0:h, 0:w] / max(h, w)
    rng = np.random.default_rng(seed)
    rgb = np.stack([0.2 + 0.5 * x, 0.3 + 0.3 * y, 0.4 + 0.1 * x * y], -1) * brightness
    rgb = rgb + noise * rng.standard_normal(rgb.shape)
    crack = np.zeros((h, w, 1))
    crack[h // 2 - 1 : h // 2 + 2, 4 + crack_shift : w - 4 + crack_shift] = 1.0
    out = {"beauty": np.concatenate([rgb, np.ones((h, w, 1))], -1).astype(np.float32)}
    values = {
        "albedo": np.stack([x, y, 0.5 + 0 * x], -1),
        "N": np.stack([0 * x, 0 * x, 1 + 0 * x], -1),
        "depth": (2.0 + x)[..., None] * depth_scale,
        "crack": crack,
    }
    out.update({name: values[name].astype(np.float32) for name in layers})
    return out


def write(folder: Path, number: int, layers: dict[str, np.ndarray]) -> Path:
    return write_exr(folder / f"shot.{number:04d}.exr", layers, {})
