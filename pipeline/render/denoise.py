"""Denoising rendered frames with Intel Open Image Denoise (``pyoidn``, on the CPU).

The ray-tracing filter is given the HDR colour and two guides from the renderer's guide pass (a
quarter of the samples by default, ``render.guide_spp``): the albedo and the normal at the first
non-specular hit (see :mod:`pipeline.layers`); both are averages over the pixel's samples,
noise-free but for their pixel coverage, so they are passed as clean (passing them as noisy
measured worse: docs/explanation/decisions.md).
Thin crack walls survive because they show in both guides.
"""

from __future__ import annotations

import numpy as np

from pipeline.render.backend import RenderError


def oidn_version() -> str:
    """The Open Image Denoise library version pyoidn bundles (``"unavailable"`` without pyoidn)."""
    try:
        import pyoidn
    except ImportError:
        return "unavailable"
    return str(pyoidn.version.oidn_version)


def denoiser_description(quality: str) -> str:
    """The EXR header value naming what denoised a frame."""
    return f"oidn {oidn_version()} RT hdr albedo+normal quality={quality}"


def denoise(
    color: np.ndarray, albedo: np.ndarray, normal: np.ndarray, quality: str = "high", clean_guides: bool = True
) -> np.ndarray:
    """The denoised colour.

    Args:
        color: ``(h, w, 3)`` linear HDR RGB, >= 0.
        albedo: ``(h, w, 3)`` in [0, 1].
        normal: ``(h, w, 3)`` world-space, [-1, 1] (0 where nothing was hit).
        quality: ``high``, ``balanced`` or ``fast``.
        clean_guides: the guides carry no noise (OIDN's ``cleanAux``); False lets the denoiser
            treat them as noisy.

    Returns:
        ``(h, w, 3)`` float32.
    """
    try:
        import pyoidn
    except ImportError as error:
        raise RenderError(f"the denoiser needs pyoidn ({error}); reinstall crackle, or render with --no-denoise") from None
    colour = np.ascontiguousarray(np.maximum(np.nan_to_num(color, nan=0.0, posinf=0.0), 0.0), dtype=np.float32)
    guide_albedo = np.ascontiguousarray(np.clip(np.nan_to_num(albedo), 0.0, 1.0), dtype=np.float32)
    guide_normal = np.ascontiguousarray(np.clip(np.nan_to_num(normal), -1.0, 1.0), dtype=np.float32)
    try:
        return np.asarray(
            pyoidn.denoise(colour, guide_albedo, guide_normal, hdr=True, clean_aux=clean_guides, quality=quality),
            dtype=np.float32,
        )
    except (RuntimeError, ValueError, TypeError) as error:
        raise RenderError(f"the denoiser failed: {error}") from None
