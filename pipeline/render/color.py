"""Colour spaces of the frames crackle writes (issue 37, part 3), by OpenColorIO.

Mitsuba's RGB variants render in linear Rec.709 (sRGB primaries, D65 white). Every EXR says so in
its ``chromaticities`` attribute, the one Nuke and OpenImageIO read; a scene may ask for ACEScg
frames instead (``render.color_space = "acescg"``), converted by OpenColorIO's built-in ACES 2.0
config rather than by a matrix typed here, and written with AP1's chromaticities. Previews view
frames through that config's display views (ACES 2.0 SDR). Numpy and OpenColorIO only.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import PyOpenColorIO as ocio

#: OpenColorIO's built-in CG config (ACES 2.0): no file to ship, the same on every machine.
CONFIG = "ocio://cg-config-v4.0.0_aces-v2.0_ocio-v2.5"
#: The display and the view ``crackle preview --view aces2`` shows through.
DISPLAY, ACES_VIEW = "sRGB - Display", "ACES 2.0 - SDR 100 nits (Rec.709)"


@dataclass(frozen=True)
class ColorSpace:
    """A colour space frames may be written in.

    Attributes:
        name: the config's name for it.
        chromaticities: ``(red x, y, green x, y, blue x, y, white x, y)``, CIE 1931, as the EXR
            ``chromaticities`` attribute holds them.
    """

    name: str
    chromaticities: tuple[float, float, float, float, float, float, float, float]


#: ``render.color_space`` values: linear Rec.709 (what the renderer makes) and ACEScg (AP1, the
#: ACES white point).
COLOR_SPACES: dict[str, ColorSpace] = {
    "rec709": ColorSpace("Linear Rec.709 (sRGB)", (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290)),
    "acescg": ColorSpace("ACEScg", (0.713, 0.293, 0.165, 0.830, 0.128, 0.044, 0.32168, 0.33767)),
}
#: What the renderer makes.
RENDERED = "rec709"


@functools.cache
def _config() -> ocio.Config:
    return ocio.Config.CreateFromFile(CONFIG)


@functools.cache
def _processor(source: str, target: str) -> ocio.CPUProcessor:
    return _config().getProcessor(COLOR_SPACES[source].name, COLOR_SPACES[target].name).getDefaultCPUProcessor()


@functools.cache
def _view_processor(view: str) -> ocio.CPUProcessor:
    transform = ocio.DisplayViewTransform(src=COLOR_SPACES[RENDERED].name, display=DISPLAY, view=view)
    return _config().getProcessor(transform).getDefaultCPUProcessor()


def _applied(processor: ocio.CPUProcessor, rgb: np.ndarray) -> np.ndarray:
    values = np.ascontiguousarray(np.asarray(rgb, dtype=np.float32).reshape(-1, 3)).copy()
    processor.applyRGB(values)
    return values.reshape(np.shape(rgb))


def converted(rgb: np.ndarray, target: str, source: str = RENDERED) -> np.ndarray:
    """``rgb`` ``(..., 3)`` linear colours from ``source`` to ``target`` (keys of
    :data:`COLOR_SPACES`), float32, a new array."""
    if target == source:
        return np.array(rgb, dtype=np.float32)
    return _applied(_processor(source, target), rgb)


def conversion_matrix(target: str, source: str = RENDERED) -> np.ndarray:
    """``(3, 3)`` the linear map ``converted`` applies (columns: the images of the primaries):
    what a pixel's variance goes through, squared element by element."""
    return converted(np.eye(3, dtype=np.float32), target, source).T.astype(np.float64)


def displayed(rgb: np.ndarray, view: str = ACES_VIEW) -> np.ndarray:
    """Linear Rec.709 ``(..., 3)`` through the config's ``view`` of the sRGB display: display
    code values in [0, 1] (already encoded for the screen), float32."""
    return np.clip(_applied(_view_processor(view), rgb), 0.0, 1.0)
