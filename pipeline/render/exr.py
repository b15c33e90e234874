"""EXR frames: one part, the layers of :mod:`pipeline.layers` (beauty ``R,G,B,A`` and ``noisy.*``
in half, data layers in float), ZIP compression (lossless: frames are compared as references).

Files are written to a temporary name and renamed: a reader never sees half a frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR

from pipeline.atomic import replacing
from pipeline.layers import LAYERS


def exr_channels(layers: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Channel name -> ``(h, w)`` array in its stored type, for layers by name (``beauty`` first)."""
    channels: dict[str, np.ndarray] = {}
    for name, layer in LAYERS.items():
        if name not in layers:
            continue
        values = np.asarray(layers[name])
        values = values.reshape(values.shape[0], values.shape[1], -1)
        if values.shape[2] != len(layer.channels):
            raise ValueError(f"layer {name!r} has {values.shape[2]} channels, expected {len(layer.channels)}")
        dtype = np.float16 if layer.half else np.float32
        for k, channel in enumerate(layer.channel_names()):
            channels[channel] = np.ascontiguousarray(values[..., k], dtype=dtype)
    unknown = set(layers) - set(LAYERS)
    if unknown:
        raise ValueError(f"unknown layer(s) {sorted(unknown)}; known: {', '.join(LAYERS)}")
    return channels


def write_exr(path: Path, layers: dict[str, np.ndarray], attributes: dict[str, int | float | str]) -> Path:
    """Write one frame.

    Args:
        path: the ``.exr`` file.
        layers: layer name (a key of :data:`pipeline.layers.LAYERS`; ``beauty`` is required) ->
            ``(h, w, c)`` float array.
        attributes: extra header attributes (plain ints, floats, strings).
    """
    if "beauty" not in layers:
        raise ValueError("a frame needs its beauty layer")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    header.update({key: (value if isinstance(value, str) else float(value) if isinstance(value, float) else int(value))
                   for key, value in attributes.items()})
    channels = exr_channels(layers)
    path = Path(path)
    with replacing(path) as temporary:
        OpenEXR.File(header, channels).write(str(temporary))
    return path


def read_exr(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """Channels by exact name and the header of a single-part EXR."""
    with OpenEXR.File(str(path), separate_channels=True) as image:
        channels = {name: np.array(channel.pixels) for name, channel in image.channels().items()}
        return channels, dict(image.header())


def write_image(path: Path, image: np.ndarray) -> Path:
    """A float RGB image ``(h, w, 3)`` as a single-layer float EXR (environment maps, textures)."""
    image = np.asarray(image, dtype=np.float32)
    channels = {c: np.ascontiguousarray(image[..., k], dtype=np.float32) for k, c in enumerate("RGB")}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    path = Path(path)
    with replacing(path) as temporary:
        OpenEXR.File(header, channels).write(str(temporary))
    return path
