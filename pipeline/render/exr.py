"""EXR frames: one part, the layers of :mod:`pipeline.layers` (beauty ``R,G,B,A`` and ``noisy.*``
in half, data layers in float), ZIP compression (lossless: frames are compared as references).

Files are written to a temporary name and renamed: a reader never sees half a frame. Each frame's
header carries ``pixelsSha256``, the SHA-256 of its channels as stored, so that a reader can tell a
whole frame from a truncated or damaged one (:func:`verified_frame`) before trusting its header.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import OpenEXR

from pipeline.atomic import OutputError, replacing
from pipeline.errors import CrackleError
from pipeline.layers import LAYERS
from pipeline.render.color import COLOR_SPACES, RENDERED
from pipeline.validation import image_size, input_problem

#: The header attribute holding :func:`pixel_digest` of the frame's channels.
CHECKSUM = "pixelsSha256"
#: Largest EXR crackle reads (a 16384 x 16384 frame of every layer, uncompressed, is 11 GiB; a
#: frame of crackle's is tens of MiB): a bound on what a damaged or hostile file can make us read.
MAX_EXR_BYTES = 16 * 2**30
#: Most pixels an EXR crackle reads may claim in its header (the largest film it renders).
MAX_FRAME_PIXELS = 16384 * 16384


class ImageFileError(CrackleError):
    """An image file cannot be read (missing, not a regular file, too large, or not an EXR), or a
    folder of frames is ambiguous (two files of one frame number)."""


#: A frame file's number: the digits before ``.exr`` (``shot.0012.exr`` -> 12).
FRAME_NUMBER = re.compile(r"(\d+)\.exr$", re.IGNORECASE)


def frame_files(folder: Path) -> dict[int | str, Path]:
    """The EXR files of a folder by frame number (by name when a file has no number).

    Raises:
        ImageFileError: two files carry one frame number (``shot.1.exr`` and ``shot.0001.exr``): which
            one is the frame is not for crackle to guess.
    """
    files: dict[int | str, Path] = {}
    for path in sorted(Path(folder).glob("*.exr")):
        match = FRAME_NUMBER.search(path.name)
        key: int | str = int(match.group(1)) if match else path.name
        if key in files:
            raise ImageFileError(
                f"{folder}: {files[key].name} and {path.name} are both frame {key}; keep one of them "
                "(move the other out of the folder)"
            )
        files[key] = path
    return files


def pixel_digest(channels: dict[str, np.ndarray]) -> str:
    """SHA-256 of channels by name: names, types, shapes and bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(channels):
        values = np.ascontiguousarray(channels[name])
        digest.update(f"{name}\0{values.dtype.str}\0{values.shape}\0".encode())
        digest.update(values.tobytes())
    return digest.hexdigest()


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


def _header_value(value: int | float | str | tuple[float, ...]) -> int | float | str | tuple[float, ...]:
    """A header attribute as OpenEXR takes it: strings, floats, ints, and tuples of floats (the
    ``chromaticities``: eight floats)."""
    if isinstance(value, str):
        return value
    if isinstance(value, tuple):
        return tuple(float(v) for v in value)
    return float(value) if isinstance(value, float) else int(value)


def write_exr(path: Path, layers: dict[str, np.ndarray], attributes: dict[str, int | float | str | tuple[float, ...]]) -> Path:
    """Write one frame.

    Args:
        path: the ``.exr`` file.
        layers: layer name (a key of :data:`pipeline.layers.LAYERS`; ``beauty`` is required) ->
            ``(h, w, c)`` float array.
        attributes: extra header attributes (plain ints, floats, strings, tuples of floats); a
            frame without ``chromaticities`` gets linear Rec.709's (what the renderer makes).
    """
    if "beauty" not in layers:
        raise ValueError("a frame needs its beauty layer")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    header["chromaticities"] = COLOR_SPACES[RENDERED].chromaticities
    header.update({key: _header_value(value) for key, value in attributes.items()})
    channels = exr_channels(layers)
    header[CHECKSUM] = pixel_digest(channels)
    path = Path(path)
    with replacing(path) as temporary:
        try:
            OpenEXR.File(header, channels).write(str(temporary))
        except OSError:
            raise
        except Exception as error:  # OpenEXR reports a full disk or an I/O error as a plain exception
            raise OutputError(f"{path}: cannot write the frame: {error}") from None
    return path


def read_exr(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """Channels by exact name and the header of a single-part EXR.

    Raises:
        ImageFileError: not a regular file, or larger than :data:`MAX_EXR_BYTES` (OpenEXR raises
            its own exceptions for a file that is not an EXR; callers name the file).
    """
    problem = input_problem(Path(path), MAX_EXR_BYTES, "frame")
    if problem:
        raise ImageFileError(f"{path}: {problem}")
    size = image_size(Path(path))  # None: not an EXR header; OpenEXR's own read below says why
    if size is not None and not 0 < size[0] * size[1] <= MAX_FRAME_PIXELS:  # a header may claim what no memory holds
        raise ImageFileError(
            f"{path}: its header claims {size[0]:,} x {size[1]:,} pixels, more than crackle reads "
            f"({MAX_FRAME_PIXELS:,}: 16384 x 16384)"
        )
    with OpenEXR.File(str(path), separate_channels=True) as image:
        channels = {name: np.array(channel.pixels) for name, channel in image.channels().items()}
        return channels, dict(image.header())


@contextmanager
def _silenced() -> Iterator[None]:
    """OpenEXR's C library prints what it finds wrong with a file on the process's stdout and
    stderr; a damaged frame that is about to be rendered again must not break ``--json`` output."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    quiet = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(quiet, 1)
        os.dup2(quiet, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for handle in (*saved, quiet):
            os.close(handle)


def verified_frame(path: Path) -> dict | None:
    """The header of the frame at ``path`` when the file reads whole and its pixels match the
    checksum its header records; None for anything else (no file, not an EXR, truncated,
    damaged, or written without a checksum). A full read: a header alone can survive the loss
    of the pixels after it."""
    try:
        with _silenced():
            channels, header = read_exr(Path(path))
    except Exception:  # a damaged or foreign file: OpenEXR raises plain exceptions
        return None
    recorded = header.get(CHECKSUM)
    if not isinstance(recorded, str) or recorded != pixel_digest(channels):
        return None
    return header


def write_image(path: Path, image: np.ndarray) -> Path:
    """A float RGB image ``(h, w, 3)`` as a single-layer float EXR (environment maps, textures)."""
    image = np.asarray(image, dtype=np.float32)
    channels = {c: np.ascontiguousarray(image[..., k], dtype=np.float32) for k, c in enumerate("RGB")}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    path = Path(path)
    with replacing(path) as temporary:
        OpenEXR.File(header, channels).write(str(temporary))
    return path
