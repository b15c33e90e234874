"""One render request: what to render and how, built once (by the command line) and taken by every
entry point: :func:`pipeline.stages.sequence.render_sequence`, the farm
(:func:`pipeline.stages.farm.render_on_cluster` and its chunks), wedges and reference sets.

Frozen and plain (paths, numbers, strings): it pickles for Dask, and its overrides enter each
frame's render key exactly as the separate arguments did (:meth:`RenderRequest.key_settings`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class RenderRequest:
    """Frames of a scene to render into a folder.

    Attributes:
        frames: first and last frame, inclusive.
        out_dir: where the EXRs go.
        variant: a working backend variant (see :func:`pipeline.render.variants.choose_variant`).
        resolution: ``(width, height)`` pixels instead of the scene's (None: the scene's).
        spp: samples per pixel instead of the scene's (None: the scene's).
        denoise: instead of the scene's ``render.denoise`` (None: the scene's).
        backend: the renderer backend (see :data:`pipeline.render.backend.BACKENDS`).
        force: render every frame, up to date or not.
        keep_going: a frame that fails is recorded and the next one rendered (a farm retries it);
            otherwise the first failure is raised.
        threads: render threads per process (None: every core).
        variance: render each frame's second moments too and write each layer's noise
            (``variance.*``): what reference sets are rendered with.
    """

    frames: tuple[int, int]
    out_dir: Path
    variant: str
    resolution: tuple[int, int] | None = None
    spp: int | None = None
    denoise: bool | None = None
    backend: str = "mitsuba"
    force: bool = False
    keep_going: bool = False
    threads: int | None = None
    variance: bool = False

    def chunk(self, first: int, last: int) -> RenderRequest:
        """The same request for frames ``first..last`` only (a farm's chunk)."""
        return dataclasses.replace(self, frames=(first, last))
