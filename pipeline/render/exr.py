"""Writing EXR frames: one part, ``R,G,B,A`` in half, data layers in float, ZIP compression.

Channel names follow VFX conventions so that standard tools read them: ``albedo.R/G/B``,
``N.X/Y/Z``, ``depth.Z`` and the crack mask ``crack.Y`` (coverage of crack-wall first hits).
Files are written to a temporary name and renamed: a reader never sees half a frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR

from pipeline.atomic import replacing

#: Layer name -> channel suffixes, in file order.
LAYERS = {"albedo": ("R", "G", "B"), "N": ("X", "Y", "Z"), "depth": ("Z",), "crack": ("Y",)}


def write_exr(path: Path, beauty: np.ndarray, layers: dict[str, np.ndarray], attributes: dict[str, int | float | str]) -> Path:
    """Write one frame.

    Args:
        path: the ``.exr`` file.
        beauty: ``(h, w, 4)`` RGBA, written as half.
        layers: name -> ``(h, w, c)`` float arrays (names and channel counts of :data:`LAYERS`).
        attributes: extra header attributes (plain ints, floats, strings).
    """
    channels = {name: np.ascontiguousarray(beauty[..., k], dtype=np.float16) for k, name in enumerate("RGBA")}
    for name, values in layers.items():
        suffixes = LAYERS[name]
        values = values.reshape(values.shape[0], values.shape[1], -1)
        for k, suffix in enumerate(suffixes):
            channels[f"{name}.{suffix}"] = np.ascontiguousarray(values[..., k], dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    header.update({key: (value if isinstance(value, str) else float(value) if isinstance(value, float) else int(value))
                   for key, value in attributes.items()})
    path = Path(path)
    with replacing(path) as temporary:
        OpenEXR.File(header, channels).write(str(temporary))
    return path


def read_exr(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """Channels by exact name and the header of a single-part EXR."""
    with OpenEXR.File(str(path), separate_channels=True) as image:
        channels = {name: np.array(channel.pixels) for name, channel in image.channels().items()}
        return channels, dict(image.header())
